# The HD map around one intersection. Published latched (reliable + transient local, depth 1).
# header.frame_id: the world frame; header.stamp: when the map was loaded.
std_msgs/Header header
string map_id                 # e.g. "hdmap4" (the map file the lanes came from)
LaneSegment[] lanes
