<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>obb_fabric</name>
  <version>0.1.0</version>
  <description>
    Collision-free robotic transport of hanging fabric: point-cloud OBB perception, obstacle
    top-surface segmentation, OBB-Transformer motion prediction, quintic trajectory planning,
    a DENSO RC8 b-CAP driver bridge and a digital twin of the robot cell.
  </description>
  <maintainer email="obb-fabric@example.com">obb_fabric developers</maintainer>
  <license>Apache-2.0</license>

  <depend>obb_fabric_msgs</depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>action_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>control_msgs</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>tf2_ros_py</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <!-- With the PyPI wheels, tf2_msgs and control_msgs are built from std_msg_defs/ and
       tf2_ros_py is absent (obb_fabric.tf_buffer stands in for it). -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-shapely</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <!-- From PyPI (no rosdep key): torch, open3d, mcap, mcap-ros2-support; see requirements/. -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
