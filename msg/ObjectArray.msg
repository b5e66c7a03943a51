# Objects of one frame (mapping node) or of the whole map (world node).
std_msgs/Header header          # world frame; stamp of the input frame (mapping) or of publication (world)
Object[] objects
