"""Ghost-offset attack (held out from training): a constant offset in a per-episode random direction.

Beyond the paper's attack set (Sec. VII-C): positions only (Sec. III-B). The
received track moves exactly with the received velocity (a velocity-consistent spoof).
"""
from __future__ import annotations

import torch

from ..stateful_transform import non_negative
from .context import AttackContext
from .direction import DirectionAttack

__all__ = ["GhostOffset"]


class GhostOffset(DirectionAttack):
    """``p~_t = p_t + offset * u``, ``u`` fixed per entry and episode.

    Args:
        offset: the offset norm (m, >= 0).
        **schedule: :class:`~torchrl_daecrit.attacks.base.PositionAttack` options.

    >>> import torch
    >>> new, _ = GhostOffset(2.0, seed=0).apply_tensors(torch.zeros(1, 2))
    >>> round(float(new.norm()), 6)
    2.0
    """

    name = "ghost_offset"
    held_out = True

    def __init__(self, offset: float = 1.0, **schedule) -> None:
        self.offset = non_negative("GhostOffset offset", offset)
        super().__init__(**schedule)

    def _repr_args(self) -> str:
        return f"offset={self.offset!r}"

    def corrupt(self, pos: torch.Tensor, true_pos: torch.Tensor, ctx: AttackContext) -> torch.Tensor:
        return pos + self.offset * ctx.state[self.direction_key]
