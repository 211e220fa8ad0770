"""Shared fixtures: every ROS process a test starts stays on this machine and on
a ROS domain of its own (held by the launcher's lock files)."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config"
MACHINES = 1e-3
"""The relative tolerance of a quoted figure of a 36 s run: numpy's kernels take other
SIMD paths on other CPUs (AVX-512 or not), and the learning loop carries their last-bit
differences to about 1e-4 of the RMS (6.7998e-04 rad on one machine, 6.7991e-04 on
another, every mode bit-identical on each)."""

# A run takes an exported ROS_DOMAIN_ID as its own: the tests' runs lease their own domains
# (one shell's domain for every test would make parallel runs refuse each other).
os.environ.pop("ROS_DOMAIN_ID", None)

TIERS = {
    "test_cdr": "unit",
    "test_bag_integrity": "loop",
    "test_loops": "loop",
    "test_contract_and_params": "unit",
    "test_equations": "unit",
    "test_learning": "unit",
    "test_plant": "unit",
    "test_speed_filter": "unit",
    "test_signals": "unit",
    "test_check_code": "unit",
    "test_docstrings": "unit",
    "test_law_interface": "unit",
    "test_live": "unit",
    "test_pacing": "unit",
    "test_envelope": "loop",
    "test_ahead_of_time": "loop",
    "test_closed_loop": "loop",
    "test_plain_python": "loop",
    "test_studies": "loop",
    "test_end_to_end": "graph",
    "test_faults": "graph",
    "test_modes_and_replay": "graph",
    "test_by_hand": "graph",
    "test_slow_subscribers": "graph",
    "test_tune": "loop",
    "test_custom_law": "graph",
    "test_write_failures": "loop",
    "test_fallbacks": "loop",
    "test_package": "unit",
    "test_doc_commands": "unit",
    "test_bench_effects": "unit",
    "test_ros_tools": "ros_tools",
    "test_readme_figures": "loop",
    "test_figures": "loop",
}
"""The tier of each test module (pytest.ini); a test marked itself keeps its own."""


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(items):
    for item in items:
        if not any(
            item.get_closest_marker(name) for name in ("unit", "loop", "graph", "ros_tools")
        ):
            item.add_marker(getattr(pytest.mark, TIERS[item.module.__name__]))


@pytest.fixture(autouse=True)
def _stop_what_the_test_started(monkeypatch):
    """Every process a test starts (subprocess.Popen, directly or through a library), and
    what each started, is stopped by PID when the test ends, pass or fail."""
    started = []
    real_init = subprocess.Popen.__init__

    def init(self, *args, **kwargs):
        real_init(self, *args, **kwargs)
        started.append(self)

    monkeypatch.setattr(subprocess.Popen, "__init__", init)
    yield
    stop_tree([p for p in started if p.poll() is None])


@pytest.fixture(scope="session")
def compare_run(tmp_path_factory):
    """``stepper compare`` (engine, 36 s, every set and variant), once a session:
    ``(its CompletedProcess, its output folder OUT/compare)``."""
    out = tmp_path_factory.mktemp("figures") / "compare"
    exe = Path(sys.executable).parent / "stepper"
    r = subprocess.run(
        [str(exe), "compare", "--out", str(out), "--duration", "36"],
        capture_output=True,
        text=True,
        timeout=900,
        cwd=ROOT,
    )
    return r, out


@pytest.fixture
def ros_env():
    from stepper_sim.graph.launcher import DomainLease
    from stepper_sim.graph.launcher import ros_env as make_env

    lease = DomainLease()
    yield make_env(lease.domain_id)
    lease.release()


def ament_env() -> dict:
    """This environment for colcon and the ROS tools: DDS kept on this machine, and the
    venv on ``AMENT_PREFIX_PATH`` so that ``ament_index_python`` finds its packages."""
    import sys

    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    env["AMENT_PREFIX_PATH"] = os.pathsep.join(
        [sys.prefix, *filter(None, [os.environ.get("AMENT_PREFIX_PATH")])]
    )
    return env


def ideal_plant(**over):
    """Validated plant parameters without sensor noise, ADC quantisation or drive trips."""
    from stepper_sim.config import validate_section

    p = {
        "current_noise_std_A": 0.0,
        "current_adc_bits": 0,
        "trip_current_A": 1e308,
        "trip_speed_rad_s": 1e308,
    }
    p.update(over)
    return validate_section("motor_plant", p)


def plant_values(**values):
    """Validated plant parameters: the defaults with ``values``."""
    from stepper_sim.config import validate_section

    return validate_section("motor_plant", values)


def _parents() -> dict[int, int]:
    out = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                out[int(d.name)] = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                pass
    return out


def descendants(pid: int) -> list[int]:
    """The live processes below ``pid`` (children, their children, ...), from /proc."""
    tree: dict[int, list[int]] = {}
    for p, ppid in _parents().items():
        tree.setdefault(ppid, []).append(p)
    out, todo = [], [pid]
    while todo:
        for child in tree.get(todo.pop(), []):
            out.append(child)
            todo.append(child)
    return out


def running(pid: int) -> bool:
    """Whether ``pid`` is a live process (not gone, not a zombie waiting to be reaped)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state not in ("Z", "X")


def stop_tree(procs, grace_s: float = 10.0):
    """SIGTERM to every process of ``procs`` (Popen) and to each one's descendants, by PID;
    SIGKILL to what is left after ``grace_s``."""
    pids = []
    for p in procs:
        if p.poll() is None:
            pids += [*descendants(p.pid), p.pid]
    for pid in pids:
        try:
            os.kill(pid, signal.SIGTERM)
        except ProcessLookupError:
            pass
    end = time.monotonic() + grace_s
    for p in procs:
        try:
            p.wait(max(0.1, end - time.monotonic()))
        except subprocess.TimeoutExpired:
            pass
    while time.monotonic() < end and any(running(pid) for pid in pids):
        time.sleep(0.05)
    for pid in pids:
        if running(pid):
            os.kill(pid, signal.SIGKILL)
    for p in procs:
        if p.poll() is None:
            p.kill()
            p.wait(5)


@pytest.fixture
def procs():
    """``start(cmd, **popen_kwargs)``: a process this test owns; it and everything below it
    are stopped by PID when the test ends, pass or fail."""
    started = []

    def start(cmd, **kwargs):
        p = subprocess.Popen([str(x) for x in cmd], **kwargs)
        started.append(p)
        return p

    yield start
    stop_tree(started)
