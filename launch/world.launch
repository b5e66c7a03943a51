<?xml version="1.0"?>
<!-- World node: the object map. Parameters from config/world.yaml.
     roslaunch semantic_mapping world.launch [objects_topic:=/objects] [world_frame:=map] [map_dir:=~/maps] -->
<launch>
  <arg name="world_frame" default="map" doc="fixed frame the map is kept in"/>
  <arg name="objects_topic" default="/objects" doc="ObjectArray per frame from the mapping node"/>
  <arg name="config_dir" default="$(find semantic_mapping)/config" doc="where world.yaml lives"/>
  <arg name="map_dir" default="" doc="directory for saved maps, loaded at start-up; empty = world.yaml's"/>
  <arg name="autosave_period" default="" doc="seconds between autosaves, 0 = off; empty = world.yaml's"/>

  <node pkg="semantic_mapping" type="world_node" name="world" output="screen">
    <!-- Open3D's OpenMP threads spin against each other on a small shared CPU -->
    <env name="OMP_NUM_THREADS" value="1"/>
    <rosparam command="load" file="$(arg config_dir)/world.yaml"/>
    <param name="frame_id" value="$(arg world_frame)"/>
    <param if="$(eval map_dir != '')" name="map_dir" value="$(arg map_dir)"/>
    <param if="$(eval autosave_period != '')" name="autosave_period" type="double" value="$(arg autosave_period)"/>
    <remap from="~observations" to="$(arg objects_topic)"/>
  </node>
</launch>
