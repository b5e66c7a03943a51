<?xml version="1.0"?>
<!-- Camera node: colour, aligned depth, camera_info (and the simulator's ground-truth instance
     mask) on the RealSense driver's topic names. Parameters from config/camera.yaml.
     roslaunch semantic_mapping camera.launch [camera_source:=sim|folder|realsense] [camera_folder:=DIR]
       [sim_scene:=lab|warehouse] [sim_noise:=none|realsense|heavy] -->
<launch>
  <arg name="color_topic" default="/camera/color/image_raw"/>
  <arg name="camera_info_topic" default="/camera/color/camera_info"/>
  <arg name="depth_topic" default="/camera/aligned_depth_to_color/image_raw"/>
  <arg name="depth_info_topic" default="/camera/aligned_depth_to_color/camera_info"/>
  <arg name="instance_mask_topic" default="/camera/ground_truth/instance_mask"/>
  <arg name="world_frame" default="map"/>
  <arg name="config_dir" default="$(find semantic_mapping)/config" doc="where camera.yaml lives"/>
  <arg name="camera_source" default="" doc="sim | folder | realsense; empty = camera.yaml's"/>
  <arg name="camera_folder" default="" doc="7-Scenes or TUM RGB-D folder (camera_source:=folder)"/>
  <arg name="sim_scene" default="" doc="lab | warehouse; empty = camera.yaml's"/>
  <arg name="sim_noise" default="" doc="none | realsense | heavy; empty = camera.yaml's"/>

  <node pkg="semantic_mapping" type="camera_node" name="camera" output="screen">
    <rosparam command="load" file="$(arg config_dir)/camera.yaml"/>
    <param name="world_frame" value="$(arg world_frame)"/>
    <param if="$(eval camera_source != '')" name="source" value="$(arg camera_source)"/>
    <param if="$(eval camera_folder != '')" name="folder" value="$(arg camera_folder)"/>
    <param if="$(eval sim_scene != '')" name="sim/scene" value="$(arg sim_scene)"/>
    <param if="$(eval sim_noise != '')" name="sim/noise" value="$(arg sim_noise)"/>
    <remap from="~color" to="$(arg color_topic)"/>
    <remap from="~color_info" to="$(arg camera_info_topic)"/>
    <remap from="~depth" to="$(arg depth_topic)"/>
    <remap from="~depth_info" to="$(arg depth_info_topic)"/>
    <remap from="~instance_mask" to="$(arg instance_mask_topic)"/>
  </node>
</launch>
