"""Config handling and checkpoint round trip / mismatch messages."""
import pytest
import torch

from copad_predictor.checkpoint import load_checkpoint, load_model, save_checkpoint
from copad_predictor.config import ConfigMismatchError, CoPADConfig
from copad_predictor.model import CoPAD


def test_overrides_and_yaml(tmp_path):
    cfg = CoPADConfig().with_overrides(['fusion=ia', 'pta=false', 'num_anchors=3', 'lr=1e-3'])
    assert (cfg.fusion, cfg.pta, cfg.num_anchors, cfg.lr) == ('ia', False, 3, 1e-3)
    with pytest.raises(ConfigMismatchError, match='nonsense'):
        cfg.with_overrides(['nonsense=1'])
    with pytest.raises(ValueError, match='fusion'):
        cfg.with_overrides(['fusion=xx'])
    p = tmp_path / 'c.yaml'
    p.write_text('hidden_dim: 64\nmode_attention: false\n')
    y = CoPADConfig.load_yaml(p)
    assert y.hidden_dim == 64 and not y.mode_attention and y.step_dim == 128
    cfg.save_yaml(tmp_path / 'full.yaml')
    assert CoPADConfig.load_yaml(tmp_path / 'full.yaml') == cfg


def test_checkpoint_round_trip(tiny, batch_factory, tmp_path):
    cfg = tiny()
    model = CoPAD(cfg).eval()
    path = save_checkpoint(tmp_path / 'a.pt', model, cfg, metrics={'minADE': 1.0}, epoch=3)
    loaded, cfg2, ckpt = load_model(path)
    assert cfg2 == cfg and ckpt['metrics'] == {'minADE': 1.0} and ckpt['epoch'] == 3
    assert ckpt['code_version']['package']
    batch = batch_factory(cfg)
    with torch.no_grad():
        assert torch.equal(model(batch)['loc'], loaded(batch)['loc'])


def test_checkpoint_mismatch_names_fields(tiny, tmp_path):
    cfg = tiny()
    path = save_checkpoint(tmp_path / 'a.pt', CoPAD(cfg), cfg)
    ckpt = torch.load(path, weights_only=False)
    # A field the code does not know.
    bad = dict(ckpt, config={**ckpt['config'], 'warp_drive': 9})
    torch.save(bad, tmp_path / 'b.pt')
    with pytest.raises(ConfigMismatchError, match='warp_drive') as e:
        load_model(tmp_path / 'b.pt')
    assert e.value.fields == ['warp_drive']
    # A field the code needs but the checkpoint lacks.
    cfgd = dict(ckpt['config'])
    del cfgd['pta_kp']
    torch.save(dict(ckpt, config=cfgd), tmp_path / 'c.pt')
    with pytest.raises(ConfigMismatchError, match='pta_kp'):
        load_model(tmp_path / 'c.pt')
    # A training-only field added later: a config stored before it loads with the old value.
    cfgd = {k: v for k, v in ckpt['config'].items() if k != 'best_mode_by'}
    torch.save(dict(ckpt, config={**cfgd, 'best_mode_by': 'endpoint'}), tmp_path / 'g.pt')
    assert load_checkpoint(tmp_path / 'g.pt')[1].best_mode_by == 'endpoint'
    torch.save(dict(ckpt, config=cfgd), tmp_path / 'g.pt')
    assert load_checkpoint(tmp_path / 'g.pt')[1].best_mode_by == 'path'
    # Differs from what the caller expects.
    with pytest.raises(ConfigMismatchError, match='num_anchors') as e:
        load_checkpoint(path, expected_config=cfg.replace(num_anchors=3))
    assert e.value.fields == ['num_anchors']
    # Weights that do not fit the stored config.
    torch.save(dict(ckpt, config={**ckpt['config'], 'mode_attention': False}), tmp_path / 'd.pt')
    with pytest.raises(ConfigMismatchError, match='mode_attention'):
        load_model(tmp_path / 'd.pt')
    torch.save(dict(ckpt, config={**ckpt['config'], 'hidden_dim': 32}), tmp_path / 'e.pt')
    with pytest.raises(ConfigMismatchError, match='weights do not fit'):
        load_model(tmp_path / 'e.pt')
    # A different model format.
    torch.save(dict(ckpt, code_version={'package': '0', 'model_format': -1}), tmp_path / 'f.pt')
    with pytest.raises(ConfigMismatchError, match='model_format'):
        load_model(tmp_path / 'f.pt')


def test_config_stored_as_plain_json_values(tiny):
    """The stored config is generic over CoPADConfig's fields: dataclass -> plain values -> JSON
    -> the same config (what the shipping format writes)."""
    import dataclasses
    import json

    from copad_predictor.checkpoint import config_from_dict, config_to_dict
    cfg = tiny(fusion='ia', fusion_config={'gate': {'max_distance': 3.0}})
    d = config_to_dict(cfg)
    assert set(d) == {f.name for f in dataclasses.fields(CoPADConfig)}
    assert config_from_dict(json.loads(json.dumps(d))) == cfg
    with pytest.raises(ConfigMismatchError, match='not a mapping'):
        config_from_dict([1, 2], 'x.pt')


def test_matching_weights_copy_what_fits_and_list_the_rest(tiny):
    """The warm start across a head change (``copad-train --init-matching``): every weight of
    the same name and shape is copied exactly, the new head's others keep their fresh values,
    and the old head's extra layer is named as not used."""
    from copad_predictor.checkpoint import CheckpointError, fit_matching_weights
    src_cfg = tiny().replace(num_mixer_layers=2, num_mode_layers=2, decoder_patch=5)
    dst_cfg = src_cfg.replace(num_mixer_layers=1, num_mode_layers=1, decoder_patch=10)
    torch.manual_seed(0)
    src = CoPAD(src_cfg).state_dict()
    torch.manual_seed(1)
    model = CoPAD(dst_cfg)
    fresh_before = {k: v.clone() for k, v in model.state_dict().items()}
    parts = fit_matching_weights(model, src, 'src.pt')
    got = model.state_dict()
    assert parts['copied'] and all(torch.equal(got[k], src[k]) for k in parts['copied'])
    assert all(torch.equal(got[k], fresh_before[k]) for k in parts['fresh'])
    assert set(parts['copied']) | set(parts['fresh']) == set(got)
    # what the patch size changes starts fresh; the encoder and the first layers are copied
    assert 'decoder.head.weight' in parts['fresh'] and 'decoder.patch_emb' in parts['fresh']
    assert 'decoder.mixer.0.channel_mlp.0.weight' in parts['copied']
    assert any(k.startswith('encoders.0.') for k in parts['copied'])
    assert 'mode_attention.layers.1.q.weight' in parts['dropped']
    assert 'decoder.mixer.1.norm1.weight' in parts['dropped']
    # nothing fits: not a warm start; a non-finite weight: refused as by fit_weights
    with pytest.raises(ConfigMismatchError, match='no weight'):
        fit_matching_weights(model, {'x.weight': torch.zeros(2)}, 'other.pt')
    bad = dict(src)
    bad['decoder.token_in.weight'] = torch.full_like(src['decoder.token_in.weight'], float('nan'))
    with pytest.raises(CheckpointError, match='non-finite'):
        fit_matching_weights(model, bad, 'bad.pt')


def test_every_shipped_checkpoint_loads_with_this_code():
    # A config field added for training must be in ADDED_TRAINING_FIELDS, or the stored
    # checkpoints stop loading and every predictor falls back to constant velocity.
    from pathlib import Path

    from copad_predictor.checkpoint import load_model
    from copad_predictor.inference import SHIPPED_CHECKPOINT
    shipped = sorted(Path(SHIPPED_CHECKPOINT).parent.glob('*.safetensors'))
    assert Path(SHIPPED_CHECKPOINT) in shipped
    for path in shipped:
        model, cfg, _ = load_model(path)
        assert sum(p.numel() for p in model.parameters()) > 0, path
