"""Live view of a running graph in Foxglove (or any client of the foxglove-sdk protocol).

The bag recorder, which takes every topic of the graph, also serves them over
foxglove-sdk's WebSocket server (subprotocol ``foxglove.sdk.v1``): each topic as a
channel with its ``ros2msg`` schema and the very CDR bytes it records, logged at its
simulated stamp and decimated to ``rate_hz`` a topic; the server's time follows
``/clock``, so the app's timeline shows simulated time. The server binds to 127.0.0.1
unless a host is named.

A slow, stalled or vanished client never stalls the graph: the recorder hands the
messages to the server and goes on, and the server keeps at most :data:`BACKLOG`
messages for each client, dropping the oldest beyond.

With the parameters capability, the app's Parameters panel reads and sets the loop
nodes' parameters, named ``/node.parameter``: a set goes to the node's standard
``set_parameters`` service, the same path and the same refusals as ``ros2 param set``
(:mod:`stepper_interfaces.live`); a refusal comes back as an error status naming the
parameter, the value and the rule.

foxglove-sdk is imported when a live view starts.
"""

from __future__ import annotations

import threading

import numpy as np

from stepper_interfaces import contract as c

__all__ = ["BACKLOG", "DEFAULT_RATE_HZ", "parse_address", "LiveView"]

BACKLOG = 1024
"""Messages kept for each client before the oldest are dropped."""
DEFAULT_RATE_HZ = 100.0
"""Messages a second of each topic served to the live view."""
CALL_TIMEOUT_S = 5.0
"""Wall time a parameter request of the app waits for a node's answer."""


def parse_address(text: str) -> tuple[str, int]:
    """``[HOST:]PORT`` -> (host, port); the host is 127.0.0.1 unless named."""
    host, _, port = text.rpartition(":")
    if not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"{text!r}: expected [HOST:]PORT with a port in 1..65535")
    return host or "127.0.0.1", int(port)


class LiveView:
    """The WebSocket server of a recorder node.

    Parameters
    ----------
    node : rclpy.node.Node
        The recorder; its clients call the loop nodes' parameter services.
    topics : sequence of contract Topic
        The topics served.
    address : str
        ``[HOST:]PORT`` (:func:`parse_address`).
    rate_hz : float
        Messages a second of each topic, at most.
    """

    def __init__(self, node, topics, address: str, rate_hz: float = DEFAULT_RATE_HZ):
        import foxglove
        from foxglove import Capability

        from .bags.writer import schemas

        host, port = parse_address(address)
        self.context = foxglove.Context()
        self.parameters = _Parameters(node)
        self.server = foxglove.start_server(
            name="stepper",
            host=host,
            port=port,
            capabilities=[Capability.Time, Capability.Parameters],
            server_listener=self.parameters,
            context=self.context,
            message_backlog_size=BACKLOG,
        )
        self.parameters.server = self.server
        defs = schemas(sorted({t.type for t in topics}))
        self.channels = {
            t.name: foxglove.Channel(
                t.name,
                schema=foxglove.Schema(
                    name=t.type, encoding="ros2msg", data=defs[t.type][0].encode()
                ),
                message_encoding="cdr",
                context=self.context,
            )
            for t in topics
        }
        self.period_ns = max(1, round(1e9 / rate_hz))
        self.next = dict.fromkeys(self.channels, 0)  # the first stamp [ns] each may send next
        self.time_ns = -1

    @property
    def port(self) -> int:
        """The port the server listens on."""
        return self.server.port

    def forward(self, topic_name: str, stamps, payload: bytes, lengths):
        """Serve the messages of a drained batch (:func:`~stepper_interfaces.cdr.joined`),
        at most one per ``1 / rate_hz`` of simulated time."""
        ch = self.channels.get(topic_name)
        if ch is None or not len(stamps):
            return
        starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
        nxt = self.next[topic_name]
        for i in range(len(stamps)):
            t = int(stamps[i])
            if t >= nxt:
                a = int(starts[i])
                ch.log(payload[a : a + int(lengths[i])], log_time=t)
                nxt = (t // self.period_ns + 1) * self.period_ns
        self.next[topic_name] = nxt
        if topic_name == c.CLOCK.name and int(stamps[-1]) > self.time_ns:
            self.time_ns = int(stamps[-1])
            self.server.broadcast_time(self.time_ns)

    def changed(self, changes):
        """Push applied parameter changes to the clients subscribed to them
        (:meth:`_Parameters.changed`)."""
        self.parameters.changed(changes)

    def stop(self):
        self.server.stop()


class _Parameters:
    """foxglove-sdk's server listener (every method of ``foxglove.websocket.ServerListener``):
    the loop nodes' parameters through their services, and the parameters and channels
    its clients follow."""

    def __init__(self, node):
        from rcl_interfaces.srv import GetParameters, ListParameters, SetParameters

        self.server = None
        self.node = node
        self.subscribed: set[str] = set()  # parameter names some client follows
        self.clients = {
            n: (
                node.create_client(ListParameters, f"/{n}/list_parameters"),
                node.create_client(GetParameters, f"/{n}/get_parameters"),
                node.create_client(SetParameters, f"/{n}/set_parameters"),
            )
            for n in c.GRAPH_NODES
        }

    def _call(self, client, request):
        """The response of a service call made from the server's thread (the node's
        executor completes it), or None after :data:`CALL_TIMEOUT_S`."""
        if not client.service_is_ready():
            return None
        done = threading.Event()
        fut = client.call_async(request)
        fut.add_done_callback(lambda _f: done.set())
        if not done.wait(CALL_TIMEOUT_S):
            return None
        return fut.result()

    def _values(self, node: str, names=None) -> list:
        from rcl_interfaces.srv import GetParameters, ListParameters
        from rclpy.parameter import parameter_value_to_python

        lister, getter, _ = self.clients[node]
        if names is None:
            listed = self._call(lister, ListParameters.Request())
            names = list(listed.result.names) if listed else []
        got = self._call(getter, GetParameters.Request(names=names)) if names else None
        return [
            _parameter(f"/{node}.{name}", parameter_value_to_python(v))
            for name, v in zip(names, got.values if got else [])
        ]

    def changed(self, changes):
        """Tell the clients that follow them of applied changes, ``[(node, ((name, value),
        ...)), ...]``: made by ``ros2 param set``, ``--set-at`` or this view alike."""
        out = [
            _parameter(full, value)
            for node, values in changes
            for name, value in values
            if (full := f"/{node}.{name}") in self.subscribed
        ]
        if out and self.server is not None:
            self.server.publish_parameter_values(out)

    def on_parameters_subscribe(self, param_names):
        self.subscribed |= set(param_names)

    def on_parameters_unsubscribe(self, param_names):
        self.subscribed -= set(param_names)

    # The server itself keeps who subscribes to which channel, and the capabilities it does
    # not advertise (clients publishing, the connection graph, playback control) never
    # call these: nothing to do, as foxglove-sdk's own defaults do.
    def on_subscribe(self, client, channel):
        return None

    def on_unsubscribe(self, client, channel):
        return None

    def on_client_advertise(self, client, channel):
        return None

    def on_client_unadvertise(self, client, client_channel_id):
        return None

    def on_message_data(self, client, client_channel_id, data):
        return None

    def on_connection_graph_subscribe(self):
        return None

    def on_connection_graph_unsubscribe(self):
        return None

    def on_playback_control_request(self, playback_control_request):
        return None

    @staticmethod
    def _split(full: str):
        node, _, name = full.lstrip("/").partition(".")
        return node, name

    def on_get_parameters(self, client, param_names, request_id=None):
        if not param_names:
            return [p for n in c.GRAPH_NODES for p in self._values(n)]
        by_node: dict[str, list[str]] = {}
        for full in param_names:
            node, name = self._split(full)
            if node in self.clients and name:
                by_node.setdefault(node, []).append(name)
        return [p for n, names in by_node.items() for p in self._values(n, names)]

    def on_set_parameters(self, client, parameters, request_id=None):
        from foxglove import StatusLevel
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter

        by_node: dict[str, list] = {}
        for p in parameters:
            node, name = self._split(p.name)
            if node in self.clients and name:
                by_node.setdefault(node, []).append((name, p.get_value()))
        out = []
        for node, pairs in by_node.items():
            current = {q.name: q.get_value() for q in self._values(node, [n for n, _ in pairs])}
            msgs = []
            for name, v in pairs:
                if isinstance(current.get(f"/{node}.{name}"), float) and type(v) is int:
                    v = float(v)  # a whole number from the app, for a double parameter
                if isinstance(v, list) and all(type(x) is int for x in v):
                    v = [float(x) for x in v] if _floats(current, node, name) else v
                msgs.append(Parameter(name, value=v).to_parameter_msg())
            res = self._call(self.clients[node][2], SetParameters.Request(parameters=msgs))
            for (name, v), r in zip(pairs, res.results if res else []):
                if not r.successful and self.server is not None:
                    self.server.publish_status(r.reason, StatusLevel.Error)
            if res is None and self.server is not None:
                self.server.publish_status(
                    f"{node}: no answer to set_parameters", StatusLevel.Error
                )
            out += self._values(node, [n for n, _ in pairs])
        return out


def _parameter(full: str, value):
    """A foxglove ``Parameter`` of a ROS parameter's value (a float or a float array typed
    as such, so that a whole number is not taken for an integer)."""
    import foxglove

    if not isinstance(value, (bool, int, float, str)):
        value = list(value)
    kind = None
    if isinstance(value, float):
        kind = foxglove.ParameterType.Float64
    elif isinstance(value, list) and value and isinstance(value[0], float):
        kind = foxglove.ParameterType.Float64Array
    return foxglove.Parameter(full, value=value, type=kind)


def _floats(current: dict, node: str, name: str) -> bool:
    v = current.get(f"/{node}.{name}")
    return isinstance(v, list) and bool(v) and isinstance(v[0], float)
