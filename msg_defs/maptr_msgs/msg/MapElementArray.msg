# All map elements predicted for one synchronized set of camera images.
# header.stamp = stamp of the input images (the anchor camera); header.frame_id = output frame.

std_msgs/Header header
string model_name         # model file / config name that produced the elements
string[] class_names      # class_id -> name for this model
float32 score_threshold   # lowest per-class threshold applied (0 = none)
MapElement[] elements

# The area the model observed: its perception range (the BEV grid) as a polygon on the ground, in
# header.frame_id (corners of the model's x/y range, counter-clockwise seen from above). Inside it,
# "no element" means none was seen; outside it nothing is known. Empty when unknown.
geometry_msgs/Polygon observed_area
