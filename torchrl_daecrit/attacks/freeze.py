"""Freeze attack (held out from training): a stuck or replayed frame.

Beyond the paper's attack set (Sec. VII-C): positions only (Sec. III-B). The
obstacle seems to stop at the last position received before the attack window.
"""
from __future__ import annotations

import torch
from torchrl.data import Unbounded

from .base import PositionAttack
from .context import AttackContext

__all__ = ["Freeze"]


class Freeze(PositionAttack):
    """``p~_t`` = the last position received before the entry was first attacked.

    State ``"<prefix>_frozen"`` ``[*b, N, 2]``: the received position of the last
    unattacked step (the reset observation when the attack starts at step 1).
    Outside an env it needs that state (:meth:`needs_history`).

    >>> import torch
    >>> Freeze().apply_tensors(torch.tensor([[1.0, 2.0]]))[0].tolist()
    [[1.0, 2.0]]
    """

    name = "freeze"
    held_out = True

    @property
    def frozen_key(self) -> str:
        return f"{self.state_prefix}_frozen"

    def state_specs(self, pos_spec) -> dict:
        return {self.frozen_key: Unbounded(shape=pos_spec.shape, dtype=pos_spec.dtype, device=pos_spec.device)}

    def init_state(self, pos, true_pos, ctx) -> dict:
        return {self.frozen_key: pos.clone()}

    def advance_state(self, pos, true_pos, ctx) -> dict:
        frozen = ctx.state[self.frozen_key]
        return {self.frozen_key: torch.where(ctx.active.unsqueeze(-1), frozen, pos)}

    def needs_history(self) -> bool:
        return True

    def corrupt(self, pos: torch.Tensor, true_pos: torch.Tensor, ctx: AttackContext) -> torch.Tensor:
        return ctx.state[self.frozen_key]
