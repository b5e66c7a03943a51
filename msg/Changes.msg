# What change detection did in one frame (world node ~changes; published when something changed).
std_msgs/Header header          # world frame; stamp of the frame whose view decided it
uint32[] removed                # objects removed: seen through (not detected) long enough
string[] removed_labels         # their labels, in the order of removed
uint32[] moved_from             # removed objects that likely moved (a report; the map is not changed by it) ...
uint32[] moved_to               # ... to these: of its label, first seen after it was last detected, the nearest
uint32[] added                  # objects confirmed in this frame
