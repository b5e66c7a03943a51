"""ROS-bound parts: message conversions, parameter loading and the node classes."""
