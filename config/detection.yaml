# Detection node (nodes/detection_node) parameters; defaults identical to
# semantic_mapping.detection.config.DetectionConfig. launch/detection.launch loads this file
# and sets model_path from its model_path arg.
backend: onnx                 # onnx (YOLOv8-seg on onnxruntime) | ground_truth (simulator masks)
model_path: ''                # YOLOv8-seg ONNX export; set by launch/detection.launch
providers: [CPUExecutionProvider]   # e.g. [CUDAExecutionProvider, CPUExecutionProvider]
intra_op_threads: 0           # onnxruntime intra-op threads, 0 = its default
thread_spinning: false        # onnxruntime threads busy-wait after each run (steals CPU from the rest)
conf_threshold: 0.25          # minimum class score, 0..1
iou_threshold: 0.7            # class-aware NMS IoU threshold, 0..1
max_detections: 100           # per frame, after NMS
classes: []                   # allow-list of class names, e.g. [chair, dining table]; [] = all
class_names: []               # override the model's class names; [] = the model's metadata
mask_threshold: 0.5           # mask probability threshold
min_mask_pixels: 1            # drop instances whose mask has fewer pixels
sync_slop: 0.05               # s, ApproximateTimeSynchronizer slop
sync_queue_size: 10           # messages per topic kept by the synchronizer
log_every: 300                # frames between timing log lines, 0 = never
tracker:                      # ByteTrack (defaults of the paper's reference code)
  track_high_thresh: 0.5      # high-score detections (first association)
  track_low_thresh: 0.1       # below: dropped; between low and high: second association
  new_track_thresh: 0.6       # an unmatched high detection starts a track above this
  match_thresh: 0.8           # first association: max IoU distance (1 - IoU)
  second_match_thresh: 0.5    # second association (low detections): max IoU distance
  unconfirmed_match_thresh: 0.7   # unconfirmed tracks: max IoU distance
  fuse_score: true            # first-association cost uses IoU x detection score
  class_aware: true           # a track only matches detections of its own class
  track_buffer: 30            # frames a lost track is kept (at frame_rate)
  frame_rate: 30.0            # Hz, scales track_buffer
