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
    v = agent_frame_velocity(agent_pos, valid, cos, sin, fit_steps=10)
    assert torch.allclose(v, torch.tensor([[[2.0, 0.0]]]), atol=1e-4)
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
    v = agent_frame_velocity(pos, valid, one, 0 * one, fit_steps=10)
    assert torch.allclose(v[0, 0], torch.zeros(2)) and torch.allclose(v[0, 1], torch.tensor([1.0, 0]))
