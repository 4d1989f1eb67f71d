"""Dropped detections: an entry is missing at a step with a fixed probability (docs/sensing.md)."""
from __future__ import annotations

from .. import keys as K
from ..errors import ConfigError
from .base import SensingTransform

__all__ = ["Dropout"]


class Dropout(SensingTransform):
    """Each real entry is missing at each step ``t >= start`` with ``probability`` (independent draws).

    A missing entry is NaN in ``OBS_POS`` / ``OBS_VEL`` and False in ``OBS_DETECTED``
    (not zeroed: the planner's features and the defenses treat non-finite rows as
    absent).

    Args:
        probability: per-step drop probability in [0, 1].
        start: first step index (``STEP_COUNT``) at which an entry can be missing; ``start=1``
            models a robot that has acquired every neighbour at reset. The draws are made
            at every step either way, so ``start`` does not shift the later draws.
        seed, state_prefix: :class:`~.base.SensingTransform` options.
    """

    name = "dropout"
    drops = True

    def __init__(self, probability: float = 0.0, start: int = 0, **kw) -> None:
        p = probability
        if isinstance(p, bool) or not isinstance(p, (int, float)) or not 0.0 <= float(p) <= 1.0:
            raise ConfigError(f"sensing dropout must be a probability in [0, 1], got {p!r}")
        if isinstance(start, bool) or not isinstance(start, int) or start < 0:
            raise ConfigError(f"sensing dropout_start must be an int >= 0 (a step index), got {start!r}")
        self.probability = float(p)
        self.start = start
        super().__init__(**kw)

    def sense(self, pos, vel, mask, td, state):
        missing = self.rand(mask.shape, mask.device) < self.probability
        if self.start > 0:
            t = td.get(K.STEP_COUNT, None)
            if t is None:
                raise ConfigError(f"{self!r} needs {K.STEP_COUNT!r} in the tensordict (dropout_start > 0)")
            missing = missing & (t.reshape(*missing.shape[:-1], 1) >= self.start)
        return pos, vel, missing

    def _repr_args(self) -> str:
        return f"probability={self.probability}" + (f", start={self.start}" if self.start else "")
