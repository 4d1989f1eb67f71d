"""Latency: the received positions and velocities are those of ``steps`` steps earlier (docs/sensing.md)."""
from __future__ import annotations

from ..errors import ConfigError
from ..stateful_transform import history_fill, history_push, history_spec
from .base import SensingTransform

__all__ = ["Latency"]


class Latency(SensingTransform):
    """``p~_t = p_{max(t - steps, 0)}`` and the same for ``v`` (the earliest available at an episode's start).

    ``p`` is the position as it reaches this stage: the truth when the latency comes
    first, as in :func:`~.presets.make_sensing`'s order. A ring buffer of the last
    ``steps`` positions and velocities lives under the state keys
    ``"<state_prefix>_pos_history"`` / ``"<state_prefix>_vel_history"``
    (``[*b, steps, N, 2]``, index 0 = ``t - 1``), filled with the reset observation.
    They hold (delayed) ground truth: planners must not read them.

    Args:
        steps: the delay k (int >= 1).
        seed, state_prefix: :class:`~.base.SensingTransform` options (no randomness is drawn).
    """

    name = "latency"

    def __init__(self, steps: int = 1, **kw) -> None:
        if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
            raise ConfigError(f"sensing latency must be an int >= 1 (steps), got {steps!r}")
        self.steps = steps
        super().__init__(**kw)

    def needs_history(self) -> bool:
        return True

    @property
    def history_keys(self) -> tuple[str, str]:
        return f"{self.state_prefix}_pos_history", f"{self.state_prefix}_vel_history"

    def state_specs(self, pos_spec) -> dict:
        return {k: history_spec(pos_spec, self.steps) for k in self.history_keys}

    def init_state(self, pos, vel, mask) -> dict:
        kp, kv = self.history_keys
        return {kp: history_fill(pos, self.steps), kv: history_fill(vel, self.steps)}

    def advance_state(self, pos, vel, state) -> dict:
        kp, kv = self.history_keys
        return {kp: history_push(state[kp], pos), kv: history_push(state[kv], vel)}

    def sense(self, pos, vel, mask, td, state):
        kp, kv = self.history_keys
        return state[kp][..., -1, :, :], state[kv][..., -1, :, :], None

    def _repr_args(self) -> str:
        return f"steps={self.steps}"
