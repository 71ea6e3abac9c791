# The lanes derived from one set of map elements.
# header.stamp = stamp of the input images (as MapElementArray); header.frame_id = output frame.

std_msgs/Header header
string model_name             # model file / config name that produced the elements
Lane[] lanes
