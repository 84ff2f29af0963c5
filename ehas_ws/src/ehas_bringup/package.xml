<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ehas_bringup</name>
  <version>0.1.0</version>
  <description>Bringup of the EHA graph: launch files, the graph launcher, graph-level config, the run and parameter tools, the composed lockstep pair and the main job (tune, verify, report).</description>
  <maintainer email="maintainers@ehas.invalid">EHAS maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>ehas_graph</exec_depend>
  <exec_depend>ehas_plant</exec_depend>
  <exec_depend>ehas_fuzzy_controller</exec_depend>
  <exec_depend>ehas_load_profile</exec_depend>
  <exec_depend>ehas_log</exec_depend>
  <exec_depend>ehas_pso_tuner</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>builtin_interfaces</test_depend>
  <test_depend>geometry_msgs</test_depend>
  <test_depend>rosgraph_msgs</test_depend>
  <test_depend>python3-rosbags-pip</test_depend>
  <test_depend>python3-mcap-pip</test_depend>
  <test_depend>python3-mcap-ros2-support-pip</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
