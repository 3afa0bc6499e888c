"""Network structure and behaviour: shapes, masks, invariance, ablation switches, PTA."""
import math

import numpy as np
import pytest
import torch

from copad_dataset.scene import LaneSegmentData
from copad_predictor.config import CoPADConfig
from copad_predictor.data.features import build_inputs_from_histories
from copad_predictor.model import CoPAD, count_parameters
from copad_predictor.model.decoder import interpolation_matrix
from copad_predictor.model.pta import PastTimeAttention
from copad_predictor.predict import predict


def test_output_shapes_and_probabilities(tiny, batch_factory):
    cfg = tiny()
    batch = batch_factory(cfg)
    out = CoPAD(cfg).eval()(batch)
    b, n = batch.agent_mask.shape
    assert out['loc'].shape == (b, n, 6, 50, 2)
    assert out['scale'].shape == (b, n, 6, 50, 2)
    assert out['logits'].shape == (b, n, 6)
    assert out['anchors'].shape == (b, n, 6, 2, 2)
    assert (out['scale'] > 1e-3).all()
    probs = torch.softmax(out['logits'], -1)
    assert torch.allclose(probs.sum(-1), torch.ones(b, n), atol=1e-6)
    assert batch.agent_mask[1].sum() == 3 and not batch.agent_mask[1, 3:].any()


def test_padding_agents_do_not_change_real_agents(tiny, batch_factory):
    """Scene 1 alone and batched with a bigger scene (so padded) give the same outputs."""
    cfg = tiny()
    model = CoPAD(cfg).eval()
    both = batch_factory(cfg, scenes=((6, 0), (3, 1)))
    alone = batch_factory(cfg, scenes=((3, 1),))
    with torch.no_grad():
        a = model(both)['loc'][1, :3]
        b = model(alone)['loc'][0, :3]
    assert torch.allclose(a, b, atol=1e-4)


def _lanes(rot, shift):
    lanes = []
    for k, y in enumerate((-3.5, 0.0, 3.5)):
        pts = np.stack((np.linspace(-60, 60, 13), np.full(13, y)), 1)
        lanes.append(LaneSegmentData(lane_id=f'l{k}', centerline=pts @ rot.T + shift,
                                     turn_direction='LEFT' if k == 0 else 'NONE',
                                     has_traffic_control=k == 1))
    lanes.append(LaneSegmentData(lane_id='v', centerline=np.stack(
        (np.full(13, 5.0), np.linspace(-60, 60, 13)), 1) @ rot.T + shift, is_intersection=True))
    return lanes


def _histories(rng, n=5, t=50):
    start = rng.uniform(-30, 30, (n, 2))
    vel = rng.normal(0, 6, (n, 2))
    curve = rng.normal(0, 0.3, (n, 2))
    tt = (np.arange(t) - (t - 1)) * 0.1
    pos = start[:, None] + vel[:, None] * tt[None, :, None] + curve[:, None] * tt[None, :, None] ** 2
    valid = rng.random((n, t)) > 0.1
    valid[:, -1] = True
    heading = np.arctan2(vel[:, 1], vel[:, 0])[:, None].repeat(t, 1)
    return pos, valid, heading


@pytest.mark.parametrize('fusion', ['kf', 'ic'])
def test_rotation_translation_equivariance(tiny, fusion):
    cfg = tiny(fusion=fusion, dropout=0.0)
    model = CoPAD(cfg).eval()
    rng = np.random.default_rng(3)
    pos, valid, heading = _histories(rng)
    rpos, rvalid, rheading = _histories(rng)
    ids, types = [f'a{i}' for i in range(5)], ['VEHICLE'] * 5
    lights = {'l1': 'RED'}
    base = np.array([419900.0, 4731000.0])

    def run(rot, shift, angle):
        tf = lambda p: (p @ rot.T) + shift + base  # noqa: E731
        batch = build_inputs_from_histories(
            ids, types, tf(pos), valid, heading + angle, _lanes(rot, shift + base), lights,
            origin=shift + base + np.array([1.0, -2.0]), cfg=cfg,
            roadside=(tf(rpos), rvalid, rheading + angle))
        return predict(model, batch)

    ident = run(np.eye(2), np.zeros(2), 0.0)
    ang = 0.9
    rot = np.array([[math.cos(ang), -math.sin(ang)], [math.sin(ang), math.cos(ang)]])
    shift = np.array([37.0, -12.0])
    moved = run(rot, shift, ang)
    expected = (ident.trajectories - base) @ rot.T + shift + base
    assert np.abs(moved.trajectories - expected).max() < 2e-3
    assert np.allclose(moved.probabilities, ident.probabilities, atol=1e-5)
    # And the predictions do depend on the scene (not a constant).
    assert np.abs(ident.trajectories[0] - ident.trajectories[1]).max() > 0.1


def _modules(model):
    return {type(m).__name__ for m in model.modules()}


def test_ablation_switches_change_structure(tiny):
    base = CoPAD(tiny())
    p0 = count_parameters(base)
    # Fusion: ia/ic have two encoders (doubling the encoder), ic adds a projection.
    ia, ic, none = CoPAD(tiny(fusion='ia')), CoPAD(tiny(fusion='ic')), CoPAD(tiny(fusion='none'))
    assert len(base.encoders) == 1 and len(none.encoders) == 1
    assert len(ia.encoders) == 2 and ia.view_fusion.mode == 'ia'
    assert len(ic.encoders) == 2 and hasattr(ic.view_fusion, 'proj')
    enc = count_parameters(base.encoders)
    assert count_parameters(ia) == p0 + enc
    assert count_parameters(ic) > count_parameters(ia)
    assert count_parameters(none) == p0
    # PTA off: no attention projections in the PTA layers.
    nopta = CoPAD(tiny(pta=False))
    assert all(not hasattr(l, 'q') for l in nopta.encoders[0].pta_layers)
    assert all(hasattr(l, 'q') for l in base.encoders[0].pta_layers)
    assert count_parameters(nopta) < p0
    # Mode attention off: the module is absent.
    noma = CoPAD(tiny(mode_attention=False))
    assert noma.mode_attention is None and 'ModeAttention' in _modules(base)
    assert 'ModeAttention' not in _modules(noma)
    # Anchors: head output width 2 * A, and none for A = 0.
    for a in (1, 2, 3):
        m = CoPAD(tiny(num_anchors=a))
        assert m.decoder.anchor_head[-1].out_features == 2 * a
    assert CoPAD(tiny(num_anchors=0)).decoder.anchor_head is None


def test_anchor_steps_and_interpolation():
    assert CoPADConfig(num_anchors=2).anchor_steps == (25, 50)
    assert CoPADConfig(num_anchors=3).anchor_steps == (17, 33, 50)
    assert CoPADConfig(num_anchors=1).anchor_steps == (50,)
    w = interpolation_matrix((25, 50), 50)
    anchors = torch.tensor([[10.0, 2.0], [30.0, -4.0]])
    prior = w @ anchors
    assert torch.allclose(prior[24], anchors[0]) and torch.allclose(prior[49], anchors[1])
    assert torch.allclose(prior[11], anchors[0] * 12 / 25)               # from the origin
    assert torch.allclose(prior[36], anchors[0] + (anchors[1] - anchors[0]) * 12 / 25)
    assert interpolation_matrix((), 50).shape == (50, 0)


def test_mixer_token_mixing_equals_the_mlp_over_the_transposed_tokens():
    """MixerBlock.mix_tokens (token-major products, the fast path) is the token MLP applied to
    the transposed tokens: same outputs and same gradients."""
    from copad_predictor.model.decoder import MixerBlock
    torch.manual_seed(3)
    block = MixerBlock(tokens=10, dim=16, token_ratio=2, channel_ratio=2, dropout=0.0)
    z = torch.randn(2, 3, 6, 10, 16, requires_grad=True)
    fast = block.mix_tokens(z)
    literal = block.token_mlp(z.transpose(-1, -2)).transpose(-1, -2)
    assert fast.shape == z.shape
    assert torch.allclose(fast, literal, atol=1e-6)
    g = torch.randn_like(fast)
    ga = torch.autograd.grad(fast, [z, *block.token_mlp.parameters()], g)
    gb = torch.autograd.grad(literal, [z, *block.token_mlp.parameters()], g)
    assert all(torch.allclose(a, b, atol=1e-5) for a, b in zip(ga, gb))


@pytest.mark.parametrize('mode', ['auto', 'motion', 'theta'])
def test_step_headings_of_the_last_steps_are_the_tail_of_all(mode):
    """``last=q`` (the streaming encoder's newest step) gives exactly the last q columns of the
    whole output, with gaps, agents that stand still and windows shorter than the lookback."""
    from copad_predictor.model.geometry import step_headings
    g = torch.Generator().manual_seed(3)
    for t in (1, 5, 21, 50):
        pos = torch.cumsum(torch.randn(4, 7, t, 2, generator=g) * 0.8, dim=-2)
        pos[0, 0] = 2.0                                           # stands still
        valid = torch.rand(4, 7, t, generator=g) > 0.25
        theta = torch.rand(4, 7, t, generator=g) * 6.0 - 3.0
        full = step_headings(pos, valid, theta, 20, 1.0, mode)
        for q in (1, 3, t):
            tail = step_headings(pos, valid, theta, 20, 1.0, mode, last=q)
            assert torch.equal(tail, full[..., t - min(q, t):]), (t, q)


def test_pta_matches_literal_equation():
    """Equations 4-5 with a Python loop and the repeated query == the batched module and the
    one-step (streaming) form. Branch rule: MLP where the window [t - k_p, t - 1] holds no
    observed step (the window is cut at the first step), MHCA otherwise."""
    torch.manual_seed(1)
    kp, d, h = 4, 8, 2
    pta = PastTimeAttention(d, h, kp, dropout=0.0, ffn_ratio=2).eval()
    x = torch.randn(3, 12, d)
    valid = torch.rand(3, 12) > 0.2
    valid[0, 3:8] = False                       # a gap longer than k_p: MLP branch again at 8
    with torch.no_grad():
        got, kv = pta(x, valid, return_kv=True)
        xn = pta.norm(x)
        c = d // h
        rows, branches = [], []
        for t in range(12):
            lo = max(0, t - kp)
            m = valid[:, lo:t]                                               # (A, w)
            w = t - lo
            q = pta.q(xn[:, t])[:, None].repeat(1, max(w, 1), 1)             # R(d_t): (A, w, d)
            kvw = pta.kv(xn[:, lo:t])                                        # C(d_t, kp)
            k, v = kvw[..., :d], kvw[..., d:]
            outs = []
            for head in range(h):
                sl = slice(head * c, (head + 1) * c)
                if w == 0:
                    outs.append(torch.zeros(3, 1, c))
                    continue
                s = q[..., sl] @ k[..., sl].transpose(1, 2) / math.sqrt(c)  # (A, w, w)
                a = torch.softmax(s.masked_fill(~m[:, None], -1e9), -1) * m[:, None]
                outs.append(a @ v[..., sl])                                  # w equal rows
            o = torch.cat(outs, -1)
            assert torch.allclose(o, o[:, :1].expand_as(o), atol=1e-6)
            has = m.any(dim=1, keepdim=True)
            upd = torch.where(has, pta.out(o[:, 0]), pta.mlp(xn[:, t]))
            branches.append(has)
            rows.append(x[:, t] + upd)
        ref = pta.ffn(torch.stack(rows, 1))
        assert torch.allclose(got, ref, atol=1e-5)
        assert not bool(branches[0].any()) and not bool(branches[8][0])       # MLP branches
        assert bool(branches[5][1]) or bool(branches[5][2])                  # MHCA branches
        # one-step form, fed the cached keys/values of the window (padded at the start)
        for t in range(12):
            lo = t - kp
            idx = torch.arange(lo, t).clamp(min=0)
            pv = valid[:, idx] & (torch.arange(lo, t) >= 0)[None]
            out, _ = pta.step(x[:, t], kv[:, idx], pv)
            assert torch.allclose(out, got[:, t], atol=1e-5)


def test_pta_disabled_ignores_the_past():
    pta = PastTimeAttention(8, 2, 3, dropout=0.0, ffn_ratio=2, enabled=False).eval()
    x = torch.randn(2, 10, 8)
    y = x.clone()
    y[:, :5] += torch.randn(2, 5, 8)                   # change the past only
    v = torch.ones(2, 10, dtype=torch.bool)
    with torch.no_grad():
        assert torch.allclose(pta(x, v)[:, 5:], pta(y, v)[:, 5:])
    on = PastTimeAttention(8, 2, 3, dropout=0.0, ffn_ratio=2, enabled=True).eval()
    with torch.no_grad():
        assert not torch.allclose(on(x, v)[:, 5:8], on(y, v)[:, 5:8])


def test_edge_cases_single_agent_short_history_empty_map(tiny):
    cfg = tiny()
    model = CoPAD(cfg).eval()
    rng = np.random.default_rng(0)
    pos, valid, heading = _histories(rng, n=3)
    valid[1] = False
    valid[1, -1] = True                     # one observed step
    valid[2] = False
    valid[2, -2:] = True                    # two observed steps
    batch = build_inputs_from_histories(['a', 'b', 'c'], ['VEHICLE', 'PEDESTRIAN', 'BICYCLE'],
                                        pos, valid, heading, None, None, np.zeros(2), cfg)
    assert batch.predict_mask.tolist() == [[True, False, True]]
    assert batch.lane_mask.shape[1] == 1 and not batch.lane_mask.any()
    res = predict(model, batch)
    assert res.trajectories.shape == (3, 6, 50, 2) and np.isfinite(res.trajectories).all()
    # A single agent, no map.
    one = build_inputs_from_histories(['a'], ['VEHICLE'], pos[:1], valid[:1], heading[:1],
                                      [], {}, np.zeros(2), cfg)
    res = predict(model, one)
    assert res.trajectories.shape == (1, 6, 50, 2) and np.isfinite(res.trajectories).all()
    assert np.allclose(res.probabilities.sum(-1), 1.0)


def test_gradients_flow_and_are_finite(tiny, batch_factory):
    from copad_predictor.loss import copad_loss
    cfg = tiny()
    model = CoPAD(cfg)
    batch = batch_factory(cfg)
    loss = copad_loss(model(batch), batch, cfg)['loss']
    loss.backward()
    grads = [p.grad for p in model.parameters() if p.requires_grad]
    assert all(g is None or torch.isfinite(g).all() for g in grads)
    assert sum(g is not None and g.abs().sum() > 0 for g in grads) > 0.9 * len(grads)


def test_default_config_size():
    n = count_parameters(CoPAD(CoPADConfig()))
    assert 3.0e6 <= n <= 3.4e6
