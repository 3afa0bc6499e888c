"""RViz markers of a forecast, serialized straight from numpy (ROS-free).

One ``visualization_msgs/Marker`` LINE_STRIP per agent and mode (namespace
:data:`NAMESPACE`, id = agent index x K + mode rank), opacity growing with the mode's
probability, after a DELETEALL that removes the previous frame's strips. At 64 agents that is
384 markers of 50 points: built as rclpy ``Marker``/``Point`` objects and serialized by rclpy it
cost ~100 ms of the node's executor thread per drawing (py-spy on the running node, 64 agents),
holding the GIL that the inference thread needs. Here the same bytes are written with
:class:`~copad_msgs_py.cdr.CdrWriter` (``test_markers.py`` checks them against rclpy's own
serialisation of the message built field by field).
"""
from __future__ import annotations

import numpy as np

from copad_msgs_py.arrays import PredictionArrays
from copad_msgs_py.cdr import CdrWriter, as_bytes, points_bytes, repeat_record

NAMESPACE = 'copad_predictions'
LINE_STRIP, ADD, DELETEALL = 4, 0, 3          # visualization_msgs/Marker constants
COLOR_RGB = (0.1, 0.4, 1.0)
#: Opacity of a mode of probability p: MIN_ALPHA + (1 - MIN_ALPHA) * p.
MIN_ALPHA = 0.15


def mode_alpha(probability: np.ndarray) -> np.ndarray:
    return (MIN_ALPHA + (1.0 - MIN_ALPHA) * np.asarray(probability, np.float64)).astype(np.float32)


def _marker(w: CdrWriter, stamp_ns: int, frame_id: str, ns: str, marker_id: int, kind: int,
            action: int, line_width: float, rgba: tuple, xy: np.ndarray) -> dict:
    """One visualization_msgs/Marker (Jazzy field order), identity pose, no texture or mesh.
    Returns where its variable fields landed: {'start', 'id', 'alpha', 'points'}, as
    offsets in ``w``'s stream."""
    w.align(4)
    at = {'start': w.pos}
    w.time(stamp_ns)                          # header
    w.string(frame_id)
    w.string(ns)
    w.align(4)
    at['id'] = w.pos
    w.i32(marker_id)
    w.i32(kind)
    w.i32(action)
    w.f64s(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)  # pose: position, orientation (x, y, z, w)
    w.f64s(line_width, 0.0, 0.0)              # scale
    w.f32s(*rgba[:3])                         # color
    at['alpha'] = w.pos
    w.f32s(rgba[3])
    w.time(0)                                 # lifetime: forever (the next DELETEALL clears)
    w.u8(0)                                   # frame_locked
    at['points'] = w.points(xy)               # points
    w.u32(0)                                  # colors
    w.string('')                              # texture_resource
    w.time(0)                                 # texture: sensor_msgs/CompressedImage
    w.string('')
    w.string('')
    w.u32(0)
    w.u32(0)                                  # uv_coordinates
    w.string('')                              # text
    w.string('')                              # mesh_resource
    w.string('')                              # mesh_file: filename, data
    w.u32(0)
    w.u8(0)                                   # mesh_use_embedded_materials
    return at


_NO_POINTS = np.zeros((0, 2))


def encode_prediction_markers(p: PredictionArrays, line_width: float) -> bytes:
    """PredictionArrays -> serialized visualization_msgs/msg/MarkerArray (CDR bytes).

    The strips all have the same strings and point count, and each holds an 8-byte aligned
    field (the pose), so from the second strip on every strip starts at the same offset modulo
    8 and has the same bytes but for its id, opacity and points: strips 0 and 1 are written
    field by field, the others are copies of strip 1 with those three fields filled in by numpy
    (:func:`~copad_msgs_py.cdr.repeat_record`; ~0.6 ms instead of ~10 ms of Python, and ~110 ms
    as rclpy objects, per drawing at 64 agents)."""
    n, k = p.probability.shape[:2] if len(p) else (0, 0)
    m = n * k
    w = CdrWriter()
    w.u32(1 + m)
    _marker(w, 0, p.frame_id, '', 0, 0, DELETEALL, 0.0, (0.0, 0.0, 0.0, 0.0), _NO_POINTS)
    if m == 0:
        return w.bytes()
    alpha = mode_alpha(p.probability).reshape(m)
    pos = np.asarray(p.positions, np.float64).reshape(m, -1, 2)
    ats = [_marker(w, p.stamp_ns, p.frame_id, NAMESPACE, j, LINE_STRIP, ADD, float(line_width),
                   (*COLOR_RGB, float(alpha[j])), pos[j]) for j in range(min(m, 2))]
    if m <= 2:
        return w.bytes()
    # Strip 1 starts at the offset (mod 8) every later strip starts at (the pose fixes the
    # layout after it), so strips 2.. are its copies (repeat_record checks the period).
    at, rest = ats[1], slice(2, m)
    return repeat_record(w, at['start'], 4, [
        (at['id'], as_bytes(np.arange(2, m), '<i4')),
        (at['alpha'], as_bytes(alpha[rest], '<f4')),
        (at['points'], points_bytes(pos[rest]))])
