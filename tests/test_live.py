"""Parameters of a running graph: tunable ones applied at a step and recorded, structural
ones and bad values refused, and a tuned run replayed bit for bit.

A test client, as ``ros2 param set`` is, calls the nodes' standard parameter services
over DDS during a processes-mode run; an engine run with ``--changes-from`` that bag
must give the same bag, topic by topic and payload by payload.
"""

import subprocess
import sys
import time
from pathlib import Path

import pytest

from stepper_interfaces import contract as c
from stepper_sim.bags.reader import bag_changes
from stepper_sim.config import load_run
from stepper_sim.graph.launcher import DomainLease
from stepper_sim.specs import RunSpec

from conftest import CONFIG, ROOT

STEPPER = Path(sys.executable).parent / "stepper"


def test_the_gains_and_the_plant_constants_are_tunable_and_the_sizes_not():
    from stepper_sim.config import NODE_SPECS

    params = load_run(CONFIG / "adaptive_learning_n15.yaml", CONFIG / "motor.yaml")
    tunable = {
        node: {s.name for s in NODE_SPECS[node](params[node], "") if s.tunable}
        for node in c.GRAPH_NODES
    }
    assert {"k_theta", "k_omega", "k_v", "mu_q", "bound_q"} <= tunable[c.POSITION_CONTROLLER]
    assert {"k_id", "k_iq", "r_d", "r_q", "mu_alpha", "mu_delta"} <= tunable[c.CURRENT_CONTROLLER]
    assert tunable[c.SPEED_FILTER] == {"bandwidth_hz"}
    assert {"resistance_ohm", "ball_mass_kg", "bus_voltage_V"} <= tunable[c.PLANT]
    for node, names in (
        (c.POSITION_CONTROLLER, {"algorithm", "n_fourier", "period_s", "rotor_teeth"}),
        (c.PLANT, {"rotor_teeth", "pwm_mode", "seed", "encoder_ppr", "initial_theta_rad"}),
    ):
        assert not names & tunable[node], node


@pytest.mark.parametrize("node", c.GRAPH_NODES)
def test_every_tunable_parameter_changes_its_block(node):
    """A tunable parameter is never accepted and ignored: changing it changes the record
    the node's block runs on."""
    import numpy as np

    from stepper_interfaces.live import Change
    from stepper_sim.config import NODE_SPECS, RECORDS, changed_values

    cfg = {
        c.POSITION_CONTROLLER: "adaptive_learning_n15",
        c.CURRENT_CONTROLLER: "repetitive_pade_m7",
    }.get(node, "pi_baseline")
    params = load_run(CONFIG / f"{cfg}.yaml", CONFIG / "motor.yaml")

    def same(a, b):
        if isinstance(a, tuple):
            return all(same(x, y) for x, y in zip(a, b))
        if isinstance(a, np.ndarray):
            return a.shape == b.shape and np.array_equal(a, b)
        return a == b

    before = RECORDS[node](params[node])
    checked = 0
    for spec in NODE_SPECS[node](params[node], ""):
        if not spec.tunable:
            continue
        v = params[node][spec.name]
        small = 0.01 * (spec.hi if spec.hi is not None else 1.0)  # for a value that is 0
        if isinstance(v, bool):
            new = not v
        elif spec.choices is not None:  # another of its choices
            new = next(x for x in spec.choices if x != v)
        elif isinstance(v, list):
            new = [x * 0.9 + (0.0 if x else 0.01) for x in v]
        else:
            new = v * 0.9 if v else small
        if isinstance(v, list) and spec.name == "flux_harmonic_ratios":
            new[0] = 1.0  # L_m1 stays the unit
        values = changed_values(params, Change(1, node, ((spec.name, new),)))
        assert not same(RECORDS[node](values), before), spec.name
        checked += 1
    assert checked >= 1


@pytest.mark.graph
def test_a_gain_set_on_a_running_graph_is_applied_recorded_and_replayed(tmp_path, procs):
    import rclpy
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import DescribeParameters, SetParameters
    from rclpy.qos import qos_profile_sensor_data
    from rosgraph_msgs.msg import Clock

    lease = DomainLease()
    domain = lease.domain_id
    lease.release()  # the run takes it
    bag = tmp_path / "tuned"
    cfg = CONFIG / "adaptive_learning_n15.yaml"
    run = procs(
        [STEPPER, "run", "--config", cfg, "--duration", "3", "--bag", bag]
        + ["--domain-id", domain, "--stall-timeout", "60"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    try:
        node = rclpy.create_node("tuner", context=ctx)
        sim = {"t": -1.0}

        def on_clock(m):
            sim["t"] = m.clock.sec + m.clock.nanosec * 1e-9

        node.create_subscription(Clock, "/clock", on_clock, qos_profile_sensor_data)
        ex = rclpy.executors.SingleThreadedExecutor(context=ctx)
        ex.add_node(node)

        def service(node_name, kind, srv):
            cli = node.create_client(srv, f"/{node_name}/{kind}")
            end = time.monotonic() + 120
            while not cli.wait_for_service(timeout_sec=0.5):
                assert time.monotonic() < end, f"no {node_name}/{kind}"
                assert run.poll() is None, run.communicate()
            return cli

        def ask(cli, req):
            fut = cli.call_async(req)
            ex.spin_until_future_complete(fut, timeout_sec=30)
            assert fut.done()
            return fut.result()

        def value(v):
            if isinstance(v, str):
                return ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=v)
            return ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=v)

        def set_(cli, name, v):
            req = SetParameters.Request(parameters=[Parameter(name=name, value=value(v))])
            return ask(cli, req).results[0]

        pos = service(c.POSITION_CONTROLLER, "set_parameters", SetParameters)
        plant = service(c.PLANT, "set_parameters", SetParameters)
        describe = service(c.POSITION_CONTROLLER, "describe_parameters", DescribeParameters)
        d = ask(describe, DescribeParameters.Request(names=["k_theta", "algorithm"]))
        assert [x.read_only for x in d.descriptors] == [False, True]
        end = time.monotonic() + 120
        while sim["t"] < 0.8:  # mid-run
            ex.spin_once(timeout_sec=0.05)
            assert time.monotonic() < end and run.poll() is None
        refused = {
            "algorithm": set_(pos, "algorithm", "repetitive_pade"),
            "range": set_(pos, "k_theta", -1.0),
            "type": set_(pos, "k_theta", "fast"),
        }
        for why, r in refused.items():
            assert not r.successful, why
        assert "read-only" in refused["algorithm"].reason
        assert "k_theta" in refused["range"].reason and "-1.0" in refused["range"].reason
        assert set_(pos, "k_theta", 20.0).successful
        assert set_(plant, "ball_mass_kg", 0.2).successful
        t_set = sim["t"]
    finally:
        node.destroy_node()
        rclpy.shutdown(context=ctx)
    out, err = run.communicate(timeout=300)
    assert run.returncode == 0, err
    changes = bag_changes(bag)
    assert sorted((ch.node, ch.values) for ch in changes) == [  # each at its own step
        (c.PLANT, (("ball_mass_kg", 0.2),)),
        (c.POSITION_CONTROLLER, (("k_theta", 20.0),)),
    ]
    assert all(t_set - 0.5 < ch.t_ns * 1e-9 < 3.0 for ch in changes)  # after the set, in the run
    assert "parameter changes" in out and "k_theta = 20.0" in out
    assert f"  export ROS_DOMAIN_ID={domain}\n" in out  # printed at step 0, to attach
    assert "  export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST\n" in out
    from stepper_sim.graph.modes import execute

    from test_modes_and_replay import payloads

    replay = tmp_path / "replayed"
    execute(RunSpec(cfg, CONFIG / "motor.yaml", 3.0, "engine", replay, changes=changes))
    a, b = payloads(bag), payloads(replay)
    assert set(a) == set(b) and len(a[c.PARAMETER_EVENTS.name]) == 2
    for topic in a:
        assert a[topic] == b[topic], topic
    untuned = tmp_path / "untuned"
    execute(RunSpec(cfg, CONFIG / "motor.yaml", 3.0, "engine", untuned))
    step = min(ch.step for ch in changes)
    u = payloads(untuned)[c.POSITION_OUTPUT.name]
    assert u[:step] == a[c.POSITION_OUTPUT.name][:step]  # the same run up to the change
    assert u[step + 1 :] != a[c.POSITION_OUTPUT.name][step + 1 :]  # and it acted


@pytest.mark.parametrize(
    "args, words",
    [
        (["--domain-id", "233"], "--domain-id: 233: must be in 0..232"),
        (["--mode", "engine", "--domain-id", "5"], "--domain-id needs a graph mode"),
        (["--mode", "engine", "--live", "8765"], "--live needs a graph mode"),
        (["--mode", "engine", "--realtime"], "--realtime needs a graph mode"),
        (["--live", "host:0"], "--live 'host:0': expected [HOST:]PORT"),
        (["--set-at", "1", "position_controller.n_fourier=5"], "n_fourier = 5: structural"),
        (["--set-at", "1", "position_controller.k_theta=-1"], "k_theta = -1.0: must be in"),
        (["--set-at", "x", "position_controller.k_theta=1"], "'x' is not a time"),
        (["--set", "position_controller.k_thet=1"], "unknown parameter 'k_thet' = 1"),
        (["--set", "position_controller.k_theta=fast"], "k_theta = 'fast': expected float"),
        (["--set", "position_controller.k_theta=1e7"], "k_theta = 10000000.0: must be in"),
        (["--set", "plant.k_theta=1"], "override 'plant.k_theta': expected NODE.PARAM"),
        (["--set", "motor_plant.ball_mass_kg"], "expected NODE.PARAM=VALUE"),
    ],
)
def test_bad_live_options_are_refused_before_anything_starts(args, words, capsys, tmp_path):
    from stepper_sim.cli import main

    cfg = str(CONFIG / "adaptive_learning_n15.yaml")
    try:
        status = main(
            ["run", "--config", cfg, "--duration", "1", "--bag", str(tmp_path / "b"), *args]
        )
    except SystemExit as exc:  # argparse's own refusals
        status = exc.code
    assert status == 2
    assert words in capsys.readouterr().err
    assert not (tmp_path / "b").exists()


def test_a_one_off_override_is_the_value_run_and_recorded(tmp_path):
    from stepper_sim.bags.reader import run_info
    from stepper_sim.cli import main

    cfg, bag = str(CONFIG / "adaptive_learning_n15.yaml"), tmp_path / "b"
    args = ["run", "--config", cfg, "--duration", "0.5", "--mode", "engine", "--bag", str(bag)]
    over = ["--set", "position_controller.k_theta=20", "--set", "speed_filter.bandwidth_hz=40"]
    assert main(args + over) == 0
    params = run_info(bag)["params"]
    assert params[c.POSITION_CONTROLLER]["k_theta"] == 20.0
    assert params[c.SPEED_FILTER]["bandwidth_hz"] == 40.0
    assert params[c.CURRENT_CONTROLLER]["k_iq"] == 9.0  # the file's, untouched


async def connect_live(port: int, proc, tries: int = 600, pause_s: float = 0.2):
    """A ``foxglove.sdk.v1`` client of the live view on ``port`` once it listens (``proc``,
    the run serving it, must still be running while it does not)."""
    import asyncio

    import websockets

    for _ in range(tries):
        try:
            return await websockets.connect(
                f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"], max_size=None
            )
        except OSError:
            assert proc.poll() is None, proc.communicate()
            await asyncio.sleep(pause_s)
    raise AssertionError("no live view")


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_the_live_views_listener_has_every_callback_of_foxglove_sdk():
    """foxglove-sdk calls each ``ServerListener`` method it knows; one missing is an
    ``AttributeError`` in the log at every subscription (``on_subscribe``, ...)."""
    import inspect

    from foxglove.websocket import ServerListener

    from stepper_sim.liveview import _Parameters

    wanted = {n for n, _ in inspect.getmembers(ServerListener) if n.startswith("on_")}
    assert {"on_subscribe", "on_parameters_subscribe"} <= wanted
    for name in sorted(wanted):
        ours = getattr(_Parameters, name, None)
        assert callable(ours), f"_Parameters.{name} is missing"
        want = list(inspect.signature(getattr(ServerListener, name)).parameters)
        got = list(inspect.signature(ours).parameters)
        assert got[: len(want)] == want, (name, got, want)


class _Server:
    def __init__(self):
        self.pushed = []

    def publish_parameter_values(self, params):
        self.pushed.append([(p.name, p.get_value()) for p in params])


def test_applied_changes_are_pushed_to_the_clients_that_follow_them():
    from stepper_sim.liveview import _Parameters

    listener = _Parameters.__new__(_Parameters)  # no node: the services are not called
    listener.subscribed, listener.server = set(), _Server()
    listener.on_parameters_subscribe(["/position_controller.k_theta", "/motor_plant.ball_mass_kg"])
    listener.changed([(c.POSITION_CONTROLLER, (("k_theta", 20.0), ("k_v", -1.0)))])
    listener.changed([(c.SPEED_FILTER, (("bandwidth_hz", 60.0),))])  # followed by none
    listener.on_parameters_unsubscribe(["/position_controller.k_theta"])
    listener.changed([(c.POSITION_CONTROLLER, (("k_theta", 21.0),))])
    listener.changed([(c.PLANT, (("ball_mass_kg", 0.2),))])
    assert listener.server.pushed == [
        [("/position_controller.k_theta", 20.0)],
        [("/motor_plant.ball_mass_kg", 0.2)],
    ]


@pytest.mark.graph
def test_the_live_view_serves_the_graph_and_its_parameters_as_foxglove_does(tmp_path, procs):
    """A client over a real socket with the foxglove.sdk.v1 subprotocol: serverInfo,
    advertise with the ros2msg schemas, subscribe, message frames equal to the bag's at
    the same stamps, the server's time, a parameter set through the socket applied and
    recorded, and a second client that never reads while the run still finishes."""
    import asyncio
    import json
    import struct

    import websockets

    from test_modes_and_replay import payloads

    port, bag = _free_port(), tmp_path / "live"
    run = procs(
        [STEPPER, "run", "--config", CONFIG / "adaptive_learning_n15.yaml", "--duration", "4"]
        + ["--bag", bag, "--live", f"127.0.0.1:{port}", "--live-rate", "50"]
        + ["--set-at", "2.0", "position_controller.k_omega=6.0"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    seen = {"info": None, "channels": {}, "frames": [], "times": [], "status": [], "params": []}

    def connect():
        return connect_live(port, run)

    async def client():
        ws = await connect()
        stalled = await connect()  # subscribes to everything, then never reads
        follow = ["/position_controller.k_omega", "/position_controller.k_theta"]
        await ws.send(json.dumps({"op": "subscribeParameterUpdates", "parameterNames": follow}))
        subs, sent_set = {}, False
        try:
            while True:
                msg = await asyncio.wait_for(ws.recv(), 60)
                if isinstance(msg, str):
                    d = json.loads(msg)
                    if d["op"] == "serverInfo":
                        seen["info"] = d
                    elif d["op"] == "advertise":
                        for ch in d["channels"]:
                            seen["channels"][ch["id"]] = ch
                        wanted = [
                            cid
                            for cid, ch in seen["channels"].items()
                            if ch["topic"] in (c.ENCODER.name, c.POSITION_OUTPUT.name)
                        ]
                        subs = {i: seen["channels"][cid]["topic"] for i, cid in enumerate(wanted)}
                        req = [{"id": i, "channelId": cid} for i, cid in enumerate(wanted)]
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": req}))
                        every = [
                            {"id": i, "channelId": cid} for i, cid in enumerate(seen["channels"])
                        ]
                        await stalled.send(json.dumps({"op": "subscribe", "subscriptions": every}))
                    elif d["op"] == "status":
                        seen["status"].append(d["message"])
                    elif d["op"] == "parameterValues":
                        seen["params"].append(d)
                elif msg[0] == 1:  # message data: subscription, log time, payload
                    sub, t = struct.unpack_from("<IQ", msg, 1)
                    seen["frames"].append((subs[sub], t, bytes(msg[13:])))
                    if len(seen["frames"]) == 100 and not sent_set:
                        sent_set = True
                        p = [
                            {
                                "name": "/position_controller.k_theta",
                                "value": 15.0,
                                "type": "float64",
                            },
                            {
                                "name": "/position_controller.k_omega",
                                "value": -1.0,
                                "type": "float64",
                            },
                        ]
                        await ws.send(
                            json.dumps({"op": "setParameters", "parameters": p, "id": "s"})
                        )
                elif msg[0] == 2:  # time
                    seen["times"].append(struct.unpack_from("<Q", msg, 1)[0])
        except (websockets.ConnectionClosed, asyncio.TimeoutError):
            pass
        finally:
            await ws.close()
            stalled.transport.abort()

    asyncio.run(client())
    out, err = run.communicate(timeout=300)
    assert run.returncode == 0, err
    # the address to connect to is said once the graph runs
    assert f"live view: ws://127.0.0.1:{port} (Foxglove" in out + err, out + err
    assert {"parameters", "time"} <= set(seen["info"]["capabilities"])
    enc = next(ch for ch in seen["channels"].values() if ch["topic"] == c.ENCODER.name)
    assert (enc["schemaName"], enc["encoding"], enc["schemaEncoding"]) == (
        "sensor_msgs/msg/JointState",
        "cdr",
        "ros2msg",
    )
    assert {ch["topic"] for ch in seen["channels"].values()} == {t.name for t in c.TOPICS}
    recorded = payloads(bag)
    by_stamp = {topic: dict(msgs) for topic, msgs in recorded.items()}
    assert len(seen["frames"]) >= 50
    for topic, t, raw in seen["frames"]:
        assert by_stamp[topic][t] == raw, (topic, t)
    stamps = sorted(t for topic, t, _ in seen["frames"] if topic == c.ENCODER.name)
    assert min(b - a for a, b in zip(stamps, stamps[1:])) >= 20_000_000  # 50 Hz a topic
    assert seen["times"] and seen["times"] == sorted(seen["times"])
    assert seen["times"][-1] <= 4_000_000_000  # simulated time, not the wall clock
    assert any("k_omega" in s and "-1.0" in s for s in seen["status"]), seen["status"]
    changes = bag_changes(bag)
    assert sorted((ch.node, ch.values) for ch in changes) == [
        (c.POSITION_CONTROLLER, (("k_omega", 6.0),)),
        (c.POSITION_CONTROLLER, (("k_theta", 15.0),)),
    ]
    # the change of --set-at, made by no client, is pushed to the client that follows it
    pushed = [
        (p["name"], p["value"]) for d in seen["params"] if "id" not in d for p in d["parameters"]
    ]
    assert ("/position_controller.k_omega", 6.0) in pushed, seen["params"]
