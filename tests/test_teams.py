"""Teams of learned robots (the paper's Algorithm 2; docs/teams.md)."""
from __future__ import annotations

import numpy as np
import torch

from torchrl_daecrit import keys as K
from torchrl_daecrit.envs.crowd import CrowdNavEnv
from torchrl_daecrit.envs.scenarios import Scenario


def _two_robot_env():
    env = CrowdNavEnv(batch_size=1, num_robots=2, obstacles=0, n_max=1, action_mode="velocity")
    case = Scenario(np.array([[0.0, 3.8], [2.0, -4.0]]), np.array([[0.0, 4.0], [2.0, 4.0]]), np.zeros((0, 2)), np.zeros((0, 2)))
    env.queue_cases([case])
    return env


def test_finished_robot_reports_its_last_move_then_parks_with_v_zero():
    env = _two_robot_env()
    td = env.reset()
    p0 = td[K.ROBOT_STATE][0, 0, :2].clone()
    td = env.step(td.set(K.ACTION, torch.tensor([[[0.0, 1.0], [0.0, 1.0]]])))["next"]
    assert td[K.SUCCESS][0, 0] and not td[K.DONE].any()
    # terminal step: the robot moved with (0, 1) and reports it, so p_t = p_{t-1} + dt v_t
    p1, v1 = td[K.ROBOT_STATE][0, 0, :2].clone(), td[K.ROBOT_STATE][0, 0, 2:4].clone()
    torch.testing.assert_close(v1, torch.tensor([0.0, 1.0]))
    torch.testing.assert_close(p1, p0 + env.dt * v1)
    # robot 1 sees robot 0 (its row 0) with the same, consistent state
    torch.testing.assert_close(td[K.TRUE_VEL][0, 1, 0], v1)
    # next step: parked where it is with v = 0, and its previous state is the terminal one
    td = env.step(td.set(K.ACTION, torch.tensor([[[1.0, 0.0], [0.0, 1.0]]])))["next"]
    torch.testing.assert_close(td[K.ROBOT_STATE][0, 0, :2], p1)
    torch.testing.assert_close(td[K.ROBOT_STATE][0, 0, 2:4], torch.zeros(2))
    torch.testing.assert_close(td[K.TRUE_PREV_POS][0, 1, 0], p1)
    torch.testing.assert_close(td[K.TRUE_PREV_VEL][0, 1, 0], v1)
    torch.testing.assert_close(td[K.TRUE_POS][0, 1, 0], td[K.TRUE_PREV_POS][0, 1, 0] + env.dt * td[K.TRUE_VEL][0, 1, 0])
    # and it stays there
    td = env.step(td.set(K.ACTION, torch.tensor([[[1.0, 0.0], [0.0, 1.0]]])))["next"]
    torch.testing.assert_close(td[K.TRUE_PREV_POS][0, 1, 0], p1)
    torch.testing.assert_close(td[K.TRUE_PREV_VEL][0, 1, 0], torch.zeros(2))
    torch.testing.assert_close(td[K.TRUE_POS][0, 1, 0], p1)


def test_single_robot_terminal_step_reports_the_applied_velocity_and_the_row_stays_frozen():
    env = CrowdNavEnv(batch_size=1, obstacles=0, n_max=1, action_mode="velocity")
    env.queue_cases([Scenario(np.array([[0.0, 3.8]]), np.array([[0.0, 4.0]]), np.zeros((0, 2)), np.zeros((0, 2)))])
    td = env.reset()
    td = env.step(td.set(K.ACTION, torch.tensor([[0.0, 1.0]])))["next"]
    assert td[K.DONE].all() and td[K.SUCCESS].all()
    torch.testing.assert_close(td[K.ROBOT_STATE][0, 2:4], torch.tensor([0.0, 1.0]))
    again = env.step(td.clone().set(K.ACTION, torch.tensor([[1.0, 0.0]])))["next"]
    torch.testing.assert_close(again[K.ROBOT_STATE], td[K.ROBOT_STATE])
