"""Scoring a recorded fused stream against the bag's ground truth."""
import numpy as np

from copad_bag.fusion_score import score_recorded_fusion
from copad_bag.reader import read_track_arrays
from copad_testing.nodes import sample_bag


def test_truth_scored_against_itself_is_perfect_and_noise_shows():
    bag = sample_bag()
    gt = [a for _, a in read_track_arrays(bag, '/v2x/ground_truth/tracks', strict=False)]
    perfect = score_recorded_fusion(bag, gt)
    assert perfect['completeness'] == 1.0 and perfect['rmse'] == 0.0
    assert perfect['id_switches'] == 0 and perfect['false_tracks'] == 0
    rng = np.random.default_rng(0)
    noisy = []
    for f in gt:
        g = f.take(np.arange(len(f)))
        g.position = g.position + rng.normal(0, 0.5, g.position.shape) * [1, 1, 0]
        noisy.append(g)
    res = score_recorded_fusion(bag, noisy)
    assert 0.5 < res['rmse'] < 0.9                  # ~0.5 * sqrt(2) for 2-D noise
    half = [f.take(np.arange(len(f)) % 2 == 0) for f in gt]
    assert 0.4 < score_recorded_fusion(bag, half)['completeness'] < 0.7
