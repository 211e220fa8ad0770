"""The three packages as ROS 2 users install them: declared dependencies that cover every
import, the launch file against the topic contract and the installed parameter files, and
``colcon build`` / ``colcon test`` of the workspace.

The launch file under the real ``ros2 launch`` is tests/test_ros_tools.py's; here, what it
computes before any node starts (:mod:`stepper_sim.graph.ros_launch`).
"""

import ast
import os
import re
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from stepper_interfaces import contract as c

from conftest import ROOT, ament_env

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
    "zlib_ng": "zlib-ng",
    "dask": "dask",
    "distributed": "distributed",
    "tqdm": "tqdm",
    "setproctitle": "setproctitle",
    "foxglove": "foxglove-sdk",
    "optuna": "optuna",
    "control": "control",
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
ROS = {
    "rclpy",
    "std_msgs",
    "sensor_msgs",
    "rosgraph_msgs",
    "rcl_interfaces",
    "diagnostic_msgs",
    "launch",
    "launch_ros",
}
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
        for key in (
            "share/stepper_sim/config",
            "share/stepper_sim/config/robustness",
            "share/stepper_sim/config/tune",
        )
        for f in files[key]
    }
    assert installed == {p.resolve() for p in (ROOT / "config").rglob("*.yaml")}


def test_a_relative_parameter_file_is_the_current_directorys_first_then_shares(tmp_path):
    from stepper_sim.errors import ConfigError
    from stepper_sim.graph.ros_launch import find_param_file

    here, share = tmp_path / "here", tmp_path / "share"
    for d in (here / "config", share / "config", share):
        d.mkdir(parents=True, exist_ok=True)
    (here / "config" / "a.yaml").write_text("x")
    (share / "config" / "a.yaml").write_text("x")  # share/config/config/a.yaml's mistake
    (share / "b.yaml").write_text("x")
    (here / "b.yaml").write_text("x")
    assert find_param_file("config", "config/a.yaml", share, here) == here / "config" / "a.yaml"
    assert find_param_file("config", "b.yaml", share, here) == here / "b.yaml"
    (here / "b.yaml").unlink()
    assert find_param_file("config", "b.yaml", share, here) == share / "b.yaml"
    absolute = share / "config" / "a.yaml"
    assert find_param_file("motor", str(absolute), tmp_path / "no", here) == absolute
    with pytest.raises(ConfigError) as e:
        find_param_file("motor", "c.yaml", share, here)
    assert str(e.value) == (
        f"motor:=c.yaml: no such parameter file; tried {here / 'c.yaml'}, {share / 'c.yaml'}"
    )


def test_the_launch_checks_its_arguments_and_gives_the_nodes_what_stepper_run_does(tmp_path):
    import json

    from stepper_sim.errors import ConfigError
    from stepper_sim.graph.launcher import run_params
    from stepper_sim.graph.ros_launch import ARGUMENTS, LAUNCH_ORDER, launch_spec

    args = {name: default for name, default, _ in ARGUMENTS}
    args["bag"] = str(tmp_path / "bag")
    spec = launch_spec(dict(args, live="8765"), ROOT / "config", tmp_path)
    assert spec.config == ROOT / "config" / "adaptive_learning_n15.yaml"
    assert spec.duration_s == float(args["duration"]) and spec.live == "8765"
    params = run_params(spec)
    assert set(params) == set(LAUNCH_ORDER) and LAUNCH_ORDER[0] == c.RECORDER
    assert params[c.PLANT]["require_recorder"] is True
    info = json.loads(params[c.RECORDER]["run_info"])
    assert info["stepper.controller_set"] == "adaptive_learning_n15"
    assert json.loads(info["stepper.params"]) == spec.params
    for bad, words in [
        ({"duration": "soon"}, "duration:=soon: expected seconds"),
        ({"duration": "-1"}, "must be in [0, 1e6] s"),
        ({"live": "host:port"}, "live:='host:port': expected [HOST:]PORT"),
        ({"bag": str(tmp_path)}, "exists already"),
        ({"config": "nope.yaml"}, "config:=nope.yaml: no such parameter file"),
    ]:
        with pytest.raises(ConfigError, match=re.escape(words)):
            launch_spec(dict(args, **bad), ROOT / "config", tmp_path)


def test_a_node_that_ends_the_run_is_named_with_its_reason():
    from stepper_sim.graph.ros_launch import _exit_text

    assert _exit_text(c.POSITION_CONTROLLER, -9) == (
        "node position_controller was killed by SIGKILL: the run is stopped"
    )
    assert "drive tripped (exit status 3" in _exit_text(c.PLANT, 3)
    assert _exit_text(c.RECORDER, 2).startswith("node bag_recorder failed (exit status 2")
    assert "stopped before the run ended" in _exit_text(c.SPEED_FILTER, 0)


COLCON = Path(sys.executable).parent / "colcon"


@pytest.mark.graph
@pytest.mark.skipif(not COLCON.exists(), reason="colcon is not installed in this environment")
def test_colcon_builds_installs_and_tests_the_workspace(tmp_path):
    """``colcon build`` installs the launch file and the parameter files to share/, and
    ``colcon test`` runs each package's test/ folder."""
    env = ament_env()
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
