"""copad-eval --filter-single-view (issue 22, a fair cooperative gain offline): with a kf
checkpoint, tracks only one view saw go through the offline fusion's filter and smoother
(copad_fusion ``offline.filter_unmatched``) instead of raw, so a vehicle-only root is smoothed as a
fused target is; the default is unchanged."""
from __future__ import annotations

import numpy as np
import pytest

from copad_dataset.cliutil import UsageError
from copad_predictor.config import CoPADConfig
from copad_predictor.data.cache import cache_key
from copad_predictor.data.preprocess import scene_to_sample
from copad_predictor.evaluate import filter_single_view_config, main
from copad_predictor.synthetic import make_scene


def test_config_turns_on_filter_unmatched_and_keeps_the_rest():
    cfg = CoPADConfig().replace(fusion_config={'offline': {'stitch': False},
                                               'noise': {'process_accel_std': 3.0}})
    out = filter_single_view_config(cfg)
    assert out.fusion_config == {'offline': {'stitch': False, 'filter_unmatched': True},
                                 'noise': {'process_accel_std': 3.0}}
    assert cfg.fusion_config['offline'] == {'stitch': False}          # not changed in place
    assert filter_single_view_config(CoPADConfig()).fusion_config == {
        'offline': {'filter_unmatched': True}}
    with pytest.raises(UsageError, match="fusion 'kf'"):
        filter_single_view_config(CoPADConfig().replace(fusion='ic'))


def test_cli_refuses_it_with_online_histories(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        main(['--data', str(tmp_path), '--checkpoint', str(tmp_path / 'x'), '--histories',
              'online', '--filter-single-view'])
    assert e.value.code == 2
    assert '--filter-single-view' in capsys.readouterr().err


def _jerk(pos, valid):
    """RMS second difference of the observed steps of each agent's history, pooled."""
    out = []
    for p, v in zip(pos, valid):
        idx = np.flatnonzero(v)
        if len(idx) >= 3 and np.all(np.diff(idx) == 1):
            out.append(np.diff(p[idx], 2, axis=0))
    return float(np.sqrt(np.mean(np.concatenate(out) ** 2)))


def test_vehicle_only_history_is_smoothed_only_when_asked(tmp_path):
    scene = make_scene(num_agents=6, seed=3, split='val', roadside=False, noise=0.3, dropout=0.0)
    raw_cfg = CoPADConfig()
    filt_cfg = filter_single_view_config(raw_cfg)
    raw, filt = scene_to_sample(scene, raw_cfg), scene_to_sample(scene, filt_cfg)
    assert raw['meta']['agent_ids'] == filt['meta']['agent_ids']
    rp, rv = raw['agent_pos'][0].numpy(), raw['agent_valid'][0].numpy()
    fp, fv = filt['agent_pos'][0].numpy(), filt['agent_valid'][0].numpy()
    np.testing.assert_array_equal(rv, fv)                              # the same steps observed
    # raw: the vehicle rows as recorded (the default, what the checkpoints trained on)
    veh = scene.vehicle
    first = raw['meta']['agent_ids'][0]
    rows = veh.take((veh.track_id == first) & (veh.timestamp <= veh.timestamp.min() + 4.95))
    origin = np.asarray(raw['meta']['origin'])
    np.testing.assert_allclose(rp[0][rv[0]], rows.position[:, :2] - origin, atol=1e-4)
    assert not np.allclose(rp[rv], fp[fv], atol=1e-3)
    assert _jerk(fp, fv) < 0.5 * _jerk(rp, rv)
    np.testing.assert_array_equal(raw['target'].numpy(), filt['target'].numpy())
    # a sample cached raw is never served for the filtered run
    assert cache_key(tmp_path, 'val', 's0', raw_cfg) != cache_key(tmp_path, 'val', 's0', filt_cfg)
