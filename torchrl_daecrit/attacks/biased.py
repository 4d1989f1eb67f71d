"""Biased attack: Gaussian offsets on the received positions [Sec. VII-A, VII-B, VII-C]."""
from __future__ import annotations

import torch
from torchrl.data import Unbounded

from ..errors import ConfigError
from ..stateful_transform import non_negative
from .base import PositionAttack
from .context import AttackContext

__all__ = ["Biased"]


class Biased(PositionAttack):
    """``p~ = p + scale * delta``, ``delta ~ N(0, I2)`` i.i.d. per entry and step.

    ``scale=1`` is Table II's attack and one of the DAE training attacks
    (Sec. VII-A); ``scale=2`` is Table I's (Sec. VII-B).

    Args:
        scale: standard deviation of the offset per axis (finite, >= 0).
        per_episode: draw ``delta`` once per entry and episode (state ``"<prefix>_offset"``)
            instead of every step (False, the default and the paper's reading).
        **schedule: :class:`~torchrl_daecrit.attacks.base.PositionAttack` options.

    >>> import torch
    >>> new, applied = Biased(0.0).apply_tensors(torch.ones(3, 2))
    >>> bool((new == 1).all()), applied.tolist()
    (True, [True, True, True])
    """

    name = "biased"

    def __init__(self, scale: float = 1.0, per_episode: bool = False, **schedule) -> None:
        self.scale = non_negative("Biased scale", scale)
        if not isinstance(per_episode, bool):
            raise ConfigError(f"Biased per_episode must be true or false, got {per_episode!r}")
        self.per_episode = per_episode
        super().__init__(**schedule)

    def _repr_args(self) -> str:
        return f"scale={self.scale!r}" + (", per_episode=True" if self.per_episode else "")

    @property
    def offset_key(self) -> str:
        return f"{self.state_prefix}_offset"

    def state_specs(self, pos_spec) -> dict:
        if not self.per_episode:
            return {}
        return {self.offset_key: Unbounded(shape=pos_spec.shape, dtype=pos_spec.dtype, device=pos_spec.device)}

    def init_state(self, pos, true_pos, ctx) -> dict:
        return {self.offset_key: ctx.randn(pos)} if self.per_episode else {}

    def corrupt(self, pos: torch.Tensor, true_pos: torch.Tensor, ctx: AttackContext) -> torch.Tensor:
        if self.per_episode:
            return pos + self.scale * ctx.state[self.offset_key]
        return pos + self.scale * ctx.randn(pos)
