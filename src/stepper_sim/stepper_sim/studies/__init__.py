"""Studies of many runs: the paper's comparison, parameter sweeps, benchmarks."""
