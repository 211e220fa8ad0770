"""Every shell command in README.md, CONTRIBUTING.md and the docs' getting-started and
how-to pages, checked against what it calls: ``stepper`` commands parse with the CLI's own
parser and name files that exist; ``make`` targets exist in the Makefile; a node's
``--ros-args`` name parameters it declares and parameter files that exist; ``ros2
run|launch|param`` name installed executables, launch arguments and parameters; scripts
exist. A stale option, file or parameter fails here.
"""

import re
import shlex
import sys
from pathlib import Path

import pytest

from stepper_interfaces import contract as c
from stepper_sim.cli import build_parser
from stepper_sim.config import NODE_SPECS
from stepper_sim.graph.launcher import EXECUTABLES
from stepper_sim.graph.ros_launch import ARGUMENTS
from stepper_sim.nodes.bag_recorder import RECORDER_PARAMS

from conftest import ROOT

PAGES = [
    ROOT / "README.md",
    ROOT / "CONTRIBUTING.md",
    ROOT / "docs" / "getting-started.md",
    ROOT / "docs" / "results.md",
    ROOT / "docs" / "envelope.md",
    *sorted((ROOT / "docs" / "howto").glob("*.md")),
]
NODES = {exe: node for node, (exe, _module) in EXECUTABLES.items()}
SKIPPED = {"export", "source", "cd", "dask", "pip", "git", "colcon", "setarch"}
"""Commands of other tools, or of the shell: not this project's to check."""


def commands(path: Path) -> list[tuple[int, str]]:
    """(line number, command) of every shell command in the indented or fenced blocks of
    ``path``: lines whose first word is a command of this project or of ROS, with
    backslash continuations joined and comments cut."""
    lines = path.read_text().splitlines()
    out, fenced, i = [], False, 0
    while i < len(lines):
        raw = lines[i]
        if raw.strip().startswith("```"):
            fenced = not fenced
            i += 1
            continue
        text = raw[4:] if raw.startswith("    ") and not fenced else raw if fenced else None
        start = i
        while text is not None and text.rstrip().endswith("\\") and i + 1 < len(lines):
            i += 1
            text = text.rstrip()[:-1] + " " + lines[i].strip()
        i += 1
        if text is None:
            continue
        try:
            words = shlex.split(text, comments=True)
        except ValueError:
            continue
        if not words:
            continue
        first = words[0].removeprefix(".venv/bin/")
        if first in {"stepper", "make", "ros2", "python", *NODES, *SKIPPED} and not (
            len(words) > 1 and words[1].endswith(":")  # program output ("stepper run: ...")
        ):
            # shown as refused on purpose: its quoted answer (tests/test_ros_tools.py)
            refused = text.partition("#")[2].strip().partition(":")[2].strip()
            refused = (
                refused.strip('"') if text.partition("#")[2].strip().startswith("refused") else ""
            )
            out.append((start + 1, " ".join(shlex.quote(w) for w in words), refused))
    return out


ALL = [(p, n, cmd, refused) for p in PAGES for n, cmd, refused in commands(p)]


def _specs(node: str) -> dict:
    if node == c.RECORDER:
        specs = RECORDER_PARAMS
    elif node == "bag_player":
        from stepper_sim.nodes.bag_player import PLAYER_PARAMS as specs
    elif node == c.PLANT:
        from stepper_sim.nodes.motor_plant import RUN_PARAMS

        specs = (*NODE_SPECS[node]({}, ""), *RUN_PARAMS)
    else:
        specs = NODE_SPECS[node]({}, "")
    from stepper_interfaces.node_utils import startup_param_specs

    return {s.name: s for s in (*specs, *startup_param_specs())}


def _check_files(words):
    for w in words:
        for part in w.split("=", 1)[-1:]:
            if re.fullmatch(r"(config|scripts|examples)/[\w./-]+\.(yaml|py)", part):
                assert (ROOT / part).exists(), f"{part} does not exist"


def _check_ros_args(node: str, args: list[str]):
    specs = _specs(node)
    assert args[:1] == ["--ros-args"], args
    it = iter(args[1:])
    for a in it:
        if a == "--params-file":
            assert (ROOT / next(it)).exists()
        elif a == "-p":
            name = next(it).split(":=", 1)[0]
            assert name in specs, f"{node} declares no parameter {name!r}"
        elif a == "-r":
            next(it)
        else:
            raise AssertionError(f"unexpected ROS argument {a!r}")


def _makefile_targets() -> set[str]:
    text = (ROOT / "Makefile").read_text()
    return {m.group(1) for m in re.finditer(r"^([\w-]+):", text, re.M)}


def test_the_pages_have_commands():
    assert len(ALL) > 40
    per_page = {p.name for p, _, _, _ in ALL}
    assert {"README.md", "nodes-by-hand.md", "run-the-graph.md", "live.md"} <= per_page


@pytest.mark.parametrize(
    "path,line,cmd,refused", ALL, ids=[f"{p.relative_to(ROOT)}:{n}" for p, n, _, _ in ALL]
)
def test_a_documented_command_is_current(path, line, cmd, refused):
    words = shlex.split(cmd)
    first = words[0].removeprefix(".venv/bin/")
    if first in SKIPPED:
        return
    if first == "stepper":
        try:
            build_parser().parse_args(words[1:])
        except SystemExit as exc:
            raise AssertionError(f"`{cmd}` does not parse (exit {exc.code})") from None
        _check_files(words)
    elif first == "make":
        targets = [w for w in words[1:] if "=" not in w and not w.startswith("-")]
        assert set(targets) <= _makefile_targets(), targets
    elif first == "python":
        script = next(w for w in words[1:] if not w.startswith("-"))
        assert (ROOT / script).exists() or script == "-m", script
    elif first in NODES:
        _check_ros_args(NODES[first], words[1:])
    elif first == "ros2":
        verb = words[1]
        if verb == "run":
            pkg, exe = words[2], words[3]
            assert exe in NODES and EXECUTABLES[NODES[exe]][1].startswith(pkg + ".")
            _check_ros_args(NODES[exe], words[4:])
        elif verb == "launch":
            assert words[2:4] == ["stepper_sim", "stepper_graph.launch.py"], words
            declared = {name for name, _, _ in ARGUMENTS}
            assert {w.split(":=")[0] for w in words[4:] if not w.startswith("-")} <= declared
            assert {w for w in words[4:] if w.startswith("-")} <= {"--show-args"}
        elif verb == "param":
            node, name = words[3].lstrip("/"), words[4]
            assert name in _specs(node), f"{node} declares no parameter {name!r}"
            read_only = refused.startswith("Trying to set a read-only parameter")
            assert _specs(node)[name].tunable != read_only, f"{node}.{name}: tunable?"
            if refused and not read_only:  # a tunable one refused: by its type or range
                spec = _specs(node)[name]
                assert name in refused or "Wrong parameter type" in refused, refused
                if "out of range" in refused:
                    assert f"Min: {spec.lo}" in refused, (refused, spec.rule())
        elif verb in ("topic", "bag"):
            topic = next((w for w in words[2:] if w.startswith("/")), None)
            assert topic is None or topic in c.TOPIC_BY_NAME or topic.startswith("/bags")
        else:
            raise AssertionError(f"an unchecked ros2 verb: {verb}")


def test_the_generated_reference_covers_every_node_law_and_command(tmp_path):
    sys.path.insert(0, str(ROOT / "docs" / "_ext"))
    try:
        import stepper_reference
    finally:
        sys.path.pop(0)
    from stepper_control.laws import CURRENT_LAWS, POSITION_LAWS
    from stepper_sim.cli import subparsers

    pages = {p.name: p.read_text() for p in stepper_reference.write_pages(tmp_path)}
    params = pages["parameters.md"]
    for node in (c.PLANT, c.SPEED_FILTER, c.POSITION_CONTROLLER, c.CURRENT_CONTROLLER):
        assert f"## {node}" in params
    for law in [*POSITION_LAWS, *CURRENT_LAWS]:
        assert f"law `{law}`" in params
    for spec in RECORDER_PARAMS:
        assert f"| `{spec.name}` |" in params
    assert all(f"| `{t.name}` |" in pages["topics.md"] for t in c.TOPICS)
    for sub in subparsers(build_parser()):
        assert f"## `stepper {sub.prog.split()[-1]}`" in pages["cli.md"]
    assert "| 3 | the drive tripped" in pages["exit-codes.md"]


NEWCOMER = [
    ROOT / "README.md",
    ROOT / "docs" / "getting-started.md",
    ROOT / "docs" / "results.md",
    ROOT / "docs" / "envelope.md",
    *sorted((ROOT / "docs" / "howto").glob("*.md")),
]
"""The pages in the order a newcomer reads them, after ``make run``."""


def test_the_pages_runs_write_no_bag_an_earlier_command_wrote(tmp_path, monkeypatch):
    """``make run`` first, then every page's ``stepper run`` and ``ros2 launch`` in order:
    none is refused for a bag that ``make run`` or a command before it wrote (each names a
    bag of its own, says --overwrite, or takes the default, which is new each run)."""
    from stepper_sim.cli.runs import bag_for

    monkeypatch.chdir(tmp_path)  # the default bags are made here, not in the checkout
    make = shlex.split(re.search(r"stepper run (.*)", _make_run_recipe()).group(1))
    written = {Path(make[make.index("--bag") + 1])}
    parser = build_parser()
    for page in NEWCOMER:
        for n, cmd, refused in commands(page):
            words = [w.removeprefix(".venv/bin/") for w in shlex.split(cmd)]
            if refused or "--help" in words:
                continue
            if words[:2] == ["stepper", "run"]:
                a = parser.parse_args(words[1:])
                if a.no_bag:
                    continue
                bag = bag_for(a, Path(a.config).stem)
                overwrite = a.overwrite
            elif words[:2] == ["ros2", "launch"]:
                given = dict(w.split(":=", 1) for w in words if ":=" in w)
                if "--show-args" in words or "bag" not in given:
                    continue
                bag, overwrite = Path(given["bag"]), False
            else:
                continue
            where = f"{page.name}:{n}: {cmd}"
            assert overwrite or bag not in written, f"{where}: {bag} is written before it"
            written.add(bag)
            bag.mkdir(parents=True, exist_ok=True)  # as the run leaves it


def _make_run_recipe() -> str:
    text = (ROOT / "Makefile").read_text()
    recipe = text.split("\nrun:", 1)[1].split("\n\n", 1)[0]
    return " ".join(line.strip().rstrip("\\") for line in recipe.splitlines())
