"""Physical-removal attack: one obstacle reported at another's position [Sec. VII-C]."""
from __future__ import annotations

import math

import torch

from .. import keys as K
from ..errors import ConfigError
from .base import PositionAttack
from .context import AttackContext

__all__ = ["PhysicalRemoval", "nearest_other"]


def nearest_other(true_pos: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """For every row j, the index k != j of the nearest other real obstacle.

    Args:
        true_pos: ``[*b, N, 2]`` true positions.
        mask: ``[*b, N]`` real obstacles.

    Returns:
        ``(k, has_other)``: ``[*b, N]`` int64 indices and a bool mask that is
        False where no other real obstacle exists (then ``k`` is meaningless).
        Non-finite distances rank after every finite one.
    """
    n = true_pos.shape[-2]
    if n == 0:  # no obstacle rows at all: nothing to copy from
        return torch.zeros(mask.shape, dtype=torch.int64, device=mask.device), torch.zeros_like(mask)
    d = torch.linalg.vector_norm(true_pos.unsqueeze(-2) - true_pos.unsqueeze(-3), dim=-1)  # [*b, N, N]
    eye = torch.eye(n, dtype=torch.bool, device=true_pos.device)
    valid = mask.unsqueeze(-2) & ~eye  # candidate k for row j
    big = torch.finfo(d.dtype).max
    d = torch.where(valid, d.nan_to_num(nan=big, posinf=big), torch.full_like(d, math.inf))
    return d.argmin(-1), valid.any(-1)


class PhysicalRemoval(PositionAttack):
    """``p~_j = p_k`` with ``k != j`` (Sec. VII-C): obstacle j "disappears".

    ``k`` is the real obstacle nearest to ``j`` by **true** position, re-chosen
    every step (ties: lowest index); the copied value is ``k``'s received
    position (its true position unless another attack ran first). With no other
    real obstacle (a one-obstacle scene) ``j`` is left unchanged and not marked
    attacked. Which ``j`` are attacked is the schedule's ``targets``;
    ``targets="nearest"`` (the obstacle nearest the robot) is the other reading
    measured in docs/attacks.md, ``"all"`` the default.

    Args:
        copy_velocity: also replace ``OBS_VEL[j]`` by ``OBS_VEL[k]``.
        **schedule: :class:`~torchrl_daecrit.attacks.base.PositionAttack` options.

    >>> import torch
    >>> pos = torch.tensor([[0.0, 0.0], [1.0, 0.0], [5.0, 0.0]])
    >>> PhysicalRemoval().apply_tensors(pos)[0].tolist()
    [[1.0, 0.0], [0.0, 0.0], [1.0, 0.0]]
    """

    name = "physical_removal"

    def __init__(self, copy_velocity: bool = False, **schedule) -> None:
        if not isinstance(copy_velocity, bool):
            raise ConfigError(f"copy_velocity must be a bool, got {copy_velocity!r}")
        self.copy_velocity = copy_velocity
        super().__init__(**schedule)

    def reads(self) -> tuple[str, ...]:
        return (K.OBS_VEL,) if self.copy_velocity else ()

    def writes_velocity(self) -> bool:
        return self.copy_velocity

    def _repr_args(self) -> str:
        return f"copy_velocity={self.copy_velocity!r}"

    def corrupt(self, pos: torch.Tensor, true_pos: torch.Tensor, ctx: AttackContext):
        k, has_other = nearest_other(true_pos, ctx.mask)
        idx = k.unsqueeze(-1).expand(*k.shape, 2)
        if self.copy_velocity and ctx.vel is not None:
            ctx.new_vel = ctx.vel.gather(-2, idx)
        return pos.gather(-2, idx), has_other
