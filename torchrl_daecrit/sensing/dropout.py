"""Dropped detections: an entry is missing at a step with a fixed probability (docs/sensing.md)."""
from __future__ import annotations

from ..errors import ConfigError
from .base import SensingTransform

__all__ = ["Dropout"]


class Dropout(SensingTransform):
    """Each real entry is missing at each step with ``probability`` (independent draws).

    A missing entry is NaN in ``OBS_POS`` / ``OBS_VEL`` and False in ``OBS_DETECTED``
    (not zeroed: the planner's features and the defenses treat non-finite rows as
    absent).

    Args:
        probability: per-step drop probability in [0, 1].
        seed, state_prefix: :class:`~.base.SensingTransform` options.
    """

    name = "dropout"
    drops = True

    def __init__(self, probability: float = 0.0, **kw) -> None:
        p = probability
        if isinstance(p, bool) or not isinstance(p, (int, float)) or not 0.0 <= float(p) <= 1.0:
            raise ConfigError(f"sensing dropout must be a probability in [0, 1], got {p!r}")
        self.probability = float(p)
        super().__init__(**kw)

    def sense(self, pos, vel, mask, td, state):
        return pos, vel, self.rand(mask.shape, mask.device) < self.probability

    def _repr_args(self) -> str:
        return f"probability={self.probability}"
