"""Scene -> tensors: fusion modes, targets, masks, lanes, lights, cache, live inputs."""
import numpy as np
import pytest
import torch

from copad_dataset.scene import HISTORY_STEPS
from copad_dataset.writer import write_scene
from copad_predictor.config import CoPADConfig
from copad_predictor.data.batch import collate
from copad_predictor.data.dataset import SceneDataset
from copad_predictor.data.features import build_inputs_from_histories
from copad_predictor.data.preprocess import scene_to_sample
from copad_predictor.model import CoPAD
from copad_predictor.predict import outputs_to_scene, predict
from copad_predictor.vocab import LIGHT_STATES


def _drop_rows(view, keep):
    return view.take(keep)


def _special_scene(scene_factory):
    """Agent 105 roadside-only, agent 104 only in the future (vehicle), agent 103 seen once."""
    s = scene_factory(6, seed=4)
    v = s.vehicle
    hist_end = s.timestamps()[HISTORY_STEPS - 1] + 1e-3
    t_hist = v.timestamp <= hist_end
    keep = ~(v.track_id == '105')
    keep &= ~((v.track_id == '104') & t_hist)
    first103 = np.nonzero((v.track_id == '103') & t_hist)[0]
    keep &= ~((v.track_id == '103') & t_hist)
    keep[first103[-1]] = True
    s.vehicle = v.take(keep)
    return s


def test_fusion_modes_agents_views_and_targets(scene_factory, tiny):
    s = _special_scene(scene_factory)
    none = scene_to_sample(s, tiny(fusion='none'))
    ids = none['meta']['agent_ids']
    assert ids == ['100', '101', '102', '103']           # 104 never in the history, 105 absent
    assert none['agent_pos'].shape == (1, 4, 50, 2)
    assert none['predict_mask'].tolist() == [True, True, True, False]   # 103 seen once
    assert none['is_av'].tolist() == [True, False, False, False]
    assert none['is_target_agent'].tolist() == [False, True, False, False]
    kf = scene_to_sample(s, tiny(fusion='kf'))
    kid = kf['meta']['agent_ids']
    assert '105' not in kid and 'inf-905' in kid and kf['agent_pos'].shape[0] == 1
    j = kid.index('inf-905')
    assert not kf['target_valid'][j].any()               # roadside-only: no vehicle-side future
    assert kf['target_valid'][kid.index('101')].all()
    for fusion in ('ia', 'ic'):
        for align in ('fusion', 'proximity'):
            two = scene_to_sample(s, tiny(fusion=fusion, view_alignment=align))
            tid = two['meta']['agent_ids']
            assert two['agent_pos'].shape[0] == 2
            assert 'inf-905' in tid and '105' not in tid
            i = tid.index('102')                         # seen by both views, aligned
            assert two['agent_valid'][0, i].any() and two['agent_valid'][1, i].any()
            assert not two['agent_valid'][0, tid.index('inf-905')].any()
            d = (two['agent_pos'][0, i] - two['agent_pos'][1, i]).norm(dim=-1)
            both = two['agent_valid'][0, i] & two['agent_valid'][1, i]
            assert d[both].mean() < 1.5


def test_ground_truth_targets(scene_factory, tiny):
    s = _special_scene(scene_factory)
    gt = scene_to_sample(s, tiny(fusion='kf', target_source='ground_truth'))
    veh = scene_to_sample(s, tiny(fusion='kf'))
    ids = gt['meta']['agent_ids']
    j = ids.index('inf-905')
    assert gt['target_valid'][j].all()                   # truth reached through road_side_id
    assert gt['meta']['target_source'] == 'ground_truth'
    # Truth is noise free: smoother than the vehicle-side future.
    i = ids.index('101')
    acc_gt = gt['target'][i].diff(dim=0).diff(dim=0).norm(dim=-1).mean()
    acc_v = veh['target'][i].diff(dim=0).diff(dim=0).norm(dim=-1).mean()
    assert acc_gt < 0.5 * acc_v
    s.ground_truth = None
    with pytest.raises(ValueError, match='ground truth'):
        scene_to_sample(s, tiny(target_source='ground_truth'))


def test_frames_precision_lanes_and_lights(scene_factory, tiny):
    s = scene_factory(5, seed=2)
    cfg = tiny(fusion='none', map_radius=30.0)
    smp = scene_to_sample(s, cfg)
    origin = np.array(smp['meta']['origin'])
    assert np.allclose(origin, s.origin)
    # Positions relative to the origin, float32, exact to float32 resolution of small numbers.
    g = s.vehicle.to_grid(s.timestamps()[:50])
    i = list(g.track_id).index('101')
    ok = g.valid[i]
    ref = g.position[i, ok, :2] - origin
    assert np.abs(smp['agent_pos'][0, 1][torch.from_numpy(ok)].numpy() - ref).max() < 1e-4
    assert smp['agent_pos'].dtype == torch.float32
    # Frame heading = direction of motion (agents drive straight-ish along their lane).
    last = ref[-1] - ref[-10]
    assert abs(np.arctan2(last[1], last[0]) - float(smp['frame_heading'][1])) < 0.1
    # Lanes only within map_radius of an agent's observed history (so that every per-step
    # lane neighbourhood is in the sample); vectors <= lane_vector_length.
    lp = smp['lane_pos']
    hist = smp['agent_pos'][smp['agent_valid']]
    d = torch.cdist(lp, hist).min(dim=1).values
    assert (d <= 30.0 + 1e-4).all() and len(lp) > 10
    assert smp['lane_light'].shape == (len(lp), cfg.history_steps)
    assert torch.equal(smp['lane_light'][:, -1], smp['lane_attr'][:, 3])
    assert smp['agent_heading'].shape == smp['agent_valid'].shape
    assert (smp['lane_vec'].norm(dim=-1) <= cfg.lane_vector_length + 1e-4).all()
    capped = scene_to_sample(s, tiny(fusion='none', max_lane_vectors=7))
    assert capped['lane_pos'].shape[0] == 7
    # Lights: the synthetic scene sets 4 lanes GREEN/RED/YELLOW/RED.
    lights = smp['lane_attr'][:, 3]
    for colour in ('RED', 'YELLOW', 'GREEN', 'UNKNOWN'):
        assert (lights == LIGHT_STATES.index(colour)).any()
    s.hd_map = None
    empty = scene_to_sample(s, cfg)
    assert empty['lane_pos'].shape == (0, 2)
    b = collate([empty])
    assert b.lane_mask.shape == (1, 1) and not b.lane_mask.any()


def test_light_state_from_last_history_step(scene_factory, tiny):
    s = scene_factory(3, seed=1)
    lid = s.traffic_lights.lane_id[0]
    tl = s.traffic_lights
    late = tl.timestamp == tl.timestamp.max()
    tl.color[late & (tl.lane_id == lid)] = 'YELLOW'
    from copad_predictor.data.preprocess import lights_at
    states = lights_at(s, s.timestamps()[49])
    assert states[lid] == 'YELLOW'
    assert lights_at(s, tl.timestamp.min() - 1.0) == {}
    from copad_predictor.data.preprocess import lights_per_step
    ts = s.timestamps()[:50]
    per = lights_per_step(s, ts)
    assert per == [lights_at(s, t) for t in ts]


def test_dataset_cache(scene_factory, tmp_path, monkeypatch):
    root = tmp_path / 'data'
    for i in range(2):
        write_scene(root, scene_factory(4, seed=i, scene_id=f'{i:03d}'))
    cfg = CoPADConfig(fusion='kf')
    calls = []
    import copad_predictor.data.dataset as dsmod
    real = dsmod.scene_to_sample
    monkeypatch.setattr(dsmod, 'scene_to_sample', lambda sc, c: calls.append(1) or real(sc, c))
    ds = SceneDataset(root, 'train', cfg, cache_dir=tmp_path / 'cache')
    a = ds[0]
    assert len(calls) == 1
    b = SceneDataset(root, 'train', cfg, cache_dir=tmp_path / 'cache')[0]   # new run
    assert len(calls) == 1 and torch.equal(a['agent_pos'], b['agent_pos'])
    assert b['meta'] == a['meta']
    # A field that does not change preprocessing keeps the cache; one that does misses.
    SceneDataset(root, 'train', cfg.replace(lr=1.0), cache_dir=tmp_path / 'cache')[0]
    assert len(calls) == 1
    SceneDataset(root, 'train', cfg.replace(map_radius=20.0), cache_dir=tmp_path / 'cache')[0]
    assert len(calls) == 2
    # Touching an input file invalidates the scene.
    import os
    from copad_dataset.layout import view_csv
    p = view_csv(root, 'vehicle', 'train', '000')
    st = p.stat()
    os.utime(p, ns=(st.st_atime_ns, st.st_mtime_ns + 10_000_000))
    SceneDataset(root, 'train', cfg, cache_dir=tmp_path / 'cache')[0]
    assert len(calls) == 3


def test_build_inputs_and_predict_world_frame(tiny):
    cfg = tiny(fusion='kf')
    model = CoPAD(cfg).eval()
    rng = np.random.default_rng(0)
    origin = np.array([419850.0, 4730990.0])
    pos = origin + rng.uniform(-20, 20, (3, 1, 2)) + np.linspace(-5, 0, 50)[None, :, None] * [1, 0.5]
    valid = np.ones((3, 50), bool)
    valid[2, :48] = False
    batch = build_inputs_from_histories(['x', 'y', 'z'], ['VEHICLE', 'BICYCLE', 'PEDESTRIAN'],
                                        pos, valid, None, None, {}, origin, cfg)
    assert batch.meta[0]['agent_ids'] == ['x', 'y', 'z']
    assert batch.agent_type.tolist() == [[1, 2, 3]]
    assert torch.allclose(batch.frame_pos[0], torch.tensor(pos[:, -1] - origin, dtype=torch.float32))
    res = predict(model, batch)
    assert res.trajectories.dtype == np.float64 and res.trajectories.shape == (3, 6, 50, 2)
    with torch.no_grad():
        scene = outputs_to_scene(model(batch), batch)
    assert np.allclose(res.trajectories, scene['loc'][0].double().numpy() + origin)
    assert np.allclose(res.probabilities.sum(-1), 1.0)
    assert res.scales.shape == (3, 6, 50, 2) and (res.scales > 0).all()
    with pytest.raises(ValueError, match='roadside'):
        build_inputs_from_histories(['x'], ['VEHICLE'], pos[:1], valid[:1], None, None, {},
                                    origin, tiny(fusion='ia'))


def test_kf_target_found_when_the_fused_track_starts_on_roadside_only_rows(scene_factory, tiny):
    """Fused provenance is per row: a track whose first rows came from the roadside alone (its
    vehicle-side id '' there) must still get the vehicle-side future of its later vehicle id."""
    s = scene_factory(6, seed=4)
    v = s.vehicle
    early = (v.track_id == '101') & (v.timestamp < s.timestamps()[10])
    s.vehicle = v.take(~early)                       # the vehicle sees 101 only from step 10 on
    kf = scene_to_sample(s, tiny(fusion='kf'))
    ids = kf['meta']['agent_ids']
    assert '101' in ids
    assert kf['target_valid'][ids.index('101')].all()
