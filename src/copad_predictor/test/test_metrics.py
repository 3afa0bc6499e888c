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
