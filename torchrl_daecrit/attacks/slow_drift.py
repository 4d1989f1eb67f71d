"""Slow-drift attack (held out from training): a ramp in a per-episode random direction.

Beyond the paper's attack set (Sec. VII-C): it corrupts positions only, as the
threat model of Sec. III-B allows, and walks a filter away slowly.
"""
from __future__ import annotations

import torch

from .. import keys as K
from ..stateful_transform import non_negative
from .context import AttackContext
from .direction import DirectionAttack

__all__ = ["SlowDrift"]


class SlowDrift(DirectionAttack):
    """``p~_t = p_t + rate * (t - start_step + 1) * u`` (a ramp; ``u`` per entry and episode).

    Args:
        rate: drift per step (m, >= 0); 0.05 m/step = 0.2 m/s by default.
        **schedule: :class:`~torchrl_daecrit.attacks.base.PositionAttack` options.

    Without a tensordict (``apply_tensors``) the step is taken as ``start_step``.

    >>> import torch
    >>> new, _ = SlowDrift(0.5, seed=0).apply_tensors(torch.zeros(1, 2))
    >>> round(float(new.norm()), 6)
    0.5
    """

    name = "slow_drift"
    held_out = True

    def __init__(self, rate: float = 0.05, **schedule) -> None:
        self.rate = non_negative("SlowDrift rate", rate)
        super().__init__(**schedule)

    def _repr_args(self) -> str:
        return f"rate={self.rate!r}"

    def corrupt(self, pos: torch.Tensor, true_pos: torch.Tensor, ctx: AttackContext) -> torch.Tensor:
        start = self.schedule.start_step
        step = ctx.get(K.STEP_COUNT, None)
        if step is None:
            k = torch.ones(pos.shape[:-1], dtype=pos.dtype, device=pos.device)
        else:
            k = (step.reshape(*pos.shape[:-2], 1).to(pos.dtype) - start + 1).clamp_min(0).expand(pos.shape[:-1])
        return pos + self.rate * k.unsqueeze(-1) * ctx.state[self.direction_key]
