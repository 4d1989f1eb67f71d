"""A per-episode velocity bias (a miscalibrated velocity estimate; docs/sensing.md)."""
from __future__ import annotations

import torch
from torchrl.data import Unbounded

from ..stateful_transform import non_negative
from .base import SensingTransform

__all__ = ["VelocityBias"]


class VelocityBias(SensingTransform):
    """``v~ = v + b``, ``b ~ N(0, sigma^2 I2)`` drawn per obstacle row at reset, constant through the episode.

    The bias lives under the state key ``"<state_prefix>_bias"`` (``[*b, N, 2]``),
    redrawn for the rows that are reset.

    Args:
        sigma: SD of the bias per axis (m/s, >= 0).
        seed, state_prefix: :class:`~.base.SensingTransform` options.
    """

    name = "velocity"

    def __init__(self, sigma: float = 0.0, **kw) -> None:
        self.sigma = non_negative("sensing velocity_bias", sigma)
        super().__init__(**kw)

    @property
    def bias_key(self) -> str:
        return f"{self.state_prefix}_bias"

    def state_specs(self, pos_spec) -> dict:
        return {self.bias_key: Unbounded(shape=pos_spec.shape, dtype=pos_spec.dtype, device=pos_spec.device)}

    def init_state(self, pos, vel, mask) -> dict:
        return {self.bias_key: self.sigma * self.randn(vel)}

    def sense(self, pos, vel, mask, td, state):
        return pos, vel + state[self.bias_key], None

    def _repr_args(self) -> str:
        return f"sigma={self.sigma}"
