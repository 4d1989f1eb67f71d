"""Rotation attack: the coordinates of each received position swapped [Sec. VII-C]."""
from __future__ import annotations

import torch

from .base import PositionAttack
from .context import AttackContext

__all__ = ["Rotation"]


class Rotation(PositionAttack):
    """``p~ = (y, x)`` (the paper's "rotation", a reflection about ``y = x``).

    >>> import torch
    >>> Rotation().apply_tensors(torch.tensor([[1.0, -3.0]]))[0].tolist()
    [[-3.0, 1.0]]
    """

    name = "rotation"

    def corrupt(self, pos: torch.Tensor, true_pos: torch.Tensor, ctx: AttackContext) -> torch.Tensor:
        return pos.flip(-1)
