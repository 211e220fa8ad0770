"""Compilation of the blocks: numba's ``njit`` where numba is installed and enabled.

Every block is written once, in numba-compatible Python over named parameter
records (:class:`typing.NamedTuple` of floats and arrays) and state records
(NamedTuples of arrays, updated in place). With numba the functions are
compiled and cached on disk; without numba, or with ``NUMBA_DISABLE_JIT=1``,
the very same source runs as plain Python.

numba itself, and its compiler's target context, are imported on the first call
of a compiled function, not when a block module is imported: a process that runs
only functions compiled ahead of time (:func:`aot_find`) never imports it
(docs/performance.md, import costs).

numba's disk cache does not notice when a function that a cached function
calls changes in another file, nor when a module-level value it froze in (a
slot of the contract's layouts) changes. The cache is therefore keyed on the
source: it lives in a folder named after :data:`SOURCE_DIGEST`, the SHA-256 of
every ``.py`` file of the three packages ``stepper_interfaces``,
``stepper_control`` and ``stepper_sim`` (their paths within the package and
their bytes), of the Python version and of numba's and numpy's versions:
``$XDG_CACHE_HOME/stepper/numba/<digest>``, or ``$NUMBA_CACHE_DIR/<digest>``
when ``NUMBA_CACHE_DIR`` is set. An edit of any file of the packages starts a
fresh cache, so that no compiled code, ahead-of-time module (the ``aot``
folder) or stored record (:func:`stored`, the ``records`` folder) of another
source is ever found. The price: after an edit of any file, even one that
compiled code does not read, the first run compiles again (1-2 min for the
ahead-of-time module, ``make`` does it).

The ahead-of-time module is built with ``numba.pycc`` (:func:`aot_build`),
pending deprecation since numba 0.57 and kept here with numba pinned in
``requirements.txt`` (0.68.1) and bounded to 0.68 in ``setup.py``, and with
setuptools pinned beside it (pycc's build needs it; Python 3.12's ``venv`` no
longer ships it). pycc's wrapper holds the GIL, so the build
subclasses its ``Flags`` to release it. When pycc goes away, or its build
fails, the blocks run as numba's just-in-time functions from the same disk
cache: the same machine code, the same numbers, and each process then imports
numba and its target context and loads the cache (about 0.6 s more at start-up
per process, docs/performance.md, import costs) -- a warning says so
(:func:`fallback`). The replacement path is numba's cache alone, or an
extension built from the same functions by another ahead-of-time compiler.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import importlib.machinery
import importlib.util
import json
import os
import shutil
import sys
import types
import warnings
from pathlib import Path

import numpy as np

__all__ = [
    "njit",
    "bind",
    "enabled",
    "uncached",
    "on_numba",
    "type_key",
    "recording",
    "aot_build",
    "aot_find",
    "aot_path",
    "aot_built",
    "stored",
    "fallback",
    "building",
    "plain_warning",
    "aot_listing",
    "SOURCE_DIGEST",
    "PACKAGES",
    "package_roots",
    "source_digest",
]


PACKAGES = ("stepper_interfaces", "stepper_control", "stepper_sim")
"""The packages whose sources the compiled code's cache is keyed on."""


def package_roots() -> list[Path]:
    """The folders of :data:`PACKAGES` as they would be imported (found, not imported)."""
    roots = []
    for name in PACKAGES:
        spec = importlib.util.find_spec(name)
        if spec is not None and spec.submodule_search_locations:
            roots += [Path(p) for p in spec.submodule_search_locations]
    return roots


@functools.cache
def _version_file(package: str, name: str) -> str:
    """The text of ``package``'s version file ``name`` (found, not imported; "" if none),
    read once per process: cheaper at start-up than importlib.metadata, which every process
    would import."""
    spec = importlib.util.find_spec(package)
    if spec is None or not spec.submodule_search_locations:
        return ""
    try:
        return (Path(spec.submodule_search_locations[0]) / name).read_text()
    except OSError:
        return ""


def source_digest(roots) -> str:
    """The digest of the sources under ``roots`` (every ``.py`` file, by its path within
    its root and its bytes), of the Python version and of numba's and numpy's versions."""
    digest = hashlib.sha256()
    numba_version = _version_file("numba", "_version.py")
    digest.update(f"{sys.version_info[:3]} {numba_version} {np.__version__}".encode())
    for root in roots:
        root = Path(root)
        for f in sorted(root.rglob("*.py")) if root.is_dir() else ():
            digest.update(f"{root.name}/{f.relative_to(root).as_posix()}\0".encode())
            digest.update(f.read_bytes())
    return digest.hexdigest()[:16]


SOURCE_DIGEST = source_digest(package_roots())
"""The digest of this workspace's sources that names the compiled code's cache."""


def _cache_dir() -> str:
    given = os.environ.get("NUMBA_CACHE_DIR")
    if given and Path(given).name == SOURCE_DIGEST:  # set by this module in a parent
        return given
    if given:
        return str(Path(given) / SOURCE_DIGEST)
    base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
    return str(base / "stepper" / "numba" / SOURCE_DIGEST)


os.environ["NUMBA_CACHE_DIR"] = _cache_dir()

enabled = (
    importlib.util.find_spec("numba") is not None
    and int(os.environ.get("NUMBA_DISABLE_JIT", "0") or 0) == 0
)
"""Whether the blocks are compiled (numba installed, ``NUMBA_DISABLE_JIT`` unset or 0)."""

_numba = None
_hooks: list = []


def on_numba(hook) -> None:
    """Call ``hook(numba)`` when numba is imported (at once if it is already): the place for
    numba extensions (overloads), which must exist before anything compiles."""
    if _numba is not None:
        hook(_numba)
    else:
        _hooks.append(hook)


def _load():
    """numba, imported once; the hooks of :func:`on_numba` run first."""
    global _numba
    if _numba is None:
        import numba
        from numba.extending import typeof_impl

        @typeof_impl.register(Lazy)
        def _typeof_lazy(val, c):  # a compiled function seen by numba: its dispatcher
            return typeof_impl(val.dispatcher, c)

        _numba = numba
        for hook in _hooks:
            hook(numba)
        _hooks.clear()
    return _numba


class Lazy:
    """A function of :func:`njit`: numba is imported, and the function compiled (or loaded
    from the cache), on first use. Attributes other than ``py_func`` are the dispatcher's."""

    def __init__(self, fn, options: dict):
        functools.update_wrapper(self, fn)
        self.py_func = fn
        self.options = options
        self._dispatcher = None

    @property
    def dispatcher(self):
        """numba's dispatcher of the function."""
        if self._dispatcher is None:
            self._dispatcher = _load().njit(**self.options)(self.py_func)
        return self._dispatcher

    def __call__(self, *args):
        return self.dispatcher(*args)

    def __getattr__(self, name):  # compile, overloads, targetoptions, ...
        if name.startswith("_"):  # not the dispatcher's (and no recursion before __init__)
            raise AttributeError(name)
        return getattr(self.dispatcher, name)


def njit(*args, **kwargs):
    """``numba.njit``, imported and applied on first use (:class:`Lazy`); the function itself
    without numba.

    A function of this project's :data:`PACKAGES` is compiled without numba's reference
    counting of arrays (``_nrt=False``) unless it says otherwise: a block allocates nothing
    in a step (its scratch is in its state), and the counts' atomic increments and
    decrements, on every view and record field an inlined call passes, were 38 % of the
    loop's time (docs/performance.md). One that allocates (the bag's walks) passes
    ``_nrt=True``. Another module's function (a user's law) keeps numba's default."""
    if args and callable(args[0]):
        return njit(**kwargs)(args[0])
    if not enabled:
        return lambda f: f

    def wrap(f):
        options = dict(kwargs)
        if f.__module__.split(".")[0] in PACKAGES:
            options.setdefault("_nrt", False)
        return Lazy(f, options)

    return wrap


_warned: set[str] = set()
_building = False


@contextlib.contextmanager
def building():
    """The install step: the ahead-of-time module is missing because it is being built,
    which is not a fallback to warn of."""
    global _building
    outer, _building = _building, True
    try:
        yield
    finally:
        _building = outer


def fallback(cause: str, cost: str) -> None:
    """One warning line on stderr, once per process and cause, where a slower path is
    taken: what caused it and what it costs. A fallback that changes the speed by 1.5x or
    more must never be silent."""
    if cause not in _warned:
        _warned.add(cause)
        print(f"stepper: warning: {cause}; {cost}", file=sys.stderr, flush=True)


PLAIN_COST = (
    "the blocks run as plain Python, about 100x slower than compiled (a run of 36 s "
    "simulated takes minutes)"
)


def plain_warning() -> None:
    """:func:`fallback` for plain-Python mode (numba missing or ``NUMBA_DISABLE_JIT``)."""
    why = (
        "numba is not installed"
        if importlib.util.find_spec("numba") is None
        else ("NUMBA_DISABLE_JIT is set")
    )
    fallback(f"{why}: plain-Python mode", PLAIN_COST)


JIT_COST = (
    "numba's just-in-time code runs instead: numba and its target context are imported "
    "(about 0.6 s more a process) and the code is loaded from numba's cache, or compiled "
    "(30-60 s) where it is empty; `python -m stepper_sim.graph.engine` builds the module"
)


def bind(fn, *args):
    """``fn`` compiled (or loaded) for the types of ``args``, callable without numba's
    per-call type dispatch, which costs microseconds per NamedTuple argument; ``fn`` itself
    without numba.

    Where the install step compiled ``fn`` ahead of time for exactly these types
    (:func:`aot_find`), that function is returned and numba is not imported.
    """
    if not enabled:
        plain_warning()
        return fn
    if _recorded is not None:
        _recorded.append((fn, args))
    ahead = aot_find(fn, args)
    if ahead is not None:
        return ahead
    numba = _load()
    return fn.dispatcher.compile(tuple(numba.typeof(a) for a in args))


_recorded: list | None = None


@contextlib.contextmanager
def recording():
    """Collect the ``(fn, args)`` of every :func:`bind` call made inside the block: the
    entry points that the install step compiles ahead of time (:func:`aot_build`)."""
    global _recorded
    outer, _recorded = _recorded, []
    try:
        yield _recorded
    finally:
        _recorded = outer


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
    options = {k: v for k, v in fn.options.items() if k in ("nogil", "fastmath", "_nrt")}
    return Lazy(twin, dict(cache=False, **options))


def type_key(x):
    """The numba type of ``x`` as plain data, computed without numba: NamedTuples by class,
    arrays by dtype, dimensions, layout and writeability, scalars by kind. Two values with the
    same key take the same machine code; an ahead-of-time function is called only with
    arguments of the key it was compiled for."""
    if isinstance(x, np.ndarray):
        f = x.flags
        layout = "C" if f.c_contiguous else "F" if f.f_contiguous else "A"
        return ["array", x.dtype.str, x.ndim, layout, bool(f.writeable), bool(f.aligned)]
    if isinstance(x, tuple) and hasattr(type(x), "_fields"):
        cls = type(x)
        return [f"{cls.__module__}.{cls.__qualname__}", [type_key(v) for v in x]]
    if isinstance(x, (bool, np.bool_)):
        return "bool"
    if isinstance(x, np.number):
        return x.dtype.str
    if isinstance(x, (int, float)):
        return type(x).__name__
    raise TypeError(f"no ahead-of-time type for {type(x).__name__}")


AOT_MODULE = "stepper_blocks"
"""The extension module of the functions compiled ahead of time, in the cache's ``aot``."""


def _cache(folder: str) -> Path:
    """A folder of the compiled code's digest-named cache (``NUMBA_CACHE_DIR``)."""
    return Path(os.environ["NUMBA_CACHE_DIR"]) / folder


def _aot_dir() -> Path:
    return _cache("aot")


def aot_path(module: str = AOT_MODULE) -> Path:
    """Where the ahead-of-time module of this source is (built or not)."""
    return _aot_dir() / f"{module}{importlib.machinery.EXTENSION_SUFFIXES[0]}"


def _entry_key(fn, args) -> str:
    """What an ahead-of-time function is found by: the compiled function and the
    :func:`type_key` of its arguments."""
    py = fn.py_func
    return json.dumps([f"{py.__module__}:{py.__qualname__}", [type_key(a) for a in args]])


def aot_build(entries, module: str = AOT_MODULE) -> Path:
    """Compile ``entries`` (pairs of a compiled function and example arguments) ahead of time
    into the extension module ``module`` of the cache, with the GIL released; returns its
    path. The same source and the same machine code as the just-in-time functions; needs a C
    compiler (build time only). :func:`aot_find` then finds each by function and types."""
    numba = _load()
    import tempfile

    import numba.pycc.compiler as pycc_compiler
    from numba.pycc import CC

    final = _aot_dir()
    final.mkdir(parents=True, exist_ok=True)
    # built in a folder of its own beside the module, then renamed into place: a reader
    # (another checkout of this source, which shares the cache) sees the old module or the
    # new one, never neither, and a process that loaded the old one keeps its file
    out = Path(tempfile.mkdtemp(prefix=f".{module}-build-", dir=final))
    cc = CC(module)
    cc.output_dir = str(out)
    cc.verbose = False
    manifest = {}
    for fn, args in entries:
        key = _entry_key(fn, args)
        if key in manifest.values():
            continue
        export = f"f{len(manifest)}"
        argtys = tuple(numba.typeof(a) for a in args)
        fn.dispatcher.compile(argtys)
        cc.export(export, fn.dispatcher.overloads[argtys].signature)(fn.py_func)
        manifest[export] = key
    compile_extra = pycc_compiler.compile_extra
    nrt = {fn.py_func: fn.options.get("_nrt", True) for fn, _ in entries}

    def _compile_extra(typingctx, targetctx, func, args, return_type, flags, **kw):
        flags = flags.copy()
        flags.release_gil = True  # pycc's wrapper holds the GIL unless told otherwise
        flags.nrt = nrt[func]  # each export with its function's reference counting
        return compile_extra(typingctx, targetctx, func, args, return_type, flags, **kw)

    pycc_compiler.compile_extra = _compile_extra
    try:
        cc.compile()
        built = out / aot_path(module).name
        (out / _listing(module).name).write_text(json.dumps(manifest, indent=0))
        os.replace(built, aot_path(module))  # the module first: a listing names its exports
        os.replace(out / _listing(module).name, _listing(module))
    finally:
        pycc_compiler.compile_extra = compile_extra
        shutil.rmtree(out, ignore_errors=True)
    _aot_module.cache_clear()
    return aot_path(module)


@contextlib.contextmanager
def aot_lock(module: str = AOT_MODULE):
    """Held while this source's ahead-of-time module is built: a second build of the same
    source (another checkout, or a parallel ``make``) waits for the first, then finds the
    module built (``flock`` on a file beside it; released if the holder dies)."""
    import fcntl

    _aot_dir().mkdir(parents=True, exist_ok=True)
    with open(_aot_dir() / f".{module}.lock", "w") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def aot_built(module: str = AOT_MODULE) -> bool:
    """Whether the ahead-of-time module of this source was built (its listing is written
    last)."""
    return aot_path(module).exists() and _listing(module).exists()


def _listing(module: str) -> Path:
    return _aot_dir() / f"{module}.json"


@functools.cache
def _aot_module(module: str):
    """(the extension module, {key: export name}), or (None, {}) when it was not built or
    does not load here (another numpy ABI, say: then numba's functions run, with a warning)."""
    path, listing = aot_path(module), _listing(module)
    if not enabled or not aot_built(module):
        return None, {}
    try:
        spec = importlib.util.spec_from_file_location(module, path)
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        table = {key: export for export, key in json.loads(listing.read_text()).items()}
    except (ImportError, OSError, ValueError, AttributeError) as exc:
        warnings.warn(f"{path} does not load ({exc}); numba's functions run", RuntimeWarning)
        return None, {}
    sys.modules.setdefault(module, mod)
    return mod, table


def aot_find(fn, args, module: str = AOT_MODULE):
    """``fn`` compiled ahead of time (:func:`aot_build`) for the :func:`type_key` of ``args``,
    or None (then numba's just-in-time function must run)."""
    mod, table = _aot_module(module)
    if mod is None:
        if enabled and not aot_built(module) and not _building:
            fallback(
                f"the ahead-of-time module of this source is not built ({aot_path(module)})",
                JIT_COST,
            )
        return None
    try:
        key = _entry_key(fn, args)
    except (TypeError, AttributeError):
        return None
    export = table.get(key)
    if export is None:
        name = json.loads(key)[0]
        built = [k for k in table if json.loads(k)[0] == name]
        if built:  # built for other argument types: a miss
            where = _first_difference(json.loads(key)[1], json.loads(built[0])[1])
            fallback(
                f"{name} was built ahead of time for other argument types ({where})", JIT_COST
            )
        return None
    return getattr(mod, export)


def _first_difference(a, b, path="arguments") -> str:
    """Where two :func:`type_key` trees first differ, as text."""
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        for i, (x, y) in enumerate(zip(a, b)):
            if x != y:
                return _first_difference(x, y, f"{path}[{i}]")
    return f"{path}: {a} where {b} was built"


def aot_listing(module: str = AOT_MODULE) -> dict:
    """``{export: [function, argument type keys]}`` of the built ahead-of-time module, or
    {} where it is not built."""
    if not aot_built(module):
        return {}
    try:
        return {k: json.loads(v) for k, v in json.loads(_listing(module).read_text()).items()}
    except (OSError, ValueError):
        return {}


def stored(fn):
    """``fn(*scalars) -> ndarray`` kept on disk, in the compiled code's cache, by its
    arguments, its name, :data:`SOURCE_DIGEST` (so every function it calls in the packages)
    and scipy's version: for the builders of parameter records that call scipy (a Riccati
    equation, a matrix exponential), so that a run whose records were built before does
    not import scipy. The array is the one ``fn`` returned, bit for bit; a process reads
    each from disk once and returns a fresh copy of it at each call.
    """
    read: dict = {}  # by file: what this process read or built

    @functools.wraps(fn)
    def wrapper(*args):
        if any(not isinstance(a, (int, float)) for a in args):
            raise TypeError(f"{fn.__qualname__}: stored() takes scalar arguments only")
        key = repr((SOURCE_DIGEST, fn.__module__, fn.__qualname__, fn.__defaults__, args))
        scipy = _version_file("scipy", "version.py")
        name = f"{hashlib.sha256((key + scipy).encode()).hexdigest()[:32]}.npy"
        path = _cache("records") / name
        if path not in read:
            read[path] = _stored(fn, args, path)
        return read[path].copy()

    return wrapper


def _stored(fn, args, path: Path) -> np.ndarray:
    """:func:`stored`'s array of ``fn(*args)``: read from ``path``, else built and written
    there."""
    try:
        return np.load(path)
    except (OSError, ValueError):
        pass
    out = np.asarray(fn(*args))
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        with open(tmp, "wb") as f:
            np.save(f, out)
        os.replace(tmp, path)  # whole or not at all, whoever writes it at the same time
    except OSError:
        pass
    return out
