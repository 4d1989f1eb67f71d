"""Percentage attack: received positions scaled about the world origin [Sec. VII-A, VII-C]."""
from __future__ import annotations

import math

import torch

from .base import AttackContext, PositionAttack

__all__ = ["Percentage"]


class Percentage(PositionAttack):
    """``p~ = factor * p`` in the world frame.

    ``factor=1.25`` is Table II's attack; ``factor=2`` the DAE training attack
    (Sec. VII-A). See notes/literature.md Sec. 4.3 on Table II's reported strength.

    Args:
        factor: finite multiplier.
        **schedule: :class:`~torchrl_daecrit.attacks.base.PositionAttack` options.

    >>> import torch
    >>> Percentage(2.0).apply_tensors(torch.tensor([[1.0, -3.0]]))[0].tolist()
    [[2.0, -6.0]]
    """

    name = "percentage"

    def __init__(self, factor: float = 1.25, **schedule) -> None:
        if isinstance(factor, bool) or not isinstance(factor, (int, float)) or not math.isfinite(factor):
            raise ValueError(f"Percentage factor must be a finite number, got {factor!r}")
        super().__init__(**schedule)
        self.factor = float(factor)

    def _repr_args(self) -> str:
        return f"factor={self.factor!r}"

    def corrupt(self, pos: torch.Tensor, true_pos: torch.Tensor, ctx: AttackContext) -> torch.Tensor:
        return pos * self.factor
