"""The compiled code's cache follows every source it reads; every slower path says so once.

The cache folder is named after a digest of the three packages' sources: an edit of a
layout of the contract (a value the compiled loop freezes in) gives another folder, so the
code compiled from the old contract is never found. Each fallback that costs 1.5x or more
prints one warning line per process that names the cause and the cost.
"""

import os
import shutil
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from stepper_control import jit

from conftest import CONFIG, ROOT

SRC = ROOT / "src"
PACKAGE_DIRS = {
    "stepper_interfaces": SRC / "stepper_interfaces" / "stepper_interfaces",
    "stepper_control": SRC / "stepper_control" / "stepper_control",
    "stepper_sim": SRC / "stepper_sim" / "stepper_sim",
}


@pytest.fixture
def said(monkeypatch, capsys):
    """The warning lines printed from here on (each cause once a process)."""
    monkeypatch.setattr(jit, "_warned", set())
    capsys.readouterr()
    return lambda: [x for x in capsys.readouterr().err.splitlines() if "warning" in x]


def _copy(tmp: Path) -> dict[str, Path]:
    out = {}
    for name, d in PACKAGE_DIRS.items():
        out[name] = tmp / name / name
        shutil.copytree(d, out[name], ignore=shutil.ignore_patterns("__pycache__"))
    return out


def _cache_dir_of(copy: dict[str, Path]) -> str:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(str(p.parent) for p in copy.values()))
    env.pop("NUMBA_CACHE_DIR", None)
    code = "import os, stepper_control.jit as j; print(j.__file__, os.environ['NUMBA_CACHE_DIR'])"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    module, folder = out.stdout.split()
    assert module.startswith(str(copy["stepper_control"]))  # the copy was imported
    return folder


def test_the_cache_folder_follows_an_edit_of_a_layout_and_of_any_source(tmp_path):
    copy = _copy(tmp_path)
    before = jit.source_digest(copy.values())
    assert before == jit.SOURCE_DIGEST  # the copy is the same source
    first = _cache_dir_of(copy)
    assert Path(first).name == before
    contract = copy["stepper_interfaces"] / "contract.py"
    text = contract.read_text()
    assert '"i_d_ref_A",' in text
    contract.write_text(text.replace('"i_d_ref_A",', '"i_d_ref_A", "spare",', 1))
    after = jit.source_digest(copy.values())
    assert after != before and Path(_cache_dir_of(copy)).name == after
    cli = copy["stepper_sim"] / "cli" / "entry.py"  # a file without compiled code counts too
    cli.write_text(cli.read_text() + "\n# edited\n")
    assert jit.source_digest(copy.values()) not in (before, after)


def test_a_given_numba_cache_dir_gets_the_digest_below_it(tmp_path):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "mine"))
    code = "import os, stepper_control.jit as j; print(os.environ['NUMBA_CACHE_DIR'])"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.stdout.strip() == str(tmp_path / "mine" / jit.SOURCE_DIGEST)
    env["NUMBA_CACHE_DIR"] = out.stdout.strip()  # a child of a process that set it: kept
    again = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert again.stdout.strip() == out.stdout.strip()


def test_a_stored_record_is_keyed_on_the_source_digest(monkeypatch, tmp_path):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    calls = []

    @jit.stored
    def build(x):
        calls.append(x)
        return np.array([x, 2.0 * x])

    assert build(1.5).tolist() == [1.5, 3.0] and build(1.5).tolist() == [1.5, 3.0]
    assert calls == [1.5]  # the second from disk
    monkeypatch.setattr(jit, "SOURCE_DIGEST", "another source")
    assert build(1.5).tolist() == [1.5, 3.0] and calls == [1.5, 1.5]


def _loop_args():
    from stepper_sim.config import load_run
    from stepper_sim.graph import engine

    b = engine.build_blocks(load_run(CONFIG / "pi_baseline.yaml", CONFIG / "motor.yaml"))
    rows = [np.zeros((2, w)) for w in (len(engine.MS), *engine._row_widths())]
    return engine, b, engine.loop_args(b, b.noise.rows(2), *rows, True)


def test_an_ahead_of_time_miss_says_where_the_types_differ_once(said):
    engine, b, args = _loop_args()
    if not jit.aot_built():
        pytest.skip("the ahead-of-time module is not built")
    assert jit.aot_find(engine.loop, args) is not None and said() == []
    field = b.plant._fields[0]
    odd = b._replace(plant=b.plant._replace(**{field: int(getattr(b.plant, field))}))
    odd_args = (engine.for_loop(odd), *args[1:])
    assert jit.aot_find(engine.loop, odd_args) is None
    assert jit.aot_find(engine.loop, odd_args) is None
    lines = said()
    assert len(lines) == 1, lines
    assert (
        "stepper_sim.graph.engine:loop was built ahead of time for other argument types"
        in (lines[0])
    )
    assert "arguments[0][1][0][1][0]: int where float was built" in lines[0]
    assert "about 0.6 s more a process" in lines[0]


def test_a_module_not_built_says_so_once(said):
    engine, _b, args = _loop_args()
    assert jit.aot_find(engine.loop, args, module="not_built_here") is None
    assert jit.aot_find(engine.loop, args, module="not_built_here") is None
    lines = said()
    assert len(lines) == 1 and "the ahead-of-time module of this source is not built" in lines[0]
    assert "not_built_here" in lines[0]


def test_a_refused_fork_and_a_missing_setarch_say_so_once(said, monkeypatch):
    from stepper_sim.graph import launcher
    from stepper_sim.graph.forked import may_fork

    hold = threading.Event()
    t = threading.Thread(target=hold.wait)
    t.start()
    try:
        assert may_fork() is False and may_fork() is False
    finally:
        hold.set()
        t.join()
    monkeypatch.setattr(launcher.shutil, "which", lambda _name: None)
    assert launcher.placed_command(["node"]) == ["node"]
    launcher.placed_command(["node"])
    lines = said()
    assert len(lines) == 2, lines
    assert "not forked" in lines[0] and "3 s more" in lines[0]
    assert "setarch" in lines[1] and "1.6x slower" in lines[1]


def test_a_failed_ahead_of_time_build_stops_the_install_unless_told(monkeypatch, said, capsys):
    from stepper_sim.graph import engine

    def broken():
        raise RuntimeError("no compiler here")

    monkeypatch.setattr(engine, "build_ahead", broken)
    monkeypatch.setattr(engine, "warm", lambda: None)
    monkeypatch.delenv(engine.AOT_OPTIONAL, raising=False)
    assert engine.main([]) == 1
    err = capsys.readouterr().err
    assert "the ahead-of-time build failed: no compiler here" in err and "gcc" in err
    monkeypatch.setenv(engine.AOT_OPTIONAL, "1")
    assert engine.main([]) == 0
    lines = said()
    assert len(lines) == 1 and "the ahead-of-time build failed (no compiler here)" in lines[0]


def test_plain_python_mode_says_so_once_per_process():
    env = dict(os.environ, NUMBA_DISABLE_JIT="1", ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    cmd = [Path(sys.executable).parent / "stepper", "run", "--mode", "engine"]
    cmd += ["--config", CONFIG / "pi_baseline.yaml", "--duration", "0.05", "--no-bag"]
    r = subprocess.run([str(x) for x in cmd], env=env, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    lines = [x for x in r.stderr.splitlines() if "warning" in x]
    assert lines == [
        "stepper: warning: NUMBA_DISABLE_JIT is set: plain-Python mode; " + jit.PLAIN_COST
    ]


def test_doctor_names_what_this_machine_runs():
    r = subprocess.run(
        [str(Path(sys.executable).parent / "stepper"), "doctor"], capture_output=True, text=True
    )
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    heads = [x.split(":", 1)[0] for x in lines]
    assert heads == [
        "compiled",
        "cache",
        "ahead-of-time module",
        "C compiler (ahead-of-time build only)",
        "nodes (processes mode)",
        "CPU placement",
        "DDS here",
    ]
    assert lines[0].startswith("compiled: yes, numba 0.68")
    assert jit.SOURCE_DIGEST in lines[1]
    if jit.aot_built():
        from stepper_sim.graph.engine import _builtin_pairings

        assert f"loops for {len(list(_builtin_pairings()))} law pairings" in lines[2]
        assert "pade + pade" in lines[2] and "adaptive + pi" in lines[2]
    assert "forked from the command's process" in lines[4]
    assert "ROS_AUTOMATIC_DISCOVERY_RANGE=" in lines[6] and "1..100" in lines[6]
