<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ehas_graph</name>
  <version>0.1.0</version>
  <description>Contract and node runtime of the EHA node graph: topic and service names, message layouts, QoS, stamps, episode status, the CDR fast path, spin loops, parameter descriptors and run_node.</description>
  <maintainer email="maintainers@ehas.invalid">EHAS maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <!-- ehas_graph.testing: the pytest fixtures every package's node tests use -->
  <exec_depend>python3-pytest</exec_depend>


  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
