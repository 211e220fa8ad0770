"""The topic contract of the stepper graph.

Every node, the recorder, the launcher and the analysis take topic names,
message types, QoS and array layouts from here, so that no file hard-codes
an index into a ``Float64MultiArray``.

Time
----
The plant is the only clock. Step ``k`` is stamped ``t_k = k * Ts`` with
``Ts = 250 us``; stamps travel as integer nanoseconds.

Float64MultiArray layout
------------------------
``std_msgs/Float64MultiArray`` has no header, so every array of the contract
starts with the sim-time stamp as two elements, ``stamp_sec`` and
``stamp_nanosec`` (exact integers in float64), and its layout has a single
dimension whose ``label`` lists the element names separated by commas, e.g.
``"stamp_sec,stamp_nanosec,i_a_A,i_b_A"`` (``size`` = ``stride`` = number of
elements). A bag alone therefore says what each number is; the element name
carries its SI unit as a suffix.

rclpy and the message packages are imported inside the functions that build
messages: start-up that engine runs and the bag tools never need
(docs/performance.md, import costs).
"""

from __future__ import annotations

from collections import namedtuple
from dataclasses import dataclass, field

SAMPLE_TIME_NS = 250_000
"""Sampling interval Ts of the whole graph, ns (paper section VI: 250 us)."""
SAMPLE_TIME_S = SAMPLE_TIME_NS * 1e-9
JOINT_NAME = "rotor"
"""``JointState.name`` of every rotor position/velocity message."""

DOMAIN_IDS = (0, 232)
"""The ROS_DOMAIN_ID values a run may use, inclusive: the range whose ports Fast DDS's
default port mapping keeps valid (ROS 2 documents 0..101 as safe on Linux next to the
ephemeral ports; ``stepper run`` leases one in 1..100 unless told)."""

STAMP_FIELDS = ("stamp_sec", "stamp_nanosec")

# node names (also the section names of the parameter files)
PLANT = "motor_plant"
SPEED_FILTER = "speed_filter"
POSITION_CONTROLLER = "position_controller"
CURRENT_CONTROLLER = "current_controller"
RECORDER = "bag_recorder"
CONTROL_NODES = (SPEED_FILTER, POSITION_CONTROLLER, CURRENT_CONTROLLER)
GRAPH_NODES = (PLANT,) + CONTROL_NODES


def step_to_ns(k: int) -> int:
    """Stamp of step ``k`` in ns."""
    return k * SAMPLE_TIME_NS


def ns_to_step(t_ns: int) -> int:
    """Step index of a stamp in ns (stamps are always whole steps)."""
    return t_ns // SAMPLE_TIME_NS


def split_ns(t_ns: int) -> tuple[int, int]:
    """(sec, nanosec) of a stamp in ns."""
    return t_ns // 1_000_000_000, t_ns % 1_000_000_000


def slots(name: str, names):
    """The index of every named value of a row, as a named tuple of ints.

    Blocks write and read the rows of a layout through it (``out[PO.e_theta_rad]``),
    never through a number. numba freezes such a module-level tuple into the
    compiled code as constants, so a named slot costs nothing in a compiled step.

    >>> s = slots("Example", ["i_a_A", "i_b_A"])
    >>> s.i_b_A, len(s)
    (1, 2)
    """
    names = tuple(names)
    return namedtuple(name, names)(*range(len(names)))


class Layout:
    """Named elements of one Float64MultiArray topic.

    Parameters
    ----------
    names : sequence of str
        Element names after the two stamp elements, each ending in its unit.
    slot_name : str
        Class name of :attr:`slot`.

    Attributes
    ----------
    slot : named tuple of int
        The index of each value among the values after the stamp (:func:`slots`): the
        rows the blocks write hold these values only.
    """

    def __init__(self, names, slot_name: str = "Slots"):
        self.slot = slots(slot_name, names)
        self.fields = STAMP_FIELDS + tuple(names)
        self.index = {n: i for i, n in enumerate(self.fields)}
        self.label = ",".join(self.fields)
        self.size = len(self.fields)

    def __contains__(self, name):
        return name in self.index

    def message(self):
        """A Float64MultiArray with this layout filled in (zeros)."""
        from std_msgs.msg import Float64MultiArray, MultiArrayDimension

        msg = Float64MultiArray()
        msg.layout.dim = [MultiArrayDimension(label=self.label, size=self.size, stride=self.size)]
        msg.layout.data_offset = 0
        msg.data = [0.0] * self.size
        return msg

    def pack(self, t_ns: int, values) -> list[float]:
        """Data list for a message stamped ``t_ns`` with ``values`` (in layout order)."""
        sec, nsec = split_ns(t_ns)
        data = [float(sec), float(nsec)]
        data.extend(float(v) for v in values)
        if len(data) != self.size:
            raise ValueError(
                f"layout {self.label!r} needs {self.size - 2} values, got {len(data) - 2}"
            )
        return data

    def fill(self, msg, t_ns: int, values):
        """Set ``msg.data`` and return ``msg`` (re-uses the layout already in ``msg``)."""
        msg.data = self.pack(t_ns, values)
        return msg

    @staticmethod
    def stamp_ns(data) -> int:
        """Stamp in ns of a data sequence of any contract layout."""
        return int(data[0]) * 1_000_000_000 + int(data[1])

    def unpack(self, data) -> dict[str, float]:
        """Element name -> value (the stamp elements included)."""
        return dict(zip(self.fields, data))

    @staticmethod
    def names_of(msg) -> tuple[str, ...]:
        """Element names of a received or recorded message, from its layout alone."""
        dims = msg.layout.dim
        if len(dims) != 1 or not dims[0].label:
            raise ValueError("not a stepper contract array: expected one labelled dimension")
        return tuple(dims[0].label.split(","))


@dataclass(frozen=True)
class Topic:
    """One topic of the contract: name, ROS type, producer, consumers, layout."""

    name: str
    type: str  # ROS 2 type name, e.g. "sensor_msgs/msg/JointState"
    producer: str
    consumers: tuple[str, ...]
    layout: Layout | None = field(default=None, compare=False)
    per_step: bool = True
    """One message per simulation step."""

    @property
    def msg_class(self):
        pkg, _, name = self.type.split("/")
        module = __import__(f"{pkg}.msg", fromlist=[name])
        return getattr(module, name)


JOINT_STATE = "sensor_msgs/msg/JointState"
ARRAY = "std_msgs/msg/Float64MultiArray"
CLOCK_TYPE = "rosgraph_msgs/msg/Clock"

PHASE_CURRENTS_LAYOUT = Layout(["i_a_A", "i_b_A"], "PhaseCurrents")
TRUE_STATE_LAYOUT = Layout(
    [
        "theta_rad",
        "omega_rad_s",
        "i_a_A",
        "i_b_A",
        "i_d_A",
        "i_q_A",
        "u_a_V",
        "u_b_V",
        "torque_Nm",
        "bus_current_A",
        "bus_voltage_V",
        "voltage_saturated",
        "supply_current_limited",
    ],
    "TrueState",
)
POSITION_OUTPUT_LAYOUT = Layout(
    [
        "theta_ref_rad",
        "dtheta_ref_rad_s",
        "theta_meas_rad",
        "e_theta_rad",
        "omega_ref_rad_s",
        "omega_hat_rad_s",
        "e_omega_rad_s",
        "learning_A",
        "dlearning_A_s",
        "i_d_ref_A",
        "i_q_ref_A",
    ],
    "PositionOutput",
)
CURRENT_OUTPUT_LAYOUT = Layout(
    [
        "u_a_V",
        "u_b_V",
        "u_d_V",
        "u_q_V",
        "i_d_A",
        "i_q_A",
        "e_id_A",
        "e_iq_A",
        "q_d_hat_V",
        "q_q_hat_V",
        "i_d_ref_A",
        "i_q_ref_A",
    ],
    "CurrentOutput",
)
MEASUREMENTS = slots(
    "Measurements", ["theta_rad", "i_a_A", "i_b_A", "theta_hat_rad", "omega_hat_rad_s"]
)
"""The per-step row of what the loop measures and estimates: the encoder angle, the
measured phase currents and the speed filter's output. The engine keeps one such row a
step and the bag writer turns its slots into the encoder, phase-current and
speed-estimate messages."""

CLOCK = Topic("/clock", CLOCK_TYPE, PLANT, ())
ENCODER = Topic("/motor/encoder", JOINT_STATE, PLANT, (SPEED_FILTER, POSITION_CONTROLLER))
PHASE_CURRENTS = Topic(
    "/motor/phase_currents",
    ARRAY,
    PLANT,
    (POSITION_CONTROLLER, CURRENT_CONTROLLER),
    PHASE_CURRENTS_LAYOUT,
)
TRUE_STATE = Topic("/motor/true_state", ARRAY, PLANT, (), TRUE_STATE_LAYOUT)
"""The plant's true state, for analysis only: no controller may subscribe."""
SPEED_ESTIMATE = Topic("/speed_filter/state", JOINT_STATE, SPEED_FILTER, (POSITION_CONTROLLER,))
POSITION_OUTPUT = Topic(
    "/position_controller/output",
    ARRAY,
    POSITION_CONTROLLER,
    (CURRENT_CONTROLLER,),
    POSITION_OUTPUT_LAYOUT,
)
CURRENT_OUTPUT = Topic(
    "/current_controller/output", ARRAY, CURRENT_CONTROLLER, (PLANT,), CURRENT_OUTPUT_LAYOUT
)
"""Phase voltage commands u_a, u_b (plus the current loop's diagnostics)."""

FAULT = Topic("/motor/fault", "diagnostic_msgs/msg/DiagnosticArray", PLANT, (), per_step=False)
"""Published once when the drive trips: level ERROR, the fault, its time and the values."""

PARAMETER_EVENTS = Topic(
    "/parameter_events", "rcl_interfaces/msg/ParameterEvent", "", (), per_step=False
)
"""The standard topic of parameter changes. The bag holds the changes the graph's nodes
applied, one message per accepted change (``changed_parameters``), stamped with the
simulated time of the step where it took effect; the nodes' start-up declarations are
not recorded."""

TOPICS = (
    CLOCK,
    ENCODER,
    PHASE_CURRENTS,
    TRUE_STATE,
    SPEED_ESTIMATE,
    POSITION_OUTPUT,
    CURRENT_OUTPUT,
    FAULT,
    PARAMETER_EVENTS,
)
TOPIC_BY_NAME = {t.name: t for t in TOPICS}

PLANT_PUBLISH_ORDER = (ENCODER, PHASE_CURRENTS, CLOCK, TRUE_STATE)
"""The plant's per-step topics in the order it publishes them at each step: the loop's
inputs first, so that the controllers start while the rest goes out (the bare ring of
``stepper bench --floor`` publishes in this order too)."""


def topics_of(producer: str, per_step_only: bool = True) -> tuple[Topic, ...]:
    """The topics ``producer`` publishes (by default only those of every step)."""
    return tuple(t for t in TOPICS if t.producer == producer and (t.per_step or not per_step_only))


def fault_message(t_ns: int, fault: str, text: str, values: dict):
    """The DiagnosticArray of a drive trip (published on FAULT)."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

    msg = DiagnosticArray()
    msg.header.stamp.sec, msg.header.stamp.nanosec = split_ns(t_ns)
    st = DiagnosticStatus(
        level=DiagnosticStatus.ERROR,
        name=f"{PLANT}: {fault}",
        message=text,
        hardware_id="simulated hybrid step motor drive",
    )
    st.values = [KeyValue(key=k, value=repr(float(v))) for k, v in values.items()]
    msg.status = [st]
    return msg


def qos():
    """QoS of every topic: reliable, keep-all, volatile (nothing is ever dropped)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(
        history=HistoryPolicy.KEEP_ALL,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
        depth=0,
    )


def stamp_of_header(msg) -> int:
    """Stamp in ns of a message with a header (JointState) or of a Clock message."""
    st = msg.header.stamp if hasattr(msg, "header") else msg.clock
    return st.sec * 1_000_000_000 + st.nanosec


def joint_state(t_ns: int, position: float, velocity: float | None = None, msg=None):
    """A JointState for the rotor stamped ``t_ns`` (``name`` and stamp always filled)."""
    if msg is None:
        from sensor_msgs.msg import JointState

        msg = JointState()
        msg.name = [JOINT_NAME]
    msg.header.stamp.sec, msg.header.stamp.nanosec = split_ns(t_ns)
    msg.position = [float(position)]
    msg.velocity = [] if velocity is None else [float(velocity)]
    return msg
