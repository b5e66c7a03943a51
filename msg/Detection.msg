# One segmented instance in one colour image.
int32 track_id                  # ByteTrack ID, unique for the detection node's life; -1 if untracked
int32 class_id                  # class index of the model (COCO: 0 = person ... 79 = toothbrush)
string label                    # class name, e.g. "chair"
float32 score                   # detection confidence, 0..1
sensor_msgs/RegionOfInterest box  # bounding box in pixels of the colour image (x_offset, y_offset, width, height)
sensor_msgs/Image mask          # mono8, box.height x box.width, 0 = background, 255 = instance; pixel (0,0) is (box.x_offset, box.y_offset)
