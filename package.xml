<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>rukf_ros</name>
  <version>0.1.0</version>
  <description>
    Estimation of systems with discontinuous dynamics with a receding-horizon unscented Kalman
    filter (RUKF): a simulated DC motor with Stribeck friction, an RUKF estimator, an adaptive
    friction-compensating controller, and rosbag2 (MCAP) recording and replay.
  </description>
  <maintainer email="maintainers@rukf-ros.dev">rukf_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <!-- launch/closed_loop.launch.py -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <!-- the compiled estimation core (rukf_ros.estimation.compiled); without it the numpy reference runs -->
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <!-- rosbags, mcap and mcap-ros2-support (the bag layer) have no rosdep keys: they come
       from PyPI, pinned in requirements.lock. -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
