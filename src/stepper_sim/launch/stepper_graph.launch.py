"""Launch the stepper graph: the bag recorder, the three control nodes and the plant.

    ros2 launch stepper_sim stepper_graph.launch.py config:=repetitive_pade_m7.yaml \
        duration:=36.0 bag:=bags/pade_m7

Arguments (``ros2 launch stepper_sim stepper_graph.launch.py --show-args``):

- ``config``: the controller set (one section per controller node): a path, relative to
  the current directory, or a file of ``share/stepper_sim/config/``;
- ``motor``: the plant's parameter file, found the same way (``motor.yaml``);
- ``bag``: the folder of the MCAP bag to record (must not exist);
- ``duration``: simulated time to run [s], after which the recorder closes the bag and
  the launch ends (0: until stopped);
- ``live``: ``[HOST:]PORT`` of a Foxglove live view of every topic (empty: none).

The files, the bag and the address are checked before any node starts, and every node
gets the parameters ``stepper run --mode processes`` gives it, so the bag is the same,
its run info included. The launch ends with the run: exit 0 once the bag is closed, 1
with the node named when a node dies or the drive trips
(:mod:`stepper_sim.graph.ros_launch`). Every process runs with
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` unless the environment sets it.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction, SetEnvironmentVariable
from launch.substitutions import EnvironmentVariable
from launch_ros.substitutions import FindPackageShare

from stepper_sim.graph.ros_launch import ARGUMENTS, graph_actions


def generate_launch_description():
    """The arguments, the DDS range, then the graph (resolved once the arguments are)."""

    def graph(context):
        share = FindPackageShare("stepper_sim").perform(context)
        return graph_actions(context, f"{share}/config")

    return LaunchDescription(
        [DeclareLaunchArgument(n, default_value=d, description=t) for n, d, t in ARGUMENTS]
        + [
            SetEnvironmentVariable(
                "ROS_AUTOMATIC_DISCOVERY_RANGE",
                EnvironmentVariable("ROS_AUTOMATIC_DISCOVERY_RANGE", default_value="LOCALHOST"),
            ),
            OpaqueFunction(function=graph),
        ]
    )
