<?xml version="1.0"?>
<!-- Detection node: YOLOv8-seg (onnxruntime) + ByteTrack. Parameters from config/detection.yaml.
     roslaunch semantic_mapping detection.launch [model_path:=...] [backend:=onnx|ground_truth]
       [providers:="[CUDAExecutionProvider, CPUExecutionProvider]"] [color_topic:=...]
     The node is required: when it cannot start (model missing or unusable: one FATAL line says
     what and what to do) or dies, the whole launch ends instead of mapping nothing. -->
<launch>
  <arg name="color_topic" default="/camera/color/image_raw"/>
  <arg name="depth_topic" default="/camera/aligned_depth_to_color/image_raw"/>
  <arg name="camera_info_topic" default="/camera/color/camera_info"/>
  <arg name="instance_mask_topic" default="/camera/ground_truth/instance_mask" doc="32SC1, ground_truth backend only"/>
  <arg name="detections_topic" default="/detection_results"/>
  <arg name="config_dir" default="$(find semantic_mapping)/config" doc="where detection.yaml lives"/>
  <arg name="model_path" default="" doc="YOLOv8-seg ONNX export; empty = the default model (the float32 export of the shared int8 model, from the model cache; see README)"/>
  <arg name="required" default="true" doc="end the whole launch when the detection node exits (e.g. its model is missing)"/>
  <arg name="backend" default="" doc="onnx | ground_truth; empty = detection.yaml's"/>
  <arg name="providers" default="" doc="onnxruntime execution providers (YAML list); empty = detection.yaml's"/>

  <node pkg="semantic_mapping" type="detection_node" name="detection" output="screen"
        required="$(arg required)">
    <!-- numpy's OpenBLAS threads cost more than they save on the node's small matrices and
         compete with onnxruntime's own threads -->
    <env name="OPENBLAS_NUM_THREADS" value="1"/>
    <rosparam command="load" file="$(arg config_dir)/detection.yaml"/>
    <param if="$(eval model_path != '')" name="model_path" value="$(arg model_path)"/>
    <param if="$(eval backend != '')" name="backend" value="$(arg backend)"/>
    <rosparam if="$(eval providers != '')" param="providers" subst_value="true">$(arg providers)</rosparam>
    <remap from="~color" to="$(arg color_topic)"/>
    <remap from="~depth" to="$(arg depth_topic)"/>
    <remap from="~camera_info" to="$(arg camera_info_topic)"/>
    <remap from="~instance_mask" to="$(arg instance_mask_topic)"/>
    <remap from="~detections" to="$(arg detections_topic)"/>
  </node>
</launch>
