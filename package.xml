<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>gyro_allan</name>
  <version>0.1.0</version>
  <description>Allan-deviation noise identification (IEEE Std 952) for MEMS gyroscopes: CRM100 driver, recorder and analysis nodes.</description>
  <maintainer email="gyro-allan@example.com">gyro_allan developers</maintainer>
  <license>Apache-2.0</license>

  <!-- the compiled loops, gyro_allan/core/_kernels.c: a C compiler and the Python headers -->
  <build_depend>python3-dev</build_depend>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-serial</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-statsmodels</exec_depend>
  <exec_depend>python3-rosbags</exec_depend>
  <exec_depend>python3-threadpoolctl</exec_depend>

  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
