"""Structural checks of the source tree, run by ``make test``.

1. No import cycle among the modules of ``src/``: the imports of every module (a
   package's ``__init__`` included), those inside functions too, form a graph without a
   cycle. Importing ``a.b.c`` counts as an edge to ``a.b.c`` only, not to its parents.
2. No literal index into a signal array: rows of the contract's layouts are written
   and read through their slots (``out[PO.e_theta_rad]``), never as ``out[3]``.
   A subscript of one of :data:`SIGNAL_ARRAYS` whose index, an element of it or a
   bound of a slice of it is an integer literal is refused, in the modules of
   :data:`SIGNAL_MODULES`: the blocks, the nodes, the engine and the bag writer.
   (The CDR codec and the MCAP records index bytes, not signals.)
3. Imports point down the layers of :data:`LAYERS`: a module may import (at import time
   or inside a function) only modules of its own layer or of a lower one, so that the
   plant's parts never reach for a runner or the command line (``model/`` importing
   from ``cli/`` is refused). A module in no layer is refused too.
4. No control character but tab and newline in a source, docs or config file
   (:data:`TEXT_GLOBS`): a ``\\f`` typed for ``\\frac`` in a docstring becomes a form
   feed, which renders as a broken equation and nothing else notices.
5. A function outside the compiled blocks (no ``@njit``) fits on a screen: at most
   :data:`MAX_FUNCTION_LINES` lines, its docstring included.
6. No module takes another module's private name (``_x``, not ``__x__``): neither by
   ``from m import _x`` nor as ``m._x`` of a module it imported. What two modules share
   is public in one of them.

Prints one line per finding and exits 1 if there is any.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src"

SIGNAL_ARRAYS = {"out", "M", "P", "C", "T", "po", "co", "m", "sample", "sampled", "row", "rows"}
"""The names the blocks, the engine, the nodes and the bag writer give to signal rows:
block outputs, the engine's per-step rows and the plant's sampled row."""


SIGNAL_MODULES = (
    "stepper_control",
    "stepper_sim.model",
    "stepper_sim.nodes",
    "stepper_sim.graph.engine",
    "stepper_sim.bags.writer",
    "stepper_sim.studies.bench",
)
"""The modules (and packages) whose arrays hold signal rows."""

LAYERS = (
    ("stepper_interfaces",),
    ("stepper_control",),
    ("stepper_sim", "stepper_sim.errors", "stepper_sim.yamlfile", "stepper_sim.pacing"),
    ("stepper_sim.model",),
    ("stepper_sim.config", "stepper_sim.specs"),
    ("stepper_sim.bags",),
    ("stepper_sim.analysis", "stepper_sim.liveview"),
    ("stepper_sim.nodes",),
    ("stepper_sim.graph",),
    ("stepper_sim.studies",),
    ("stepper_sim.cli",),
)
"""The layers of the packages, lowest first: each entry a module or a package (its
modules with it). The contract, the blocks, the plant's parts, the parameter files, the
bags, their analysis and the live view, the nodes, the runners, the studies, the
command line on top."""

TEXT_GLOBS = (
    "src/**/*.py",
    "tests/**/*.py",
    "scripts/**/*.py",
    "docs/**/*.md",
    "docs/**/*.py",
    "config/**/*.yaml",
    "*.md",
    "Makefile",
)
"""The files of the control-character check."""

MAX_FUNCTION_LINES = 80
"""The longest function outside the compiled blocks, in lines from ``def`` to its end."""


def modules() -> dict[str, Path]:
    """Dotted module name -> file, for every module of the packages under ``src/``."""
    out = {}
    for pkg in sorted(SRC.glob("*/*/__init__.py")):
        base = pkg.parent.parent
        for f in sorted(pkg.parent.rglob("*.py")):
            parts = f.relative_to(base).with_suffix("").parts
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = f
    return out


def _top_level(tree: ast.Module):
    """The statements run at import: the module body and the blocks of its if/try."""
    todo = list(tree.body)
    while todo:
        node = todo.pop(0)
        yield node
        if isinstance(node, (ast.If, ast.Try)):
            for field in ("body", "orelse", "finalbody"):
                todo.extend(getattr(node, field, []))
            for h in getattr(node, "handlers", []):
                todo.extend(h.body)


def imports_of(name: str, path: Path, known: dict[str, Path], anywhere=False) -> set[str]:
    """The modules of ``known`` that module ``name`` imports at import time (with
    ``anywhere``: also inside functions)."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    tree = ast.parse(path.read_text(), str(path))
    found = set()
    for node in ast.walk(tree) if anywhere else _top_level(tree):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names if a.name in known)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            for a in node.names:
                sub = f"{target}.{a.name}"
                if sub in known:  # a submodule
                    found.add(sub)
                elif target in known:
                    found.add(target)
    found.discard(name)
    return found


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """One cycle through each strongly connected part of ``graph`` that has one."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            part = []
            while True:
                w = stack.pop()
                on.discard(w)
                part.append(w)
                if w == v:
                    break
            if len(part) > 1:
                out.append(sorted(part))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def layer_of(name: str) -> int | None:
    """The index in :data:`LAYERS` of module ``name``: its longest matching entry. An
    entry holds its submodules, unless the layers name some of them (``stepper_sim``
    holds its ``__init__`` only)."""
    every = [e for entries in LAYERS for e in entries]
    best, depth = None, -1
    for i, entries in enumerate(LAYERS):
        for e in entries:
            holds = not any(o.startswith(e + ".") for o in every)
            if (name == e or holds and name.startswith(e + ".")) and e.count(".") > depth:
                best, depth = i, e.count(".")
    return best


def upward_imports(known: dict[str, Path]) -> list[str]:
    """``module -> module`` of every import that points up :data:`LAYERS`."""
    out = []
    for name, path in known.items():
        mine = layer_of(name)
        if mine is None:
            out.append(f"{name}: in no layer of LAYERS (scripts/check_code.py)")
            continue
        for m in sorted(imports_of(name, path, known, anywhere=True)):
            theirs = layer_of(m)
            if theirs is not None and theirs > mine:
                out.append(
                    f"upward import: {name} -> {m} ({LAYERS[mine][0]} below {LAYERS[theirs][0]})"
                )
    return out


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def private_imports(name: str, path: Path, known: dict[str, Path]) -> list[str]:
    """``file:line: module._x`` of every private name of another module of ``known`` that
    module ``name`` imports or reads as an attribute of a module it imported."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    tree = ast.parse(path.read_text(), str(path))
    rel, out, modules_as = path.relative_to(ROOT), [], {}
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
            target = (
                ".".join(base + ([node.module] if node.module else []))
                if node.level
                else node.module or ""
            )
            for a in node.names:
                if f"{target}.{a.name}" in known:
                    modules_as[a.asname or a.name] = f"{target}.{a.name}"
                elif target in known and _private(a.name):
                    out.append(f"{rel}:{node.lineno}: {target}.{a.name}: a private name")
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name in known and a.asname:
                    modules_as[a.asname] = a.name
    for node in ast.walk(tree):
        if (
            isinstance(node, ast.Attribute)
            and isinstance(node.value, ast.Name)
            and node.value.id in modules_as
            and _private(node.attr)
        ):
            out.append(
                f"{rel}:{node.lineno}: {modules_as[node.value.id]}.{node.attr}: a private name"
            )
    return out


def control_characters() -> list[str]:
    """``file:line: U+XXXX`` of every control character but tab and newline in the text
    files of :data:`TEXT_GLOBS`."""
    out = []
    files = sorted({f for g in TEXT_GLOBS for f in ROOT.glob(g) if f.is_file()})
    for f in files:
        if ".venv" in f.parts or "_build" in f.parts:
            continue
        for n, line in enumerate(f.read_text(errors="replace").split("\n"), start=1):
            bad = [ch for ch in line if (ord(ch) < 32 and ch != "\t") or ord(ch) == 127]
            if bad:
                codes = ", ".join(sorted({f"U+{ord(ch):04X}" for ch in bad}))
                out.append(f"{f.relative_to(ROOT)}:{n}: control character {codes}")
    return out


def long_functions(path: Path) -> list[str]:
    """``file:line: name`` of every function of ``path`` without ``@njit`` that is longer
    than :data:`MAX_FUNCTION_LINES`."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            continue
        if any("njit" in ast.unparse(d) for d in node.decorator_list):
            continue
        n = node.end_lineno - node.lineno + 1
        if n > MAX_FUNCTION_LINES:
            rel = path.relative_to(ROOT)
            out.append(
                f"{rel}:{node.lineno}: {node.name} has {n} lines (at most {MAX_FUNCTION_LINES})"
            )
    return out


def _is_int(node) -> bool:
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
        node = node.operand
    return isinstance(node, ast.Constant) and type(node.value) is int


def _index_parts(index):
    """The parts of a subscript's index that name a position: the index itself, each
    element of a tuple, each bound of a slice (``ms.i_b_A + 1`` is a slot, not a literal)."""
    for part in index.elts if isinstance(index, ast.Tuple) else [index]:
        if isinstance(part, ast.Slice):
            yield from (b for b in (part.lower, part.upper) if b is not None)
        else:
            yield part


def literal_indices(path: Path) -> list[str]:
    """``file:line: name[...]`` of every subscript of a signal array by an integer literal."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if not (isinstance(node, ast.Subscript) and isinstance(node.value, ast.Name)):
            continue
        if node.value.id not in SIGNAL_ARRAYS:
            continue
        ints = [n for n in _index_parts(node.slice) if _is_int(n)]
        if ints:
            rel = path.relative_to(ROOT)
            out.append(f"{rel}:{node.lineno}: {ast.unparse(node)}: index a signal by its slot")
    return out


def main() -> int:
    known = modules()
    graph = {n: imports_of(n, p, known, anywhere=True) for n, p in known.items()}
    problems = [f"import cycle: {' -> '.join(c)}" for c in cycles(graph)]
    problems += upward_imports(known)
    problems += control_characters()
    for name, path in known.items():
        problems += long_functions(path)
        problems += private_imports(name, path, known)
        if any(name == m or name.startswith(m + ".") for m in SIGNAL_MODULES):
            problems += literal_indices(path)
    for line in problems:
        print(line)
    print(f"check_code: {len(known)} modules, {len(problems)} problem(s)")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
