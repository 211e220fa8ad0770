<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>stepper_control</name>
  <version>0.1.0</version>
  <description>Kalman speed filter, reference generator, position/learning controller and current loop of the learning position controls for hybrid step motors.</description>
  <maintainer email="maintainers@stepper-learning-control.invalid">stepper learning control maintainers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>stepper_interfaces</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <!-- pip only (no rosdep key): numba, see setup.py -->
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
