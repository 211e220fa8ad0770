"""YAML text to Python values with libyaml's safe loader where PyYAML was built with it
(much faster than the pure-Python one): the parameter files and the bags' metadata."""

from __future__ import annotations

import copy
import functools

import yaml

__all__ = ["load"]

_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def load(text: str):
    """``yaml.safe_load`` of ``text`` (a :class:`yaml.YAMLError` for bad YAML): a fresh copy
    of the values each call, parsed once per process and text (a study reads the same two
    parameter files for each of its thousands of runs)."""
    return copy.deepcopy(_parsed(text))


@functools.lru_cache(maxsize=64)
def _parsed(text: str):
    return yaml.load(text, Loader=_LOADER)
