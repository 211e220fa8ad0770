"""Running the graph: the engine's sampling loop, the launcher, the three modes."""

MODES = ("processes", "composed", "engine")
"""The modes of a run (:mod:`.modes`), here so that the CLI parses them without the blocks."""
