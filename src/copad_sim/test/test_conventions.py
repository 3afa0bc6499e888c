"""SUMO -> dataset conventions on hand-computed cases."""
import numpy as np
import pytest

from copad_sim.conventions import (dataset_type, front_to_centre, heading_velocity,
                                   sumo_angle_to_theta, sumo_pose_to_dataset)


@pytest.mark.parametrize('angle, theta', [(0.0, np.pi / 2), (90.0, 0.0), (180.0, -np.pi / 2),
                                          (270.0, -np.pi), (45.0, np.pi / 4), (-90.0, -np.pi)])
def test_angle_clockwise_from_north_to_ccw_from_x(angle, theta):
    assert sumo_angle_to_theta(angle) == pytest.approx(theta)


def test_front_bumper_to_centre_hand_case():
    # A 4 m car whose front bumper is at (10, 5), driving east (SUMO angle 90): centre 2 m west.
    centre, theta = sumo_pose_to_dataset(np.array([10.0, 5.0]), 90.0, 4.0)
    assert theta == pytest.approx(0.0)
    assert centre == pytest.approx([8.0, 5.0])
    # A 12 m bus driving north-east (SUMO 45 deg): centre 6 m back along (cos 45, sin 45).
    centre, theta = sumo_pose_to_dataset(np.array([0.0, 0.0]), 45.0, 12.0)
    assert centre == pytest.approx([-6 / np.sqrt(2), -6 / np.sqrt(2)])
    # Vectorised over rows.
    c = front_to_centre(np.array([[0.0, 0.0], [1.0, 1.0]]), np.array([np.pi / 2, np.pi]),
                        np.array([2.0, 4.0]))
    assert c == pytest.approx(np.array([[0.0, -1.0], [3.0, 1.0]]))


def test_velocity_and_types():
    assert heading_velocity(2.0, np.pi / 2) == pytest.approx([0.0, 2.0])
    assert dataset_type('delivery') == ('VEHICLE', 'VAN')
    assert dataset_type('bicycle') == ('BICYCLE', 'CYCLIST')
    assert dataset_type('pedestrian') == ('PEDESTRIAN', 'PEDESTRIAN')
    assert dataset_type('tram') == ('UNKNOWN', 'UNKNOWN')


def test_simulated_car_centre_lies_on_its_lane():
    """A lone car driving east on the 4-way's west approach: theta 0 and the centre on the lane
    centreline (SUMO reports the front bumper; the converted centre is half a length behind)."""
    import tempfile
    from pathlib import Path

    from copad_sim.junctions import JUNCTIONS, build_network
    from copad_sim.simulate import run_simulation

    spec = JUNCTIONS['4way']
    with tempfile.TemporaryDirectory() as d:
        net = build_network(spec, d)
        routes = Path(d) / 'one.rou.xml'
        routes.write_text('<routes><vType id="car" vClass="passenger" length="5.0" width="1.8"/>'
                          '<trip id="v0" type="car" depart="0" from="W2C" to="C2E" '
                          'departLane="2" departSpeed="10"/></routes>')
        rec = run_simulation(net, routes, 60, seed=1)
    assert list(rec.agent_id) == ['v0']
    assert np.abs(rec.row_heading) == pytest.approx(np.zeros(len(rec.row_heading)), abs=1e-6)
    # W2C lane 2 is the first driving lane: lane 0 sidewalk 2.5 m, lane 1 bike lane 1.5 m, then
    # 3.5 m lanes; the centreline's y is therefore -(3 * 3.5 - 3.5 / 2) = -8.75 for 3 lanes.
    assert rec.row_xy[:, 1] == pytest.approx(np.full(len(rec.row_xy), -8.75), abs=1e-6)
    # x advances with speed * 0.1 s per step; the first row's centre is 2.5 m behind the front.
    assert np.all(np.diff(rec.row_xy[:, 0]) > 0)
