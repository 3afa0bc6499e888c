# One future mode of one agent: positions at times header.stamp + (i + 1) * time_step, i = 0..n-1.
float32 probability           # in [0, 1]; the modes of one agent sum to 1
geometry_msgs/Point[] positions  # future box centres in the world frame [m] (z = 0)
# Per-point uncertainty: scale b of a Laplace distribution per axis [m], same length as
# positions, or empty when the model gives none (e.g. the constant-velocity fallback).
geometry_msgs/Vector3[] scales
