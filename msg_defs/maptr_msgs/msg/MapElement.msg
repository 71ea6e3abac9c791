# One vectorized map element predicted by the model (or taken from ground truth).

uint8 DIVIDER=0
uint8 PED_CROSSING=1
uint8 BOUNDARY=2
uint8 CENTERLINE=3

uint8 class_id            # one of the constants above
string class_name         # e.g. "divider"; authoritative list in MapElementArray.class_names
float32 score             # sigmoid confidence in [0, 1] (1.0 for ground truth)
geometry_msgs/Point[] points  # metres, in MapElementArray.header.frame_id; 20 for model output
bool closed               # true: polygon, last point connects back to the first (ped crossings)
bool directed             # true: point order is the driving direction (centerlines)
uint32 instance_id        # track id (ground truth: the GT instance, stable across frames); 0 = untracked
uint32 track_hits         # frames the track was detected in (0 = untracked)
uint32 track_age          # frames since the track was born (0 = untracked)
