"""The robustness study's plants, a failing point recorded as such, the periodic analysis."""

import json
import math
import os
import shlex
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from stepper_interfaces import contract as c
from stepper_sim.analysis.metrics import HARMONICS, periodic_part
from stepper_sim.config import load_param_file
from stepper_sim.specs import RunSpec, StudySpec
from stepper_sim.studies.jobs import run_jobs
from stepper_sim.studies.plants import cases
from stepper_sim.studies.robustness import robustness

from conftest import CONFIG, ROOT


def test_robustness_cases_change_one_quantity_or_a_corner():
    nominal = load_param_file(CONFIG / "motor.yaml")[c.PLANT]
    cs = cases(nominal)
    assert len(cs) == 1 + 7 * 2 + 8 and cs["nominal"] == {}
    assert cs["R +30%"] == {"motor_plant.resistance_ohm": pytest.approx(0.52)}
    assert cs["load masses -30%"] == {
        "motor_plant.bar_mass_kg": pytest.approx(0.1155),
        "motor_plant.ball_mass_kg": pytest.approx(0.1995),
    }
    flux = cs["flux harmonics +30%"]["motor_plant.flux_harmonic_ratios"]
    assert flux == pytest.approx([1.0, 0.0, 0.039, 0.0, 0.013])  # L_m1 stays the unit
    corner = cs["corner R -30%, K_m +30%, load -30%"]
    assert corner["motor_plant.torque_constant_Nm_A"] == pytest.approx(0.403)
    assert len(corner) == 4


def test_a_run_that_trips_is_recorded_and_the_others_go_on():
    job = lambda name, ov: (
        name,
        str(CONFIG / "pi_baseline.yaml"),
        str(CONFIG / "motor.yaml"),
        "engine",
        1.0,
        None,
        ov,
    )
    res = run_jobs(
        [job("ok", {}), job("trips", {"motor_plant.trip_current_A": 0.5})],
        StudySpec(None, workers=1),
        keep_going=True,
    )
    assert res["ok"]["rms_e_theta_rad"] > 0
    assert "overcurrent" in res["trips"]["error"]


def test_robustness_table_of_a_short_study(tmp_path):
    study = StudySpec(tmp_path, CONFIG / "motor.yaml", 2.0, workers=2, echo=None)
    doc = robustness(study, sets=["pi_baseline"], config_dir=CONFIG)
    assert len(doc["results"]["pi_baseline"]) == 23
    text = (tmp_path / "robustness.md").read_text()
    assert "| corner R +30%, K_m +30%, load +30% |" in text and "(1.00)" in text


def test_periodic_part_of_a_known_signal():
    """x = a + b sin(w t) + 3 c sin(5 w t) + noise over 6 periods, the last 4 averaged:
    the mean and harmonics come back, the noise goes to the rest."""
    ts, T = 2.5e-4, 4.0
    t = np.arange(round(24.0 / ts) + 1) * ts
    w = 2 * math.pi / T
    rng = np.random.default_rng(0)
    clean = 0.2 + 0.5 * np.sin(w * t) + 0.3 * np.cos(5 * w * t)
    p = periodic_part(t, clean + 0.1 * rng.standard_normal(len(t)), T, 4)
    assert p["periods"] == 4 and p["window_s"] == [8.0, 24.0]
    h = p["harmonics"]
    assert len(h) == HARMONICS + 1
    assert h[0] == pytest.approx(0.2, abs=2e-3) and h[1] == pytest.approx(0.5, abs=2e-3)
    assert h[5] == pytest.approx(0.3, abs=2e-3) and max(h[2:5] + h[6:]) < 3e-3
    assert p["rms_harmonics"] == pytest.approx(math.sqrt(0.04 + 0.125 + 0.045), rel=0.01)
    assert p["rms_rest"] == pytest.approx(0.1 * math.sqrt(3 / 4), rel=0.02)  # K - 1 of K
    assert p["rms_total"] ** 2 == pytest.approx(p["rms_periodic"] ** 2 + p["rms_rest"] ** 2)


VARIANTS = """
samples: 2
seed: 7
vary:
  R: {parameters: [resistance_ohm], uniform: [-0.3, 0.3]}
  load masses: {parameters: [bar_mass_kg, ball_mass_kg], normal: [0.0, 0.1]}
"""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def cluster_commands(port: int, dashboard_port: int) -> list[list[str]]:
    """The how-to's ``dask scheduler`` and ``dask worker`` lines, as written there but for
    the ports: 8786 and 8787 become free ones (parallel runs of the tests)."""
    text = (ROOT / "docs/howto/studies-on-dask.md").read_text()
    lines = [x.strip() for x in text.splitlines() if x.startswith("    dask ")]
    assert [x.split()[1] for x in lines] == ["scheduler", "worker"], lines
    return [
        shlex.split(x.replace("8786", str(port)).replace("8787", str(dashboard_port)), True)
        for x in lines
    ]


def listening(pids) -> list[str]:
    """The local addresses (``ip:port``) of the TCP sockets that ``pids`` listen on, from
    /proc: each socket inode a process holds, matched in /proc/net/tcp and tcp6."""
    inodes = set()
    for pid in pids:
        fd_dir = Path(f"/proc/{pid}/fd")
        for fd in fd_dir.iterdir() if fd_dir.exists() else ():
            try:
                target = os.readlink(fd)
            except OSError:  # closed meanwhile
                continue
            if target.startswith("socket:["):
                inodes.add(target[8:-1])
    out = []
    for table, width in (("/proc/net/tcp", 8), ("/proc/net/tcp6", 32)):
        for row in Path(table).read_text().splitlines()[1:]:
            f = row.split()
            if f[3] == "0A" and f[9] in inodes:  # state LISTEN
                ip, port = f[1].split(":")
                raw = bytes.fromhex(ip)
                # the kernel writes each 32-bit word in host (little-endian) order
                words = b"".join(raw[i : i + 4][::-1] for i in range(0, len(raw), 4))
                host = socket.inet_ntop(socket.AF_INET if width == 8 else socket.AF_INET6, words)
                out.append(f"{host}:{int(port, 16)}")
    return out


@pytest.fixture
def dask_cluster(procs, tmp_path):
    """The how-to's ``dask scheduler`` and two of its ``dask worker`` on free ports; stopped
    by PID at the end (the ``procs`` fixture). Yields (address, the processes' PIDs)."""
    port, bin_dir = _free_port(), Path(sys.executable).parent
    address = f"tcp://127.0.0.1:{port}"
    scheduler, worker = cluster_commands(port, _free_port())
    logs = tmp_path / "dask"
    logs.mkdir()
    out = lambda name: open(logs / f"{name}.log", "w")  # noqa: E731
    started = [
        procs(
            [bin_dir / "dask", *scheduler[1:]], stdout=out("scheduler"), stderr=subprocess.STDOUT
        )
    ]
    for i in range(2):
        started.append(
            procs(
                [bin_dir / "dask", *worker[1:]],
                stdout=out(f"worker{i}"),
                stderr=subprocess.STDOUT,
                cwd=logs,  # the workers' scratch folders
            )
        )
    from distributed import Client

    with Client(address, timeout="60s") as client:
        client.wait_for_workers(2, timeout=60)
    yield address, [p.pid for p in started]


@pytest.mark.graph
def test_the_documented_cluster_listens_on_localhost_only(dask_cluster):
    """Before the fix, the how-to's scheduler listened on 0.0.0.0, and each worker's
    dashboard did even with --host 127.0.0.1."""
    from conftest import descendants

    _, pids = dask_cluster
    every = [q for p in pids for q in (p, *descendants(p))]
    addresses = listening(every)
    # the scheduler and its dashboard; per worker its nanny, the worker and its dashboard
    assert len(addresses) >= 2 + 2 * 3, addresses
    assert all(a.startswith("127.0.0.1:") for a in addresses), addresses


def _rms(doc):
    return {
        (s, case): r.get("rms_e_theta_rad", r.get("error"))
        for s, by_case in doc["results"].items()
        for case, r in by_case.items()
    }


@pytest.mark.graph
def test_a_study_on_a_real_cluster_equals_the_local_cluster_and_single_runs(
    tmp_path, dask_cluster
):
    from distributed import Client

    from stepper_sim.studies.jobs import make_job, run_one

    variants = tmp_path / "v.yaml"
    variants.write_text(VARIANTS)
    cfg = CONFIG / "pi_baseline.yaml"
    common = ["robustness", "--variants", variants, "--config", cfg, "--duration", "1"]
    stepper = Path(sys.executable).parent / "stepper"
    runs = {}
    address, _ = dask_cluster
    for how, extra in (("remote", ["--scheduler", address]), ("local", ["--jobs", "2"])):
        r = subprocess.run(
            [str(x) for x in [stepper, *common, "--out", tmp_path / how, *extra]],
            capture_output=True,
            text=True,
            timeout=300,
            cwd=ROOT,
        )
        assert r.returncode == 0, r.stderr
        runs[how] = json.loads((tmp_path / how / "robustness.json").read_text())
    with Client(address, timeout="20s") as client:
        ran = client.run(lambda: "stepper_sim.graph.engine" in sys.modules)
    assert len(ran) == 2 and any(ran.values())  # the cluster's workers ran the jobs
    remote, local = _rms(runs["remote"]), _rms(runs["local"])
    assert len(remote) == 3 and all(isinstance(v, float) for v in remote.values())
    assert remote == local
    for (s, case), value in remote.items():
        ov = runs["remote"]["cases"][case]
        study = StudySpec(tmp_path, CONFIG / "motor.yaml", 1.0)
        _, single = run_one(make_job(case, study, cfg, None, ov))
        assert single["rms_e_theta_rad"] == value, case
    assert runs["remote"]["factors"]["variant000"] != runs["remote"]["factors"]["variant001"]


def _plant_jobs(study, n, cfg=CONFIG / "pi_baseline.yaml"):
    from stepper_sim.studies.jobs import make_job
    from stepper_sim.studies.plants import Variants, plant_cases

    variants = Variants(CONFIG / "robustness/uniform_30.yaml", samples=n - 1, seed=3)
    _, _, cases_, _ = plant_cases(study, variants)
    return [make_job(name, study, cfg, None, ov) for name, ov in cases_.items()]


def _without_wall(r):
    return {k: v for k, v in r.items() if k != "wall_s"}


def test_a_batch_gives_the_runs_one_by_one_bit_for_bit():
    """Plants run one after the other in one task (a trip among them) give the figures of
    the same plants run alone, in the opposite order: nothing of a run leaks into the
    next."""
    from stepper_sim.studies.jobs import batch_size, make_job, run_batch, run_one

    study = StudySpec(None, CONFIG / "motor.yaml", 1.0)
    jobs = _plant_jobs(study, 4)
    trip = {"motor_plant.trip_current_A": 0.5}
    jobs.insert(2, make_job("trips", study, CONFIG / "pi_baseline.yaml", None, trip))
    batch = run_batch(jobs, keep_going=True)
    assert [name for name, _ in batch] == [j[0] for j in jobs]
    alone = {j[0]: run_one(j, keep_going=True)[1] for j in reversed(jobs)}
    assert "overcurrent" in dict(batch)["trips"]["error"]
    for name, r in batch:
        assert _without_wall(r) == _without_wall(alone[name]), name
    rms = [r["rms_e_theta_rad"] for name, r in batch if name != "trips"]
    assert len(set(rms)) == 4  # four different plants
    assert [batch_size(n, 2) for n in (1, 13, 100, 10000)] == [1, 1, 12, 32]


def test_the_local_cluster_starts_its_workers_with_its_settings():
    """A study's local workers start with glibc's settings of jobs.MALLOC, read at their
    start (Dask's own default, a 64 KiB trim threshold, would be there otherwise), and
    they keep the heap a run has freed for the next run: a second run of 8 s faults in
    almost no page (about 100 with Dask's default, and 20,000 for the first run). Their
    statistical profiler is off: no sample of the runs."""
    from stepper_sim.studies.jobs import MALLOC, cluster

    def faults_of_two_runs():
        import resource

        from stepper_sim.analysis.metrics import Figures
        from stepper_sim.config import load_run
        from stepper_sim.graph.engine import run_engine

        params = load_run(CONFIG / "adaptive_learning_n15.yaml", CONFIG / "motor.yaml")
        counts = []
        for _ in range(2):
            before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
            run_engine(params, 8.0, sinks=(Figures((4.0, 8.0), 4.0),))
            counts.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
        return {k: os.environ.get(k) for k, _ in MALLOC}, counts

    with cluster(1) as client:
        ((env, (first, second)),) = client.run(faults_of_two_runs).values()
        client.submit(faults_of_two_runs, pure=False).result()  # as a task: 0.3 s of runs
        time.sleep(2.0)  # a profiler's samples are reported once its 1 s cycle closes
        samples = client.profile()["count"]  # about 30 with Dask's default
    assert env == {k: str(v) for k, v in MALLOC}
    assert samples == 0
    assert second <= 10 < first, (first, second)


def test_a_robustness_study_in_batches_resumes_to_the_same_report(tmp_path):
    """A study of 12 plants on one worker goes in batches (3 plants, then fewer); cut short
    after 5 plants and resumed, it runs the other 7 and writes the same report; the report
    keeps a few figures a plant while points.jsonl has all of them."""
    from stepper_sim.studies.jobs import run_one
    from stepper_sim.studies.plants import Variants
    from stepper_sim.studies.robustness import KEPT

    variants = Variants(CONFIG / "robustness/uniform_30.yaml", samples=11, seed=3)
    study = lambda out, **kw: StudySpec(
        out, CONFIG / "motor.yaml", 1.0, workers=1, echo=None, **kw
    )
    kw = dict(configs=[CONFIG / "pi_baseline.yaml"], variants=variants)
    full = robustness(study(tmp_path / "a"), **kw)
    first = full["results"]["pi_baseline"]
    assert len(first) == 12 and all(set(r) <= set(KEPT) for r in first.values())
    lines = (tmp_path / "a" / "points.jsonl").read_text().splitlines()
    recs = [json.loads(x) for x in lines]
    assert len(recs) == 12 and all("trials" in r["result"] for r in recs)
    job = recs[4]["job"]
    _, alone = run_one(tuple(job))
    assert _without_wall(alone) == _without_wall(recs[4]["result"])  # batch = single run
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / "points.jsonl").write_text("\n".join(lines[:5]) + "\n")
    again = robustness(study(tmp_path / "b", resume=True), **kw)
    assert again["results"] == full["results"]
    after = (tmp_path / "b" / "points.jsonl").read_text().splitlines()
    assert after[:5] == lines[:5] and len(after) == 12
    assert {json.loads(x)["name"] for x in after} == {r["name"] for r in recs}


def test_a_sweep_resumes_where_it_stopped_and_records_its_failures(tmp_path):
    from stepper_sim.studies.sweep import sweep

    sets = ["motor_plant.trip_current_A=0.5,20", "position_controller.k_omega=0.5,1"]
    cfg, motor = CONFIG / "pi_baseline.yaml", CONFIG / "motor.yaml"
    study = lambda **kw: sweep(  # noqa: E731
        StudySpec(tmp_path, motor, 1.0, workers=2, echo=None, **kw), cfg, sets, bags=False
    )
    first = study()
    assert ["error" in first[f"point{i:03d}"] for i in range(4)] == [True, True, False, False]
    assert "overcurrent" in first["point000"]["error"]
    lines = (tmp_path / "points.jsonl").read_text().splitlines()
    assert len(lines) == 4
    kept = [x for x in lines if json.loads(x)["name"] != "point001"]
    (tmp_path / "points.jsonl").write_text("\n".join(kept) + "\n")  # as if cut short
    again = study(resume=True)
    after = (tmp_path / "points.jsonl").read_text().splitlines()
    assert after[:3] == kept and json.loads(after[3])["name"] == "point001"  # ran again
    for name in ("point002", "point003"):  # taken from the file: the same wall time
        assert again[name] == first[name]
    assert again["point001"]["error"] == first["point001"]["error"]
    csv_rows = (tmp_path / "sweep.csv").read_text().splitlines()
    assert len(csv_rows) == 5 and csv_rows[1].startswith("point000,0.5,0.5,,")
    assert (tmp_path / "sweep.png").stat().st_size > 10_000


def test_bench_repeats_alternate_graph_and_ring_and_report_medians(monkeypatch):
    """``stepper bench --floor --repeat 3``: each graph run is followed by its ring run, and
    the table holds the medians and the median of the ratios pair by pair, with their range."""
    from stepper_sim.studies import bench as b

    calls, graph, ring = [], iter([3.0, 5.0, 4.0]), iter([2.0, 2.0, 1.0])

    def execute(spec, *args, **kw):
        calls.append(spec.mode)
        s = next(graph)
        return {"wall_s": s + 1.0, "to_step0_s": 0.5, "to_last_step_s": s + 0.5}, {}

    def run_ring(mode, steps, cpu_placement):
        calls.append("ring")
        return {"startup_s": 0.1, "wall_s": next(ring) + 0.1}

    monkeypatch.setattr(b, "execute", execute)
    monkeypatch.setattr(b, "run_ring", run_ring)
    monkeypatch.setattr(b, "block_costs", lambda *a: {})
    out = []
    spec = RunSpec(CONFIG / "adaptive_learning_n15.yaml", CONFIG / "motor.yaml", 0.01)
    rows = b.bench(spec, ["composed"], floor=True, repeat=3, echo=out.append)
    assert calls == ["composed", "ring"] * 3
    assert rows == [("composed", "adaptive_learning_n15", 0.01, 5.0, pytest.approx(0.002))]
    line = next(x for x in out if "pairs" in x)
    # graph 3, 5, 4 s against rings of 2, 2, 1 s: ratios 1.5, 2.5, 4.0
    assert line.split()[:4] == ["composed", "4.00", "2.00", "2.50"]
    assert line.endswith("ratio 1.50-4.00 over 3 pairs")


def test_bench_blocks_times_each_block_inside_the_compiled_loop():
    """``stepper bench --blocks``' figures, on few steps: every block's cost a step is
    positive and below 100 us; the whole loop is of the order of its largest block (each
    block alone may run slower than inside the loop, where it is inlined, but not by 2x);
    the plant's interval holds its RK4 torque functions; the loop's own is what the whole
    costs beyond the blocks."""
    from stepper_sim.studies.blockbench import block_costs_in_loop

    costs = block_costs_in_loop(CONFIG / "pi_baseline.yaml", CONFIG / "motor.yaml", 2000, 1)
    whole = costs.pop("whole loop")
    own = costs.pop("loop's own (rows, calls)")
    assert all(0 < v < 100 for v in costs.values()), costs
    assert whole > 0.5 * max(costs.values()), (whole, costs)
    assert (
        costs["plant: interval (bridges, RK4, heat)"]
        > costs["plant:     their 4 torque functions"]
    )
    parts = [
        k
        for k in costs
        if not k.startswith(("plant:  ", "position controller:", "current controller:"))
    ]
    assert own == pytest.approx(whole - sum(costs[k] for k in parts), rel=1e-9)
