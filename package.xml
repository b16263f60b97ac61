<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>cglp_ros</name>
  <version>0.1.0</version>
  <description>CgLp reset control for precision motion stages: design, stability, simulation, ROS 2 nodes and bag analysis.</description>
  <maintainer email="cglp@example.com">cglp developers</maintainer>
  <license>Apache-2.0</license>

  <!-- Every runtime and test import is a rosdep key (test/test_package_xml.py checks it), so
       a rosdep install of the workspace gives a working "ros2 run" (README, lab PC). -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- from pip through rosdep: python-control, cvxpy (brings the Clarabel solver), rosbags
       (brings ruamel.yaml, lz4 and zstd, which the bag reader uses) -->
  <exec_depend>python-control-pip</exec_depend>
  <exec_depend>python3-cvxpy-pip</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <!-- optuna (cglp tune) has no rosdep key (rosdistro rosdep/python.yaml lists none,
       neither python3-optuna nor python3-optuna-pip): install it with pip, as the README's
       lab-PC section does.  Only `cglp tune` imports it. -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-pytest-timeout</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>python3-packaging</test_depend>
  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
