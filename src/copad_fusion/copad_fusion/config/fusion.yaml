# copad_fusion parameters (ROS 2 params file). Generated from copad_fusion.config.FusionConfig defaults;
# see src/copad_fusion/README.md for the meaning of each name.
# QoS of a topic, for peers that publish with other QoS (README "Connecting a stack with
# other QoS"; resolved topic names), e.g. a best-effort tracker and a volatile map:
#     qos_overrides:
#       /v2x/vehicle/tracks: {subscription: {reliability: best_effort}}
#       /v2x/map: {subscription: {durability: volatile}}
# Autoware's tracker as an input (README "Beside Autoware"; node parameters, off by default):
#     vehicle_input_type: copad    # copad (copad_msgs/TrackArray) | autoware (autoware_perception_msgs/TrackedObjects)
#     roadside_input_type: copad   # the same for v2x/infrastructure/tracks
#     autoware_min_existence_probability: 0.0   # TrackedObjects below it are dropped, in [0, 1]
copad_fusion:
  ros__parameters:
    gate.max_distance: 4.0
    gate.max_mahalanobis: 3.5
    gate.max_heading_diff: 1.5707963267948966
    gate.heading_min_speed: 1.0
    cost.metric: mahalanobis
    cost.heading_weight: 0.5
    cost.infeasible: 1000000.0
    noise.vehicle.position_std: 0.3
    noise.vehicle.velocity_std: 0.5
    noise.vehicle.use_velocity: true
    noise.roadside.position_std: 0.6
    noise.roadside.velocity_std: 1.5
    noise.roadside.use_velocity: true
    noise.process_accel_std: 4.0
    noise.initial_velocity_std: 5.0
    offline.history_steps: 50
    offline.anchor_mode: scene
    offline.include_future: true
    offline.stitch: true
    offline.roadside_id_prefix: inf-
    offline.smooth: true
    offline.filter_unmatched: false
    online.max_roadside_age: 0.5
    online.keep_gate_factor: 1.5
    online.max_coast: 2.0
    online.partner_hold: 0.5
    online.vehicle_silent_after: 0.5
    online.roadside_silent_after: 1.0
    online.backward_tolerance: 0.001
    online.min_speed_for_unflip: 1.0
    online.validate_inputs: true
    online.temporal_filter: false
    plausibility.unknown.max_speed: 70.0
    plausibility.unknown.max_accel: 20.0
    plausibility.unknown.max_length: 30.0
    plausibility.unknown.max_width: 6.0
    plausibility.unknown.max_height: 6.0
    plausibility.unknown.default_length: 4.5
    plausibility.unknown.default_width: 1.9
    plausibility.unknown.default_height: 1.6
    plausibility.vehicle.max_speed: 70.0
    plausibility.vehicle.max_accel: 15.0
    plausibility.vehicle.max_length: 30.0
    plausibility.vehicle.max_width: 6.0
    plausibility.vehicle.max_height: 6.0
    plausibility.vehicle.default_length: 4.5
    plausibility.vehicle.default_width: 1.9
    plausibility.vehicle.default_height: 1.6
    plausibility.bicycle.max_speed: 20.0
    plausibility.bicycle.max_accel: 8.0
    plausibility.bicycle.max_length: 4.0
    plausibility.bicycle.max_width: 2.5
    plausibility.bicycle.max_height: 3.0
    plausibility.bicycle.default_length: 1.8
    plausibility.bicycle.default_width: 0.7
    plausibility.bicycle.default_height: 1.6
    plausibility.pedestrian.max_speed: 8.0
    plausibility.pedestrian.max_accel: 6.0
    plausibility.pedestrian.max_length: 2.5
    plausibility.pedestrian.max_width: 2.5
    plausibility.pedestrian.max_height: 2.5
    plausibility.pedestrian.default_length: 0.6
    plausibility.pedestrian.default_width: 0.6
    plausibility.pedestrian.default_height: 1.7
    plausibility.unknown_unmovable.max_speed: 5.0
    plausibility.unknown_unmovable.max_accel: 10.0
    plausibility.unknown_unmovable.max_length: 30.0
    plausibility.unknown_unmovable.max_width: 10.0
    plausibility.unknown_unmovable.max_height: 10.0
    plausibility.unknown_unmovable.default_length: 0.5
    plausibility.unknown_unmovable.default_width: 0.5
    plausibility.unknown_unmovable.default_height: 1.0
    plausibility.teleport_margin: 3.0
    plausibility.velocity_margin: 3.0
    plausibility.max_compare_dt: 1.0
    plausibility.map_margin: 50.0
    plausibility.check_roadside: true
    plausibility.check_vehicle: false
    caps.max_tracks_per_frame: 512
    caps.max_fused_tracks: 1024
    caps.max_coasting_tracks: 1024
    caps.max_abs_position: 100000000.0
    caps.max_abs_velocity: 300.0
    caps.max_variance: 1000000.0
    caps.max_message_tracks: 65536
    caps.max_map_lanes: 100000
    caps.max_lane_points: 10000
    caps.max_map_points: 2000000
    caps.max_string_length: 256
