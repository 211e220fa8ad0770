"""Launch the stepper graph: the bag recorder, the three control nodes and the plant.

    ros2 launch stepper_sim stepper_graph.launch.py config:=repetitive_pade_m7.yaml \
        duration:=36.0 bag:=bags/pade_m7

Arguments (``ros2 launch stepper_sim stepper_graph.launch.py --show-args``):

- ``config``: a controller set of ``share/stepper_sim/config/`` (one section per
  controller node), or a path;
- ``motor``: the plant's parameter file, ``share/stepper_sim/config/motor.yaml``;
- ``bag``: the folder of the MCAP bag to record (must not exist);
- ``duration``: simulated time to run [s], after which the recorder closes the bag and
  the plant stops (0: until stopped);
- ``live``: ``[HOST:]PORT`` of a Foxglove live view of every topic (empty: none).

Every process runs with ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` unless the
environment sets it. The node names, executables and parameter sections are those of
``stepper_interfaces.contract`` (``stepper_sim.graph.launcher.EXECUTABLES``); the same
graph without ``ros2 launch`` is ``stepper run --mode processes``.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, SetEnvironmentVariable
from launch.substitutions import EnvironmentVariable, LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

ARGUMENTS = (
    ("config", "adaptive_learning_n15.yaml", "controller set: a file of share/stepper_sim/config"),
    ("motor", "motor.yaml", "plant parameter file: a file of share/stepper_sim/config"),
    ("bag", "bags/stepper_graph", "folder of the MCAP bag to record (must not exist)"),
    ("duration", "36.0", "simulated time to run [s]; 0: until stopped"),
    ("live", "", "[HOST:]PORT of a Foxglove live view of every topic; empty: none"),
)
"""Each launch argument: name, default, description."""


def generate_launch_description():
    """The recorder first (the other nodes wait for its subscriptions), then the speed
    filter, the position and current controllers, and the plant, which owns /clock."""
    arg = LaunchConfiguration
    share = PathJoinSubstitution([FindPackageShare("stepper_sim"), "config"])
    config = PathJoinSubstitution([share, arg("config")])
    motor = PathJoinSubstitution([share, arg("motor")])
    duration = arg("duration")

    def node(package, executable, parameters):
        return Node(
            package=package,
            executable=executable,
            name=executable,
            parameters=parameters,
            output="screen",
        )

    return LaunchDescription(
        [DeclareLaunchArgument(n, default_value=d, description=t) for n, d, t in ARGUMENTS]
        + [
            SetEnvironmentVariable(
                "ROS_AUTOMATIC_DISCOVERY_RANGE",
                EnvironmentVariable("ROS_AUTOMATIC_DISCOVERY_RANGE", default_value="LOCALHOST"),
            ),
            node(
                "stepper_sim",
                "bag_recorder",
                [{"bag_path": arg("bag"), "stop_after_s": duration, "live": arg("live")}],
            ),
            node("stepper_control", "speed_filter", [config]),
            node("stepper_control", "position_controller", [config]),
            node("stepper_control", "current_controller", [config]),
            node("stepper_sim", "motor_plant", [motor, {"duration_s": duration}]),
        ]
    )
