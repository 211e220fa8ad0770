"""``stepper tune`` and ``stepper plant check``: feasible choices, determinism, resume, the
database, bad input; short runs (1 s) on small envelopes."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import CONFIG, ROOT

STEPPER = str(Path(sys.executable).parent / "stepper")
PI = str(CONFIG / "pi_baseline.yaml")

ENVELOPE = """\
samples: 1
seed: 3
vary:
  load masses: {parameters: [bar_mass_kg, ball_mass_kg], uniform: [-0.3, 0.3]}
"""
# with the set's 80 Hz filter, k_omega above about 25 A s/rad trips the drive (the speed
# loop's crossover k_omega K_m / J passes the filter's cut-off), and so do many of the
# current gains the default space spans: part of the range trips, by construction
SPACE = """\
speed_filter.bandwidth_hz: 80
position_controller.k_omega: [2, 80]
position_controller.k_theta: [5, 30]
"""


def stepper(*args, timeout=600, **kw):
    return subprocess.run(
        [STEPPER, *map(str, args)], capture_output=True, text=True, timeout=timeout, cwd=ROOT, **kw
    )


@pytest.fixture
def inputs(tmp_path):
    (tmp_path / "env.yaml").write_text(ENVELOPE)
    (tmp_path / "space.yaml").write_text(SPACE)
    return tmp_path


def tune_args(inputs, out, *extra, trials=8) -> list:
    """``stepper tune``'s arguments of these tests: pi_baseline, 1 s runs, the small
    envelope and space of ``inputs``."""
    return ["tune", "--config", PI, "--trials", trials, "--duration", 1] + [
        "--envelope",
        inputs / "env.yaml",
        "--space",
        inputs / "space.yaml",
        "--out",
        out,
        *extra,
    ]


def tune(inputs, out, *extra, trials=8):
    return stepper(*tune_args(inputs, out, *extra, trials=trials))


def load(out):
    import optuna

    return optuna.load_study(study_name="tune_pi_baseline", storage=f"sqlite:///{out}/study.db")


def test_a_space_that_partly_trips_gives_a_feasible_choice(inputs):
    out = inputs / "a"
    r = tune(inputs, out, "--seed", 1, "--jobs", 2)
    assert r.returncode == 0, r.stderr
    study = load(out)  # Optuna's own loader reads the study
    assert len(study.trials) == 8
    trips = [t.user_attrs["trips"] for t in study.trials]
    assert any(trips) and not all(trips), trips  # part of the range trips, by construction
    from stepper_sim.studies.tunereport import feasible

    ok = {t.number: t for t in feasible(study)}
    chosen = int(r.stdout.split("chosen: trial ")[1].split()[0])
    assert chosen in ok and ok[chosen].user_attrs["trips"] == 0
    bound = study.user_attrs["e_theta_bound"][0]  # 10 x the set's own nominal e_theta
    own = study.user_attrs["reference"]["runs"]["nominal"]["e_theta"]
    assert bound == pytest.approx(10 * own)
    for t in study.trials:
        if t.number not in ok:  # a trip, or a worst e_theta above the bound
            assert t.user_attrs["trips"] > 0 or t.user_attrs["worst_e_theta"] > bound
    assert ok[chosen].user_attrs["worst_e_theta"] <= bound
    text = (out / "tuned.yaml").read_text()
    assert f"trial {chosen} of tune_pi_baseline" in text
    from stepper_sim.config import load_run

    tuned = load_run(out / "tuned.yaml", CONFIG / "motor.yaml")
    assert tuned["speed_filter"]["bandwidth_hz"] == 80.0
    for key in ("k_omega", "k_theta"):
        assert tuned["position_controller"][key] == ok[chosen].params[f"position_controller.{key}"]
    for f in ("pareto.png", "history.png", "report.md"):
        assert (out / f).stat().st_size > 0, f
    report = (out / "report.md").read_text()
    if len(ok) < 8:  # too few to rank on: not drawn, and said
        assert not (out / "importance.png").exists()
        assert f"importance.png is not drawn: {len(ok)} feasible trials" in report
    else:
        assert (out / "importance.png").stat().st_size > 0
    assert "optuna-dashboard sqlite:///" in report and "| nominal |" in report


def test_a_seeded_study_on_one_worker_is_repeatable(inputs):
    docs = []
    for name in ("one", "two"):
        r = tune(inputs, inputs / name, "--seed", 7, "--jobs", 1, trials=5)
        assert r.returncode == 0, r.stderr
        study = load(inputs / name)
        docs.append(([t.params for t in study.trials], [t.values for t in study.trials]))
    assert docs[0] == docs[1]
    texts = [
        (inputs / n / "tuned.yaml").read_text().replace(str(inputs / n), "OUT")
        for n in ("one", "two")
    ]
    assert texts[0] == texts[1]


def test_resume_goes_on_to_the_total_from_the_database(inputs):
    out = inputs / "r"
    assert tune(inputs, out, "--seed", 2, "--jobs", 1, trials=3).returncode == 0
    first = [t.params for t in load(out).trials]
    again = tune(inputs, out, "--seed", 2, "--jobs", 1, trials=3)
    assert again.returncode == 2 and "--resume" in again.stderr  # never a second study silently
    r = tune(inputs, out, "--seed", 2, "--jobs", 1, "--resume", trials=6)
    assert r.returncode == 0, r.stderr
    study = load(out)
    assert len(study.trials) == 6 and [t.params for t in study.trials[:3]] == first


def test_ctrl_c_keeps_the_finished_trials_and_resume_completes_them(inputs):
    out = inputs / "c"
    cmd = [STEPPER, *tune_args(inputs, out, "--jobs", 1, trials=60)]
    proc = subprocess.Popen([str(x) for x in cmd], cwd=ROOT, stderr=subprocess.PIPE, text=True)
    end = time.monotonic() + 120
    while not (out / "study.db").exists() or len(_finished(out)) < 3:
        assert proc.poll() is None and time.monotonic() < end, proc.stderr.read()
        time.sleep(0.2)
    proc.send_signal(signal.SIGINT)
    assert proc.wait(60) == 130
    kept = _finished(out)
    assert len(kept) >= 3
    cut = [t for t in load(out).trials if t.user_attrs.get("interrupted")]  # in flight, if any
    r = tune(inputs, out, "--jobs", 1, "--resume", trials=len(kept) + 2)
    assert r.returncode == 0, r.stderr
    study = load(out)
    counted = [t for t in study.trials if not t.user_attrs.get("interrupted")]
    assert len(counted) == len(kept) + 2
    assert [t.params for t in counted[: len(kept)]] == [t.params for t in kept]
    # the trials the interruption cut short are asked again first, and counted once
    again = counted[len(kept) : len(kept) + len(cut)]
    assert [t.params for t in again] == [t.params for t in cut]
    report = (out / "report.md").read_text()
    said = f" ({len(cut)} more cut short by an interruption" if cut else ","
    assert f"{len(kept) + 2} trials{said}" in report


def _finished(out):
    import sqlite3

    import optuna

    try:  # read only, until the tool has made the schema: a reader's optuna would make it too
        with sqlite3.connect(f"file:{out / 'study.db'}?mode=ro", uri=True) as db:
            db.execute("SELECT version_num FROM alembic_version").fetchone()
        study = load(out)
    except Exception:  # not created yet
        return []
    done = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.FAIL)
    return [t for t in study.trials if t.state in done and not t.user_attrs.get("interrupted")]


def test_resume_goes_on_with_the_studys_settings_or_refuses_the_one_that_differs(inputs):
    """--resume with another objective, duration, envelope or space: one line naming the
    option, exit 2, no trial added; with fewer trials than the study has: it says that
    nothing ran."""
    out = inputs / "r"
    assert tune(inputs, out, "--seed", 2, "--jobs", 1, trials=2).returncode == 0
    other = inputs / "other_space.yaml"
    other.write_text(SPACE.replace("[5, 30]", "[5, 20]"))
    for extra, option in (
        (["--objective", "theta"], "--objective"),
        (["--duration", 2], "--duration"),
        (["--max-e-theta", 0.5], "--max-e-theta"),
    ):
        r = tune(inputs, out, "--seed", 2, "--jobs", 1, "--resume", *extra, trials=3)
        assert r.returncode == 2, (option, r.stdout, r.stderr)
        assert r.stderr.count("\n") == 1 and f"--resume: {option} differs" in r.stderr, r.stderr
    args = [a if a != inputs / "space.yaml" else other for a in tune_args(inputs, out, trials=3)]
    r = stepper(*args, "--seed", 2, "--jobs", 1, "--resume")
    assert r.returncode == 2 and "--resume: --space differs" in r.stderr, r.stderr
    assert len(load(out).trials) == 2
    r = tune(inputs, out, "--seed", 2, "--jobs", 1, "--resume", trials=1)
    assert r.returncode == 0 and "no trial ran" in r.stdout, r.stdout + r.stderr
    assert len(load(out).trials) == 2


def test_a_trial_that_does_not_track_is_never_chosen(inputs):
    """A bound on e_theta no trial meets: exit 1, the reason of each trial named, no
    tuned.yaml; --max-e-iq applies as a constraint with both objectives too, and is named."""
    out = inputs / "t"
    r = tune(inputs, out, "--seed", 1, "--jobs", 2, "--max-e-theta", 1e-9, trials=3)
    assert r.returncode == 1, r.stdout + r.stderr
    line = [x for x in r.stderr.splitlines() if x.startswith("stepper: error:")][0]
    assert "no feasible trial in 3:" in line and "worst e_theta above its bound" in line, line
    assert "no tuned.yaml is written" in line and not (out / "tuned.yaml").exists()
    out = inputs / "q"
    r = tune(inputs, out, "--seed", 1, "--jobs", 2, "--max-e-iq", 1e-6, trials=3)
    assert r.returncode == 1 and "worst e_iq above --max-e-iq" in r.stderr, r.stderr
    study = load(out)
    assert all("e_iq_over_bound_A" in t.constraints for t in study.trials)


def test_one_objective_keeps_the_worst_e_iq_for_the_front_and_the_figure(inputs):
    out = inputs / "o"
    r = tune(inputs, out, "--seed", 1, "--jobs", 2, "--objective", "theta", trials=3)
    assert r.returncode == 0, r.stderr
    study = load(out)
    assert all(t.user_attrs["worst_e_iq"] > 0 for t in study.trials if not t.user_attrs["trips"])
    front = (out / "report.md").read_text().split("## The Pareto front")[1].split("\n## ")[0]
    rows = [x for x in front.splitlines() if x.startswith("| ") and x[2].isdigit()]
    assert rows and all(x.split(" | ")[2] != "-" for x in rows), rows


def test_the_report_prints_values_with_the_digits_that_matter():
    from stepper_sim.studies.tunereport import _value

    assert _value(1.4 * 0.7) == "0.98" and _value(3) == "3" and _value(1e-5) == "1e-05"


@pytest.mark.parametrize(
    "args, words",
    [
        (["--space", "STRINGS"], "['a', 'b']: a range is two numbers [low, high]"),
        (["--space", "MIXED"], "[10, 'b']: a range is two numbers"),
        (["--space", "QUOTED"], "['10', '20']: a range is two numbers"),
        (["--space", "QUOTED_HIGH"], "['9', '100']: a range is two numbers"),
        (["--space", "BOOL"], "[True, 500]: a range is two numbers"),
        (["--scheduler", "tcp://127.0.0.1:1"], "--scheduler tcp://127.0.0.1:1: cannot connect"),
        (["--max-e-theta", "0"], "--max-e-theta 0: must be an angle in (0, 1000) rad"),
        (["--storage", "sqlite:////no/such/folder/x.db"], "--storage sqlite:////no/such/folder"),
        (["--trials", "0"], "--trials"),
        (["--space", "BAD"], "position_controller.k_omegga: unknown parameter"),
        (["--space", "STRUCT"], "position_controller.period_s: structural"),
        (["--space", "RANGE"], "position_controller.k_omega"),
        (["--space", "PLANT"], "motor_plant.resistance_ohm: the plant is not tuned"),
        (["--envelope", "EMPTY"], "samples = 0"),
    ],
)
def test_bad_input_is_refused_in_one_line_before_anything_runs(tmp_path, args, words):
    files = {
        "BAD": "position_controller.k_omegga: [1, 2]\n",
        "STRUCT": "position_controller.period_s: [2, 8]\n",
        "RANGE": "position_controller.k_omega: [-1, 2]\n",
        "PLANT": "motor_plant.resistance_ohm: [0.3, 0.5]\n",
        "EMPTY": ENVELOPE.replace("samples: 1", "samples: 0"),
        "STRINGS": 'position_controller.k_omega: ["a", "b"]\n',
        "MIXED": 'position_controller.k_omega: [10, "b"]\n',
        "QUOTED": 'position_controller.k_omega: ["10", "20"]\n',
        "QUOTED_HIGH": 'position_controller.k_omega: ["9", "100"]\n',
        "BOOL": "position_controller.k_omega: [true, 500]\n",
    }
    args = list(args)
    if args[-1] in files:
        (tmp_path / "f.yaml").write_text(files[args[-1]])
        args[-1] = tmp_path / "f.yaml"
    r = stepper("tune", "--config", PI, "--duration", 1, "--out", tmp_path / "out", *args)
    assert r.returncode == 2, r.stderr
    assert r.stderr.count("\n") == 1 and words in r.stderr, r.stderr
    if "did you mean" in r.stderr or "k_omegga" in words:
        assert "did you mean 'k_omega'?" in r.stderr
    assert not (tmp_path / "out").exists()  # nothing left behind, not even the folder


@pytest.mark.graph
def test_the_tuned_set_runs_in_every_mode(inputs):
    from stepper_sim.graph.modes import execute
    from stepper_sim.specs import RunSpec

    from test_modes_and_replay import payloads

    out = inputs / "m"
    assert tune(inputs, out, "--seed", 1, "--jobs", 2, trials=3).returncode == 0
    bags = {}
    for mode in ("engine", "composed", "processes"):
        bags[mode] = inputs / mode
        execute(RunSpec(out / "tuned.yaml", CONFIG / "motor.yaml", 1.0, mode, bags[mode]))
    ref = payloads(bags["engine"])
    for mode in ("composed", "processes"):
        assert payloads(bags[mode]) == ref, mode


def test_plant_check_prints_the_derived_figures_and_warns(tmp_path):
    r = stepper(
        "plant",
        "check",
        "--motor",
        CONFIG / "motor_nema17.yaml",
        "--config",
        CONFIG / "adaptive_learning_n15.yaml",
        "--rated-current",
        2.0,
    )
    assert r.returncode == 0, r.stderr
    rows = {
        x[2:40].strip(): x[40:].split()[0] for x in r.stdout.splitlines() if x.startswith("  ")
    }
    assert float(rows["holding torque"]) == pytest.approx(0.59, rel=0.01)  # the datasheet's
    assert float(rows["electrical time constant"]) == pytest.approx(0.003 / 1.4, rel=1e-3)
    assert float(rows["speed-loop crossover"]) > 80.0  # the paper's k_omega on a small rotor
    warnings = [x for x in r.stdout.splitlines() if x.startswith("warning: ")]
    assert float(rows["speed loop: phase margin"]) < 0.0  # linearised: no margin left
    assert any(
        "the speed loop's phase margin is -42" in w and "below 30 deg" in w for w in warnings
    ), warnings
    assert "warning: the linearised graph, every loop closed, is unstable" in r.stdout
    default = stepper("plant", "check", "--motor", CONFIG / "motor.yaml", "--config", PI)
    assert default.returncode == 0 and "phase margin is" not in default.stdout
    rows = {
        x[2:40].strip(): x[40:].split()[0]
        for x in default.stdout.splitlines()
        if x.startswith("  ")
    }
    assert float(rows["speed loop: phase margin"]) == pytest.approx(87.2, abs=0.1)
    assert "trip_current_A / 2" in default.stdout  # the rated current it assumed, said
    bad = tmp_path / "bad.yaml"
    bad.write_text("motor_plant:\n  ros__parameters:\n    resistence_ohm: 1.0\n")
    r = stepper("plant", "check", "--motor", bad)
    assert r.returncode == 2 and "did you mean 'resistance_ohm'?" in r.stderr
    low = tmp_path / "low_bus.yaml"
    low.write_text(
        (CONFIG / "motor.yaml").read_text().replace("bus_voltage_V: 80.0", "bus_voltage_V: 2.0")
    )
    r = stepper("plant", "check", "--motor", low, "--config", PI, "--rated-current", 6)
    assert "too low for the rated current at the reference's peak speed" in r.stdout, r.stdout
    assert os.path.exists(CONFIG / "motor_nema17.yaml")


def test_plant_check_says_its_rules_and_where_values_come_from(tmp_path):
    """The rated current's real rule; a motor file without the motor's own constants is
    refused naming them; values left to the default plant are said; the inertia warning
    points to --config where no set is given."""
    r = stepper("plant", "check", "--motor", CONFIG / "motor.yaml", "--rated-current", 1e9)
    assert r.returncode == 2 and "must be in (0, 10 x trip_current_A = " in r.stderr, r.stderr
    for text in (
        "motor_plant: {ros__parameters: {}}\n",
        "motor_plant:\n  ros__parameters:\n    trip_current_A: 6.0\n",
    ):
        f = tmp_path / "m.yaml"
        f.write_text(text)
        r = stepper("plant", "check", "--motor", f)
        assert r.returncode == 2 and "the motor's own constants are missing" in r.stderr
        assert "resistance_ohm" in r.stderr and r.stderr.count("\n") == 1, r.stderr
    r = stepper("plant", "check", "--motor", CONFIG / "motor_nema17.yaml")
    assert r.returncode == 0, r.stderr
    inertia = [x for x in r.stdout.splitlines() if "load / rotor inertia" in x and "warning" in x]
    assert inertia and "see below" not in inertia[0] and "--config SET" in inertia[0]
    defaults = [x for x in r.stdout.splitlines() if x.startswith("from the default plant")]
    assert len(defaults) <= 1


def test_a_phase_margin_floor_is_a_constraint_of_every_trial(inputs):
    """--min-phase-margin: each trial keeps the smallest phase margin of its loops over the
    plants (the linearised loops' own, recomputed here for its nominal plant); a trial
    below the floor is infeasible and says so; the option is a setting --resume keeps."""
    import math

    from stepper_sim.config import load_run, with_overrides
    from stepper_sim.studies.loops import loop_systems, margins

    out = inputs / "pm"
    r = tune(inputs, out, "--seed", 2, "--jobs", 2, "--min-phase-margin", 75, trials=6)
    assert r.returncode in (0, 1), r.stderr
    study = load(out)
    trials = [t for t in study.trials if t.values is not None]
    assert len(trials) == 6
    base = load_run(PI, CONFIG / "motor.yaml")
    below = 0
    for t in trials:
        worst = t.user_attrs["worst_phase_margin_deg"]
        params = with_overrides(base, {k: v for k, v in t.params.items()})
        loops = loop_systems(params, math.pi)
        nominal = min(margins(x)["phase_margin_deg"] for x in loops.values())
        assert worst <= nominal + 1e-9, (worst, nominal)
        feasible = all(v <= 0 for v in t.constraints.values())
        if worst < 75:
            below += 1
            assert not feasible and t.constraints["phase_margin_under_bound_deg"] > 0
    assert below >= 1  # k_omega up to 80 A s/rad takes the margin away
    r = stepper(*tune_args(inputs, out, "--seed", 2, "--jobs", 2, "--resume", trials=7))
    assert r.returncode == 2 and "--min-phase-margin differs" in r.stderr, r.stderr
    r = stepper(*tune_args(inputs, inputs / "bad", "--min-phase-margin", 95))
    assert r.returncode == 2 and "must be in (0, 90) deg" in r.stderr, r.stderr


def test_an_interruption_waits_for_a_trial_to_be_asked_and_pending():
    """Ctrl-C while Optuna asks a trial is held back to the block's end (a trial asked and
    not yet pending stayed RUNNING, unmarked, and --resume counted it cut short)."""
    from stepper_sim.studies.tune import _signals_deferred

    reached = []
    with pytest.raises(KeyboardInterrupt):
        with _signals_deferred():
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)
            reached.append("the block's end")
    assert reached == ["the block's end"]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
