"""Topic contract helpers, parameter validation, parameter files."""

import math
import os
import subprocess
import time
from pathlib import Path

import pytest

from stepper_interfaces import contract as c
from stepper_interfaces.cdr import stamp_of_raw
from stepper_interfaces.params import ParameterError
from stepper_sim.config import ConfigError, load_param_file, load_run, validate_section

from conftest import CONFIG


def test_layout_pack_unpack_and_raw_stamp():
    from rclpy.serialization import serialize_message

    lay = c.POSITION_OUTPUT_LAYOUT
    t_ns = c.step_to_ns(123457)
    msg = lay.fill(lay.message(), t_ns, range(lay.size - 2))
    assert c.Layout.names_of(msg) == lay.fields
    assert c.Layout.stamp_ns(msg.data) == t_ns
    assert lay.unpack(msg.data)["e_theta_rad"] == 3.0
    raw = serialize_message(msg)
    assert stamp_of_raw(c.POSITION_OUTPUT, raw) == t_ns
    js = c.joint_state(t_ns, 1.5, 2.5)
    assert js.name == [c.JOINT_NAME]
    assert stamp_of_raw(c.ENCODER, serialize_message(js)) == t_ns
    with pytest.raises(ValueError):
        lay.pack(0, [1.0])


def test_inputs_are_matched_by_stamp_not_by_arrival():
    """A node's StampMatcher completes a step once all its inputs of that stamp came, in
    whatever order and interleaved with the next step's, and keeps nothing after it."""
    from stepper_interfaces.node_utils import StampMatcher

    done = []
    m = StampMatcher(("theta", "omega", "currents"), lambda t, x: done.append((t, dict(x))))
    put = m.put
    put("omega", 2, 0.2)
    put("theta", 1, 1.0)
    put("theta", 2, 2.0)
    put("currents", 1, (1.5, -1.5))
    assert done == [] and set(m.pending) == {1, 2}
    put("omega", 1, 0.1)
    assert done == [(1, {"theta": 1.0, "currents": (1.5, -1.5), "omega": 0.1})]
    put("currents", 2, (2.5, -2.5))
    assert done[1] == (2, {"omega": 0.2, "theta": 2.0, "currents": (2.5, -2.5)})
    assert m.pending == {}


def test_every_topic_has_a_producer_and_named_elements():
    names = [t.name for t in c.TOPICS]
    assert len(set(names)) == len(names)
    for t in c.TOPICS:  # /parameter_events: every node publishes its own changes
        assert t.producer in c.GRAPH_NODES or (t is c.PARAMETER_EVENTS and t.producer == "")
        if t.type == c.ARRAY:
            assert t.layout is not None and t.layout.fields[:2] == c.STAMP_FIELDS
    assert c.TRUE_STATE.consumers == ()  # no controller may read the true state
    # the plant publishes each of its per-step topics once, the controllers' inputs first
    order = c.PLANT_PUBLISH_ORDER
    assert sorted(t.name for t in order) == sorted(t.name for t in c.topics_of(c.PLANT))
    assert all(t.consumers for t in order[:2]) and not any(t.consumers for t in order[2:])


def test_shipped_parameter_files_are_valid():
    params = load_run(CONFIG / "pi_baseline.yaml", CONFIG / "motor.yaml")
    assert params[c.PLANT]["initial_theta_rad"] == pytest.approx(math.pi)
    assert params[c.POSITION_CONTROLLER]["k_theta"] == 13.0


@pytest.mark.parametrize("motor", ["motor.yaml", "motor_bench.yaml"])
def test_every_plant_parameter_is_in_the_motor_files(motor):
    """A copy of a motor file shows every parameter the plant has (the trip levels were
    missing, so a user's copy never showed them); the default's each with its provenance."""
    import yaml

    from stepper_sim.model.plant import PLANT_PARAMS

    text = (CONFIG / motor).read_text()
    values = yaml.safe_load(text)[c.PLANT]["ros__parameters"]
    assert sorted(values) == sorted(s.name for s in PLANT_PARAMS)
    if motor == "motor.yaml":
        for line in text.splitlines():
            name = line.strip().partition(":")[0]
            if name in values:
                assert "#" in line and line.partition("#")[2].strip(), line


def test_a_run_says_once_when_the_sets_known_values_differ_from_the_motor(tmp_path, capsys):
    from stepper_sim.cli import main
    from stepper_sim.config import known_value_differences

    small = tmp_path / "small_motor.yaml"
    small.write_text(
        (CONFIG / "motor.yaml").read_text().replace("inductance_H: 0.0035", "inductance_H: 0.0025")
    )
    cfg = CONFIG / "pi_baseline.yaml"
    assert known_value_differences(load_run(cfg, CONFIG / "motor.yaml")) == []
    differ = known_value_differences(load_run(cfg, small))
    assert differ == [
        f"{node}.{name} = 0.0035 (motor inductance_H = 0.0025)"
        for node, name in [
            (c.POSITION_CONTROLLER, "inductance_H"),
            (c.CURRENT_CONTROLLER, "inductance_H"),
            (c.CURRENT_CONTROLLER, "r_d"),
            (c.CURRENT_CONTROLLER, "r_q"),
        ]
    ]
    args = ["run", "--config", str(cfg), "--mode", "engine", "--no-bag", "--duration", "0.01"]
    assert main(args + ["--motor", str(small)]) == 0
    notes = [x for x in capsys.readouterr().out.splitlines() if "known motor values" in x]
    assert len(notes) == 1 and "; ".join(differ) in notes[0] and str(small) in notes[0]
    assert main(args) == 0
    assert "known motor values" not in capsys.readouterr().out


@pytest.mark.parametrize(
    "text, words",
    [
        (
            "motor_plant: {ros__parameters: {resistance_ohm: -1.0}}",
            ["resistance_ohm", "-1.0", "[1e-06, 100.0]"],
        ),
        (
            "motor_plant: {ros__parameters: {resistanse_ohm: 1.0}}",
            ["unknown parameter", "resistanse_ohm", "did you mean 'resistance_ohm'?"],
        ),
        ("motor_plant: {ros__parameters: {pwm_mode: fast}}", ["pwm_mode", "fast", "averaged"]),
        ("motor_plant: {ros__parameters: {encoder_ppr: 10.5}}", ["encoder_ppr", "10.5", "int"]),
        ("plant: {ros__parameters: {}}", ["unknown node section", "plant"]),
        ("motor_plant: {ros__parameters: [1, 2", ["YAML syntax error", "line"]),
    ],
)
def test_bad_parameter_files_are_refused_naming_key_and_value(tmp_path, text, words):
    f = tmp_path / "bad.yaml"
    f.write_text(text)
    with pytest.raises(ConfigError) as e:
        load_param_file(f)
    for w in words:
        assert w in str(e.value)
    assert str(f) in str(e.value)


def test_missing_file_is_refused(tmp_path):
    with pytest.raises(ConfigError, match="no such parameter file"):
        load_param_file(tmp_path / "none.yaml")


def test_a_path_that_is_no_parameter_file_is_named_for_what_it_is(tmp_path):
    """A directory, a device and an empty file are each said as such, not as missing."""
    empty = tmp_path / "empty.yaml"
    empty.write_text("")
    for path, words in (
        (tmp_path, "a directory, not a parameter file"),
        (Path("/dev/null"), "not a regular file (a character device)"),
        (empty, "an empty file, not a parameter file"),
    ):
        with pytest.raises(ConfigError) as e:
            load_param_file(path)
        assert str(e.value).startswith(f"{path}: {words}"), e.value


@pytest.mark.parametrize(
    "args, words",
    [
        (["--realtime", "0"], "--realtime 0: the factor must be in (0, 100]"),
        (["--realtime", "-2"], "--realtime -2: the factor must be in (0, 100]"),
        (["--config", "/dev/null"], "/dev/null: not a regular file (a character device)"),
        (["--config", str(CONFIG)], f"{CONFIG}: a directory, not a parameter file"),
        (["--motor", "/dev/null"], "/dev/null: not a regular file (a character device)"),
    ],
)
def test_a_bad_run_is_refused_in_one_line_before_anything_starts(tmp_path, capsys, args, words):
    """As its help says: --realtime in (0, 100], 0 too; the paths said for what they are."""
    from stepper_sim.cli import main

    bag = tmp_path / "bag"
    argv = ["run", "--config", str(CONFIG / "pi_baseline.yaml"), "--bag", str(bag)]
    try:
        code = main([*argv, "--duration", "0.01", *args])
    except SystemExit as e:
        code = e.code
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and words in err, err
    assert not bag.exists()


PAPER_GAINS = {
    "position_controller": {
        "k_theta": 13.0,
        "k_omega": 5.0,
        "k_v": -2.0,
        "rotor_teeth": 50,
        "inductance_H": 3.5e-3,
        "period_s": 4.0,
    },
    "current_controller": {
        "k_id": 9.0,
        "k_iq": 9.0,
        "r_d": 3.5e-3,
        "r_q": 3.5e-3,
        "rotor_teeth": 50,
        "inductance_H": 3.5e-3,
    },
}
"""The gains of (2), (10), (11) in the paper (section V) and the motor's N_r and L0."""


@pytest.mark.parametrize("node", sorted(PAPER_GAINS))
def test_controller_defaults_are_the_papers_and_positive_gains_stay_positive(node):
    """Defaults as in the paper; a gain that must be positive for (2), (10), (11) to be
    stable, and every physical constant, refuses 0 and a negative value (k_v may be either)."""
    v = validate_section(node, {"algorithm": "pi"})
    assert {k: v[k] for k in PAPER_GAINS[node]} == PAPER_GAINS[node]
    for name in PAPER_GAINS[node]:
        if name == "k_v":
            validate_section(node, {"algorithm": "pi", "k_v": 2.0})
            continue
        for bad in (0, -1) if name == "rotor_teeth" else (0.0, -1.0):
            with pytest.raises(ParameterError, match=name):
                validate_section(node, {"algorithm": "pi", name: bad})


def test_plant_rule_for_harmonics():
    with pytest.raises(ParameterError, match="n >= 4"):
        validate_section("motor_plant", {"flux_harmonic_ratios": [1.0, 0.0]})


def test_node_refuses_a_bad_parameter_at_start_up(ros_env):
    """The real node process exits with status 2 and names parameter, value and range."""
    from stepper_sim.graph.launcher import node_command

    r = subprocess.run(
        node_command(c.PLANT) + ["--ros-args", "-p", "resistance_ohm:=-1.0"],
        env=ros_env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2
    assert "resistance_ohm" in r.stderr and "-1.0" in r.stderr and "[1e-06, 100.0]" in r.stderr
    r = subprocess.run(
        node_command(c.POSITION_CONTROLLER) + ["--ros-args", "-p", "algorithm:=magic"],
        env=ros_env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2 and "algorithm" in r.stderr and "magic" in r.stderr


def test_stepper_control_never_imports_stepper_sim():
    import ast
    from pathlib import Path

    root = Path(__file__).resolve().parents[1] / "src" / "stepper_control"
    for f in root.rglob("*.py"):
        tree = ast.parse(f.read_text())
        for node in ast.walk(tree):
            mods = []
            if isinstance(node, ast.Import):
                mods = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                mods = [node.module or ""]
            assert not any(m.split(".")[0] == "stepper_sim" for m in mods), f"{f} imports {mods}"


@pytest.mark.parametrize("value", ["0", "-5", "nan", "inf", "1e9", "abc"])
def test_a_bad_duration_is_refused_in_one_line_before_anything_starts(value, capsys):
    """--duration 0 used to mean "until stopped" to the plant and the recorder."""
    from stepper_sim.cli import main

    with pytest.raises(SystemExit) as e:
        main(["run", "--config", str(CONFIG / "pi_baseline.yaml"), f"--duration={value}"])
    err = capsys.readouterr().err
    assert e.value.code == 2
    assert err.count("\n") == 1 and "--duration" in err and repr(value) in err


def test_a_bad_domain_id_is_refused_in_one_line(capsys):
    from stepper_sim.cli import main

    with pytest.raises(SystemExit) as e:
        main(["replay", "bags/none", "--domain-id", "abc"])
    err = capsys.readouterr().err
    assert e.value.code == 2 and err.count("\n") == 1 and "--domain-id" in err


SWEEP = ["sweep", "--config", str(CONFIG / "pi_baseline.yaml"), "--duration", "1", "--no-bag"]


@pytest.mark.parametrize(
    "args, words",
    [
        (["--set", "position_controller.k_omega"], "expected NODE.PARAM=V1,V2"),
        (["--set", "k_omega=1,2"], "expected NODE.PARAM=V1,V2"),
        (["--set", "position_controller.k_omega="], "expected NODE.PARAM=V1,V2"),
        (["--set", "position_controller.k_omega=1,,2"], "an empty value"),
        (["--set", "nowhere.k_omega=1,2"], "NODE one of"),
        (["--set", "position_controller.no_such_gain=1,2"], "no_such_gain"),
        (["--set", "position_controller.k_omega=-1,2"], "k_omega"),
        (["--set", "position_controller.beta+beta=0.8,0.9"], "expected NODE.PARAM=V1,V2"),
        (["--jobs", "0"], "--jobs"),
        (["--scheduler", "localhost:8786"], "tcp://HOST:PORT"),
        (["--duration", "nan"], "--duration"),
    ],
)
def test_a_bad_sweep_is_refused_in_one_line_before_anything_starts(tmp_path, capsys, args, words):
    refused_before_anything_starts(SWEEP, args, words, tmp_path, capsys)


def refused_before_anything_starts(command, args, words, tmp_path, capsys):
    """``stepper COMMAND ARGS`` exits 2 with one line holding ``words``, and writes nothing."""
    from stepper_sim.cli import main

    out = tmp_path / "out"
    try:
        code = main([*command, "--out", str(out), *args])
    except SystemExit as e:
        code = e.code
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and words in err, err
    assert not out.exists()  # nothing started


def test_parameters_joined_by_a_plus_take_each_value_together():
    from stepper_sim.studies.sweep import parse_grid

    grid = parse_grid(["position_controller.beta+current_controller.beta=0.8,0.9", "a.b=1,2"])
    assert grid == [
        {"position_controller.beta": 0.8, "current_controller.beta": 0.8, "a.b": 1},
        {"position_controller.beta": 0.8, "current_controller.beta": 0.8, "a.b": 2},
        {"position_controller.beta": 0.9, "current_controller.beta": 0.9, "a.b": 1},
        {"position_controller.beta": 0.9, "current_controller.beta": 0.9, "a.b": 2},
    ]


ROBUST = ["robustness", "--duration", "1"]


@pytest.mark.parametrize(
    "args, words",
    [
        (["--loads", "0.5,2"], "--loads and --cutoffs set the grid of --filter-map"),
        (["--filter-map", "--loads", "0.5,2"], "the map needs the nominal load, 1"),
        (["--filter-map", "--loads", "2,1"], "increasing order"),
        (["--filter-map", "--cutoffs", "20,-5"], "positive and finite"),
        (["--filter-map", "--cutoffs", "20,fast"], "numbers separated by commas"),
    ],
)
def test_a_bad_filter_map_grid_is_refused_in_one_line(tmp_path, capsys, args, words):
    refused_before_anything_starts(ROBUST, args, words, tmp_path, capsys)


VARIANT = "samples: 2\nvary:\n  R: {{parameters: [resistance_ohm], {}}}\n"


@pytest.mark.parametrize(
    "text, words",
    [
        (VARIANT.format("uniform: [0.3, -0.3]"), "must be below high"),
        (VARIANT.format("uniform: [-1.2, 0.3]"), "must stay above 0"),
        (VARIANT.format("normal: [0.0, 0.4]"), "must stay above 0"),
        (VARIANT.format("normal: [0.0, 0.0]"), "std 0 must be positive"),
        (VARIANT.format("uniform: [-0.3]"), "expected two finite numbers"),
        (VARIANT.format("beta: [1, 2]"), "expected exactly one of uniform, normal"),
        (VARIANT.format("uniform: [-0.1, 0.1], normal: [0, 0.1]"), "exactly one of"),
        (VARIANT.replace("resistance_ohm", "no_such").format("uniform: [0, 1]"), "no_such"),
        ("samples: 0\nvary: {}\n", "expected a map with 'vary'"),
        (VARIANT.replace("samples: 2", "samples: -3").format("uniform: [0, 1]"), "samples"),
        ("vary: [", "not YAML"),
    ],
)
def test_a_bad_variants_file_is_refused_in_one_line(tmp_path, capsys, text, words):
    from stepper_sim.cli import main

    f, out = tmp_path / "v.yaml", tmp_path / "out"
    f.write_text(text)
    code = main(["robustness", "--variants", str(f), "--duration", "1", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and words in err, err
    assert not out.exists()


def test_every_option_of_every_command_has_a_help_text_and_the_exit_codes():
    import argparse

    from stepper_sim.cli import EXIT_CODES, build_parser

    def parsers(p):
        yield p
        for a in p._actions:
            if isinstance(a, argparse._SubParsersAction):
                for sub in a.choices.values():
                    yield from parsers(sub)

    seen = 0
    for p in parsers(build_parser()):
        for a in p._actions:
            if isinstance(a, (argparse._HelpAction, argparse._SubParsersAction)):
                continue
            assert a.help and a.help != argparse.SUPPRESS, (p.prog, a.option_strings or a.dest)
            seen += 1
        assert p.format_help().rstrip().endswith(EXIT_CODES.splitlines()[-1]), p.prog
        assert "``" not in p.format_help(), p.prog  # no reST markup in plain-text help
        assert not p.allow_abbrev, p.prog
    assert seen > 50
    for code in ("0 ", "1 ", "2 ", "3 ", "130 "):
        assert f"\n  {code}" in EXIT_CODES


def test_an_abbreviated_option_is_refused_not_taken_for_a_longer_one(capsys):
    """``--set`` was read as ``--set-at`` (argparse's abbreviations), before ``--set`` existed."""
    from stepper_sim.cli import main

    with pytest.raises(SystemExit) as e:
        main(["run", "--config", str(CONFIG / "pi_baseline.yaml"), "--set-a", "1", "x=2"])
    assert e.value.code == 2
    assert "unrecognized arguments: --set-a" in capsys.readouterr().err


def test_version(capsys):
    from stepper_sim.cli import main

    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0 and capsys.readouterr().out.startswith("stepper 0.")


def test_progress_is_one_line_in_place_on_a_terminal_and_plain_lines_otherwise(monkeypatch):
    import io
    import shutil

    from stepper_sim.studies.progress import Progress

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    # a pty that reports 0 x 0 (tqdm would hide the bar): the fallback size is used
    monkeypatch.setattr(shutil, "get_terminal_size", lambda fallback: os.terminal_size(fallback))
    term = Terminal()
    with Progress(36.0, desc="stepper run: ", stream=term) as bar:
        for k in range(0, 144002, 16000):
            bar.update_to(k * 2.5e-4)
        bar.update_to(36.00025)  # the last stamp: clamped to the total
    text = term.getvalue()
    assert text.count("\n") == 1 and text.count("\r") >= 2  # one line, redrawn in place
    last = text.rstrip("\n").rsplit("\r", 1)[-1]
    assert last.startswith("stepper run: 100%|") and "36/36 s simulated" in last
    assert "real-time factor" in last
    import types

    import stepper_sim.studies.progress as progress

    now = [0.0]  # a wall clock of the test's own
    monkeypatch.setattr(progress, "time", types.SimpleNamespace(monotonic=lambda: now[0]))
    log = io.StringIO()
    plain = Progress(4, unit="points", rate="points/s", stream=log, every_s=0.0)
    for k in range(1, 5):
        now[0] += 1.0
        plain.update_to(k, "1 failed" if k > 2 else "")
    plain.close()
    lines = log.getvalue().splitlines()
    assert len(lines) == 4 and "\r" not in log.getvalue()
    assert lines[0] == "1/4 points, 1 s wall, points/s ?, ETA ?"  # no rate measured yet
    assert lines[-1] == "4/4 points, 4 s wall, points/s 1.00, ETA 0 s, 1 failed"
    # the rate counts from the first progress: a 10 s start-up does not inflate the ETA
    log = io.StringIO()
    now[0] = 0.0
    run = Progress(36.0, stream=log, every_s=0.0)
    for t, done in ((10.0, 0.1), (12.0, 2.1)):
        now[0] = t
        run.update_to(done)
    assert log.getvalue().splitlines() == [
        "0.1/36 s simulated, 10 s wall, real-time factor ?, ETA ?",
        "2.1/36 s simulated, 12 s wall, real-time factor 1.00, ETA 34 s",  # not 194 s
    ]


def test_samples_without_a_variants_file_is_refused(tmp_path, capsys):
    from stepper_sim.cli import main

    out = tmp_path / "out"
    assert main(["robustness", "--samples", "3", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--samples and --seed need --variants" in err
    assert not out.exists()


class _Graph:
    """A node's view of a graph without a bag recorder: its one consumer subscribed and
    matched (what :func:`stepper_interfaces.node_utils.not_ready` asks)."""

    class _Pub:
        def get_subscription_count(self):
            return 1

    class _Sub:
        node_name = "consumer"

    class _Logger:
        def info(self, text):
            pass

    def get_node_names(self):
        return ["consumer", "me"]

    def get_subscriptions_info_by_topic(self, topic):
        return [self._Sub()]

    def get_name(self):
        return "me"

    def get_logger(self):
        return self._Logger()


def _gate_wait(first_input_ago_s, started_ago_s=10.0, settle_s=0.4):
    from stepper_interfaces.node_utils import StartupGate

    g = _Graph()
    gate = StartupGate(g, {"/out": (g._Pub(), ("consumer",))}, timeout_s=30.0)
    now = time.monotonic()
    gate.started = now - started_ago_s
    gate.first_input = None if first_input_ago_s is None else now - first_input_ago_s
    gate.wait(settle_s)
    assert gate.open
    return time.monotonic() - now


class _RecorderGraph(_Graph):
    """The same graph with a bag recorder whose subscriptions are visible on ``recorded``
    only (discovered one by one, or a recorder of a few topics), and matched."""

    def __init__(self, recorded):
        self.recorded = recorded

    class _Pub:
        def __init__(self, count):
            self.count = count

        def get_subscription_count(self):
            return self.count

    class _RecSub:
        node_name = "bag_recorder"

    def get_node_names(self):
        return ["consumer", "me", "bag_recorder"]

    def get_subscriber_names_and_types_by_node(self, node, namespace):
        assert (node, namespace) == ("bag_recorder", "/")
        return [(t, ["std_msgs/msg/Float64MultiArray"]) for t in self.recorded]

    def get_subscriptions_info_by_topic(self, topic):
        return [self._Sub()] + ([self._RecSub()] if topic in self.recorded else [])


def test_a_recorder_is_expected_on_every_topic_until_its_subscriptions_settle():
    """A node that just saw the recorder, with its subscription to another topic visible
    but not yet to this node's, waits for it (a first message sent now is lost for the
    bag: seen in a bare-ring run); a recorder seen longer ago records the topics it
    subscribes to, and one seen on this topic is waited for and then done with."""
    from stepper_interfaces.node_utils import RECORDER_TOPICS_S, StartupGate

    def pending(recorded, seen_ago_s):
        g = _RecorderGraph(recorded)
        matched = 1 + ("/out" in recorded)
        gate = StartupGate(g, {"/out": (g._Pub(matched), ("consumer",))}, timeout_s=30.0)
        if seen_ago_s is not None:
            gate.recorder_seen = time.monotonic() - seen_ago_s
        return gate.pending()

    (reason,) = pending(["/clock"], seen_ago_s=None)
    assert "expecting bag_recorder, consumer; not yet: bag_recorder" in reason
    assert len(pending(["/clock"], seen_ago_s=0.5 * RECORDER_TOPICS_S)) == 1
    assert pending(["/clock"], seen_ago_s=2.0 * RECORDER_TOPICS_S) == []
    assert pending(["/clock", "/out"], seen_ago_s=None) == []
    assert pending(["/clock", "/out"], seen_ago_s=2.0 * RECORDER_TOPICS_S) == []


def test_without_a_recorder_the_first_message_waits_the_settle_time_from_the_first_input():
    """A node started long ago whose first input just came (a recorder may have joined since
    its start, as the plant found for step 0) gives DDS the settle time from that input; one
    whose input came longer ago, or without inputs and old, sends at once."""
    assert 0.35 < _gate_wait(first_input_ago_s=0.0) < 2.0
    assert _gate_wait(first_input_ago_s=1.0) < 0.2
    assert _gate_wait(first_input_ago_s=None) < 0.2
    assert 0.35 < _gate_wait(first_input_ago_s=None, started_ago_s=0.0) < 2.0
