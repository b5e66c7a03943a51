# What the camera saw in one frame, for the world model's change detection (issue #16): the
# mapping node fills it in each ObjectArray it publishes. Empty (header.frame_id '') when the
# frame had no transform, the mapping node's view_cell is 0, or the message is the world
# node's map.
std_msgs/Header header          # the colour image's header: optical frame and stamp
uint32 cell                     # side of the pixel blocks summarized into one depth cell
sensor_msgs/Image depth         # 32FC1 metres: the nearest valid depth of each cell x cell block of the registered depth image; 0 = none valid
float64 fx                      # pinhole intrinsics of depth, in its cells (colour intrinsics scaled by 1 / cell)
float64 fy
float64 cx
float64 cy
geometry_msgs/Transform camera_pose  # T_world_camera: the optical frame's pose in the world frame (the ObjectArray's header.frame_id)
