<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>mwmr_control</name>
  <version>0.2.0</version>
  <description>
    AVPSMO-MPC trajectory tracking for a four-wheel Mecanum base: an OSQP model
    predictive controller on the nominal dynamics with an adaptive variable-power
    sliding-mode disturbance observer fed forward into the wheel commands, the
    paper's comparison observers, a simulated plant, MCAP recording and replay.
  </description>
  <maintainer email="dev@mwmr.invalid">mwmr developers</maintainer>
  <license>Apache-2.0</license>

  <!-- Every key below exists in ros/rosdistro (jazzy/distribution.yaml, rosdep/base.yaml,
       rosdep/python.yaml, checked at rosdistro 8468e88c); test/test_packaging.py keeps the list honest.
       Python packages without a rosdep key (osqp, mcap, zstandard, lz4; foxglove-sdk, optuna,
       dask[distributed] for mwmr view, tune and dask campaigns) are installed with pip, see the README
       section "Install on a full ROS 2 system". -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>mcap-ros2-support</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-rosbags-pip</test_depend>
  <test_depend>python3-websockets</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
