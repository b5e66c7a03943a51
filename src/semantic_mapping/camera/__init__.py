"""ROS-free RGB-D frame sources for the camera node and the bag tools: the simulator, folders of
recorded frames (7-Scenes, TUM RGB-D) and a RealSense device (optional ``pyrealsense2``)."""
