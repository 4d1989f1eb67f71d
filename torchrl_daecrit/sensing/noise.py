"""Gaussian measurement noise on the received positions and velocities (docs/sensing.md)."""
from __future__ import annotations

from ..stateful_transform import non_negative
from .base import SensingTransform

__all__ = ["GaussianNoise"]


class GaussianNoise(SensingTransform):
    """``p~ = p + sigma_pos n_p``, ``v~ = v + sigma_vel n_v``, ``n ~ N(0, I2)`` fresh every step.

    Per axis and per real entry (padding rows untouched); a NaN (missing) entry
    stays NaN.

    Args:
        sigma_pos: position SD per axis (m, >= 0).
        sigma_vel: velocity SD per axis (m/s, >= 0).
        seed, state_prefix: :class:`~.base.SensingTransform` options.
    """

    name = "noise"

    def __init__(self, sigma_pos: float = 0.0, sigma_vel: float = 0.0, **kw) -> None:
        self.sigma_pos = non_negative("sensing sigma_pos", sigma_pos)
        self.sigma_vel = non_negative("sensing sigma_vel", sigma_vel)
        super().__init__(**kw)

    def sense(self, pos, vel, mask, td, state):
        # Both draws every step (even at SD 0) so one stream serves any pair of SDs.
        n_pos, n_vel = self.randn(pos), self.randn(vel)
        return pos + self.sigma_pos * n_pos, vel + self.sigma_vel * n_vel, None

    def _repr_args(self) -> str:
        return f"sigma_pos={self.sigma_pos}, sigma_vel={self.sigma_vel}"
