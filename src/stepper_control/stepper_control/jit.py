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
import importlib.util
import os
import types
from pathlib import Path

__all__ = ["njit", "bind", "enabled", "uncached"]


def _cache_dir() -> str:
    roots = [Path(__file__).resolve().parent]
    sim = importlib.util.find_spec("stepper_sim")  # found, not imported
    if sim is not None and sim.submodule_search_locations:
        roots += [Path(p) for p in sim.submodule_search_locations]
    digest = hashlib.sha256()
    for root in roots:
        for f in sorted(root.rglob("*.py")) if root.is_dir() else ():
            text = f.read_bytes()
            if b"@njit" in text:  # the files of compiled functions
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


def uncached(fn, **callees):
    """A twin of the compiled function ``fn`` that is never cached, calling ``callees``
    (name -> function) in place of the functions of those names; ``fn`` itself without numba.

    numba's cache index of a function lists every signature compiled for it, and reading
    the index imports the classes of all of them: a law whose record class lives in a module
    other processes cannot import (a test module, a user's file) must not be compiled into
    the cached controllers and loop. Such a law runs through these twins instead (and, being
    uncached, they never hold stale machine code of a law that changed).
    """
    if not enabled:
        return fn
    py = fn.py_func
    scope = dict(py.__globals__)
    scope.update(callees)
    twin = types.FunctionType(py.__code__, scope, py.__name__, py.__defaults__, py.__closure__)
    options = {k: v for k, v in fn.targetoptions.items() if k in ("nogil", "fastmath")}
    return numba.njit(cache=False, **options)(twin)
