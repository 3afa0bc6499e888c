"""Bounded reading of the predictor's files and messages (issue 12): map JSON (regular file,
size, depth, lanes / points / string caps), traffic-light bytes, YAML with a safe loader."""
import json
import os
import struct

import pytest

from copad_predictor.bounded_input import (InputCaps, InputRefused, check_lights_cdr,
                                           json_depth, read_map_file)


def write_map(path, lanes=2, points=3, lane_id=None):
    data = {'LANE': {(lane_id if lane_id and i == 0 else str(100 + i)): {
        'centerline': [f'({419000.0 + j:.6f}, {4730000.0 + 4 * i:.6f})' for j in range(points)],
        'is_intersection': False, 'turn_direction': 'NONE', 'has_traffic_control': False,
        'lane_type': 'CITY_DRIVING', 'l_neighbor_id': None, 'r_neighbor_id': None,
        'predecessors': [], 'successors': []} for i in range(lanes)}}
    path.write_text(json.dumps(data))
    return path


def test_valid_map_file_reads(tmp_path):
    m = read_map_file(write_map(tmp_path / 'hdmap1.json'))
    assert m.map_id == 'hdmap1' and len(m.lanes) == 2


def test_non_regular_files_refused_without_reading(tmp_path):
    with pytest.raises(InputRefused, match='^/dev/zero: refused: a character device'):
        read_map_file('/dev/zero')
    fifo = tmp_path / 'map.json'
    os.mkfifo(fifo)
    with pytest.raises(InputRefused, match='a FIFO, not a regular file'):
        read_map_file(fifo)                 # no writer: a blocking open would hang here
    with pytest.raises(InputRefused, match='a directory'):
        read_map_file(tmp_path)
    with pytest.raises(InputRefused, match='cannot open'):
        read_map_file(tmp_path / 'missing.json')


def test_size_depth_and_content_caps(tmp_path):
    big = write_map(tmp_path / 'big.json', lanes=50, points=50)
    with pytest.raises(InputRefused, match='over the 1000 allowed'):
        read_map_file(big, InputCaps(max_map_file_bytes=1000))
    deep = tmp_path / 'deep.json'
    deep.write_text('[' * 100000 + ']' * 100000)
    with pytest.raises(InputRefused, match='JSON nested 100000 deep'):
        read_map_file(deep)
    with pytest.raises(InputRefused, match='51 lanes, at most 50'):
        read_map_file(write_map(tmp_path / 'a.json', lanes=51), InputCaps(max_map_lanes=50))
    with pytest.raises(InputRefused, match='11 centreline points, at most 10'):
        read_map_file(write_map(tmp_path / 'b.json', points=11), InputCaps(max_lane_points=10))
    with pytest.raises(InputRefused, match='40 centreline points, at most 30'):
        read_map_file(write_map(tmp_path / 'c.json', lanes=4, points=10),
                      InputCaps(max_map_points=30))
    with pytest.raises(InputRefused, match='a string of 1048576 bytes, at most 256'):
        read_map_file(write_map(tmp_path / 'd.json', lane_id='x' * (1 << 20)))


def test_json_depth_ignores_brackets_in_strings():
    assert json_depth(b'{"a": [1, {"b": "[[[[{{{{"}]}') == 3
    assert json_depth(b'"\\"[[[["') == 0
    assert json_depth(b'') == 0


def _lights_bytes(n_claimed, lane_id=b'', n_real=0):
    head = b'\x00\x01\x00\x00' + struct.pack('<iI', 1, 0) + struct.pack('<I', 4) + b'map\x00'
    head += struct.pack('<I', n_claimed)
    body = b''
    for _ in range(n_real):
        rec = b'\x00' * ((-(len(head) + len(body) - 4)) % 8) + struct.pack('<4d', 1, 2, 0, 0)
        s = lane_id + b'\x00'
        rec += struct.pack('<I', len(s)) + s + bytes([1, 1, 1])
        rec += b'\x00' * ((-(len(head) + len(body) + len(rec) - 4)) % 4) + struct.pack('<3f', 1, 2, 3)
        body += rec
    return head + body


def test_lights_bytes_checked_before_allocation():
    from copad_msgs_py.errors import MessageConversionError
    caps = InputCaps()
    assert check_lights_cdr(_lights_bytes(2, b'1000', 2), caps) == 2
    with pytest.raises(MessageConversionError, match='lights: claims 4194304 elements, at most'):
        check_lights_cdr(_lights_bytes(1 << 22), caps)
    with pytest.raises(MessageConversionError, match='only .* bytes left'):
        check_lights_cdr(_lights_bytes(1000), caps)
    with pytest.raises(MessageConversionError, match=r'lights\[0\].lane_id: string of 1048576'):
        check_lights_cdr(_lights_bytes(1, b'x' * (1 << 20), 1), caps)


def test_lights_bytes_match_rclpy_serialization():
    from rclpy.serialization import serialize_message

    from copad_msgs.msg import TrafficLight, TrafficLightArray
    msg = TrafficLightArray(lights=[TrafficLight(lane_id='12345', colors=[1, 2, 3]),
                                    TrafficLight(lane_id='', colors=[0, 0, 0])])
    assert check_lights_cdr(serialize_message(msg), InputCaps()) == 2


def test_config_yaml_uses_a_safe_loader(tmp_path):
    """A YAML file with a Python-object tag is refused, nothing runs (already safe_load; kept
    as a guard)."""
    import yaml

    from copad_predictor.config import CoPADConfig
    marker = tmp_path / 'pwned'
    p = tmp_path / 'evil.yaml'
    p.write_text(f'hidden_dim: !!python/object/apply:os.system ["touch {marker}"]\n')
    with pytest.raises(yaml.YAMLError):
        CoPADConfig.load_yaml(p)
    assert not marker.exists()


def test_decode_lane_map_equals_rclpy_and_convert():
    import numpy as np
    from geometry_msgs.msg import Point
    from rclpy.serialization import serialize_message

    from copad_msgs.msg import LaneMap, LaneSegment
    from copad_msgs_py.convert import lane_map_to_lanes
    from copad_msgs_py.errors import MessageConversionError
    from copad_predictor.bounded_input import decode_lane_map
    lanes = [LaneSegment(id=f'{100 + i}', centerline=[Point(x=1.5 * j, y=-2.0 * i)
                                                      for j in range(3 + i)],
                         is_intersection=bool(i % 2), turn_direction=i % 4,
                         has_traffic_control=i == 1, lane_type='CITY_DRIVING',
                         predecessors=[str(i)] * i, successors=['7', '8'][:i],
                         left_neighbor_id='x' if i else '', right_neighbor_id='')
             for i in range(4)]
    msg = LaneMap(map_id='hdmap9', lanes=lanes)
    map_id, got = decode_lane_map(serialize_message(msg), InputCaps())
    want = lane_map_to_lanes(msg)
    assert map_id == 'hdmap9' and len(got) == len(want) == 4
    for a, b in zip(got, want):
        np.testing.assert_array_equal(a.centerline, b.centerline)
        assert {k: v for k, v in vars(a).items() if k != 'centerline'} == \
            {k: v for k, v in vars(b).items() if k != 'centerline'}
    bad = LaneMap(lanes=[LaneSegment(id='1', turn_direction=99)])
    with pytest.raises(MessageConversionError, match='turn_direction'):
        decode_lane_map(serialize_message(bad), InputCaps())
    with pytest.raises(MessageConversionError, match=r'lanes\[0\].centerline.*at most 2'):
        decode_lane_map(serialize_message(msg), InputCaps(max_lane_points=2))
