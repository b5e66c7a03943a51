<?xml version="1.0"?>
<package format="3">
  <name>semantic_mapping</name>
  <version>0.1.0</version>
  <description>
    Object-level 3D semantic mapping for ROS 1: YOLOv8-seg instance segmentation with ByteTrack,
    depth back-projection through tf2 with mask erosion and outlier filtering, and a queryable
    world model of objects (KD-tree re-identification, 3D Dice merging, label voting) with
    Remove / Query / GetAll / CleanUp / SaveMap / LoadMap services.
  </description>
  <maintainer email="semantic-mapping@example.org">semantic_mapping developers</maintainer>
  <license>BSD-3-Clause</license>

  <buildtool_depend>catkin</buildtool_depend>
  <buildtool_depend condition="$ROS_PYTHON_VERSION == 3">python3-setuptools</buildtool_depend>

  <build_depend>message_generation</build_depend>
  <depend>std_msgs</depend>
  <depend>sensor_msgs</depend>
  <depend>geometry_msgs</depend>
  <depend>visualization_msgs</depend>
  <depend>std_srvs</depend>

  <exec_depend>message_runtime</exec_depend>
  <exec_depend>rospy</exec_depend>
  <exec_depend>roslaunch</exec_depend>
  <exec_depend>rosbag</exec_depend>
  <exec_depend>tf2_ros</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>message_filters</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend condition="$ROS_PYTHON_VERSION == 3">python3-numpy</exec_depend>
  <exec_depend condition="$ROS_PYTHON_VERSION == 3">python3-scipy</exec_depend>
  <exec_depend condition="$ROS_PYTHON_VERSION == 3">python3-yaml</exec_depend>
  <!-- open3d, onnxruntime and opencv-python-headless come from pip: requirements.txt -->

  <test_depend>rostest</test_depend>
  <test_depend>rosunit</test_depend>
  <test_depend condition="$ROS_PYTHON_VERSION == 3">python3-pytest</test_depend>
</package>
