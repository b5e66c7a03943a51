# All instances of one colour frame, with the depth and intrinsics needed to map them.
std_msgs/Header header          # stamp and frame_id (optical frame) of the colour image
Detection[] detections          # one entry per instance
sensor_msgs/Image depth         # depth registered to colour: 16UC1 (millimetres) or 32FC1 (metres)
sensor_msgs/CameraInfo camera_info  # intrinsics of the colour camera (K in pixels)
