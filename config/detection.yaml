# Detection node (nodes/detection_node) parameters; defaults identical to
# semantic_mapping.detection.config.DetectionConfig. launch/detection.launch loads this file
# and sets model_path from its model_path arg when that is given.
backend: onnx                 # onnx (YOLOv8-seg on onnxruntime) | ground_truth (simulator masks)
model_path: ''                # YOLOv8-seg ONNX export; '' = the default model (float32 export of the shared int8 model, cached)
providers: [CPUExecutionProvider]   # e.g. [CUDAExecutionProvider, CPUExecutionProvider]
intra_op_threads: 0           # onnxruntime intra-op threads, 0 = half the logical cores (at least 1): the other nodes need the rest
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
worker_queue: 1               # frames waiting for the worker (oldest skipped beyond); 1 = newest only
log_every: 300                # frames between timing log lines, 0 = never
tracker:                      # ByteTrack (defaults of the paper's reference code but new_track_thresh)
  track_high_thresh: 0.5      # high-score detections (first association)
  track_low_thresh: 0.1       # below: dropped; between low and high: second association
  new_track_thresh: 0.5       # an unmatched high detection scoring at least this starts a track (published from its 2nd frame)
  match_thresh: 0.8           # first association: max IoU distance (1 - IoU)
  second_match_thresh: 0.5    # second association (low detections): max IoU distance
  unconfirmed_match_thresh: 0.7   # unconfirmed tracks: max IoU distance
  fuse_score: true            # first-association cost uses IoU x detection score
  class_aware: true           # a track only matches detections of its own class
  track_buffer: 30            # frames a lost track is kept (at frame_rate)
  frame_rate: 30.0            # Hz, scales track_buffer
ground_truth:                 # backend ground_truth: detector-like imperfections (exact + all 0 = exact)
  preset: exact               # exact | realistic (the shared model's failures, calibrated on the
                              # real clip: the parameters below still at their default take the
                              # preset's values; see README "realistic preset")
  seed: 0                     # seed of the backend's random generators
  mask_dilation_px: 0         # grow (> 0) or shrink (< 0) every mask, pixels
  boundary_jitter: 0.0        # probability that a mask boundary pixel flips
  miss_prob: 0.0              # probability that an instance is missed in a frame
  false_positive_rate: 0.0    # expected new false positives per frame
  false_positive_frames: 5    # frames a false positive lives
  confusion_prob: 0.0         # probability of a look-alike class
  score_mean: 1.0             # scores ~ N(mean, std) clipped to [score_min, 1]
  score_std: 0.0
  score_min: 0.3
  min_pixels: 1               # drop instances with fewer visible pixels
  mask_stride: 1              # masks on a grid of cells this many px wide, upsampled (1 = exact)
  mask_close_cells: 0         # grey closing of the cell grid, cells (gaps <= 2 x cells covered)
  mask_close_rel: 0.0         # closing radius as a share of the box's shorter side (larger wins)
  mask_fill_holes: false      # fill background enclosed by the mask at the cell grid
  misregistration_px: 0.0     # masks shifted against the depth by this many px (seeded direction)
  score_half_size_px: 0.0     # mean score = score_mean * L / (L + this), L = sqrt(pixels); 0 = off
  score_object_std: 0.0       # per-object score offset N(0, this), the same in every frame
  score_view_std: 0.0         # per-object score drift with the view (smooth in box place / size)
  score_floor: 0.0            # instances scoring below are missed (the detector's conf_threshold)
