<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>stepper_sim</name>
  <version>0.1.0</version>
  <description>Full-order voltage-fed hybrid step motor plant with H-bridges, encoder, Hall sensors and single-link load; bag recorder, launcher, analysis and CLI.</description>
  <maintainer email="maintainers@stepper-learning-control.invalid">stepper learning control maintainers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>stepper_interfaces</exec_depend>
  <exec_depend>stepper_control</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-zstandard</exec_depend>
  <exec_depend>python3-setproctitle</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <!-- pip only (no rosdep key): rosbags, mcap, zlib-ng, dask/distributed, foxglove-sdk, optuna, control (python-control); see setup.py -->
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
