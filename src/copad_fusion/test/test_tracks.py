"""TrackBatch and string <-> copad_msgs code conversion."""
import numpy as np

from copad_dataset.scene import OBJECT_TYPES, SUB_TYPES
from copad_fusion.synthetic import make_view
from copad_fusion.tracks import (TAG_AGENT, TAG_AV, TAG_TARGET_AGENT, TrackBatch, batches_from_view,
                                 decode_sub_types, decode_tags, decode_types, encode_sub_types,
                                 encode_tags, encode_types, numeric_ids)


def test_type_codes_follow_the_message_order():
    codes = encode_types(np.array(OBJECT_TYPES))
    assert codes.tolist() == list(range(len(OBJECT_TYPES))) and codes.dtype == np.uint8
    assert decode_types(codes).tolist() == list(OBJECT_TYPES)
    assert encode_types(np.array(['vehicle', 'SPACESHIP'])).tolist() == [1, 0]
    sc = encode_sub_types(np.array(SUB_TYPES))
    assert decode_sub_types(sc).tolist() == list(SUB_TYPES)


def test_tags_round_trip():
    tags = np.array(['AV', 'TARGET_AGENT', 'AGENT_3', 'OTHERS', 'weird'])
    code, idx = encode_tags(tags)
    assert code.tolist() == [TAG_AV, TAG_TARGET_AGENT, TAG_AGENT, 0, 0]
    assert idx.tolist() == [0, 0, 3, 0, 0]
    assert decode_tags(code, idx).tolist() == ['AV', 'TARGET_AGENT', 'AGENT_3', 'OTHERS', 'OTHERS']


def test_numeric_ids():
    assert numeric_ids(np.array(['12', '7'])).tolist() == [12, 7]
    assert numeric_ids(np.array(['b', 'a', 'b'])).tolist() == [1, 0, 1]


def test_build_take_concatenate():
    b = TrackBatch.build([1, 2], [[0.0, 1.0], [2.0, 3.0]])
    assert b.position.shape == (2, 3) and b.covariance.shape == (2, 4, 4)
    c = TrackBatch.concatenate([b, b.take([1])])
    assert c.ids.tolist() == [1, 2, 2] and len(c) == 3


def test_batches_from_view_groups_rows_by_step():
    v = make_view(['5', '6', '5'], [0, 0, 2], [[0, 0], [1, 1], [2, 2]], t0=100.0, tag='AV')
    ts = 100.0 + 0.1 * np.arange(3)
    bs = batches_from_view(v, ts)
    assert [len(b) for b in bs] == [2, 0, 1]
    assert bs[0].ids.tolist() == [5, 6] and bs[2].ids.tolist() == [5]
    assert bs[2].tag.tolist() == [TAG_AV]
