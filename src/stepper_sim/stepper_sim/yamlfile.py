"""YAML text to Python values with libyaml's safe loader where PyYAML was built with it
(much faster than the pure-Python one): the parameter files and the bags' metadata."""

from __future__ import annotations

import yaml

__all__ = ["load"]

_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def load(text: str):
    """``yaml.safe_load`` of ``text`` (a :class:`yaml.YAMLError` for bad YAML)."""
    return yaml.load(text, Loader=_LOADER)
