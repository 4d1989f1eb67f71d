"""Percentage attack: received positions scaled about the world origin [Sec. VII-A, VII-C]."""
from __future__ import annotations

import math

import torch

from ..errors import ConfigError
from .base import PositionAttack
from .context import AttackContext

__all__ = ["Percentage"]


class Percentage(PositionAttack):
    """``p~ = factor * p`` in the world frame.

    ``factor=1.25`` is Table II's attack; ``factor=2`` the DAE training attack
    (Sec. VII-A). docs/attacks.md ("Measured attack strength") discusses Table II's reported strength.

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
            raise ConfigError(f"Percentage factor must be a finite number, got {factor!r}")
        self.factor = float(factor)
        super().__init__(**schedule)

    def _repr_args(self) -> str:
        return f"factor={self.factor!r}"

    def corrupt(self, pos: torch.Tensor, true_pos: torch.Tensor, ctx: AttackContext) -> torch.Tensor:
        return pos * self.factor
