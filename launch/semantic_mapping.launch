<?xml version="1.0"?>
<!-- The whole pipeline: camera topics in, object map out.
     roslaunch semantic_mapping semantic_mapping.launch [use_sim_time:=true] [world_frame:=map] ...
     Defaults are the RealSense driver's topic names; every topic is remapped here, so the nodes
     only use their private names. Parameters default to config/*.yaml. -->
<launch>
  <arg name="use_sim_time" default="false" doc="true when replaying a bag with rosbag play --clock"/>
  <arg name="world_frame" default="map" doc="fixed frame the map is kept in"/>
  <arg name="color_topic" default="/camera/color/image_raw"/>
  <arg name="depth_topic" default="/camera/aligned_depth_to_color/image_raw"/>
  <arg name="camera_info_topic" default="/camera/color/camera_info"/>
  <arg name="detections_topic" default="/detection_results"/>
  <arg name="objects_topic" default="/objects"/>

  <param name="/use_sim_time" value="$(arg use_sim_time)"/>

  <arg name="config_dir" default="$(find semantic_mapping)/config" doc="where detection.yaml, mapping.yaml, world.yaml live"/>

  <!-- One launch file per node (launch/<node>.launch), each included here when its arg is true.
       Each takes the args above that it needs (pass_all_args) and remaps its private topics. -->
  <arg name="camera" default="false" doc="start the camera node (simulator / folder / RealSense); off: the vendor driver or rosbag play publishes"/>
  <arg name="camera_source" default="" doc="sim | folder | realsense; empty = camera.yaml's"/>
  <arg name="camera_folder" default="" doc="folder of RGB-D frames (7-Scenes or TUM) for camera_source:=folder"/>
  <include if="$(arg camera)" file="$(find semantic_mapping)/launch/camera.launch" pass_all_args="true"/>
  <arg name="detection" default="true" doc="start the detection node (YOLOv8-seg + ByteTrack)"/>
  <arg name="model_path" default="" doc="YOLOv8-seg ONNX export for the detection node; empty = the default model (float32 export of the shared int8 model, from the model cache)"/>
  <arg name="backend" default="" doc="detector backend: onnx (YOLOv8-seg) | ground_truth (simulator masks); empty = detection.yaml's"/>
  <include if="$(arg detection)" file="$(find semantic_mapping)/launch/detection.launch" pass_all_args="true"/>
  <arg name="mapping" default="true" doc="start the mapping node (masks + depth -> world-frame object clouds, /detection_results -> /objects)"/>
  <include if="$(arg mapping)" file="$(find semantic_mapping)/launch/mapping.launch" pass_all_args="true"/>
  <arg name="world" default="true" doc="start the world node (object map: re-identification, merging, services, /objects -> /world/*)"/>
  <arg name="map_dir" default="" doc="world node: directory for saved maps, loaded at start-up and saved on shutdown; empty = world.yaml's"/>
  <include if="$(arg world)" file="$(find semantic_mapping)/launch/world.launch" pass_all_args="true"/>
  <arg name="rviz" default="false" doc="start RViz with the map's boxes, labels and cloud (needs the rviz package)"/>
  <arg name="rviz_config" default="$(find semantic_mapping)/config/semantic_mapping.rviz"/>
  <node if="$(arg rviz)" pkg="rviz" type="rviz" name="rviz" args="-d $(arg rviz_config)"/>
</launch>
