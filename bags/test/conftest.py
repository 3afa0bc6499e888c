"""Shared fixtures of the copad_bag tests: tiny synthetic scenes in the real layout, converted bags."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from copad_dataset.scene import HDMap, LaneSegmentData, Scene, TrafficLights, ViewTracks
from copad_dataset.writer import write_scene

FIXTURE_ROOT = Path(__file__).resolve().parents[2] / 'src/copad_dataset/test/fixtures/V2X-Seq-TFD'
IX = 'yizhuang#4-1_po'
STEPS = 30          # 3 s scenes keep the replay tests short


def _stamps(t0: float, n: int) -> np.ndarray:
    return np.array([round(t0 + 0.1 * k, 1) for k in range(n)])


def _view(rows: list[dict]) -> ViewTracks:
    cols = {k: [r[k] for r in rows] for k in rows[0]}
    return ViewTracks(
        timestamp=np.array(cols['t'], np.float64), track_id=np.array(cols['id'], dtype='<U32'),
        obj_type=np.array(cols['type'], dtype='<U24'), sub_type=np.array(cols['sub'], dtype='<U24'),
        tag=np.array(cols['tag'], dtype='<U24'), position=np.array(cols['pos'], np.float64),
        size=np.array(cols['size'], np.float64), heading=np.array(cols['heading'], np.float64),
        velocity=np.array(cols['vel'], np.float64),
        vic_tag=np.array(cols.get('vic_tag', []), dtype='<U24'),
        from_side=np.array(cols.get('from_side', []), dtype='<U8'),
        car_side_id=np.array(cols.get('car', []), dtype='<U32'),
        road_side_id=np.array(cols.get('road', []), dtype='<U32')).sorted()


def make_scene(scene_id: str, t0: float, seed: int, steps: int = STEPS) -> Scene:
    """A scene with string and numeric ids, AV / TARGET_AGENT / AGENT_3 tags, a roadside view with
    a gap (one step it saw nothing), ground truth with view correspondences, lights and a map."""
    rng = np.random.default_rng(seed)
    t = _stamps(t0, steps)
    agents = [  # (vehicle id, roadside id, truth id, type, sub_type, tag)
        ('1', '201', 'flow_av.0', 'VEHICLE', 'CAR', 'AV'),
        ('veh-7', '202', 'flow_1.3', 'VEHICLE', 'VAN', 'TARGET_AGENT'),
        ('12', '', 'ped_0', 'PEDESTRIAN', 'PEDESTRIAN', 'AGENT_3'),
        ('', '9000000000000000000000', 'bike_2', 'BICYCLE', 'CYCLIST', 'OTHERS'),
    ]
    # Full-precision coordinates: every bit must survive CSV -> bag -> numpy.
    base = np.array([419849.0, 4730993.0, -0.5]) + \
        rng.uniform(-50, 50, (len(agents), 3)) * [1, 1, 0]
    veh, road, truth = [], [], []
    gap_step = steps // 2
    for k, tk in enumerate(t):
        for a, (vid, rid, gid, typ, sub, tag) in enumerate(agents):
            pos = base[a] + rng.normal(0, 1e-3, 3) + [0.7 * k, 0.3 * k, 0]
            # Heading along the motion (else the reader 'repairs' flipped headings).
            common = dict(t=tk, type=typ, sub=sub, size=rng.uniform(0.5, 5, 3),
                          heading=float(np.arctan2(0.3, 0.7) + rng.normal(0, 0.05)),
                          vel=np.array([7.0, 3.0]) + rng.normal(0, 0.1, 2))
            if vid:
                veh.append(dict(common, id=vid, tag=tag, pos=pos + rng.normal(0, 0.2, 3)))
            if rid and k != gap_step and k >= 2:
                road.append(dict(common, id=rid, tag='OTHERS', pos=pos + rng.normal(0, 0.3, 3)))
            seen_road = bool(rid) and k != gap_step and k >= 2
            truth.append(dict(common, id=gid, tag=tag, pos=pos, vic_tag=tag, from_side='',
                              car=vid, road=rid if seen_road else ''))
    n_lights = 2
    lights = TrafficLights(
        timestamp=np.repeat(t, n_lights),
        position=np.tile([[419870.5, 4730985.25], [419875.0, 4730990.0]], (steps, 1)),
        direction=np.tile([1.0, 2.0], steps), lane_id=np.tile(['101', '102'], steps),
        color=np.tile([['GREEN', 'RED', 'RED'], ['RED', 'GREEN', 'YELLOW']], (steps, 1)),
        remain=np.tile([[6.0, 10.0, 10.0], [10.0, 10.0, 12.0]], (steps, 1)))
    hd_map = HDMap(map_id='hdmap4', lanes={
        '101': LaneSegmentData('101', np.array([[419820.0, 4730993.5], [419860.25, 4730993.75]]),
                               has_traffic_control=True, l_neighbor_id='102', successors=['103']),
        '102': LaneSegmentData('102', np.array([[419820.0, 4730997.0], [419861.5, 4731001.125]]),
                               turn_direction='LEFT', r_neighbor_id='101'),
        '103': LaneSegmentData('103', np.array([[419860.25, 4730993.75], [419890.0, 4730994.0]]),
                               is_intersection=True, predecessors=['101'])})
    return Scene(scene_id=scene_id, split='val', city='PEK', intersect_id=IX, vehicle=_view(veh),
                 infrastructure=_view(road), ground_truth=_view(truth), traffic_lights=lights,
                 hd_map=hd_map)


@pytest.fixture(scope='session')
def tiny_dataset(tmp_path_factory) -> Path:
    """Two 3-s scenes; the second's stamps lie BEFORE the first's (a backwards jump)."""
    root = tmp_path_factory.mktemp('ds') / 'V2X-Seq-TFD'
    write_scene(root, make_scene('20001', 1626247370.0, seed=1))
    write_scene(root, make_scene('20002', 1626200000.0, seed=2))
    return root


@pytest.fixture(scope='session')
def tiny_bag(tiny_dataset, tmp_path_factory) -> Path:
    """tiny_dataset converted with a 0.3 s roadside latency."""
    from copad_bag.convert import convert_dataset
    out = tmp_path_factory.mktemp('bag') / 'tiny'
    convert_dataset(tiny_dataset, out, infra_latency_s=0.3, progress=False)
    return out


def run_cli(*args, timeout=60, env=None) -> subprocess.CompletedProcess:
    """copad-bag ARGS in a child process (the venv's python)."""
    return subprocess.run([sys.executable, '-m', 'copad_bag.cli', *map(str, args)],
                          capture_output=True, text=True, timeout=timeout,
                          env={**os.environ, 'ROS_LOG_DIR': os.environ.get('ROS_LOG_DIR',
                                                                           '/tmp/roslog'),
                               **(env or {})})


@pytest.fixture
def cli():
    """cli(*args, timeout=60) -> CompletedProcess of ``python -m copad_bag.cli ARGS``."""
    return run_cli


@pytest.fixture
def scene_factory():
    """make_scene(scene_id, t0, seed, steps=STEPS) -> Scene."""
    return make_scene
