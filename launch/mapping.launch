<?xml version="1.0"?>
<!-- Mapping node: DetectionArray (masks + depth) -> one world-frame ObjectArray per frame, via tf2 at
     the image stamp. Parameters from config/mapping.yaml.
     roslaunch semantic_mapping mapping.launch [world_frame:=map] [detections_topic:=...] [objects_topic:=...] -->
<launch>
  <arg name="world_frame" default="map" doc="fixed frame the objects are published in"/>
  <arg name="detections_topic" default="/detection_results" doc="DetectionArray per frame from the detection node"/>
  <arg name="objects_topic" default="/objects" doc="ObjectArray per frame to the world node"/>
  <arg name="config_dir" default="$(find semantic_mapping)/config" doc="where mapping.yaml lives"/>

  <node pkg="semantic_mapping" type="mapping_node" name="mapping" output="screen">
    <!-- Open3D's OpenMP threads spin against each other on a small shared CPU -->
    <env name="OMP_NUM_THREADS" value="1"/>
    <rosparam command="load" file="$(arg config_dir)/mapping.yaml"/>
    <param name="world_frame" value="$(arg world_frame)"/>
    <remap from="~detections" to="$(arg detections_topic)"/>
    <remap from="~objects" to="$(arg objects_topic)"/>
  </node>
</launch>
