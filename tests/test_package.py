"""The three packages as ROS 2 users install them: declared dependencies that cover every
import, the launch file against the topic contract and the installed parameter files, and
``colcon build`` / ``colcon test`` of the workspace.

``launch_ros`` is not on PyPI here: the launch file runs against a stub of the launch API
that records what it builds (every action, its arguments), and the test resolves the
parameter files it names against ``setup.py``'s installed files.
"""

import ast
import os
import shutil
import subprocess
import sys
import types
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import yaml

from stepper_interfaces import contract as c
from stepper_sim.graph.launcher import EXECUTABLES

from conftest import ROOT

PACKAGES = ("stepper_interfaces", "stepper_control", "stepper_sim")

PIP = {  # import name -> the distribution setup.py names
    "numpy": "numpy",
    "scipy": "scipy",
    "numba": "numba",
    "yaml": "pyyaml",
    "matplotlib": "matplotlib",
    "rosbags": "rosbags",
    "mcap": "mcap",
    "zstandard": "zstandard",
    "distributed": "distributed",
    "tqdm": "tqdm",
    "setproctitle": "setproctitle",
    "foxglove": "foxglove-sdk",
}
ROSDEP = {  # import name -> its rosdep key, where one exists
    "numpy": "python3-numpy",
    "scipy": "python3-scipy",
    "yaml": "python3-yaml",
    "matplotlib": "python3-matplotlib",
    "tqdm": "python3-tqdm",
    "zstandard": "python3-zstandard",
    "setproctitle": "python3-setproctitle",
}
ROS = {"rclpy", "std_msgs", "sensor_msgs", "rosgraph_msgs", "rcl_interfaces", "diagnostic_msgs"}
"""Packages of the ROS distribution: package.xml names them; pip installs them as wheels."""


def _imports(pkg: str) -> set[str]:
    """The top-level modules ``pkg`` imports that are neither the standard library's nor the
    workspace's."""
    out = set()
    for f in (ROOT / "src" / pkg / pkg).rglob("*.py"):
        for n in ast.walk(ast.parse(f.read_text())):
            names = (
                [a.name for a in n.names]
                if isinstance(n, ast.Import)
                else [n.module]
                if isinstance(n, ast.ImportFrom) and n.level == 0 and n.module
                else []
            )
            out |= {x.split(".")[0] for x in names}
    return {m for m in out if m not in sys.stdlib_module_names and not m.startswith("stepper")}


def _setup_kwargs(pkg: str) -> dict:
    """What ``src/PKG/setup.py`` passes to ``setup()``."""
    import runpy

    import setuptools

    seen = {}
    real, cwd = setuptools.setup, os.getcwd()
    setuptools.setup = lambda **kw: seen.update(kw)
    try:
        os.chdir(ROOT / "src" / pkg)
        runpy.run_path("setup.py")
    finally:
        setuptools.setup = real
        os.chdir(cwd)
    return seen


def _exec_depends(pkg: str) -> set[str]:
    root = ET.parse(ROOT / "src" / pkg / "package.xml").getroot()
    return {e.text for e in root.iter("exec_depend")}


def _requirement_names(reqs) -> set[str]:
    import re

    return {re.split(r"[<>=!\[ ]", r, maxsplit=1)[0].lower() for r in reqs}


@pytest.mark.parametrize("pkg", PACKAGES)
def test_every_import_is_declared_and_every_declaration_imported(pkg):
    imports = _imports(pkg)
    if pkg == "stepper_interfaces":  # the message packages of the contract's types
        imports |= {t.type.split("/")[0] for t in c.TOPICS}
    unknown = imports - set(PIP) - ROS
    assert not unknown, f"{pkg} imports {sorted(unknown)}: map them in this test"
    pip = _requirement_names(_setup_kwargs(pkg)["install_requires"])
    assert pip - {"setuptools"} == {PIP[m] for m in imports if m in PIP}
    depends = _exec_depends(pkg)
    want = {ROSDEP[m] for m in imports if m in ROSDEP} | (imports & ROS)
    workspace = {p for p in PACKAGES if p != pkg}
    assert depends - workspace == want, (sorted(depends - workspace), sorted(want))


def test_the_installed_files_are_the_launch_file_and_every_parameter_file():
    files = dict(_setup_kwargs("stepper_sim")["data_files"])
    assert files["share/stepper_sim/launch"] == ["launch/stepper_graph.launch.py"]
    here = ROOT / "src" / "stepper_sim"
    installed = {
        (here / f).resolve()
        for key in ("share/stepper_sim/config", "share/stepper_sim/config/robustness")
        for f in files[key]
    }
    assert installed == {p.resolve() for p in (ROOT / "config").rglob("*.yaml")}


class _Recorded:
    """A stub launch object: its class name and the arguments it was built with."""

    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


def _stub_launch_api(monkeypatch):
    def module(name, **classes):
        m = types.ModuleType(name)
        for cls in classes:
            setattr(m, cls, type(cls, (_Recorded,), {}))
        monkeypatch.setitem(sys.modules, name, m)
        return m

    module("launch", LaunchDescription=1)
    module("launch.actions", DeclareLaunchArgument=1, SetEnvironmentVariable=1)
    module(
        "launch.substitutions",
        EnvironmentVariable=1,
        LaunchConfiguration=1,
        PathJoinSubstitution=1,
    )
    module("launch_ros")
    module("launch_ros.actions", Node=1)
    module("launch_ros.substitutions", FindPackageShare=1)


def _resolve(x, args: dict, share: dict):
    """A stub substitution's value with the launch arguments' defaults."""
    kind = type(x).__name__
    if kind == "LaunchConfiguration":
        return args[x.args[0]]
    if kind == "FindPackageShare":
        return share[x.args[0]]
    if kind == "PathJoinSubstitution":
        return str(Path(*(_resolve(p, args, share) for p in x.args[0])))
    if isinstance(x, dict):
        return {k: _resolve(v, args, share) for k, v in x.items()}
    return x


def test_the_launch_file_starts_the_contracts_nodes_with_the_installed_files(monkeypatch):
    _stub_launch_api(monkeypatch)
    import runpy

    path = ROOT / "src" / "stepper_sim" / "launch" / "stepper_graph.launch.py"
    ld = runpy.run_path(str(path))["generate_launch_description"]()
    actions = ld.args[0]
    declared = {
        a.args[0]: a.kwargs["default_value"]
        for a in actions
        if type(a).__name__ == "DeclareLaunchArgument"
    }
    assert set(declared) == {"config", "motor", "bag", "duration", "live"}
    env = [a for a in actions if type(a).__name__ == "SetEnvironmentVariable"]
    assert [e.args[0] for e in env] == ["ROS_AUTOMATIC_DISCOVERY_RANGE"]
    assert env[0].args[1].kwargs == {"default_value": "LOCALHOST"}
    nodes = [a.kwargs for a in actions if type(a).__name__ == "Node"]
    assert [n["name"] for n in nodes] == [c.RECORDER, *c.CONTROL_NODES, c.PLANT]
    scripts = {
        pkg: {e.split(" = ")[0] for e in _setup_kwargs(pkg)["entry_points"]["console_scripts"]}
        for pkg in ("stepper_control", "stepper_sim")
    }
    share = {"stepper_sim": str(ROOT)}  # share/stepper_sim/config/X is the repository's config/X
    for n in nodes:
        assert n["executable"] == EXECUTABLES[n["name"]][0]
        assert EXECUTABLES[n["name"]][1].startswith(n["package"] + ".")
        assert n["executable"] in scripts[n["package"]]
        for p in n["parameters"]:
            value = _resolve(p, declared, share)
            if isinstance(value, dict):
                continue
            doc = yaml.safe_load(Path(value).read_text())  # the file exists, installed
            assert "ros__parameters" in doc[n["name"]], (value, n["name"])
    recorder, plant = nodes[0]["parameters"][0], nodes[-1]["parameters"][1]
    assert set(recorder) == {"bag_path", "stop_after_s", "live"}
    assert plant["duration_s"].args == ("duration",)
    assert float(declared["duration"]) > 0


COLCON = Path(sys.executable).parent / "colcon"


@pytest.mark.graph
@pytest.mark.skipif(not COLCON.exists(), reason="colcon is not installed in this environment")
def test_colcon_builds_installs_and_tests_the_workspace(tmp_path):
    """``colcon build`` installs the launch file and the parameter files to share/, and
    ``colcon test`` runs each package's test/ folder."""
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    env["AMENT_PREFIX_PATH"] = os.pathsep.join(
        [str(Path(sys.prefix)), *filter(None, [os.environ.get("AMENT_PREFIX_PATH")])]
    )
    ws = ["--base-paths", str(ROOT / "src"), "--build-base", str(tmp_path / "build")]
    ws += ["--install-base", str(tmp_path / "install")]
    run = lambda *a: subprocess.run(  # noqa: E731
        [str(COLCON), *a], env=env, cwd=tmp_path, capture_output=True, text=True, timeout=900
    )
    r = run("build", *ws)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    share = tmp_path / "install" / "stepper_sim" / "share" / "stepper_sim"
    assert (share / "launch" / "stepper_graph.launch.py").exists()
    names = {p.name for p in (share / "config").glob("*.yaml")}
    assert names == {p.name for p in (ROOT / "config").glob("*.yaml")}
    assert (share / "config" / "robustness" / "uniform_30.yaml").exists()
    r = run("test", *ws, "--test-result-base", str(tmp_path / "results"))
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    r = run("test-result", "--test-result-base", str(tmp_path / "results"), "--all")
    lines = [x for x in r.stdout.splitlines() if x.startswith("Summary:")]
    assert r.returncode == 0 and lines and " 0 errors, 0 failures" in lines[0], r.stdout
    for pkg in PACKAGES:
        assert any((tmp_path / "results" / pkg).rglob("*.xml")), pkg
    shutil.rmtree(tmp_path / "build", ignore_errors=True)
