"""Offline analysis of a run: the figures (21), text reports, the paper's plots."""
