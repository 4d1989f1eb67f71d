"""CADRL value network (ref. [11]; CrowdNav ``cadrl.py``; Table IV of the paper).

A pairwise MLP ``13 -> 150 -> 100 -> 100 -> 1`` (ReLU, linear output) evaluated on
every (robot, obstacle) row; the value of the crowd is the minimum over the real
obstacles (CrowdNav applies ``min_i V(s, s_i)`` when it tests with several humans).

With no real obstacle the minimum is empty; the net then returns the value of one
*virtual* row: a static obstacle with the robot's radius ``far`` metres (default
10) behind the robot on the robot-goal axis, i.e. an agent too far away to matter.
This keeps the value finite and smooth in the self state.
"""
from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from ..geometry import JOINT_STATE_DIM, SELF_STATE_DIM

__all__ = ["mlp", "CADRLValue"]


def mlp(in_dim: int, dims: Sequence[int], last_relu: bool = False) -> nn.Sequential:
    """Linear layers of sizes ``dims`` with ReLU between them (CrowdNav's ``mlp``)."""
    layers: list[nn.Module] = []
    for i, out_dim in enumerate(dims):
        layers.append(nn.Linear(in_dim, out_dim))
        if i < len(dims) - 1 or last_relu:
            layers.append(nn.ReLU())
        in_dim = out_dim
    return nn.Sequential(*layers)


class CADRLValue(nn.Module):
    """``V(s) = min_i MLP(row_i)`` over the real obstacles.

    Args:
        dims: hidden and output sizes of the pairwise MLP (CrowdNav: 150, 100, 100, 1).
        far: distance (m) of the virtual obstacle used when there is none.
    """

    def __init__(self, dims: Sequence[int] = (150, 100, 100, 1), far: float = 10.0):
        super().__init__()
        if dims[-1] != 1:
            raise ValueError(f"the last MLP size must be 1 (a value), got dims={tuple(dims)}")
        if not far > 0:
            raise ValueError(f"far must be > 0 metres, got {far}")
        self.far = float(far)
        self.mlp = mlp(JOINT_STATE_DIM, dims)

    def _virtual_row(self, self_state: torch.Tensor) -> torch.Tensor:
        radius = self_state[..., 3:4]
        zero = torch.zeros_like(radius)
        far = torch.full_like(radius, self.far)
        return torch.cat([self_state, -far, zero, zero, zero, radius, far, 2 * radius], -1)

    def forward(self, self_state: torch.Tensor, rows: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """Value ``[..., 1]`` of ``self_state [..., 6]``, ``rows [..., N, 13]``, ``mask [..., N]``."""
        if self_state.shape[-1] != SELF_STATE_DIM or rows.shape[-1] != JOINT_STATE_DIM:
            raise ValueError(
                f"expected self_state [..., {SELF_STATE_DIM}] and rows [..., N, {JOINT_STATE_DIM}], "
                f"got {tuple(self_state.shape)} and {tuple(rows.shape)}"
            )
        mask = mask.bool()
        rows = torch.where(mask.unsqueeze(-1), rows, torch.zeros((), dtype=rows.dtype))
        pair = self.mlp(torch.cat([rows, self._virtual_row(self_state).unsqueeze(-2)], -2))  # [..., N+1, 1]
        virtual = pair[..., -1, :]
        pair = pair[..., :-1, :].masked_fill(~mask.unsqueeze(-1), float("inf"))
        if pair.shape[-2] == 0:
            return virtual
        best = pair.amin(-2)
        return torch.where(mask.any(-1, keepdim=True), best, virtual)
