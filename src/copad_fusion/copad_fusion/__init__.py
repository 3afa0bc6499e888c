"""Vehicle/roadside track fusion (Hungarian matching + Kalman filter): ROS-free core, offline tools and the copad_fusion node."""
