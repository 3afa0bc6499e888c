"""Input sanitising: every bad input is dropped or repaired and counted."""
import numpy as np
import pytest

from copad_dataset.scene import HDMap, LaneSegmentData
from copad_fusion.config import FusionConfig
from copad_fusion.tracks import TYPE_PEDESTRIAN, TrackBatch
from copad_fusion.validation import map_bounds, sanitize


def B(n=3, **kw):
    pos = np.stack([np.arange(n) * 10.0, np.zeros(n)], axis=1)
    return TrackBatch.build(np.arange(1, n + 1), pos, **kw)


def test_clean_batch_is_returned_unchanged():
    b = B()
    out, rep = sanitize(b)
    assert rep.ok and rep.n_in == rep.n_out == 3
    assert out.position is b.position                     # no copy on the fast path


def test_empty_batch():
    out, rep = sanitize(TrackBatch())
    assert len(out) == 0 and rep.ok


def test_nonfinite_position_dropped_and_z_repaired():
    b = B()
    b.position[0, 1] = np.nan
    b.position[1, 2] = np.inf
    out, rep = sanitize(b)
    assert rep.dropped['nonfinite_position'] == 1
    assert rep.repaired['nonfinite_z'] == 1
    assert out.ids.tolist() == [2, 3] and out.position[0, 2] == 0.0
    assert np.isnan(b.position[0, 1]) and np.isinf(b.position[1, 2])   # input untouched


def test_nonfinite_velocity_and_heading_repaired():
    b = B(velocity=[[3.0, 4.0]] * 3)
    b.velocity[0] = np.nan
    b.heading[1] = np.inf
    b.heading[2] = 7.0                                    # finite but not wrapped
    out, rep = sanitize(b)
    assert rep.repaired['nonfinite_velocity'] == 1 and rep.repaired['nonfinite_heading'] == 1
    assert out.velocity[0].tolist() == [0.0, 0.0]
    assert out.covariance[0, 2, 2] >= 1e3                 # velocity now "unknown"
    assert out.heading[1] == pytest.approx(np.arctan2(4.0, 3.0))
    assert out.heading[2] == pytest.approx(7.0 - 2 * np.pi)


def test_bad_sizes_repaired_to_class_default():
    b = B(size=[[4.5, 1.9, 1.6]] * 3)
    b.size[0, 0] = -1.0
    b.size[1, 1] = np.nan
    b.size[2, 0] = 500.0                                   # absurd length
    out, rep = sanitize(b)
    assert rep.repaired['bad_size'] == 3
    d = FusionConfig().plausibility.vehicle
    np.testing.assert_allclose(out.size, [[d.default_length, d.default_width, d.default_height]] * 3)


def test_bad_codes_repaired():
    b = B()
    b.obj_type[0] = 42
    b.sub_type[1] = 99
    b.tag[2] = 9
    out, rep = sanitize(b)
    assert rep.repaired['bad_type'] == 1 and rep.repaired['bad_sub_type'] == 1
    assert rep.repaired['bad_tag'] == 1
    assert out.obj_type[0] == 0 and out.sub_type[1] == 0 and out.tag[2] == 0


def test_bad_covariance_becomes_unknown():
    b = B()
    good = np.diag([0.1, 0.1, 0.2, 0.2])
    b.covariance[:] = good
    b.covariance[0, 0, 0] = -1.0                           # negative variance
    b.covariance[1, 0, 1] = 5.0                            # |cov| > sqrt(var var), asymmetric
    out, rep = sanitize(b)
    assert rep.repaired['bad_covariance'] == 2
    assert not out.covariance[0].any() and not out.covariance[1].any()
    np.testing.assert_array_equal(out.covariance[2], good)


def test_duplicate_ids_keep_the_first():
    b = TrackBatch.build([5, 6, 5, 5], np.zeros((4, 2)))
    b.position[:, 0] = [1, 2, 3, 4]
    out, rep = sanitize(b)
    assert rep.dropped['duplicate_id'] == 2
    assert out.ids.tolist() == [5, 6] and out.position[:, 0].tolist() == [1, 2]


def test_cap_truncates_and_reports():
    cfg = FusionConfig()
    cfg.caps.max_tracks_per_frame = 4
    out, rep = sanitize(B(10), config=cfg)
    assert len(out) == 4 and rep.dropped['truncated'] == 6
    assert out.ids.tolist() == [1, 2, 3, 4]


def test_untrusted_roadside_overspeed_and_trusted_vehicle():
    b = B(velocity=[[100.0, 0.0], [1.0, 0.0], [0.0, 0.0]], obj_type=[1, 1, TYPE_PEDESTRIAN],
          size=[[4.5, 1.9, 1.6], [4.5, 1.9, 1.6], [0.6, 0.6, 1.7]])
    b.velocity[2] = [12.0, 0.0]                            # a 12 m/s pedestrian
    out, rep = sanitize(b, source='roadside')
    assert rep.dropped['overspeed'] == 2 and out.ids.tolist() == [2]
    out, rep = sanitize(b, source='vehicle')               # vehicle input is trusted by default
    assert rep.ok and len(out) == 3


def test_teleport_and_acceleration_against_the_previous_frame():
    prev = B(velocity=[[5.0, 0.0]] * 3)
    cur = B(velocity=[[5.0, 0.0]] * 3)
    cur.position[0, 0] += 30.0                             # 30 m in 0.1 s
    cur.velocity[1] = [25.0, 0.0]                          # +20 m/s in 0.1 s
    out, rep = sanitize(cur, source='roadside', stamp=10.1, previous=prev, previous_stamp=10.0)
    assert rep.dropped['teleport'] == 1 and rep.dropped['overaccel'] == 1
    assert out.ids.tolist() == [3]
    # frames too far apart are not compared
    out, rep = sanitize(cur, source='roadside', stamp=15.0, previous=prev, previous_stamp=10.0)
    assert rep.dropped['teleport'] == 0 and rep.dropped['overaccel'] == 0


def test_outside_map_bounds():
    hd = HDMap('hdmap1', {'a': LaneSegmentData('a', np.array([[0.0, 0.0], [100.0, 50.0]]))})
    bounds = map_bounds(hd, margin=10.0)
    np.testing.assert_allclose(bounds, [-10.0, -10.0, 110.0, 60.0])
    b = TrackBatch.build([1, 2, 3], [[50.0, 20.0], [-20.0, 0.0], [105.0, 59.0]])
    out, rep = sanitize(b, source='roadside', bounds=bounds)
    assert rep.dropped['outside_map'] == 1 and out.ids.tolist() == [1, 3]
    assert map_bounds(None) is None


def test_inconsistent_lengths_raise():
    b = B()
    b.heading = np.zeros(2)
    with pytest.raises(ValueError):
        sanitize(b)


def test_report_dict_and_accumulate():
    b = B()
    b.position[0, 0] = np.nan
    _, rep = sanitize(b)
    d = rep.as_dict()
    assert d['dropped']['nonfinite_position'] == 1 and d['n_in'] == 3 and d['n_out'] == 2
    _, rep2 = sanitize(b)
    rep.accumulate(rep2)
    assert rep.dropped['nonfinite_position'] == 2 and rep.n_dropped == 2
