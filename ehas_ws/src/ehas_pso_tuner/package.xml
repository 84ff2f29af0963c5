<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ehas_pso_tuner</name>
  <version>0.1.0</version>
  <description>Accelerated PSO tuner of the fuzzy PI scaling factors: ROS-free closed-loop episodes, fitness (ITAE, relative ITAE, chattering), robust tuning over plant uncertainty, batch, Dask and graph evaluators and the tuner node.</description>
  <maintainer email="maintainers@ehas.invalid">EHAS maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>ehas_graph</exec_depend>
  <exec_depend>ehas_plant</exec_depend>
  <exec_depend>ehas_fuzzy_controller</exec_depend>
  <exec_depend>ehas_load_profile</exec_depend>
  <exec_depend>ehas_log</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-distributed</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
