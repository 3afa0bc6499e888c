# Parameters of the copad_predictor node (ros2 run copad_predictor copad-predictor-node
#   --ros-args --params-file <this file>). Every name is declared with a descriptor in node.py.
copad_predictor:
  ros__parameters:
    checkpoint: ""            # "" = the shipped checkpoint; "none" = constant velocity only
    device: cpu               # cpu | cuda
    num_threads: 2            # torch intra-op threads
    map_file: ""              # hdmap<N>.json to load instead of waiting for /v2x/map
    frame_id: map             # world frame expected on input and used on output
    min_history_steps: 2      # agents with fewer valid steps are not predicted
    drop_after_s: 2.0         # forget agents unseen for this long
    max_agents: 256           # history capacity and per-frame cap (extra tracks dropped, counted)
    predict_rate_hz: 0.0      # 0 = predict every fused frame; > 0 = at most this rate
    publish_markers: true
    marker_rate_hz: 2.0        # markers at most this often (visualisation only)
    marker_line_width: 0.3
    max_future_stamp_s: 5.0   # a frame this far ahead is dropped unless the next one confirms the jump
    diagnostics_period_s: 1.0
