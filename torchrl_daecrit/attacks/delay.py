"""Delay attack: the true position of ``steps`` steps ago is received [Sec. VII-C]."""
from __future__ import annotations

import torch

from .. import keys as K
from ..errors import ConfigError
from ..stateful_transform import history_fill, history_push, history_spec
from .base import PositionAttack
from .context import AttackContext

__all__ = ["Delay"]


class Delay(PositionAttack):
    """``p~_t = p_{t-steps}`` (true positions; ``steps=1`` is Table II's attack).

    ``steps=1`` reads ``TRUE_PREV_POS`` (equal to ``TRUE_POS`` at reset). For
    ``steps > 1`` the attack keeps a ring buffer of the last ``steps`` true
    positions under the state key ``"<state_prefix>_true_pos_history"``
    (``[*b, steps, N, 2]``, index 0 = ``t-1``); at the start of an episode the
    buffer holds the reset position, so ``p~_t = p_0`` while ``t < steps``
    (the earliest available position). That key holds ground truth: planners
    must not read it.

    Args:
        steps: delay in steps (int >= 1).
        **schedule: :class:`~torchrl_daecrit.attacks.base.PositionAttack` options.

    >>> import torch
    >>> now, before = torch.tensor([[1.0, 1.0]]), torch.tensor([[0.75, 1.0]])
    >>> Delay().apply_tensors(now, true_prev_pos=before)[0].tolist()
    [[0.75, 1.0]]
    """

    name = "delay"

    def __init__(self, steps: int = 1, **schedule) -> None:
        if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
            raise ConfigError(f"Delay steps must be an int >= 1, got {steps!r}")
        self.steps = steps
        super().__init__(**schedule)

    def reads(self) -> tuple[str, ...]:
        return (K.TRUE_PREV_POS,) if self.steps == 1 else ()

    def needs_history(self) -> bool:
        return self.steps > 1

    @property
    def history_key(self) -> str:
        return f"{self.state_prefix}_true_pos_history"

    def state_specs(self, pos_spec) -> dict:
        if self.steps == 1:
            return {}
        return {self.history_key: history_spec(pos_spec, self.steps)}

    def init_state(self, pos, true_pos, ctx) -> dict:
        if self.steps == 1:
            return {}
        return {self.history_key: history_fill(true_pos, self.steps)}

    def advance_state(self, pos, true_pos, ctx) -> dict:
        if self.steps == 1:
            return {}
        return {self.history_key: history_push(ctx.state[self.history_key], true_pos)}

    def _repr_args(self) -> str:
        return f"steps={self.steps!r}"

    def corrupt(self, pos: torch.Tensor, true_pos: torch.Tensor, ctx: AttackContext) -> torch.Tensor:
        if self.steps == 1:
            return ctx.get(K.TRUE_PREV_POS)
        if self.history_key not in ctx.state:
            raise ConfigError(f"Delay(steps={self.steps}) needs a position history; apply_tensors supports steps=1 only")
        return ctx.state[self.history_key][..., -1, :, :]
