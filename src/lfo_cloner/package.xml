<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>lfo_cloner</name>
  <version>0.1.0</version>
  <description>Behavioural cloning: PFA policy and DT, PNN, kNN, RProp-MLP, Naive Bayes baselines, predictive accuracy and Monte Carlo distance, and the clone node.</description>
  <maintainer email="lfo@example.org">LfO toolkit maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>roomba_sim</exec_depend>
  <exec_depend>lfo_recognizer</exec_depend>
  <exec_depend>python3-sklearn</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
