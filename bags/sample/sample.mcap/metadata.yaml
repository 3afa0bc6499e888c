rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data:
    copad_bag.id_mapping: 'decimal ids < 2**63 as integers; other ids: blake2b-64
      with the top bit set (copad_msgs_py.dataset.track_id_to_uint64)'
    copad_bag.infra_latency_ns: '100000000'
    copad_bag.scenes: '[{"scene_id": "10000", "split": "val", "intersect_id": "sim-4way#101-1_po",
      "map_id": "hdmap101", "stamp_start_ns": 1646000060100000000, "stamp_end_ns":
      1646000070100000000, "bag_start_ns": 1646000060100000000, "bag_end_ns": 1646000070100000000,
      "bag_minus_stamp_ns": 0, "has_ground_truth": true}, {"scene_id": "10001", "split":
      "val", "intersect_id": "sim-tee#102-1_po", "map_id": "hdmap102", "stamp_start_ns":
      1646003660100000000, "stamp_end_ns": 1646003670100000000, "bag_start_ns": 1646000070600000000,
      "bag_end_ns": 1646000080600000000, "bag_minus_stamp_ns": -3589500000000, "has_ground_truth":
      true}, {"scene_id": "10002", "split": "val", "intersect_id": "sim-skewed#103-1_po",
      "map_id": "hdmap103", "stamp_start_ns": 1646007260100000000, "stamp_end_ns":
      1646007270100000000, "bag_start_ns": 1646000081100000000, "bag_end_ns": 1646000091100000000,
      "bag_minus_stamp_ns": -7179000000000, "has_ground_truth": true}]'
    copad_bag.source: V2X-Seq-TFD/val
  duration:
    nanoseconds: 31000000000
  files:
  - duration:
      nanoseconds: 31000000000
    message_count: 1506
    path: sample.mcap.mcap
    starting_time:
      nanoseconds_since_epoch: 1646000060100000000
  message_count: 1506
  relative_file_paths:
  - sample.mcap.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 1646000060100000000
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 303
    topic_metadata:
      name: /clock
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 0
          sec: 0
        depth: 100
        durability: volatile
        history: keep_last
        lifespan:
          nsec: 0
          sec: 0
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 0
          sec: 0
        reliability: reliable
      serialization_format: cdr
      type: rosgraph_msgs/msg/Clock
      type_description_hash: 
        RIHS01_692f7a66e93a3c83e71765d033b60349ba68023a8c689a79e48078bcb5c58564
  - message_count: 3
    topic_metadata:
      name: /v2x/map
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 0
          sec: 0
        depth: 1
        durability: transient_local
        history: keep_last
        lifespan:
          nsec: 0
          sec: 0
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 0
          sec: 0
        reliability: reliable
      serialization_format: cdr
      type: copad_msgs/msg/LaneMap
      type_description_hash: 
        RIHS01_f434d53e0b15f152f45922c40ebb6854a4d9318c49dcdaf9b049d9890796b483
  - message_count: 300
    topic_metadata:
      name: /v2x/traffic_lights
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 0
          sec: 0
        depth: 100
        durability: volatile
        history: keep_last
        lifespan:
          nsec: 0
          sec: 0
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 0
          sec: 0
        reliability: reliable
      serialization_format: cdr
      type: copad_msgs/msg/TrafficLightArray
      type_description_hash: 
        RIHS01_50b61c11658a4badaec3a6e0f3c0367fa6eeede7c75efae9609ad667a24e7920
  - message_count: 300
    topic_metadata:
      name: /v2x/vehicle/tracks
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 0
          sec: 0
        depth: 100
        durability: volatile
        history: keep_last
        lifespan:
          nsec: 0
          sec: 0
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 0
          sec: 0
        reliability: reliable
      serialization_format: cdr
      type: copad_msgs/msg/TrackArray
      type_description_hash: 
        RIHS01_33ff6712a5f2c60f385e2b3f9b24c931744dc4160e008e84441bdc72aee4d487
  - message_count: 300
    topic_metadata:
      name: /v2x/infrastructure/tracks
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 0
          sec: 0
        depth: 100
        durability: volatile
        history: keep_last
        lifespan:
          nsec: 0
          sec: 0
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 0
          sec: 0
        reliability: reliable
      serialization_format: cdr
      type: copad_msgs/msg/TrackArray
      type_description_hash: 
        RIHS01_33ff6712a5f2c60f385e2b3f9b24c931744dc4160e008e84441bdc72aee4d487
  - message_count: 300
    topic_metadata:
      name: /v2x/ground_truth/tracks
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 0
          sec: 0
        depth: 100
        durability: volatile
        history: keep_last
        lifespan:
          nsec: 0
          sec: 0
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 0
          sec: 0
        reliability: reliable
      serialization_format: cdr
      type: copad_msgs/msg/TrackArray
      type_description_hash: 
        RIHS01_33ff6712a5f2c60f385e2b3f9b24c931744dc4160e008e84441bdc72aee4d487
  version: 9
