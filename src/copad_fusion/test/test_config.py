"""Configuration: defaults, dict / ROS 2 params / YAML round trips, errors."""
import pytest

from copad_fusion.config import DEFAULT_YAML, FusionConfig


def test_shipped_yaml_equals_the_defaults():
    assert DEFAULT_YAML.is_file()
    assert FusionConfig.from_yaml(DEFAULT_YAML) == FusionConfig()
    # the shipped file is what to_yaml writes (regenerate it when a default changes)
    assert DEFAULT_YAML.read_text(encoding='utf-8') == FusionConfig().to_yaml()


def test_dict_and_ros_params_round_trip():
    cfg = FusionConfig.from_dict({'gate': {'max_distance': 2.5}, 'noise': {'roadside': {'position_std': 1}}})
    assert cfg.gate.max_distance == 2.5
    assert isinstance(cfg.noise.roadside.position_std, float)       # int accepted for a float
    assert FusionConfig.from_dict(cfg.to_dict()) == cfg
    flat = cfg.to_ros_params()
    assert flat['gate.max_distance'] == 2.5 and flat['noise.roadside.position_std'] == 1.0
    assert FusionConfig.from_ros_params(flat) == cfg
    # partial and prefixed names, as rclpy may list them
    c2 = FusionConfig.from_ros_params({'copad_fusion.online.max_roadside_age': 0.2})
    assert c2.online.max_roadside_age == 0.2 and c2.gate == FusionConfig().gate


def test_plain_nested_yaml(tmp_path):
    p = tmp_path / 'c.yaml'
    p.write_text('cost:\n  metric: euclidean\ncaps:\n  max_tracks_per_frame: 64\n')
    cfg = FusionConfig.from_yaml(p)
    assert cfg.cost.metric == 'euclidean' and cfg.caps.max_tracks_per_frame == 64


@pytest.mark.parametrize('data, exc', [
    ({'gate': {'max_distanse': 1.0}}, KeyError),
    ({'nope': 1}, KeyError),
    ({'gate': {'max_distance': 'far'}}, TypeError),
    ({'online': {'validate_inputs': 1}}, TypeError),
    ({'caps': {'max_tracks_per_frame': 1.5}}, TypeError),
    ({'cost': {'metric': 'manhattan'}}, ValueError),
    ({'offline': {'anchor_mode': 'middle'}}, ValueError),
    ({'online': {'keep_gate_factor': 0.5}}, ValueError),
    ({'gate': 3}, TypeError),
])
def test_bad_values_raise(data, exc):
    with pytest.raises(exc):
        FusionConfig.from_dict(data)


def test_class_limits_lookup():
    p = FusionConfig().plausibility
    assert p.limits('PEDESTRIAN').max_speed < p.limits('VEHICLE').max_speed
    assert p.limits('UNKNOWN_UNMOVABLE') is p.unknown_unmovable
