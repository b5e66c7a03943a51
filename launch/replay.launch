<?xml version="1.0"?>
<!-- Replay a recorded (or simulated) session through the whole pipeline, on sim time.
     roslaunch semantic_mapping replay.launch bag:=/abs/path/session.bag [rate:=0.5] [backend:=ground_truth]
       [model_path:=...] [map_dir:=...] [rviz:=true]
     rosbag play publishes /clock; the nodes run with use_sim_time. The pipeline keeps running after
     the bag ends (the map stays queryable); Ctrl-C stops everything (the world node saves to map_dir). -->
<launch>
  <arg name="bag" doc="absolute path of the bag to play"/>
  <arg name="rate" default="1.0" doc="rosbag play rate factor (lower it when the nodes drop frames)"/>
  <arg name="start" default="0.0" doc="seconds into the bag to start at"/>
  <arg name="loop" default="false" doc="play the bag again and again"/>
  <arg name="delay" default="3.0" doc="seconds before playing (the nodes subscribe first)"/>
  <arg name="backend" default="" doc="onnx | ground_truth (simulator bags); empty = detection.yaml's"/>
  <arg name="model_path" default="" doc="YOLOv8-seg ONNX export; empty = the default model (float32 export of the shared int8 model, from the model cache)"/>
  <arg name="map_dir" default="" doc="world node map directory; empty = world.yaml's"/>
  <arg name="config_dir" default="$(find semantic_mapping)/config"/>
  <arg name="rviz" default="false"/>

  <include file="$(find semantic_mapping)/launch/semantic_mapping.launch">
    <arg name="use_sim_time" value="true"/>
    <arg name="backend" value="$(arg backend)"/>
    <arg name="model_path" value="$(arg model_path)"/>
    <arg name="map_dir" value="$(arg map_dir)"/>
    <arg name="config_dir" value="$(arg config_dir)"/>
    <arg name="rviz" value="$(arg rviz)"/>
  </include>
  <node unless="$(arg loop)" pkg="rosbag" type="play" name="player" output="screen"
        args="--clock -d $(arg delay) -r $(arg rate) -s $(arg start) $(arg bag)"/>
  <node if="$(arg loop)" pkg="rosbag" type="play" name="player" output="screen"
        args="--clock -l -d $(arg delay) -r $(arg rate) -s $(arg start) $(arg bag)"/>
</launch>
