"""The step reward of the paper (Sec. VI-A), shared by the env and the planner.

``paper`` form::

    R = 1                    if the robot reaches its goal
        -0.25                if d_min <= 0 (collision)
        -0.1 + 0.5 d_min     if 0 < d_min <= 0.2 (discomfort)
        0                    otherwise

``crowdnav`` form: CrowdNav's discomfort term ``(d_min - 0.2) * 0.5 * dt``
(the same shape scaled by dt). Collision takes precedence over the goal, as in
CrowdNav's ``step``; a timeout gives 0 and is handled by the env.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

from .errors import ConfigError

__all__ = ["RewardConfig", "step_reward", "REWARD_FORMS"]

REWARD_FORMS = ("paper", "crowdnav")


@dataclass(frozen=True)
class RewardConfig:
    success: float = 1.0
    collision: float = -0.25
    discomfort_dist: float = 0.2
    discomfort_factor: float = 0.5
    form: str = "paper"

    def __post_init__(self):
        if self.form not in REWARD_FORMS:
            raise ConfigError(f"reward form {self.form!r} is not one of {REWARD_FORMS}")


def step_reward(
    reached: torch.Tensor, collided: torch.Tensor, d_min: torch.Tensor, dt: float, cfg: RewardConfig = RewardConfig()
) -> torch.Tensor:
    """Reward of one step from its outcome; all inputs broadcast, output float32.

    ``d_min`` is the closest boundary distance to any obstacle over the step
    (``+inf`` without obstacles); ``collided`` should be ``d_min < 0`` or an
    env-specific collision flag.
    """
    if cfg.form == "paper":
        discomfort = -0.1 + cfg.discomfort_factor * d_min
    else:
        discomfort = (d_min - cfg.discomfort_dist) * cfg.discomfort_factor * dt
    in_danger = (d_min >= 0) & (d_min < cfg.discomfort_dist)
    r = torch.where(in_danger, discomfort, torch.zeros_like(d_min))
    r = torch.where(reached, torch.full_like(r, cfg.success), r)
    r = torch.where(collided, torch.full_like(r, cfg.collision), r)
    return r.to(torch.float32)
