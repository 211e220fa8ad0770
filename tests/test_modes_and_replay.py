"""The three modes give the same bag; replay into a fresh speed filter; info, plots, sweep."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from stepper_interfaces import cdr
from stepper_interfaces import contract as c
from stepper_sim.config import load_run
from stepper_sim.graph.launcher import DomainLease, node_command, ros_env
from stepper_sim.graph.modes import execute
from stepper_sim.specs import RunSpec

from conftest import CONFIG, ROOT


def payloads(bag):
    from rosbags.rosbag2 import Reader

    out = {}
    with Reader(bag) as r:
        for conn, t, raw in r.messages():
            out.setdefault(conn.topic, []).append((t, bytes(raw)))
    return out


@pytest.mark.parametrize(
    "name,motor,overrides",
    [
        ("adaptive_learning_n15", "motor.yaml", {}),
        ("repetitive_pade_m7", "motor.yaml", {}),
        ("adaptive_learning_n15", "motor_bench.yaml", {}),  # every bench effect on
        ("repetitive_pade_m7", "motor.yaml", {"motor_plant.electrical": "ideal_current"}),
    ],
)
def test_three_modes_write_bit_identical_payloads(tmp_path, name, motor, overrides):
    spec = RunSpec(CONFIG / f"{name}.yaml", CONFIG / motor, 2.0, "engine", None, overrides)
    bags = {}
    for mode in ("engine", "composed", "processes"):
        bags[mode] = tmp_path / mode
        execute(spec.but(mode=mode, bag=bags[mode]))
    ref = payloads(bags["engine"])
    assert set(ref) == {t.name for t in c.TOPICS if t.per_step}  # and no fault
    for topic, msgs in ref.items():
        assert len(msgs) == 8001
    for mode in ("composed", "processes"):
        got = payloads(bags[mode])
        for topic in ref:
            assert got[topic] == ref[topic], (mode, topic)  # every stamp and every byte


def run_refilter(bag, out, bandwidth_hz):
    """Replay only the encoder of ``bag`` into a fresh speed_filter and record its output."""
    lease = DomainLease()
    env = ros_env(lease.domain_id)
    procs = []
    try:
        procs.append(
            subprocess.Popen(
                node_command(c.RECORDER)
                + [
                    "--ros-args",
                    "-p",
                    f"bag_path:={out}",
                    "-p",
                    "topics:=['/speed_filter/state']",
                    "-p",
                    "stop_after_s:=1.0",
                ],
                env=env,
                stdout=subprocess.DEVNULL,
            )
        )
        procs.append(
            subprocess.Popen(
                node_command(c.SPEED_FILTER)
                + [
                    "--ros-args",
                    "--params-file",
                    str(CONFIG / "pi_baseline.yaml"),
                    "-p",
                    f"bandwidth_hz:={bandwidth_hz}",
                    "-p",
                    "wait_for_consumers:=false",
                ],
                env=env,
            )
        )
        player = subprocess.run(
            node_command("bag_player")
            + [
                "--ros-args",
                "-p",
                f"bag_path:={bag}",
                "-p",
                "topics:=['/motor/encoder']",
                "-p",
                "rate:=0.0",
                "-p",
                "wait_for_subscribers:=1",
                "-p",
                "wait_for_consumers:=false",
            ],
            env=env,
            timeout=120,
            capture_output=True,
            text=True,
        )
        assert player.returncode == 0, player.stderr
        assert procs[0].wait(60) == 0
    finally:
        for p in procs:
            if p.poll() is None:
                p.send_signal(2)
                p.wait(10)
        lease.release()
    return [cdr.decode_joint_state(raw)[1:] for _, raw in payloads(out)[c.SPEED_ESTIMATE.name]]


def test_replaying_the_encoder_into_a_fresh_filter_reproduces_it(tmp_path):
    cfg, motor = CONFIG / "pi_baseline.yaml", CONFIG / "motor.yaml"
    bag = tmp_path / "run"
    execute(RunSpec(cfg, motor, 1.0, "engine", bag))
    recorded = [cdr.decode_joint_state(raw)[1:] for _, raw in payloads(bag)[c.SPEED_ESTIMATE.name]]
    own = load_run(cfg, motor)[c.SPEED_FILTER]["bandwidth_hz"]
    same = run_refilter(bag, tmp_path / "same", own)  # the set's own cut-off
    assert same == recorded  # exactly, every sample
    other = run_refilter(bag, tmp_path / "other", 20.0)
    assert len(other) == len(recorded)
    diff = np.array([o[1][0] - r[1][0] for o, r in zip(other, recorded)])
    assert np.sqrt(np.mean(diff**2)) > 1e-3  # rad/s: measurably different


def stepper(*args):
    exe = Path(sys.executable).parent / "stepper"
    return subprocess.run([str(exe), *args], capture_output=True, text=True, timeout=300, cwd=ROOT)


def test_info_plots_and_json_from_the_bag_alone(tmp_path):
    bag = tmp_path / "run"
    r = stepper(
        "run",
        "--config",
        str(CONFIG / "repetitive_pade_m7.yaml"),
        "--duration",
        "8",
        "--mode",
        "engine",
        "--bag",
        str(bag),
    )
    assert r.returncode == 0, r.stderr
    info = stepper("info", str(bag))
    assert info.returncode == 0
    assert (
        "repetitive_pade_m7" in info.stdout
        and "/motor/encoder" in info.stdout
        and "32001" in info.stdout
    )
    assert "pade_order: 7" in info.stdout
    an = stepper("analyze", str(bag), "--window", "4", "8", "--plots", str(tmp_path / "plots"))
    assert an.returncode == 0, an.stderr
    pngs = sorted(p.name for p in (tmp_path / "plots").glob("*.png"))
    assert pngs == [
        "current_errors.png",
        "e_theta.png",
        "harmonics.png",
        "phase_currents.png",
        "speed_learning.png",
        "trial_rms.png",
    ]
    assert all((tmp_path / "plots" / p).stat().st_size > 10_000 for p in pngs)
    assert "trial" in an.stdout and "    2  [  4.0,   8.0)" in an.stdout


def test_a_current_fed_run_says_in_its_bag_that_the_voltages_were_not_applied(tmp_path):
    from stepper_sim.bags.reader import load_columns, run_info

    bag = tmp_path / "fed"
    cfg = str(CONFIG / "adaptive_learning_n15.yaml")
    over = "motor_plant.electrical=ideal_current"
    r = stepper("run", "--config", cfg, "--duration", "1", "--set", over, "--bag", str(bag))
    assert r.returncode == 0, r.stderr
    info = stepper("info", str(bag))
    assert info.returncode == 0
    assert "plant: current-fed (electrical: ideal_current): the current controller's voltages "
    "are recorded, not applied" in info.stdout, info.stdout
    meta = run_info(bag)
    assert meta["stepper.plant_electrical"] == "ideal_current"
    assert meta["stepper.current_output_applied"] == "false"
    cols = load_columns(bag)
    assert abs(cols["cur.u_q_V"]).max() > 1.0  # the current loop ran and asked for voltages,
    assert abs(cols["true.u_a_V"]).max() == abs(cols["true.u_b_V"]).max() == 0.0  # not applied
    i_q_ref, i_q = cols["cur.i_q_ref_A"], cols["true.i_q_A"]
    assert abs(i_q[1:] - i_q_ref[:-1]).max() < 1e-12  # i_q(t_k+1) = i_q* of step k


def test_sweep_runs_the_grid(tmp_path):
    r = stepper(
        "sweep",
        "--config",
        str(CONFIG / "pi_baseline.yaml"),
        "--duration",
        "1",
        "--set",
        "position_controller.ki_omega=10.0,40.0",
        "--no-bag",
        "--out",
        str(tmp_path),
    )
    assert r.returncode == 0, r.stderr
    rows = [
        l for l in (tmp_path / "sweep.md").read_text().splitlines() if l.startswith("| point0")
    ]
    assert len(rows) == 2
    values = [float(l.split("|")[-3]) for l in rows]  # RMS e_iq
    assert values[0] != values[1]


def test_compare_writes_the_report_with_both_tables_and_every_finding(compare_run):
    r, tmp_path = compare_run
    assert r.returncode == 0, r.stderr
    report = (tmp_path / "report.md").read_text()
    for words in (
        "Table II",
        "Table III",
        "| adaptive_learning_n15 |",
        "| repetitive_pade_m3 |",
        "2.400e-03",
        "1.460e-02",
        "convergence.png",
        "More Fourier terms",
        "higher Padé order",
        "Learning in the current loops",
        "first trial",
        "similar steady-state",
        "| adaptive_learning_n15_rig |",
        "Targets on the default plant",
        "periodic e_iq",
        "## What a bench adds",
        "| all together | adaptive_learning_n15 |",
        "| dead-time | repetitive_pade_m7 |",
        "with every effect together",
        "## From current-fed to full-order",
        "| repetitive_pade_m3 | 7.",
        "--set motor_plant.electrical=ideal_current",
        "Step 1, a current-fed design",
        "inferred rig, 20 Hz [rad]",
    ):
        assert words in report, words
    assert (tmp_path / "convergence.png").stat().st_size > 10_000
    import json

    res = json.loads((tmp_path / "results.json").read_text())
    from stepper_sim.studies.compare import BENCH_EFFECTS, PAPER

    for n in PAPER:  # the inferred rig: the paper's 20 Hz filter, no trip
        assert res[f"{n}@inferred_rig"]["rms_e_theta_rad"] > 0, n
    for effect in [*BENCH_EFFECTS, "all together"]:  # each effect, each paper set, no trip
        for n in PAPER:
            assert res[f"{n}@{effect.replace(' ', '_')}"]["rms_e_theta_rad"] > 0, (n, effect)
    # the paper's orderings, as measured by the compiled kernel
    assert (
        res["adaptive_learning_n15"]["rms_e_theta_rad"]
        < res["adaptive_learning_n5"]["rms_e_theta_rad"]
    )
    assert (
        res["repetitive_pade_m7"]["rms_e_theta_rad"] < res["repetitive_pade_m3"]["rms_e_theta_rad"]
    )
    assert (
        res["pi_baseline"]["rms_e_theta_rad"] > 3 * res["adaptive_learning_n15"]["rms_e_theta_rad"]
    )
    # the targets on the default plant, with the 3-state speed filter of ref. [21]
    a5, a15 = (
        res[n]["rms_e_theta_rad"] for n in ("adaptive_learning_n5", "adaptive_learning_n15")
    )
    p3, p7 = (res[n]["rms_e_theta_rad"] for n in ("repetitive_pade_m3", "repetitive_pade_m7"))
    assert a15 <= 1.0e-3 and a15 / a5 <= 0.5 and p7 / p3 <= 0.5
    per = lambda n: res[n]["periodic"]["e_iq_A"]["rms_harmonics"]
    assert per("adaptive_learning_n15") < per("adaptive_learning_n15_pi_current")
    # the current-fed plant: the same position law, the currents its references exactly;
    # on this plant e_theta is within 5 % of the full-order plant's with PI current loops
    for n in PAPER:
        fed = res[f"{n}@current_fed"]
        pi = res[n + "_pi_current"]
        assert fed["rms_e_theta_rad"] == pytest.approx(pi["rms_e_theta_rad"], rel=0.05), n
        assert fed["rms_e_theta_rad"] != pi["rms_e_theta_rad"], n  # another plant ran
    assert "Table II" in r.stdout
