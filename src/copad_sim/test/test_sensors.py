"""Occlusion geometry, id assignment and the sensor models on constructed and simulated data."""
import numpy as np
import pytest

from copad_sim.sensors import (RoadsideSensorConfig, Truth, VehicleSensorConfig, assign_ids,
                               box_corners, observe_roadside, observe_vehicle, rays_blocked,
                               visible)

BUS = (12.0, 2.55, 3.2)
CAR = (4.6, 1.85, 1.5)


def _agents(*rows):
    """rows: (x, y, heading, (l, w, h)) -> centre, heading, size arrays."""
    centre = np.array([[r[0], r[1]] for r in rows], dtype=float)
    heading = np.array([r[2] for r in rows], dtype=float)
    size = np.array([r[3] for r in rows], dtype=float)
    return centre, heading, size


def test_rays_blocked_basic_cases():
    box = np.array([[5.0, 0.0, 0.0, 2.0, 2.0]])           # a 2 x 2 square around (5, 0)
    p0 = np.zeros((4, 2))
    p1 = np.array([[10.0, 0.0],    # straight through
                   [10.0, 5.0],    # passes above the box
                   [4.5, 0.0],     # ends inside the box: blocked before reaching the end
                   [3.0, 0.0]])    # stops short of the box
    assert rays_blocked(p0, p1, box)[:, 0].tolist() == [True, False, True, False]
    # Rotated box: a 45-degree diamond of half-diagonal sqrt(2) reaches y = 1.41 at x = 5.
    diamond = np.array([[5.0, 0.0, np.pi / 4, 2.0, 2.0]])
    assert rays_blocked(np.array([[5.0, -5.0]]), np.array([[5.0, 5.0]]), diamond)[0, 0]
    assert not rays_blocked(np.array([[0.0, 1.3]]), np.array([[3.6, 1.3]]), diamond)[0, 0]
    # Parallel to a slab, outside it: never blocked.
    assert not rays_blocked(np.array([[0.0, 1.5]]), np.array([[10.0, 1.5]]), box)[0, 0]


def test_car_behind_bus_is_occluded_and_beside_it_visible():
    # Sensor at the origin; a bus across the line of sight at x = 10; cars behind it and off it.
    centre, heading, size = _agents((10.0, 0.0, np.pi / 2, BUS),      # bus, standing across
                                    (20.0, 0.0, 0.0, CAR),            # right behind the bus
                                    (20.0, 20.0, 0.0, CAR),           # clear of the bus
                                    # Half hidden: the rays to the centre and three corners hit
                                    # the bus (whose near face spans |y| < 6 at x = 8.725); the
                                    # one to the corner (17.7, 13.225) passes above it.
                                    (20.0, 12.3, 0.0, CAR))
    vis = visible(np.zeros(2), centre, heading, size, occluder=np.ones(4, bool))
    assert vis.tolist() == [True, False, True, True]
    # Without occluders everything is visible; an agent never occludes itself.
    assert visible(np.zeros(2), centre, heading, size, np.zeros(4, bool)).all()
    # Only the 'target' agents are tested.
    only = np.array([False, True, True, False])
    assert visible(np.zeros(2), centre, heading, size, np.ones(4, bool),
                   target=only).tolist() == [False, False, True, False]


def test_roadside_height_lets_the_pole_see_over_a_bus_at_long_range():
    # Pole 6 m high at the origin, bus (3.2 m) along the x axis from x = 4 to 16.
    centre, heading, size = _agents((10.0, 0.0, 0.0, BUS), (20.0, 0.0, 0.0, CAR),
                                    (60.0, 0.0, 0.0, CAR))
    vis = visible(np.zeros(2), centre, heading, size, occluder=np.array([True, False, False]),
                  sensor_z=6.0)
    # To the car 20 m out the ray is at 6 - 4.5 * 16 / 20 = 2.4 m (< 3.2) where it leaves the
    # bus: hidden. To the car 60 m out it is at 6 - 4.5 * 16 / 60 = 4.8 m: seen over the bus.
    assert vis.tolist() == [True, False, True]
    # In 2-D both would be hidden.
    vis2d = visible(np.zeros(2), centre, heading, size, occluder=np.array([True, False, False]))
    assert vis2d.tolist() == [True, False, False]


def test_box_corners():
    c = box_corners(np.array([1.0, 2.0]), np.pi / 2, 4.0, 2.0)
    assert sorted(map(tuple, np.round(c, 9))) == [(0.0, 0.0), (0.0, 4.0), (2.0, 0.0), (2.0, 4.0)]


def test_assign_ids_keeps_id_over_short_gaps_and_switches_after_long_ones():
    det = np.zeros((2, 30), bool)
    det[0, 0:10] = True
    det[0, 15:20] = True   # gap of 5 steps (0.5 s): same id
    det[0, 26:30] = True   # gap of 6 steps: new id
    det[1, 3:8] = True
    ids = assign_ids(det, gap_steps=5, first_id=100)
    assert set(ids[0, 0:20][det[0, 0:20]]) == {'100'}
    assert set(ids[0, 26:30]) == {'102'}
    assert set(ids[1, 3:8]) == {'101'}          # ids in order of track start
    assert (ids[~det] == '').all()


def _truth_line(n_agents_behind=1):
    """AV at the origin looking along +x; a bus at 10 m; a car hidden behind it; all standing."""
    rows = [(0.0, 0.0, 0.0, CAR), (10.0, 0.0, np.pi / 2, BUS), (20.0, 0.0, 0.0, CAR),
            (15.0, 20.0, 0.0, CAR)]
    centre, heading, size = _agents(*rows)
    t = 20
    return Truth(agent_id=np.array(['av', 'bus', 'hidden', 'free']),
                 vclass=np.array(['passenger', 'bus', 'passenger', 'passenger']),
                 size=size, xy=np.repeat(centre[:, None], t, axis=1),
                 heading=np.repeat(heading[:, None], t, axis=1), speed=np.zeros((4, t)),
                 valid=np.ones((4, t), bool))


def test_vehicle_view_misses_the_car_behind_the_bus():
    truth = _truth_line()
    cfg = VehicleSensorConfig(p_miss_near=0.0, p_miss_far=0.0)
    obs = observe_vehicle(truth, 0, cfg, np.random.default_rng(0))
    assert obs.detected[0].all() and obs.detected[1].all() and obs.detected[3].all()
    assert not obs.detected[2].any()
    assert (obs.track_id[2] == '').all()
    # Noise is small near the sensor and the ego's own box is nearly exact.
    assert np.abs(obs.xy[1] - truth.xy[1]).max() < 0.5
    assert np.abs(obs.xy[0] - truth.xy[0]).max() < 0.1
    # The ids are numeric strings from the vehicle range.
    assert all(100000 <= int(x) < 500000 for x in obs.track_id[obs.detected])


def test_roadside_view_quirks_and_id_range():
    truth = _truth_line()
    # Give the agents some motion so velocity bias is measurable.
    truth.speed[:] = 5.0
    cfg = RoadsideSensorConfig(p_miss_near=0.0, p_miss_far=0.0, p_flip=0.5, vel_sigma=0.0)
    obs = observe_roadside(truth, np.array([0.0, -30.0]), cfg, np.random.default_rng(1))
    # From a pole at (0, -30) the ray to 'hidden' (20, 0) passes beside the bus, while the one to
    # 'free' (15, 20) crosses the bus 2/3 of the way, at 6 - 4.5 * 2/3 = 3 m < 3.2 m: hidden.
    assert obs.detected[:3].all() and not obs.detected[3].any()
    det = obs.detected
    assert all(500000 <= int(x) < 1000000 for x in obs.track_id[det])
    # About half of the headings are flipped by pi.
    d = np.abs(np.angle(np.exp(1j * (obs.heading - truth.heading))))[det]
    flipped = d > np.pi / 2
    assert 0.3 < flipped.mean() < 0.7
    # Velocities are scaled by 1.06 and rotated by 0.04 rad.
    v_true, v_obs = truth.velocity[det], obs.velocity[det]
    assert np.linalg.norm(v_obs, axis=-1) == pytest.approx(1.06 * np.linalg.norm(v_true, axis=-1))
    ang = np.angle(np.exp(1j * (np.arctan2(v_obs[..., 1], v_obs[..., 0])
                                - np.arctan2(v_true[..., 1], v_true[..., 0]))))
    assert ang == pytest.approx(np.full(ang.shape, 0.04))


def test_occlusion_on_simulated_scenes(dense_scenes):
    """On simulated data: every ground-truth row of an agent in the AV's range that is fully
    hidden behind a bus or truck (recomputed from the ground truth) is absent from the vehicle
    view."""
    hidden_rows = 0
    for scene in dense_scenes:
        gt = scene.ground_truth
        for t in np.unique(gt.timestamp):
            rows = np.nonzero(gt.timestamp == t)[0]
            av = rows[gt.tag[rows] == 'AV']
            assert len(av) == 1
            av_xy = gt.position[av[0], :2]
            tall = np.isin(gt.sub_type[rows], ('BUS', 'TRUCK'))
            d = np.linalg.norm(gt.position[rows, :2] - av_xy, axis=1)
            target = (d <= 60.0) & (gt.tag[rows] != 'AV')
            vis = visible(av_xy, gt.position[rows, :2], gt.heading[rows], gt.size[rows],
                          occluder=tall, target=target)
            hidden = target & ~vis
            hidden_rows += int(hidden.sum())
            assert (gt.car_side_id[rows][hidden] == '').all()
    assert hidden_rows > 0, 'the dense scenes should contain agents hidden behind tall vehicles'
