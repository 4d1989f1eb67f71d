"""Attacks that push each entry along one random unit direction per episode (shared helper).

Used by the held-out attacks ``slow_drift`` and ``ghost_offset`` (docs/attacks.md,
"Held-out attacks"): the direction is per-episode state, so TorchRL's partial-reset
merge keeps it for the rows that were not reset.
"""
from __future__ import annotations

import math

import torch
from torchrl.data import Unbounded

from .base import PositionAttack

__all__ = ["DirectionAttack", "random_unit"]


def random_unit(shape: torch.Size, generator: torch.Generator, dtype, device) -> torch.Tensor:
    """``[*shape, 2]`` unit vectors with uniform angles, from ``generator``."""
    angle = torch.rand(tuple(shape), generator=generator, dtype=torch.float64) * (2 * math.pi)
    return torch.stack([angle.cos(), angle.sin()], -1).to(dtype).to(device)


class DirectionAttack(PositionAttack):
    """Base of the attacks with one random unit direction per entry and episode.

    State ``"<prefix>_direction"`` ``[*b, N, 2]``, drawn from the attack's
    generator at each episode start.
    """

    @property
    def direction_key(self) -> str:
        return f"{self.state_prefix}_direction"

    def state_specs(self, pos_spec) -> dict:
        return {self.direction_key: Unbounded(shape=pos_spec.shape, dtype=pos_spec.dtype, device=pos_spec.device)}

    def init_state(self, pos, true_pos, ctx) -> dict:
        return {self.direction_key: random_unit(pos.shape[:-1], ctx.generator, pos.dtype, pos.device)}
