# One lane derived from the map elements (or taken from ground truth), in LaneArray.header.frame_id.

# border kinds
uint8 KIND_UNKNOWN=0          # no border found on that side
uint8 KIND_DIVIDER=1          # a painted divider whose paint style is not known
uint8 KIND_DIVIDER_DASHED=2
uint8 KIND_DIVIDER_SOLID=3
uint8 KIND_DIVIDER_DOUBLE=4
uint8 KIND_BOUNDARY=5         # road boundary (kerb)

# lane change across a border
uint8 CHANGE_UNKNOWN=0
uint8 CHANGE_ALLOWED=1        # dashed divider
uint8 CHANGE_FORBIDDEN=2      # solid or double divider, road boundary

uint32 id                     # > 0; stable across frames where the elements carry track ids
bool directed                 # true: the point order is the driving direction (centerline models, GT)
geometry_msgs/Point[] centerline   # metres; left / right refer to this point order
geometry_msgs/Point[] left_border  # same order; empty where no border was found
geometry_msgs/Point[] right_border
float32 width                 # median distance between the borders [m]; 0 where one is missing
uint8 left_kind               # KIND_*
uint8 right_kind
float32 confidence            # [0, 1]: the borders' (or the centerline's) score; 1 for ground truth
uint32 left_neighbor_id       # the lane across the left border, 0 = none
uint32 right_neighbor_id
uint8 left_change             # CHANGE_* across the left border
uint8 right_change
uint32[] successor_ids        # lane graph: lanes this one leads to
uint32[] predecessor_ids      # lanes leading to this one
