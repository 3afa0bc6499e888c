# Forecasts of all agents of one fused frame.
# header.stamp: the time of the last observed state (the stamp of the fused TrackArray that was
# predicted); header.frame_id: the world frame of all positions.
std_msgs/Header header
builtin_interfaces/Duration time_step   # spacing of the future points (0.1 s for CoPAD)
string model                  # which model produced it, e.g. "copad:<checkpoint>" or "constant_velocity"
AgentPrediction[] agents
