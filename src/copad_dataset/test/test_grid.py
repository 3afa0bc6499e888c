"""ViewTracks.to_grid on a small hand-checked case."""
import numpy as np

from copad_dataset.scene import STEP_S, ViewTracks


def test_to_grid_small_case():
    t0 = 1626247370.0
    # Agent 'b' seen at steps 0 and 2 (blinks at 1); agent 'a' at steps 1, 2; one row off-grid.
    t = np.array([t0, t0 + 0.1, t0 + 0.2, t0 + 0.2, t0 + 0.25])
    ids = np.array(['b', 'a', 'a', 'b', 'a'])
    pos = np.arange(15, dtype=float).reshape(5, 3)
    v = ViewTracks(timestamp=t, track_id=ids, obj_type=np.array(['PEDESTRIAN', 'VEHICLE',
                                                                  'VEHICLE', 'PEDESTRIAN',
                                                                  'VEHICLE']),
                   sub_type=np.array(['PEDESTRIAN', 'CAR', 'CAR', 'PEDESTRIAN', 'CAR']),
                   tag=np.array(['OTHERS', 'AV', 'AV', 'OTHERS', 'AV']), position=pos,
                   size=np.ones((5, 3)), heading=np.arange(5, dtype=float),
                   velocity=np.zeros((5, 2)))
    grid = v.to_grid(t0 + STEP_S * np.arange(4))
    assert grid.track_id.tolist() == ['a', 'b']
    assert grid.valid.tolist() == [[False, True, True, False], [True, False, True, False]]
    assert grid.position[0, 1].tolist() == [3.0, 4.0, 5.0]
    assert grid.position[1, 2].tolist() == [9.0, 10.0, 11.0]
    assert grid.heading[0].tolist() == [0.0, 1.0, 2.0, 0.0]  # off-grid row (t0 + 0.25) ignored
    assert not grid.position[~grid.valid].any()
    assert grid.obj_type.tolist() == ['VEHICLE', 'PEDESTRIAN'] and grid.tag.tolist() == ['AV', 'OTHERS']


def test_take_and_concatenate_with_empty_cooperative_columns():
    v = ViewTracks(timestamp=np.array([1.0, 2.0]), track_id=np.array(['1', '2']),
                   obj_type=np.array(['VEHICLE'] * 2), sub_type=np.array(['CAR'] * 2),
                   tag=np.array(['OTHERS'] * 2), position=np.zeros((2, 3)), size=np.ones((2, 3)),
                   heading=np.zeros(2), velocity=np.zeros((2, 2)))
    assert v.take(np.array([1])).from_side.tolist() == ['']
    c = ViewTracks.concatenate([v, v.take(np.array([0]))])
    assert len(c) == 3 and c.road_side_id.tolist() == ['', '', '']
