"""Registers ``torchrl_daecrit/CrowdNav-v0`` with gymnasium (cheap: no torch import).

Called by ``import torchrl_daecrit`` (gymnasium 1.x has no plugin loading), so
``import torchrl_daecrit; gymnasium.make("torchrl_daecrit/CrowdNav-v0")`` works, and so
does ``gymnasium.make("torchrl_daecrit:torchrl_daecrit/CrowdNav-v0")`` without the import.
"""
from __future__ import annotations

ENV_ID = "torchrl_daecrit/CrowdNav-v0"


def register_envs() -> None:
    import gymnasium

    if ENV_ID not in gymnasium.registry:
        gymnasium.register(
            id=ENV_ID,
            entry_point="torchrl_daecrit.envs.gym_adapter:CrowdNavGymEnv",
            max_episode_steps=None,
        )
