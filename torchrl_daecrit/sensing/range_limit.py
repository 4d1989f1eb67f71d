"""Range-limited detection: entries farther than ``max_range`` from the robot are missing (docs/sensing.md)."""
from __future__ import annotations

import torch

from .. import keys as K
from ..stateful_transform import non_negative
from .base import SensingTransform

__all__ = ["RangeLimit"]


class RangeLimit(SensingTransform):
    """Entries whose received position is farther than ``max_range`` m from the robot are not detected.

    The distance is from the robot position (``ROBOT_STATE[..., :2]``) to the
    entry's position as it reaches this stage (the true one when it comes first).
    Missing entries: NaN in ``OBS_POS`` / ``OBS_VEL``, False in ``OBS_DETECTED``.

    Args:
        max_range: detection range R (m, > 0).
        seed, state_prefix: :class:`~.base.SensingTransform` options (no randomness is drawn).
    """

    name = "range"
    drops = True
    reads = (K.ROBOT_STATE,)

    def __init__(self, max_range: float = 10.0, **kw) -> None:
        self.max_range = non_negative("sensing range", max_range, positive=True)
        super().__init__(**kw)

    def sense(self, pos, vel, mask, td, state):
        robot = td.get(K.ROBOT_STATE)[..., None, K.RS_PX : K.RS_PY + 1]
        d = torch.linalg.vector_norm(pos - robot, dim=-1)
        return pos, vel, d > self.max_range

    def _repr_args(self) -> str:
        return f"max_range={self.max_range}"
