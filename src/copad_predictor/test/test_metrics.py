"""Metrics and the constant-velocity baseline against hand-computed values."""
import numpy as np
import pytest

from copad_predictor.baseline import constant_velocity
from copad_predictor.metrics import (MetricAccumulator, displacement_metrics, evaluation_masks,
                                     per_agent_errors)


def _case():
    gt = np.array([[[1, 0], [2, 0], [3, 0]], [[0, 0], [0, 0], [0, 0]]], float)
    pred = np.array([
        [[[1, 1], [2, 1], [3, 1]],          # A mode 0: errors 1 1 1 (best by FDE)
         [[1, 0], [2, 0], [3, 2]]],         # A mode 1: errors 0 0 2 (better ADE, worse FDE)
        [[[0, 0], [0, 0], [3, 4]],          # B mode 0: FDE 5
         [[0, 0], [0, 3], [0, 3]]],         # B mode 1: errors 0 3 3 (best)
    ], float)
    return pred, gt


def test_best_mode_by_final_displacement():
    pred, gt = _case()
    ade, fde, best = per_agent_errors(pred, gt)
    assert best.tolist() == [0, 1]
    assert np.allclose(ade, [1.0, 2.0]) and np.allclose(fde, [1.0, 3.0])
    m = displacement_metrics(pred, gt)
    assert m == pytest.approx({'minADE': 1.5, 'minFDE': 2.0, 'MR': 0.5, 'count': 2})


def test_ade_over_valid_steps_and_accumulation():
    pred, gt = _case()
    valid = np.array([[True, True, True], [True, False, True]])
    m = displacement_metrics(pred, gt, valid)
    assert m['minADE'] == pytest.approx((1.0 + 1.5) / 2)
    acc = MetricAccumulator()
    acc.update(pred[:1], gt[:1])
    acc.update(pred[1:], gt[1:])
    assert acc.result() == pytest.approx(displacement_metrics(pred, gt))
    other = MetricAccumulator()
    other.load_sums(acc.sums)
    assert other.result() == acc.result()
    with pytest.raises(ValueError):
        per_agent_errors(pred, gt, np.array([[True, True, False], [True, True, True]]))


def test_miss_threshold_is_strict():
    gt = np.zeros((1, 2, 2))
    pred = np.zeros((1, 1, 2, 2))
    pred[0, 0, -1] = (2.0, 0.0)
    assert displacement_metrics(pred, gt)['MR'] == 0.0
    pred[0, 0, -1] = (2.01, 0.0)
    assert displacement_metrics(pred, gt)['MR'] == 1.0


def test_empty_metrics_are_nan():
    m = displacement_metrics(np.zeros((0, 6, 50, 2)), np.zeros((0, 50, 2)))
    assert m['count'] == 0 and np.isnan(m['minADE'])


def test_evaluation_masks():
    tv = np.ones((3, 4), bool)
    tv[1, -1] = False
    tv[2, 0] = False
    masks = evaluation_masks(tv, np.array([True, True, True]), np.array([False, True, True]))
    assert masks['target'].tolist() == [False, False, True]
    assert masks['all'].tolist() == [True, False, False]


def test_constant_velocity_baseline():
    pos = np.zeros((3, 4, 2))
    pos[0, :, 0] = [0, 1, 2, 3]
    valid = np.ones((3, 4), bool)
    pos[1, :2, 0] = [0, 1]
    valid[1, 2:] = False                        # last seen at step 1, then gone
    pos[2, [0, 2], 0] = [0, 4]
    valid[2, [1, 3]] = False                    # gap: velocity over 2 steps
    traj, probs, scales = constant_velocity(pos, valid, future_steps=5, num_modes=6)
    assert traj.shape == (3, 6, 5, 2) and np.allclose(probs, 1 / 6)
    assert np.allclose(traj[0, 0, :, 0], [4, 5, 6, 7, 8]) and np.allclose(traj[0, :, :, 1], 0)
    assert np.allclose(traj[1, 3, :, 0], [4, 5, 6, 7, 8])
    assert np.allclose(traj[2, 5, :, 0], [8, 10, 12, 14, 16])
    assert (traj == traj[:, :1]).all()
    # Seen once: stands still.
    t2, _, _ = constant_velocity(np.ones((1, 4, 2)), np.array([[False, False, False, True]]), 3)
    assert np.allclose(t2, 1.0)


def test_constant_velocity_fit_is_robust_to_position_noise():
    rng = np.random.default_rng(0)
    n, t = 200, 50
    truth = np.zeros((n, t, 2))
    truth[:, :, 0] = np.arange(t)                   # 1 m per step
    noisy = truth + rng.normal(0, 0.3, truth.shape)
    valid = np.ones((n, t), bool)
    fit, _, _ = constant_velocity(noisy, valid, future_steps=50, fit_steps=10)
    two, _, _ = constant_velocity(noisy, valid, future_steps=50, fit_steps=2)
    end_truth = t - 1 + 50
    err_fit = np.abs(fit[:, 0, -1, 0] - end_truth).mean()
    err_two = np.abs(two[:, 0, -1, 0] - end_truth).mean()
    assert err_fit < 0.3 * err_two


# --- smoothness, stationary agents, calibration (hand-computed values) -----------------------

def test_mean_abs_jerk_by_hand():
    from copad_predictor.metrics import mean_abs_jerk
    t = np.arange(8) * 0.1
    cubic = np.stack((t ** 3, np.zeros(8)), axis=-1)          # jerk 6 m/s^3 everywhere
    line = np.stack((3 * t, 2 * t), axis=-1)                    # no jerk
    assert mean_abs_jerk(cubic) == pytest.approx(6.0)
    assert mean_abs_jerk(line) == pytest.approx(0.0, abs=1e-9)
    # one 1 m spike at step 5: third differences of the 5 windows 0, 0, 1, -3, 3 (/ 0.1^3)
    spike = np.zeros((8, 2))
    spike[5, 0] = 1.0
    assert mean_abs_jerk(spike) == pytest.approx(7 / 5 * 1000)
    valid = np.ones(8, bool)
    valid[1] = False                                            # windows 0 and 1 are out
    assert mean_abs_jerk(spike, valid) == pytest.approx(7 / 3 * 1000)
    valid[4] = False                                            # no window of 4 valid points
    assert np.isnan(mean_abs_jerk(spike, valid))
    both = mean_abs_jerk(np.stack((cubic, spike)))              # batched over leading dims
    assert both == pytest.approx([6.0, 1400.0])


def test_stationary_by_hand():
    from copad_predictor.metrics import stationary
    gt = np.zeros((3, 4, 2))
    gt[0] = [[5, 5], [5.3, 5], [5, 5.3], [5.2, 5.2]]           # within 0.5 m of (5, 5)
    gt[1, :, 0] = [0, 0.2, 0.4, 0.6]                            # ends 0.6 m away: moving
    gt[2] = [[9, 9], [1, 1], [1, 1.4], [1, 1]]                  # first step unknown
    valid = np.ones((3, 4), bool)
    valid[2, 0] = False
    mask, stand = stationary(gt, valid)
    assert mask.tolist() == [True, False, True]
    assert np.allclose(stand, [[5, 5], [0, 0], [1, 1]])


def test_brier_and_reliability_by_hand():
    from copad_predictor.metrics import brier_best, reliability
    assert brier_best([[0.5, 0.3, 0.2]], [0]) == pytest.approx([0.25 + 0.09 + 0.04])
    assert brier_best(np.full((1, 6), 1 / 6), [2]) == pytest.approx([25 / 36 + 5 / 36])
    rel = reliability([[0.85, 0.15], [0.65, 0.35]], [0, 1])
    assert rel['count'][8] == rel['count'][1] == rel['count'][6] == rel['count'][3] == 1
    assert sum(rel['count']) == 4
    assert rel['frequency_best'][8] == 1.0 and rel['frequency_best'][6] == 0.0
    # |1 - .85| + |0 - .15| + |0 - .65| + |1 - .35| over 4 pairs
    assert rel['ece'] == pytest.approx(1.6 / 4)


def test_agent_records_summary_by_hand():
    from copad_predictor.metrics import AgentRecords
    steps = np.linspace(0.1, 1.0, 10)[:, None]
    gt = np.zeros((2, 10, 2))                                   # agent 0 stands at (0, 0)
    gt[1, :, 0] = 10 * steps[:, 0]                              # agent 1 drives to (10, 0)
    pred = np.zeros((2, 2, 10, 2))
    pred[0, 0] = steps * [3, 4]                                 # top mode: ends 5 m away
    pred[0, 1] = steps * [0, 0.5]                               # best mode: ends 0.5 m away
    pred[1, 0] = steps * [10, 1]                                # best: FDE 1
    pred[1, 1] = steps * [0, 0]
    probs = np.array([[0.7, 0.3], [0.6, 0.4]])
    acc = AgentRecords()
    acc.update(pred[:1], gt[:1], probs=probs[:1], classes=['vehicles'])
    acc.update(pred[1:], gt[1:], probs=probs[1:], classes=['pedestrians'])
    r = acc.result()
    assert r['count'] == 2 and r['minFDE'] == pytest.approx((0.5 + 1.0) / 2)
    assert r['MR'] == 0.0
    assert r['stationary_count'] == 1
    assert r['stationary_median_best_fd'] == pytest.approx(0.5)
    assert r['stationary_median_top_fd'] == pytest.approx(5.0)
    # Brier: agent 0 best = mode 1: 0.7^2 + 0.7^2; agent 1 best = mode 0: 0.4^2 + 0.4^2
    assert r['brier_best_mode'] == pytest.approx((0.98 + 0.32) / 2)
    assert r['jerk_best_mode'] == pytest.approx(0.0, abs=1e-6)   # straight, constant speed
    assert r['jerk_true'] == pytest.approx(0.0, abs=1e-6)
    assert np.isnan(r['jerk_ratio'])                            # no ratio to a jerk-free truth
    pc = acc.per_class()
    assert pc['vehicles']['count'] == 1 and pc['pedestrians']['count'] == 1
    assert pc['cyclists']['count'] == 0 and np.isnan(pc['cyclists']['minFDE'])
    assert pc['pedestrians']['stationary_count'] == 0
    assert pc['vehicles']['minFDE'] == pytest.approx(0.5)


def test_class_of_type():
    from copad_predictor.metrics import class_of_type
    assert [class_of_type(t) for t in ('VEHICLE', 'pedestrian', 'BICYCLE', 'UNKNOWN', 'x')] == [
        'vehicles', 'pedestrians', 'cyclists', 'other', 'other']


def test_lane_distance_is_point_to_segment():
    from copad_predictor.metrics import lane_distance
    a, b = np.array([[0.0, 0.0], [0.0, 10.0]]), np.array([[10.0, 0.0], [0.0, 20.0]])
    pts = np.array([[5.0, 3.0],      # above the first segment's middle: 3 m
                    [-4.0, 0.0],     # before its start: 4 m to the end point
                    [1.0, 15.0]])    # beside the second: 1 m
    assert np.allclose(lane_distance(pts, a, b), [3.0, 4.0, 1.0])
    assert np.isinf(lane_distance(pts, np.zeros((0, 2)), np.zeros((0, 2)))).all()


def test_off_lane_share_by_hand():
    from copad_predictor.metrics import LANE_CHECK_EVERY, OFF_LANE_M, agent_records, off_lane_share
    lanes = (np.array([[0.0, 0.0]]), np.array([[100.0, 0.0]]))            # the x axis
    t = np.arange(1, 51) * 1.0
    on = np.stack((t, np.zeros(50)), -1)                                   # along the lane
    drift = np.stack((t, 0.1 * t), -1)                                     # y = 0.1 x: 1..5 m
    checked_y = 0.1 * t[LANE_CHECK_EVERY - 1::LANE_CHECK_EVERY]            # 1, 2, 3, 4, 5
    assert off_lane_share(on, lanes) == 0.0
    assert off_lane_share(drift, lanes) == pytest.approx((checked_y > OFF_LANE_M).mean())
    # agent records: top mode on the lane, the other drifting; truth on the lane
    pred = np.stack((on, drift))[None]                                     # (1, 2, 50, 2)
    rec = agent_records(pred, on[None], probs=np.array([[0.7, 0.3]]), lanes=lanes)
    assert rec['offlane_top'][0] == 0.0 and rec['offlane_true'][0] == 0.0
    assert rec['offlane_modes'][0] == pytest.approx(0.5 * (checked_y > OFF_LANE_M).mean())
    assert np.isnan(agent_records(pred, on[None])['offlane_top'][0])       # no lanes given


def test_wilson_interval_by_hand():
    from copad_predictor.metrics import wilson_interval
    # 40 misses of 100 at z = 1.96: Wilson's centre (0.4 + 1.92/100) / 1.0384 = 0.40370,
    # half width 1.96 * sqrt(0.0024 + 0.0000960) / 1.0384 = 0.09433
    lo, hi = wilson_interval(40, 100)
    assert lo == pytest.approx(0.40370 - 0.09433, abs=1e-4)
    assert hi == pytest.approx(0.40370 + 0.09433, abs=1e-4)
    lo, hi = wilson_interval(0, 20)                     # never below 0, never a zero width
    assert lo == pytest.approx(0.0, abs=1e-12) and 0.1 < hi < 0.2
    assert all(np.isnan(wilson_interval(0, 0)))


def test_bootstrap_interval_covers_the_mean_and_narrows_with_n():
    from copad_predictor.metrics import bootstrap_mean_interval
    rng = np.random.default_rng(3)
    small, large = rng.exponential(2.0, 50), rng.exponential(2.0, 2000)
    lo_s, hi_s = bootstrap_mean_interval(small)
    lo_l, hi_l = bootstrap_mean_interval(large)
    assert lo_s < small.mean() < hi_s and lo_l < large.mean() < hi_l
    assert (hi_l - lo_l) < 0.3 * (hi_s - lo_s)          # ~ 1 / sqrt(40) of the width
    # the standard error of the mean predicts the width: 2 * 1.96 * sd / sqrt(n)
    assert hi_l - lo_l == pytest.approx(2 * 1.96 * large.std() / np.sqrt(large.size), rel=0.15)
    assert bootstrap_mean_interval(small) == (lo_s, hi_s)   # seeded: reproducible
    assert all(np.isnan(bootstrap_mean_interval([])))


def test_agent_records_keep_the_scene_of_each_agent():
    from copad_predictor.metrics import AgentRecords
    pred, gt = _case()
    acc = AgentRecords()
    acc.update(pred[:1], gt[:1], scene='10001')
    acc.update(pred[1:], gt[1:], scene='10007')
    rows = acc.per_scene()
    assert [r[0] for r in rows] == ['10001', '10007']
    assert rows[0][2] == pytest.approx(1.0) and rows[1][2] == pytest.approx(3.0)
    res = acc.result()
    assert res['MR_ci95'][0] <= res['MR'] <= res['MR_ci95'][1]
    assert res['minFDE_ci95'][0] <= res['minFDE'] <= res['minFDE_ci95'][1]


def test_paired_gain_by_hand_and_its_interval():
    from copad_predictor.metrics import paired_gain
    base = np.array([4.0, 2.0, 6.0, 4.0])
    g, lo, hi = paired_gain(0.75 * base, base)          # 25 % better on every item
    assert g == pytest.approx(0.25) and lo == pytest.approx(0.25) and hi == pytest.approx(0.25)
    rng = np.random.default_rng(0)
    b = rng.exponential(3.0, 300)
    a = b * rng.uniform(0.5, 1.1, 300)                  # better on average, not everywhere
    g, lo, hi = paired_gain(a, b)
    assert g == pytest.approx(1 - a.mean() / b.mean()) and lo < g < hi and hi - lo < 0.15
    g, lo, hi = paired_gain(a[:20], b[:20])             # fewer scenes: a wider interval
    assert hi - lo > 0.1
    with pytest.raises(ValueError):
        paired_gain(a[:3], b[:4])
    assert all(np.isnan(paired_gain([], [])))
