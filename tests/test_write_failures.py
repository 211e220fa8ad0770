"""Outputs that cannot be written: one line naming what, the path and the errno, exit status
1, no traceback, the evidence kept (the partial bag, the node logs), and no temporary folder
of the project left behind.

The filesystems are real: a tmpfs of 1 MiB that fills up (ENOSPC) and a read-only one
(EROFS), where this test may mount them (root), and a file-size limit in the child
(RLIMIT_FSIZE, EFBIG) everywhere. EACCES is tried where the test is not root (root writes
through a folder's permission bits).
"""

import os
import resource
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import CONFIG, ROOT

STEPPER = Path(sys.executable).parent / "stepper"
PI = str(CONFIG / "pi_baseline.yaml")


def _run(args, tmp: Path, fsize: int | None = None, stdout=subprocess.PIPE, timeout=300):
    """``stepper ARGS`` with its own TMPDIR (``tmp``) and, with ``fsize``, no file larger than
    that many bytes (SIGXFSZ ignored: a write past it fails with EFBIG)."""

    def limit():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (fsize, fsize))

    tmp.mkdir(exist_ok=True)
    env = dict(
        os.environ,
        TMPDIR=str(tmp),
        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
        PYTHONDONTWRITEBYTECODE="1",
    )
    return subprocess.run(
        [str(STEPPER), *map(str, args)],
        env=env,
        cwd=ROOT,
        stdout=stdout,
        stderr=subprocess.PIPE,
        text=True,
        timeout=timeout,
        preexec_fn=limit if fsize else None,
    )


def _engine(duration: float = 0.5, *extra) -> list:
    """``stepper run`` of the PI baseline in engine mode, then ``extra``."""
    return ["run", "--mode", "engine", "--config", PI, "--duration", duration, *extra]


def _one_line(r, what: str, code: str) -> str:
    """The command's one error line, which names ``what`` and the errno ``code``."""
    assert r.returncode == 1, r.stderr
    assert "Traceback" not in r.stderr, r.stderr
    errors = [line for line in r.stderr.splitlines() if line.startswith("stepper: error:")]
    assert len(errors) == 1, r.stderr
    assert f"cannot write {what}" in errors[0] and f"({code})" in errors[0], errors[0]
    return errors[0]


def _left_in(tmp: Path, kept=()) -> list[str]:
    return sorted(p.name for p in tmp.iterdir() if p not in kept)


def _mount(where: Path, options: str) -> Path:
    where.mkdir()
    r = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(where)],
        capture_output=True,
        text=True,
    )
    if r.returncode:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.strip()}")
    return where


@pytest.fixture
def full_disk(tmp_path):
    """A tmpfs of 1 MiB: a bag of a few seconds fills it."""
    d = _mount(tmp_path / "full", "size=1m")
    yield d
    subprocess.run(["umount", "-l", str(d)], check=False)


@pytest.fixture
def read_only(tmp_path):
    """A read-only tmpfs."""
    d = _mount(tmp_path / "ro", "ro,size=1m")
    yield d
    subprocess.run(["umount", "-l", str(d)], check=False)


def test_an_engine_bag_past_the_file_size_limit_is_one_line_and_left_for_repair(tmp_path):
    bag = tmp_path / "bag"
    r = _run(_engine(4, "--bag", bag), tmp_path / "tmp", fsize=200_000)
    line = _one_line(r, "the bag", "EFBIG")
    assert f"stepper bag repair {bag}" in line
    assert (bag / "bag.mcap").stat().st_size == 200_000  # what was written is left
    assert _left_in(tmp_path / "tmp") == []


def test_an_engine_bag_on_a_full_disk(tmp_path, full_disk):
    bag = full_disk / "bag"
    r = _run(_engine(6, "--bag", bag), tmp_path / "tmp")
    assert f"stepper bag repair {bag}" in _one_line(r, "the bag", "ENOSPC")
    assert (bag / "bag.mcap").stat().st_size > 500_000
    assert _left_in(tmp_path / "tmp") == []


@pytest.mark.graph
@pytest.mark.parametrize("mode", ["processes", "composed"])
def test_a_graph_bag_on_a_full_disk_keeps_the_node_logs(tmp_path, full_disk, mode):
    """The recorder's own line names the bag; the node logs, which cannot be copied next to
    the bag on the same full disk, stay in the run's scratch folder, which the line names
    and which is the only folder left."""
    bag = full_disk / "bag"
    r = _run(
        ["run", "--mode", mode, "--config", PI, "--duration", 6, "--bag", bag], tmp_path / "tmp"
    )
    line = _one_line(r, "the bag", "ENOSPC")
    assert f"stepper bag repair {bag}" in line and (bag / "bag.mcap").exists()
    left = _left_in(tmp_path / "tmp")
    if mode == "processes":
        assert "cannot write the node logs" in line and "(ENOSPC)" in line
        assert len(left) == 1 and left[0].startswith("stepper-run-")
        kept = tmp_path / "tmp" / left[0]
        assert f"every node's log stays in {kept}" in line
        assert "cannot write the bag" in (kept / "bag_recorder.log").read_text()
        assert (kept / "motor_plant.log").exists()
    else:  # one process: its output is the log
        assert left == []


def test_outputs_in_a_read_only_folder(tmp_path, read_only):
    """The bag, the plots, a study's outputs and a repaired bag: each its own line."""
    tmp = tmp_path / "tmp"
    r = _run(_engine(0.5, "--bag", read_only / "bag"), tmp)
    _one_line(r, "the bag", "EROFS")
    r = _run(_engine(0.5, "--plots", read_only / "plots", "--no-bag"), tmp)
    _one_line(r, "the plots", "EROFS")
    for study in (
        ["compare", "--duration", 0.5],
        [
            "sweep",
            "--config",
            PI,
            "--set",
            "position_controller.k_omega=0.5,1",
            "--no-bag",
            "--duration",
            0.5,
        ],
        ["robustness", "--config", PI, "--duration", 0.5],
    ):
        r = _run([*study, "--jobs", 1, "--out", read_only / study[0]], tmp)
        _one_line(r, "the study's outputs", "EROFS")
    good = tmp_path / "good"
    assert _run(_engine(0.5, "--bag", good), tmp).returncode == 0
    (good / "metadata.yaml").unlink()  # as a recorder that died leaves it: one to repair
    r = _run(["bag", "repair", good, "--out", read_only / "repaired"], tmp)
    _one_line(r, "the repaired bag", "EROFS")
    assert _left_in(tmp) == []


def test_the_plots_and_the_json_figures_past_the_file_size_limit(tmp_path):
    tmp = tmp_path / "tmp"
    r = _run(_engine(0.5, "--plots", tmp_path / "plots", "--no-bag"), tmp, fsize=20_000)
    _one_line(r, "the plots", "EFBIG")
    bag = tmp_path / "bag"
    assert _run(_engine(0.5, "--bag", bag), tmp).returncode == 0
    with open(tmp_path / "figures.json", "w") as out:
        r = _run(["analyze", bag, "--json"], tmp, fsize=200, stdout=out)
    _one_line(r, "the figures as JSON", "EFBIG")
    assert (tmp_path / "figures.json").stat().st_size <= 200
    assert _left_in(tmp) == []


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes through permission bits")
def test_a_bag_in_a_folder_without_permission(tmp_path):
    locked = tmp_path / "locked"
    locked.mkdir(mode=0o500)
    r = _run(_engine(0.5, "--bag", locked / "bag"), tmp_path / "tmp")
    _one_line(r, "the bag", "EACCES")
