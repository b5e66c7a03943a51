<?xml version="1.0"?>
<!-- Detection node: YOLOv8-seg (onnxruntime) + ByteTrack. Parameters from config/detection.yaml.
     roslaunch semantic_mapping detection.launch [model_path:=...] [backend:=onnx|ground_truth]
       [providers:="[CUDAExecutionProvider, CPUExecutionProvider]"] [color_topic:=...] -->
<launch>
  <arg name="color_topic" default="/camera/color/image_raw"/>
  <arg name="depth_topic" default="/camera/aligned_depth_to_color/image_raw"/>
  <arg name="camera_info_topic" default="/camera/color/camera_info"/>
  <arg name="instance_mask_topic" default="/camera/ground_truth/instance_mask" doc="32SC1, ground_truth backend only"/>
  <arg name="detections_topic" default="/detection_results"/>
  <arg name="config_dir" default="$(find semantic_mapping)/config" doc="where detection.yaml lives"/>
  <arg name="shared_dir" default="$(eval optenv('SEMANTIC_MAPPING_SHARED', find('semantic_mapping') + '/../shared'))" doc="the shared data directory (beside the repository)"/>
  <arg name="model_path" default="" doc="YOLOv8-seg ONNX export; empty = the shared model, shared_dir/models/yolov8n-seg-coco-int8.onnx"/>
  <arg name="backend" default="" doc="onnx | ground_truth; empty = detection.yaml's"/>
  <arg name="providers" default="" doc="onnxruntime execution providers (YAML list); empty = detection.yaml's"/>

  <node pkg="semantic_mapping" type="detection_node" name="detection" output="screen">
    <!-- numpy's OpenBLAS threads cost more than they save on the node's small matrices and
         compete with onnxruntime's own threads -->
    <env name="OPENBLAS_NUM_THREADS" value="1"/>
    <rosparam command="load" file="$(arg config_dir)/detection.yaml"/>
    <param name="model_path" value="$(eval arg('model_path') or arg('shared_dir') + '/models/yolov8n-seg-coco-int8.onnx')"/>
    <param if="$(eval backend != '')" name="backend" value="$(arg backend)"/>
    <rosparam if="$(eval providers != '')" param="providers" subst_value="true">$(arg providers)</rosparam>
    <remap from="~color" to="$(arg color_topic)"/>
    <remap from="~depth" to="$(arg depth_topic)"/>
    <remap from="~camera_info" to="$(arg camera_info_topic)"/>
    <remap from="~instance_mask" to="$(arg instance_mask_topic)"/>
    <remap from="~detections" to="$(arg detections_topic)"/>
  </node>
</launch>
