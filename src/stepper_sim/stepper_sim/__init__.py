"""The simulated drive and what runs it: plant model, nodes, runners, bags, analysis, CLI."""
