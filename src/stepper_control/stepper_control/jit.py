"""Compilation of the blocks: numba's ``njit`` where numba is installed and enabled.

Every block is written once, in numba-compatible Python over named parameter
records (:class:`typing.NamedTuple` of floats and arrays) and state records
(NamedTuples of arrays, updated in place). With numba the functions are
compiled and cached on disk; without numba, or with ``NUMBA_DISABLE_JIT=1``,
the very same source runs as plain Python.

numba's disk cache does not notice when a function that a cached function
calls changes in another file. The cache therefore lives in a folder named
after a digest of the source files of this workspace's compiled functions
(``$XDG_CACHE_HOME/stepper/numba/<digest>``, unless ``NUMBA_CACHE_DIR`` is
set): an edit of any block starts a fresh cache.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

__all__ = ["njit", "bind", "enabled", "note_law_source"]


def _cache_dir() -> str:
    import importlib.util

    roots = [Path(__file__).resolve().parent]
    sim = importlib.util.find_spec("stepper_sim")      # found, not imported
    if sim is not None and sim.submodule_search_locations:
        roots += [Path(p) for p in sim.submodule_search_locations]
    digest = hashlib.sha256()
    for root in roots:
        for f in sorted(root.rglob("*.py")) if root.is_dir() else ():
            text = f.read_bytes()
            if b"@njit" in text:                 # the files of compiled functions
                digest.update(text)
    base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
    return str(base / "stepper" / "numba" / digest.hexdigest()[:16])


os.environ.setdefault("NUMBA_CACHE_DIR", _cache_dir())

try:
    import numba
    from numba import njit

    enabled = not numba.config.DISABLE_JIT
except ImportError:  # pragma: no cover - numba is pinned; this keeps the source runnable
    numba = None
    enabled = False

    def njit(*args, **kwargs):
        """Plain Python stand-in for ``numba.njit``."""
        if args and callable(args[0]):
            return args[0]
        return lambda f: f


def bind(fn, *args):
    """``fn`` compiled (or loaded) for the types of ``args``, callable without numba's
    per-call type dispatch (about 2.5 us per NamedTuple argument); ``fn`` itself without numba.
    """
    if not enabled:
        return fn
    return fn.compile(tuple(numba.typeof(a) for a in args))


COMPOSING = ("controllers.position_step", "controllers.current_step", "engine.loop")
"""The cached functions that carry the machine code of the laws they call."""


def note_law_source(path) -> None:
    """Forget the cached code of :data:`COMPOSING` if the law file ``path``, from outside this
    workspace, changed since it was cached (numba would not notice: see the module docstring)."""
    if not enabled:
        return
    path = Path(path).resolve()
    cache = Path(numba.config.CACHE_DIR)
    mark = cache / "laws" / (hashlib.sha256(str(path).encode()).hexdigest()[:16] + ".sha256")
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    if mark.is_file() and mark.read_text() == digest:
        return
    for index in cache.rglob("*.nbi"):
        if index.name.split("-")[0] in COMPOSING:
            index.unlink(missing_ok=True)
    mark.parent.mkdir(parents=True, exist_ok=True)
    mark.write_text(digest)
