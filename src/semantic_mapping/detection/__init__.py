"""Instance segmentation and tracking for the detection node (ROS-free).

- :mod:`.config`: :class:`DetectionConfig`, defaults identical to ``config/detection.yaml``.
- :mod:`.yolo`: a YOLOv8-seg ONNX model on onnxruntime (:class:`YoloSegmenter`).
- :mod:`.decoder`: letterbox pre-processing and the output decoder (boxes, classes, scores,
  masks in the original image's pixels), NMS.
- :mod:`.bytetrack`: ByteTrack (Kalman filter, two-stage association).
- :mod:`.base`: :class:`Backend`, the interface every backend implements.
- :mod:`.onnx_backend`: the ``onnx`` backend (:class:`YoloSegmenter` behind that interface).
- :mod:`.ground_truth`: the simulator's instance masks as a backend (with detector-like noise).
- :mod:`.backend`: :func:`make_backend`, the backend that ``DetectionConfig.backend`` names
  (the only module that imports the backends; they import only :mod:`.base`).
- :mod:`.pipeline`: backend + tracker + per-stage timing, one call per frame.
- :mod:`.draw`: the annotated debug image.
- :mod:`.export`: a float32 model from a dynamically quantized one (needs the ``onnx`` package;
  ``tools/export_model --dequantize``, the benchmark's fp32 models).
- :mod:`.models`: which model runs by default (the float32 export of the shared int8 model) and
  the hash-checked model cache that holds it (``tools/model_cache``, ``make setup``).
- :mod:`.agreement`: whether two models give the same detections (per-frame matching).
"""
