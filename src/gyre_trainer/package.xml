<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>gyre_trainer</name>
  <version>0.1.0</version>
  <description>TD3 training, replay, evaluation, recorder_node, bag datasets and the gyre command.</description>
  <maintainer email="dev@gyre.invalid">gyre developers</maintainer>
  <license>Apache-2.0</license>

    <exec_depend>gyre_sim</exec_depend>
    <exec_depend>gyre_agent</exec_depend>
    <exec_depend>rclpy</exec_depend>
    <exec_depend>nav_msgs</exec_depend>
    <exec_depend>geometry_msgs</exec_depend>
    <exec_depend>std_msgs</exec_depend>
    <exec_depend>rosgraph_msgs</exec_depend>
    <exec_depend>python3-numpy</exec_depend>
    <exec_depend>python3-torch</exec_depend>
    <exec_depend>python3-matplotlib</exec_depend>
    <exec_depend>python3-yaml</exec_depend>
    <exec_depend>python3-tqdm</exec_depend>
    <!-- gymnasium, rosbags, rerun-sdk and tensorboard have no rosdep keys: they come from
         PyPI (requirements.lock, docker/) -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
