# Objects of one frame (mapping node) or of the whole map (world node).
std_msgs/Header header          # world frame; stamp of the input frame (mapping) or of publication (world)
Object[] objects
FrameView view                  # mapping node: the frame's depth summary and camera pose (change detection); empty in the world node's map
