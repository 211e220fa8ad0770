"""Running the graph: the engine's sampling loop, the launcher, the three modes."""
