"""Biased attack: Gaussian offsets on the received positions [Sec. VII-A, VII-B, VII-C]."""
from __future__ import annotations

import torch

from .base import PositionAttack, non_negative
from .context import AttackContext

__all__ = ["Biased"]


class Biased(PositionAttack):
    """``p~ = p + scale * delta``, ``delta ~ N(0, I2)`` i.i.d. per entry and step.

    ``scale=1`` is Table II's attack and one of the DAE training attacks
    (Sec. VII-A); ``scale=2`` is Table I's (Sec. VII-B).

    Args:
        scale: standard deviation of the offset per axis (finite, >= 0).
        **schedule: :class:`~torchrl_daecrit.attacks.base.PositionAttack` options.

    >>> import torch
    >>> new, applied = Biased(0.0).apply_tensors(torch.ones(3, 2))
    >>> bool((new == 1).all()), applied.tolist()
    (True, [True, True, True])
    """

    name = "biased"

    def __init__(self, scale: float = 1.0, **schedule) -> None:
        self.scale = non_negative("Biased scale", scale)
        super().__init__(**schedule)

    def _repr_args(self) -> str:
        return f"scale={self.scale!r}"

    def corrupt(self, pos: torch.Tensor, true_pos: torch.Tensor, ctx: AttackContext) -> torch.Tensor:
        return pos + self.scale * ctx.randn(pos)
