# One lane of the HD map (a DAIR-V2X-Seq `LANE` entry), centreline in the world frame.
uint8 TURN_NONE = 0
uint8 TURN_LEFT = 1
uint8 TURN_RIGHT = 2
uint8 TURN_UTURN = 3

string id                     # lane id as in the map file
geometry_msgs/Point[] centerline  # ordered centreline points [m] (z = 0)
bool is_intersection          # lane lies inside a junction
uint8 turn_direction          # TURN_*
bool has_traffic_control      # governed by a traffic light / sign
string lane_type              # as in the map file (e.g. "CITY_DRIVING")
string[] predecessors         # ids of lanes leading into this one
string[] successors           # ids of lanes this one leads into
string left_neighbor_id       # "" when none
string right_neighbor_id      # "" when none
