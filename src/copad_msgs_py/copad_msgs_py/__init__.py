"""Helpers for the copad_msgs interfaces.

- :mod:`copad_msgs_py.codes`: the message constants as Python names and the mapping to the
  DAIR-V2X-Seq strings (``'VEHICLE'`` <-> ``Track.TYPE_VEHICLE``...).
- :mod:`copad_msgs_py.arrays`: the numpy form of a TrackArray (struct of arrays), ROS-free.
- :mod:`copad_msgs_py.convert`: vectorised conversions message <-> numpy that work with both the
  rclpy message classes and the rosbags typestore classes (same field names, one implementation).
- :mod:`copad_msgs_py.typestore`: the rosbags typestore with the *same* ``.msg`` files registered.
"""
from copad_msgs_py.arrays import PredictionArrays, TrackArrays  # noqa: F401
from copad_msgs_py.errors import MessageConversionError  # noqa: F401
