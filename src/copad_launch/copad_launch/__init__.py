"""copad-launch: starts the CoPAD nodes as supervised child processes (ROS launch file included)."""
