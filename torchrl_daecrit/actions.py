"""The holonomic action set of CrowdNav and the paper (Sec. VII-A).

81 actions: index 0 is stop, then for each of 16 headings ``j * pi / 8``
(j = 0..15; the paper's ``j/8`` is a typo) the 5 exponential speeds
``(e^(i/5) - 1) / (e - 1) * v_pref`` (i = 1..5), heading-major as in CrowdNav's
``build_action_space``. ``include_stop=False`` gives the 80-action variant.

A core module: the env (:class:`~torchrl_daecrit.envs.CrowdNavEnv`, which maps
an action index to a velocity) and the planners (one-step lookahead over the
same set, Sec. VII-A) both import it from here; :mod:`torchrl_daecrit.planning`
re-exports it as part of its public API.
"""
from __future__ import annotations

import math

import torch

__all__ = ["holonomic_action_set", "num_actions", "SPEED_SAMPLES", "ROTATION_SAMPLES"]

SPEED_SAMPLES = 5
ROTATION_SAMPLES = 16


def num_actions(include_stop: bool = True) -> int:
    return SPEED_SAMPLES * ROTATION_SAMPLES + int(include_stop)


def holonomic_action_set(
    v_pref: float = 1.0, include_stop: bool = True, dtype: torch.dtype = torch.float32
) -> torch.Tensor:
    """Velocities ``[A, 2]`` of the discrete action set (world frame, m/s)."""
    speeds = [(math.exp((i + 1) / SPEED_SAMPLES) - 1) / (math.e - 1) * v_pref for i in range(SPEED_SAMPLES)]
    headings = [j * 2 * math.pi / ROTATION_SAMPLES for j in range(ROTATION_SAMPLES)]
    vel = [(0.0, 0.0)] if include_stop else []
    for theta in headings:
        for s in speeds:
            vel.append((s * math.cos(theta), s * math.sin(theta)))
    return torch.tensor(vel, dtype=dtype)
