"""Zero-replacement attack: a virtual static obstacle at the origin [Sec. VII-A, VII-C]."""
from __future__ import annotations

import torch

from .base import PositionAttack
from .context import AttackContext

__all__ = ["ZeroReplacement"]


class ZeroReplacement(PositionAttack):
    """``p~ = (0, 0)``.

    >>> import torch
    >>> ZeroReplacement().apply_tensors(torch.tensor([[1.0, -3.0]]))[0].tolist()
    [[0.0, 0.0]]
    """

    name = "zero"

    def corrupt(self, pos: torch.Tensor, true_pos: torch.Tensor, ctx: AttackContext) -> torch.Tensor:
        return torch.zeros_like(pos)
