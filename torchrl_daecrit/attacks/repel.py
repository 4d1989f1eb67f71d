"""Repel attack (held out from training): every obstacle pushed radially away from the robot.

Beyond the paper's attack set (Sec. VII-C): positions only (Sec. III-B); free
space looks larger than it is.
"""
from __future__ import annotations

import torch

from .. import keys as K
from ..stateful_transform import non_negative
from .base import PositionAttack
from .context import AttackContext

__all__ = ["Repel"]


class Repel(PositionAttack):
    """``p~ = p + distance * (p - r) / |p - r|`` with ``r`` the robot position (``ROBOT_STATE``).

    An obstacle exactly at the robot position is left unchanged (no direction).

    Args:
        distance: how far every obstacle is pushed away from the robot (m, >= 0).
        **schedule: :class:`~torchrl_daecrit.attacks.base.PositionAttack` options.

    Raises:
        KeyError: used without ``ROBOT_STATE`` (e.g. through ``apply_tensors``).
    """

    name = "repel"
    held_out = True

    def __init__(self, distance: float = 1.0, **schedule) -> None:
        self.distance = non_negative("Repel distance", distance)
        super().__init__(**schedule)

    def reads(self) -> tuple[str, ...]:
        return (K.ROBOT_STATE,)

    def _repr_args(self) -> str:
        return f"distance={self.distance!r}"

    def corrupt(self, pos: torch.Tensor, true_pos: torch.Tensor, ctx: AttackContext) -> torch.Tensor:
        robot = ctx.get(K.ROBOT_STATE, None)
        if robot is None:
            raise KeyError(f"Repel needs {K.ROBOT_STATE!r} (the robot position) in the tensordict")
        rel = pos - robot[..., None, K.RS_PX : K.RS_PY + 1].to(pos.dtype)
        norm = torch.linalg.vector_norm(rel, dim=-1, keepdim=True)
        unit = torch.where(norm > 0, rel / norm.clamp_min(1e-12), torch.zeros_like(rel))
        return pos + self.distance * unit
