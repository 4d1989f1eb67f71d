"""Orderings of the obstacle rows fed to the recurrent value nets (Alg. 1, l. 24-25).

Crit-LSTM sorts the obstacles by *collision criticality* (ref. [9];
docs/design.md §4): the constant-velocity time to collision ``tau``
between the robot (moving with its candidate velocity) and each propagated
obstacle, criticality ``1 / tau``, ascending, so the most critical obstacle is the
LAST input of the LSTM. Ties (in particular "no collision predicted", criticality
0) are broken by decreasing distance, which is LSTM-RL's order (closest last).

Everything is computed from CrowdNav's 13-D rotated rows
(``geometry.rotate_joint_state``): relative position ``(px1', py1')``, relative
velocity ``(vx1' - vx', vy1' - vy')`` and ``radius_sum``. The time to collision is
invariant under the rotation, so the rotated rows give the world-frame order.

Each ordering returns a permutation ``[..., N]`` of the obstacle axis with the
real rows first (in feeding order) and the padding rows after them, so a causal
network can read its state after the last real row.
"""
from __future__ import annotations

import math

import torch

from ..geometry import time_to_collision

__all__ = ["criticality", "criticality_order", "distance_order", "ORDERINGS", "order_rows"]

# Columns of the 13-D row (CrowdNav's rotate): self part 0..5, obstacle part 6..12.
_VX, _VY = 4, 5
_PX1, _PY1, _VX1, _VY1 = 6, 7, 8, 9
_DA, _RADIUS_SUM = 11, 12
# Criticality is clamped to this before sorting so that +inf stays reserved for padding.
_MAX_CRITICALITY = 1e30


def criticality(rows: torch.Tensor) -> torch.Tensor:
    """Collision criticality ``1 / tau`` of each row, ``[..., N]``.

    ``+inf`` for overlapping agents (``tau = 0``), ``0`` when no collision is
    predicted (``tau = +inf``).

    Args:
        rows: ``[..., N, 13]`` rotated joint rows.
    """
    rel_pos = rows[..., _PX1 : _PY1 + 1]
    rel_vel = rows[..., _VX1 : _VY1 + 1] - rows[..., _VX : _VY + 1]
    tau = time_to_collision(rel_pos, rel_vel, rows[..., _RADIUS_SUM])
    return torch.where(tau > 0, tau.reciprocal(), torch.full_like(tau, math.inf))


def _padding_last(key: torch.Tensor, mask: torch.Tensor, tie: torch.Tensor | None = None) -> torch.Tensor:
    """Permutation sorting by ``key`` ascending (ties by ``tie`` ascending), padding rows last."""
    key = torch.where(mask, key, torch.full_like(key, math.inf))
    if tie is None:
        return torch.sort(key, dim=-1, stable=True).indices
    first = torch.sort(torch.where(mask, tie, torch.zeros_like(tie)), dim=-1, stable=True).indices
    second = torch.sort(key.gather(-1, first), dim=-1, stable=True).indices
    return first.gather(-1, second)


def criticality_order(rows: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Crit-LSTM order: criticality ascending (most critical last), ties by decreasing distance.

    Args:
        rows: ``[..., N, 13]`` rotated joint rows (finite).
        mask: ``[..., N]`` bool, True for real obstacles.

    Returns:
        ``[..., N]`` int64 permutation, real rows first, padding after.
    """
    crit = criticality(rows).clamp_max(_MAX_CRITICALITY)
    return _padding_last(crit, mask, tie=-rows[..., _DA])


def distance_order(rows: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """LSTM-RL order (CrowdNav ``LstmRL.predict``): decreasing distance, closest last.

    Args:
        rows: ``[..., N, 13]`` rotated joint rows (finite).
        mask: ``[..., N]`` bool, True for real obstacles.

    Returns:
        ``[..., N]`` int64 permutation, real rows first, padding after.
    """
    return _padding_last(-rows[..., _DA], mask)


ORDERINGS = {"criticality": criticality_order, "distance": distance_order}


def order_rows(name: str):
    """The ordering function called ``name`` (one of ``ORDERINGS``)."""
    if name not in ORDERINGS:
        raise ValueError(f"ordering {name!r} is not one of {sorted(ORDERINGS)}")
    return ORDERINGS[name]
