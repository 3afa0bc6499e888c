"""Gated association: known answers, class compatibility, pi-ambiguous headings, Mahalanobis."""
import numpy as np
import pytest

from copad_fusion.association import (associate, class_compatible, cost_matrix, distance_matrix,
                                      solve)
from copad_fusion.config import FusionConfig


def _cfg(**over):
    cfg = FusionConfig()
    cfg.cost.metric = 'euclidean'
    for k, v in over.items():
        sec, name = k.split('__')
        setattr(getattr(cfg, sec), name, v)
    return cfg


def test_known_assignment_with_a_greedy_trap():
    # Greedy nearest-first would pair a0-b0 (0.9 m) and leave a1 with b1 at 3.9 m (total 4.8);
    # the optimum pairs a0-b1 (1.0) and a1-b0 (1.0), total 2.0.
    a = np.array([[0.0, 0.0], [1.9, 0.0]])
    b = np.array([[0.9, 0.0], [-1.0, 0.0]])
    res = associate(a, b, ['VEHICLE'] * 2, ['VEHICLE'] * 2, config=_cfg())
    assert sorted(map(tuple, res.matches.tolist())) == [(0, 1), (1, 0)]
    assert res.unmatched_a.size == 0 and res.unmatched_b.size == 0


def test_gate_drops_far_pairs_and_reports_unmatched():
    a = np.array([[0.0, 0.0], [100.0, 0.0], [50.0, 50.0]])
    b = np.array([[0.5, 0.0], [103.0, 0.0], [200.0, 0.0]])
    res = associate(a, b, ['VEHICLE'] * 3, ['VEHICLE'] * 3, config=_cfg(gate__max_distance=2.0))
    assert res.matches.tolist() == [[0, 0]]
    assert res.unmatched_a.tolist() == [1, 2]
    assert res.unmatched_b.tolist() == [1, 2]


def test_infeasible_cells_get_the_large_cost():
    cfg = _cfg(gate__max_distance=2.0)
    cost, feas = cost_matrix(np.zeros((1, 2)), np.array([[1.0, 0.0], [5.0, 0.0]]), ['VEHICLE'],
                             ['VEHICLE', 'VEHICLE'], config=cfg)
    assert feas.tolist() == [[True, False]]
    assert cost[0, 0] == pytest.approx(1.0)
    assert cost[0, 1] == cfg.cost.infeasible


def test_class_compatibility():
    comp = class_compatible(['VEHICLE', 'PEDESTRIAN', 'UNKNOWN'],
                            ['VEHICLE', 'PEDESTRIAN', 'BICYCLE', 'UNKNOWN'])
    assert comp.tolist() == [[True, False, False, True],
                             [False, True, False, True],
                             [True, True, True, True]]
    # integer codes (copad_msgs TYPE_*) work the same
    assert class_compatible(np.array([1, 3], np.uint8), np.array([1, 0], np.uint8)).tolist() == \
        [[True, True], [False, True]]


def test_incompatible_classes_never_match_even_when_close():
    res = associate(np.zeros((1, 2)), np.zeros((1, 2)), ['VEHICLE'], ['PEDESTRIAN'], config=_cfg())
    assert res.matches.shape == (0, 2)


def test_heading_term_is_modulo_pi():
    cfg = _cfg(cost__heading_weight=1.0)
    a = np.zeros((1, 2))
    b = np.array([[1.0, 0.0], [1.0, 0.0], [1.0, 0.0]])
    ha = np.array([0.3])
    hb = np.array([0.3 + np.pi, 0.3 - np.pi, 0.3 + 0.5])            # flipped, flipped, +0.5 rad
    cost, feas = cost_matrix(a, b, ['VEHICLE'], ['VEHICLE'] * 3, heading_a=ha, heading_b=hb,
                             config=cfg)
    assert feas.all()
    np.testing.assert_allclose(cost[0], [1.0, 1.0, 1.5], atol=1e-12)


def test_flipped_roadside_heading_still_matches_the_right_track():
    # Two roadside boxes at the same distance; one is the same car reported with heading + pi,
    # the other is a car crossing at 90 degrees: the heading term picks the flipped one.
    cfg = _cfg(cost__heading_weight=1.0)
    res = associate(np.zeros((1, 2)), np.array([[1.0, 0.0], [-1.0, 0.0]]), ['VEHICLE'],
                    ['VEHICLE'] * 2, heading_a=np.array([0.0]),
                    heading_b=np.array([np.pi / 2, np.pi]), config=cfg)
    assert res.matches.tolist() == [[0, 1]]


def test_heading_gate_and_pedestrian_exemption():
    cfg = _cfg(gate__max_heading_diff=0.5)
    kw = dict(heading_a=np.array([0.0]), heading_b=np.array([1.2]))
    _, feas = cost_matrix(np.zeros((1, 2)), np.array([[0.5, 0.0]]), ['VEHICLE'], ['VEHICLE'],
                          config=cfg, **kw)
    assert not feas[0, 0]
    _, feas = cost_matrix(np.zeros((1, 2)), np.array([[0.5, 0.0]]), ['PEDESTRIAN'],
                          ['PEDESTRIAN'], config=cfg, **kw)
    assert feas[0, 0]                                   # pedestrian headings are not compared
    # slow objects are not compared either (gate.heading_min_speed)
    _, feas = cost_matrix(np.zeros((1, 2)), np.array([[0.5, 0.0]]), ['VEHICLE'], ['VEHICLE'],
                          speed_a=np.array([0.2]), speed_b=np.array([5.0]), config=cfg, **kw)
    assert feas[0, 0]


def test_mahalanobis_distance_known_value():
    a = np.array([[0.0, 0.0]])
    b = np.array([[3.0, 4.0]])
    ca = np.diag([1.0, 4.0])[None]
    cb = np.diag([1.0, 4.0])[None]                         # S = diag(2, 8)
    eucl, md = distance_matrix(a, b, ca, cb)
    assert eucl[0, 0] == pytest.approx(5.0)
    assert md[0, 0] == pytest.approx(np.sqrt(9 / 2 + 16 / 8))
    # with correlation: compare with numpy's solve
    cc = np.array([[[2.0, 0.7], [0.7, 1.0]]])
    _, md = distance_matrix(a, b, cc, cc)
    d = np.array([-3.0, -4.0])
    assert md[0, 0] == pytest.approx(np.sqrt(d @ np.linalg.solve(2 * cc[0], d)))


def test_mahalanobis_gate_and_euclidean_cap():
    cfg = FusionConfig()
    cfg.cost.metric = 'mahalanobis'
    cfg.gate.max_mahalanobis = 3.0
    cfg.gate.max_distance = 4.0
    big = np.eye(2)[None] * 100.0                           # very uncertain: Mahalanobis small
    small = np.eye(2)[None] * 0.01
    b = np.array([[6.0, 0.0]])
    _, feas = cost_matrix(np.zeros((1, 2)), b, ['VEHICLE'], ['VEHICLE'], cov_a=big, cov_b=big,
                          config=cfg)
    assert not feas[0, 0]                                   # capped by the 4 m Euclidean gate
    _, feas = cost_matrix(np.zeros((1, 2)), np.array([[1.0, 0.0]]), ['VEHICLE'], ['VEHICLE'],
                          cov_a=small, cov_b=small, config=cfg)
    assert not feas[0, 0]                                   # 1 m is 7 sigma here


def test_solve_prunes_and_handles_empty():
    res = solve(np.zeros((0, 3)), np.zeros((0, 3), bool))
    assert res.matches.shape == (0, 2) and res.unmatched_b.tolist() == [0, 1, 2]
    feas = np.zeros((3, 3), bool)
    feas[1, 2] = True
    res = solve(np.where(feas, 1.0, 1e6), feas)
    assert res.matches.tolist() == [[1, 2]]
    assert res.unmatched_a.tolist() == [0, 2]
    assert res.unmatched_b.tolist() == [0, 1]


def test_vectorised_cost_matches_a_loop_reference():
    rng = np.random.default_rng(0)
    cfg = _cfg(cost__heading_weight=0.7, gate__max_distance=10.0)
    a, b = rng.uniform(0, 20, (9, 2)), rng.uniform(0, 20, (11, 2))
    ha, hb = rng.uniform(-np.pi, np.pi, 9), rng.uniform(-np.pi, np.pi, 11)
    ta = rng.choice(['VEHICLE', 'UNKNOWN', 'BICYCLE'], 9)
    tb = rng.choice(['VEHICLE', 'UNKNOWN', 'BICYCLE'], 11)
    cost, feas = cost_matrix(a, b, ta, tb, heading_a=ha, heading_b=hb, config=cfg)
    for i in range(9):
        for j in range(11):
            d = np.hypot(*(a[i] - b[j]))
            dh = abs((ha[i] - hb[j]) % np.pi)
            dh = min(dh, np.pi - dh)
            ok = (ta[i] == tb[j] or 'UNKNOWN' in (ta[i], tb[j])) and d <= 10.0
            assert feas[i, j] == ok
            if ok:
                assert cost[i, j] == pytest.approx(d + 0.7 * dh)
