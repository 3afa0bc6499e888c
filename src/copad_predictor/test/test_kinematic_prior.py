"""The decoder's kinematic prior (constant-velocity future in the agent frame)."""
import math

import torch

from copad_predictor.model.kinematic_prior import agent_frame_velocity, constant_velocity_future


def test_straight_line_gives_forward_speed_in_the_agent_frame():
    theta = 0.7
    t = torch.arange(50, dtype=torch.float32)
    pos = torch.stack((2.0 * t * math.cos(theta), 2.0 * t * math.sin(theta)), -1)  # 2 m / step
    agent_pos = pos[None, None, None]                              # (B=1, V=1, N=1, T, 2)
    valid = torch.ones(1, 1, 1, 50, dtype=torch.bool)
    valid[..., -3] = False                                         # a missing step is fine
    cos, sin = torch.full((1, 1), math.cos(theta)), torch.full((1, 1), math.sin(theta))
    v, gap = agent_frame_velocity(agent_pos, valid, cos, sin, fit_steps=10)
    assert torch.allclose(v, torch.tensor([[[2.0, 0.0]]]), atol=1e-4) and int(gap) == 0
    fut = constant_velocity_future(v, 50)
    assert fut.shape == (1, 1, 50, 2) and torch.allclose(fut[0, 0, -1], torch.tensor([100.0, 0.0]),
                                                         atol=1e-2)


def test_agents_seen_once_have_no_velocity_and_views_combine():
    pos = torch.zeros(1, 2, 2, 50, 2)
    valid = torch.zeros(1, 2, 2, 50, dtype=torch.bool)
    valid[0, 0, 0, -1] = True                                      # agent 0: one observation
    pos[0, 0, 1, -10:, 0] = torch.arange(10.0)                     # agent 1: view 0 ...
    valid[0, 0, 1, -10:-5] = True
    pos[0, 1, 1, -10:, 0] = torch.arange(10.0)                     # ... and view 1 continue
    valid[0, 1, 1, -5:] = True
    one = torch.ones(1, 2)
    v, gap = agent_frame_velocity(pos, valid, one, 0 * one, fit_steps=10)
    assert torch.allclose(v[0, 0], torch.zeros(2)) and torch.allclose(v[0, 1], torch.tensor([1.0, 0]))
    assert gap.tolist() == [[0, 0]]


def test_prior_is_the_constant_velocity_baseline_also_for_agents_last_seen_earlier():
    # Agents with gaps and with their last observation 0..30 steps before the final history
    # step: the prior (agent frame, from the last observed position) put back into the scene
    # frame is baseline.constant_velocity's forecast, which fits the last 10 *observed* steps
    # and extrapolates from the last one over the steps in between.
    from copad_predictor.baseline import constant_velocity
    g = torch.Generator().manual_seed(3)
    n, t = 40, 50
    pos = torch.cumsum(torch.randn(n, t, 2, generator=g, dtype=torch.float64) * 0.3 + 1.0, 1)
    valid = torch.rand(n, t, generator=g) < 0.7
    for i in range(n):
        valid[i, t - (i % 31):] = False                       # last seen i % 31 steps before
    valid[0] = False                                          # never observed
    valid[1] = False
    valid[1, 20] = True                                       # seen once
    theta = torch.rand(n, generator=g, dtype=torch.float64) * 6.28 - 3.14
    cos, sin = torch.cos(theta)[None], torch.sin(theta)[None]
    v, gap = agent_frame_velocity(pos[None, None], valid[None, None], cos, sin, fit_steps=10)
    fut = constant_velocity_future(v, 50, gap)[0]                         # (N, F, 2) agent frame
    world = torch.stack((cos[0, :, None] * fut[..., 0] - sin[0, :, None] * fut[..., 1],
                         sin[0, :, None] * fut[..., 0] + cos[0, :, None] * fut[..., 1]), -1)
    traj, _, _ = constant_velocity(pos.numpy(), valid.numpy(), future_steps=50, num_modes=1)
    for i in range(2, n):
        last = int(torch.nonzero(valid[i]).max())
        assert int(gap[0, i]) == t - 1 - last
        expect = torch.from_numpy(traj[i, 0]) - pos[i, last]
        assert torch.allclose(world[i], expect, atol=1e-6), i
    assert torch.equal(fut[0], torch.zeros(50, 2)) and torch.equal(fut[1], torch.zeros(50, 2))
