"""Pacing to the wall clock: the schedule of step starts, the lateness of each step
against its deadline, and a paced graph run that records the free-running bag."""

import subprocess
import sys
import time
from pathlib import Path

import pytest

from stepper_interfaces import contract as c
from stepper_sim.pacing import Pacer, lateness_figures

from conftest import CONFIG, ROOT


class FakeClock:
    def __init__(self):
        self.t = 100.0
        self.slept = []

    def __call__(self):
        return self.t

    def sleep(self, s):
        self.slept.append(s)
        self.t += s


def test_step_k_starts_no_earlier_than_t0_plus_k_ts_over_the_factor():
    clock = FakeClock()
    p = Pacer(0.5, clock, clock.sleep)  # 500 us a step
    p.start(0)  # t0 = 100 s
    clock.t += 100e-6  # the graph took 100 us for step 0
    p.done(0)
    p.start(1)
    assert clock.slept == [pytest.approx(400e-6)] and clock.t == pytest.approx(100.0005)
    clock.t += 700e-6  # step 1 took 700 us: late by 200 us against 100.001
    p.done(1)
    p.start(2)  # already past its start: no wait
    assert len(clock.slept) == 1
    assert p.late == [pytest.approx(-400e-6), pytest.approx(200e-6)]


def test_lateness_figures_count_misses_percentiles_and_the_longest_run():
    late = [-1e-4, 2e-5, 3e-5, -1e-5, 1e-5, 4e-5, 5e-5, -2e-5, -3e-5, -4e-5]
    f = lateness_figures(late, 250e-6)
    assert f["steps"] == 10 and f["deadline_misses"] == 5 and f["miss_share"] == 0.5
    assert f["longest_miss_run"] == 3  # 1e-5, 4e-5, 5e-5
    assert f["lateness_max_us"] == pytest.approx(50.0)
    assert f["lateness_p50_us"] == pytest.approx(0.0, abs=1e-9)  # between -1e-5 and 1e-5
    assert f["step_period_us"] == pytest.approx(250.0)


@pytest.mark.graph
def test_a_paced_run_records_the_free_running_bag_and_its_deadlines(tmp_path):
    import json

    from stepper_sim.bags.reader import run_info
    from stepper_sim.graph.modes import execute
    from stepper_sim.specs import RunSpec

    from test_modes_and_replay import payloads

    cfg, motor = CONFIG / "pi_baseline.yaml", CONFIG / "motor.yaml"
    free = tmp_path / "free"
    execute(RunSpec(cfg, motor, 1.0, "engine", free))
    paced = tmp_path / "paced"
    stepper = Path(sys.executable).parent / "stepper"
    t0 = time.monotonic()
    r = subprocess.run(
        [str(x) for x in (stepper, "run", "--config", cfg, "--duration", "1")]
        + ["--bag", str(paced), "--realtime", "0.5"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    assert time.monotonic() - t0 >= 2.0  # 1 s simulated at half speed
    assert "paced at real-time factor 0.5 (500 us a step)" in r.stdout
    d = json.loads(run_info(paced)["stepper.realtime"])
    assert d["steps"] == 4001 and d["realtime_factor"] == 0.5
    assert 0 <= d["deadline_misses"] <= d["steps"] and d["lateness_max_us"] >= d["lateness_p99_us"]
    a, b = payloads(free), payloads(paced)
    for topic in {t.name for t in c.TOPICS if t.per_step}:
        assert a[topic] == b[topic], topic
