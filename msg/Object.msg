# One object in the map (or one observation of it on its way to the map).
std_msgs/Header header          # world frame (e.g. "map"); stamp of the last observation
uint32 id                       # map ID, assigned by the world node; 0 until then
int32 track_id                  # last ByteTrack ID that observed it; -1 if none
string label                    # class name (majority vote over observations)
int32 class_id                  # class index of the label; -1 if unknown
float32 score                   # confidence, 0..1
geometry_msgs/Point centroid    # mean of the cloud, metres, world frame
geometry_msgs/Pose box_pose     # centre and orientation of the minimal oriented bounding box, world frame
geometry_msgs/Vector3 box_size  # box extent along its own x, y, z axes, metres
sensor_msgs/PointCloud2 cloud   # cleaned points (x, y, z float32, metres, world frame); empty when a caller asked for no clouds
time first_seen                 # stamp of the first observation
time last_seen                  # stamp of the last observation
uint32 n_detections             # number of frames that observed it
bool confirmed                  # seen often enough within the confirmation window
bool dynamic                    # class is configured as dynamic (e.g. person): replaced, not accumulated
