# All tracks of one source at one observation time.
# header.stamp: the time the objects were observed (not the time of sending or receiving).
# header.frame_id: the world frame all positions are in (default "map").
std_msgs/Header header
Track[] tracks
