"""copad-bag: DAIR-V2X-Seq scenes to rosbag2 (mcap/sqlite3), replay onto topics with /clock, record.

Modules (see bags/README.md for the contract of topics, QoS and times):

- :mod:`copad_bag.convert` - ``convert_dataset(dataset_dir, out, ...)``: scenes -> one bag
  (ROS-free).
- :mod:`copad_bag.reader` - ``Bag``, ``read_track_arrays``, ``track_table``, ``read_predictions``,
  ``read_lane_maps``, ``read_traffic_lights`` (ROS-free).
- :mod:`copad_bag.player` - ``Player`` / ``play``: serialized replay with rclpy on schedule.
- :mod:`copad_bag.recorder` - ``Recorder`` / ``record``: raw subscriptions -> bag.
- :mod:`copad_bag.bagio` - atomic bag writing (temporary name, rename when complete), ``BagError``.
- :mod:`copad_bag.topics` - topic names, types, QoS and their rclpy translation.
- :mod:`copad_bag.bench` - figures for ``make bench``.
- :mod:`copad_bag.cli` - the ``copad-bag`` command.
"""
