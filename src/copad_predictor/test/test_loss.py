"""Loss terms against hand-computed values, and overfitting a few scenes."""
import math

import pytest
import torch

from copad_predictor.data.batch import Batch
from copad_predictor.loss import copad_loss
from copad_predictor.model import CoPAD


def _one_agent_batch(heading=0.0):
    f = 50
    y_local = torch.stack((torch.arange(1, f + 1).float(), torch.zeros(f)), -1)   # (F, 2)
    c, s = math.cos(heading), math.sin(heading)
    rot = torch.tensor([[c, -s], [s, c]])
    frame = torch.tensor([5.0, -3.0])
    target = y_local @ rot.T + frame
    z = lambda *sh, **kw: torch.zeros(*sh, **kw)  # noqa: E731
    batch = Batch(agent_pos=z(1, 1, 1, 50, 2), agent_valid=torch.ones(1, 1, 1, 50, dtype=torch.bool),
                  agent_heading=z(1, 1, 1, 50), lane_light=z(1, 1, 50, dtype=torch.long),
                  agent_type=z(1, 1, dtype=torch.long), agent_mask=torch.ones(1, 1, dtype=torch.bool),
                  predict_mask=torch.ones(1, 1, dtype=torch.bool), frame_pos=frame[None, None],
                  frame_heading=torch.tensor([[heading]]), lane_pos=z(1, 1, 2), lane_vec=z(1, 1, 2),
                  lane_attr=z(1, 1, 4, dtype=torch.long), lane_mask=z(1, 1, dtype=torch.bool),
                  target=target[None, None], target_valid=torch.ones(1, 1, f, dtype=torch.bool),
                  is_target_agent=torch.ones(1, 1, dtype=torch.bool),
                  is_av=z(1, 1, dtype=torch.bool))
    loc = torch.stack((y_local, y_local + torch.tensor([1.0, 0.0])))[None, None]    # (1,1,2,F,2)
    out = {'loc': loc, 'scale': torch.ones_like(loc), 'logits': torch.zeros(1, 1, 2),
           'anchors': loc[:, :, :, [24, 49]]}
    return batch, out


@pytest.mark.parametrize('heading', [0.0, 1.3])
def test_loss_terms_hand_computed(tiny, heading):
    batch, out = _one_agent_batch(heading)
    cfg = tiny(num_modes=2, cls_target='soft', anchor_loss_weight=0.5)
    res = copad_loss(out, batch, cfg)
    assert res['num_agents'] == 1
    assert float(res['reg']) == pytest.approx(2 * math.log(2.0), abs=1e-5)   # log(2b) per axis
    p = torch.softmax(torch.tensor([0.0, -1.0]), 0)                          # -L2sum / steps
    assert float(res['cls']) == pytest.approx(float(-(p * math.log(0.5)).sum()), abs=1e-5)
    assert float(res['anchor']) == pytest.approx(0.0, abs=1e-5)
    hard = copad_loss(out, batch, tiny(num_modes=2, cls_target='hard'))
    assert float(hard['cls']) == pytest.approx(math.log(2.0), abs=1e-5)
    # Anchors of the best mode off by (1, 0) at both anchors: Huber(1) = 0.5 each.
    out['anchors'] = out['anchors'] + torch.tensor([1.0, 0.0])
    res = copad_loss(out, batch, cfg)
    assert float(res['anchor']) == pytest.approx(0.5, abs=1e-5)
    assert float(res['loss']) == pytest.approx(float(res['reg'] + res['cls'] + 0.5 * 0.5), abs=1e-5)


def test_loss_ignores_agents_without_target(tiny):
    batch, out = _one_agent_batch()
    batch.target_valid[:] = False
    res = copad_loss(out, batch, tiny(num_modes=2))
    assert res['num_agents'] == 0 and float(res['loss']) == 0.0
    batch, out = _one_agent_batch()
    batch.predict_mask[:] = False
    assert copad_loss(out, batch, tiny(num_modes=2))['num_agents'] == 0


def test_loss_decreases_when_overfitting(tiny, batch_factory):
    torch.manual_seed(0)
    cfg = tiny(hidden_dim=32, step_dim=16)
    batch = batch_factory(cfg, scenes=((4, 0), (3, 1)))
    model = CoPAD(cfg)
    opt = torch.optim.AdamW(model.parameters(), lr=3e-3)
    losses = []
    for _ in range(60):
        res = copad_loss(model(batch), batch, cfg)
        opt.zero_grad()
        res['loss'].backward()
        opt.step()
        losses.append(float(res['loss'].detach()))
    assert losses[-1] < 0.5 * losses[0], losses[::10]


def test_best_mode_by_path_or_endpoint():
    """Mode 0 follows the truth and swerves 3 m in its last 5 steps; mode 1 runs 1 m beside it
    all the way: the path criterion picks mode 0, the endpoint criterion mode 1; with the future
    cut short (last 10 steps invalid) the endpoint is the last valid step, where mode 0 is exact."""
    from copad_predictor.loss import best_mode
    f = 50
    y = torch.stack((torch.arange(1, f + 1).float(), torch.zeros(f)), -1)[None]    # (1, F, 2)
    swerve = y.clone()
    swerve[0, -5:, 1] = 3.0
    beside = y + torch.tensor([0.0, 1.0])
    loc = torch.stack((swerve[0], beside[0]))[None]                              # (1, 2, F, 2)
    valid = torch.ones(1, f, dtype=torch.bool)
    best, dist = best_mode(loc, y, valid, 'path')
    assert int(best) == 0 and dist[0].tolist() == pytest.approx([15 / 50, 1.0])
    best, dist = best_mode(loc, y, valid, 'endpoint')
    assert int(best) == 1 and dist[0].tolist() == pytest.approx([3.0, 1.0])
    valid[0, -10:] = False
    best, dist = best_mode(loc, y, valid, 'endpoint')
    assert int(best) == 0 and dist[0].tolist() == pytest.approx([0.0, 1.0])


def test_endpoint_winner_changes_which_mode_is_regressed(tiny):
    batch, out = _one_agent_batch()
    # mode 0 = the truth but 3 m off over the last 5 steps; mode 1 = 1 m beside it
    out['loc'][0, 0, 0, -5:, 1] = 3.0
    out['loc'][0, 0, 1] += torch.tensor([-1.0, 1.0])          # was the truth + (1, 0)
    path = copad_loss(out, batch, tiny(num_modes=2, best_mode_by='path'))
    end = copad_loss(out, batch, tiny(num_modes=2, best_mode_by='endpoint'))
    # Laplace NLL with b = 1: log 2 per axis + |error|; mode 0 errs 3 m on 5 of 50 steps
    assert float(path['reg']) == pytest.approx(2 * math.log(2.0) + 15 / 50, abs=1e-5)
    assert float(end['reg']) == pytest.approx(2 * math.log(2.0) + 1.0, abs=1e-5)
    with pytest.raises(ValueError, match='best_mode_by'):
        tiny(best_mode_by='final')


@pytest.mark.parametrize('heading', [0.0, 1.3])
def test_endpoint_term_hand_computed(tiny, heading):
    """endpoint_loss_weight: Huber of the winner's trajectory at the last valid step (0 by
    default, so the paper's loss is unchanged)."""
    batch, out = _one_agent_batch(heading)
    base = copad_loss(out, batch, tiny(num_modes=2))
    assert float(base['endpoint']) == 0.0
    # the winner (mode 0) ends 3 m off along x, its anchors untouched; the last step is valid
    out['loc'][0, 0, 0, -1] += torch.tensor([3.0, 0.0])
    cfg = tiny(num_modes=2, endpoint_loss_weight=2.0)
    res = copad_loss(out, batch, cfg)
    assert float(res['endpoint']) == pytest.approx(3.0 - 0.5, abs=1e-5)     # Huber(3), delta 1
    assert float(res['loss']) == pytest.approx(
        float(res['reg'] + res['cls'] + res['anchor'] + 2.0 * res['endpoint']), abs=1e-5)
    # with the final step missing, the last valid step (49th) is scored: on target there
    batch.target_valid[0, 0, -1] = False
    res = copad_loss(out, batch, cfg)
    assert float(res['endpoint']) == pytest.approx(0.0, abs=1e-5)


def test_turning_agents_by_endpoint_direction():
    from copad_predictor.loss import turning_agents
    f = 50
    t = torch.arange(1, f + 1).float()
    straight = torch.stack((t, torch.zeros(f)), -1)
    lane_change = torch.stack((t, 3.5 * torch.clamp(t / 30, max=1)), -1)        # 4 deg at 50 m
    right = torch.stack((torch.clamp(t, max=10), -torch.clamp(t - 10, min=0)), -1)  # ends (10,-40)
    standing_jitter = torch.stack((0.1 * torch.ones(f), 0.3 * torch.ones(f)), -1)  # 72 deg, 0.3 m
    y = torch.stack((straight, lane_change, right, standing_jitter))
    valid = torch.ones(4, f, dtype=torch.bool)
    assert turning_agents(y, valid, 30.0, 5.0).tolist() == [False, False, True, False]
    valid[2, 25:] = False                     # the endpoint is the last valid step: (10, -15)
    assert turning_agents(y, valid, 30.0, 5.0).tolist() == [False, False, True, False]


def test_turn_loss_weight_is_a_weighted_mean_over_agents(tiny):
    # two agents: one straight, fitted exactly by mode 0; one turning right, every mode 2 m off
    batch, out = _one_agent_batch()
    f = 50
    t = torch.arange(1, f + 1).float()
    right = torch.stack((torch.clamp(t, max=10), -torch.clamp(t - 10, min=0)), -1)
    b2 = Batch(**{k: torch.cat((v, v), dim=1) if torch.is_tensor(v) and v.dim() >= 2 and
                  v.shape[1] == 1 else v for k, v in vars(batch).items()})
    b2.target[0, 1] = right + b2.frame_pos[0, 1]
    loc = out['loc'].repeat(1, 2, 1, 1, 1).clone()
    loc[0, 1] = right + torch.tensor([0.0, 2.0])
    out2 = {'loc': loc, 'scale': torch.ones_like(loc), 'logits': torch.zeros(1, 2, 2),
            'anchors': loc[:, :, :, [24, 49]]}
    cfg1 = tiny(num_modes=2, endpoint_loss_weight=1.0)
    base = copad_loss(out2, b2, cfg1)
    assert copad_loss(out2, b2, tiny(num_modes=2, endpoint_loss_weight=1.0,
                                     turn_loss_weight=1.0))['loss'] == base['loss']
    w3 = copad_loss(out2, b2, tiny(num_modes=2, endpoint_loss_weight=1.0, turn_loss_weight=3.0))
    # per-agent terms: straight agent reg 2 log 2, endpoint 0; turning agent reg 2 log 2 + 2,
    # endpoint Huber(2) = 1.5; weighted means with weights (1, 1) and (1, 3)
    r0, r1 = 2 * math.log(2.0), 2 * math.log(2.0) + 2.0
    assert float(base['reg']) == pytest.approx((r0 + r1) / 2, abs=1e-4)
    assert float(w3['reg']) == pytest.approx((r0 + 3 * r1) / 4, abs=1e-4)
    assert float(base['endpoint']) == pytest.approx(1.5 / 2, abs=1e-4)
    assert float(w3['endpoint']) == pytest.approx(3 * 1.5 / 4, abs=1e-4)
    assert float(w3['loss']) > float(base['loss'])
    with pytest.raises(ValueError):
        tiny(turn_loss_weight=0.0)


def test_default_yaml_is_the_dump_of_every_default():
    # config/default.yaml says it holds every field of CoPADConfig: it must not go stale
    import dataclasses
    from pathlib import Path

    import yaml

    from copad_predictor.config import CoPADConfig
    path = Path(__file__).resolve().parents[1] / 'copad_predictor' / 'config' / 'default.yaml'
    assert yaml.safe_load(path.read_text()) == dataclasses.asdict(CoPADConfig())
