"""The predictor's RViz markers, written from numpy, decode (rclpy) to exactly the MarkerArray
built field by field, and have the length of rclpy's own serialisation of it (rclpy leaves its
padding bytes uninitialised, so bytes are compared through the decoder)."""
import numpy as np
import pytest
from geometry_msgs.msg import Point
from rclpy.serialization import deserialize_message, serialize_message
from visualization_msgs.msg import Marker, MarkerArray

from copad_msgs_py import convert
from copad_msgs_py.arrays import PredictionArrays
from copad_predictor.markers import COLOR_RGB, NAMESPACE, encode_prediction_markers, mode_alpha


def forecast(n, k=6, t=50, seed=0, frame_id='map'):
    rng = np.random.default_rng(seed)
    return PredictionArrays(
        stamp_ns=1_646_000_061_800_000_000 + seed, frame_id=frame_id, time_step_ns=100_000_000,
        model='copad:x', track_id=np.arange(n, dtype=np.uint64), type=np.zeros(n, np.uint8),
        sub_type=np.zeros(n, np.uint8), probability=rng.dirichlet(np.ones(k), n).astype(np.float32),
        positions=rng.normal(419000.0, 50.0, (n, k, t, 2)), scales=None)


def reference(p, line_width):
    """The message built the slow way (what the node did before the encoder)."""
    out = MarkerArray()
    clear = Marker(action=Marker.DELETEALL)
    clear.header.frame_id = p.frame_id
    out.markers.append(clear)
    stamp = convert.rclpy_factory().time(p.stamp_ns)
    alpha = mode_alpha(p.probability) if len(p) else None
    for i in range(len(p)):
        for k in range(p.positions.shape[1]):
            m = Marker(type=Marker.LINE_STRIP, action=Marker.ADD, ns=NAMESPACE,
                       id=i * p.positions.shape[1] + k)
            m.header.frame_id, m.header.stamp = p.frame_id, stamp
            m.scale.x = float(line_width)
            m.pose.orientation.w = 1.0
            m.color.r, m.color.g, m.color.b = COLOR_RGB
            m.color.a = float(alpha[i, k])
            m.points = [Point(x=float(x), y=float(y)) for x, y in p.positions[i, k].tolist()]
            out.markers.append(m)
    return out


# Strips 2.. are copies of strip 1 (encode_prediction_markers): 0, 1, 2 and many strips, and
# frame ids of every length mod 8, so every alignment the copies can meet is decoded.
@pytest.mark.parametrize('n,k,t,frame_id', [
    (3, 6, 50, 'map'), (0, 6, 50, 'map'), (1, 6, 50, 'odom'), (2, 3, 7, 'a_longer_frame_id'),
    (1, 1, 50, 'm'), (1, 2, 5, 'ab'), (5, 6, 50, 'abcde'), (4, 6, 1, 'abcdefg'),
    (3, 2, 3, 'abcdef'), (2, 5, 4, 'abcdefgh')])
def test_markers_decode_to_the_message_built_field_by_field(n, k, t, frame_id):
    p = forecast(n, k, t, seed=n + t, frame_id=frame_id)
    raw = encode_prediction_markers(p, 0.3)
    slow = serialize_message(reference(p, 0.3))
    assert len(raw) == len(slow)
    back = deserialize_message(raw, MarkerArray)
    assert back == deserialize_message(slow, MarkerArray)     # float32 fields as rclpy rounds them
    assert len(back.markers) == 1 + n * k
    assert back.markers[0].action == Marker.DELETEALL
    if n:
        last = back.markers[-1]
        assert (last.ns, last.id, last.type) == (NAMESPACE, n * k - 1, Marker.LINE_STRIP)
        np.testing.assert_array_equal([[q.x, q.y] for q in last.points], p.positions[-1, -1])
