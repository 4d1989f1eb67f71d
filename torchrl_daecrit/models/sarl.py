"""SARL value network (ref. [10]; CrowdNav ``sarl.py``; Table IV of the paper).

Per row ``e_i = mlp1(row_i)`` (13 -> 150 -> 100, ReLU on the last layer too),
``h_i = mlp2(e_i)`` (100 -> 100 -> 50); attention scores
``s_i = attention([e_i, mean_j e_j])`` (200 -> 100 -> 100 -> 1); weights are the
softmax of ``s`` over the real rows; crowd feature ``c = sum_i w_i h_i``; value
``mlp3([self_state, c])`` (56 -> 150 -> 100 -> 100 -> 1).

CrowdNav masks by ``s_i != 0``, which does not mask padding rows; here an explicit
mask is used for the mean, the softmax and the sum. With no real obstacle the
weights are all zero, ``c = 0`` and the value is ``mlp3([self, 0])``: finite.
"""
from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from ..geometry import JOINT_STATE_DIM, SELF_STATE_DIM
from .cadrl import mlp

__all__ = ["SARLValue"]


class SARLValue(nn.Module):
    """Self-attention value net with an explicit padding mask.

    Args:
        mlp1_dims, mlp2_dims, attention_dims, mlp3_dims: layer sizes (CrowdNav's defaults).
    """

    def __init__(
        self,
        mlp1_dims: Sequence[int] = (150, 100),
        mlp2_dims: Sequence[int] = (100, 50),
        attention_dims: Sequence[int] = (100, 100, 1),
        mlp3_dims: Sequence[int] = (150, 100, 100, 1),
    ):
        super().__init__()
        if attention_dims[-1] != 1 or mlp3_dims[-1] != 1:
            raise ValueError(
                f"attention_dims and mlp3_dims must end in 1, got {tuple(attention_dims)} and {tuple(mlp3_dims)}"
            )
        self.mlp1 = mlp(JOINT_STATE_DIM, mlp1_dims, last_relu=True)
        self.mlp2 = mlp(mlp1_dims[-1], mlp2_dims)
        self.attention = mlp(2 * mlp1_dims[-1], attention_dims)
        self.mlp3 = mlp(SELF_STATE_DIM + mlp2_dims[-1], mlp3_dims)

    def attention_weights(self, rows: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Softmax weights ``[..., N]`` over the real rows (0 on padding) and ``h [..., N, 50]``."""
        mask = mask.bool().expand(rows.shape[:-1])
        m = mask.unsqueeze(-1)
        rows = torch.where(m, rows, torch.zeros((), dtype=rows.dtype))
        e = self.mlp1(rows)
        count = mask.sum(-1, keepdim=True).clamp_min(1).unsqueeze(-1).to(e.dtype)
        mean = (e * m).sum(-2, keepdim=True) / count
        # attention([e_i, mean]) with its first layer split: the mean half is computed once per scene.
        first, d = self.attention[0], e.shape[-1]
        pre = nn.functional.linear(e, first.weight[:, :d], first.bias) + nn.functional.linear(mean, first.weight[:, d:])
        scores = self.attention[1:](pre).squeeze(-1)
        scores = scores.masked_fill(~mask, float("-inf"))
        top = scores.amax(-1, keepdim=True) if scores.shape[-1] else scores.new_zeros(*scores.shape[:-1], 1)
        top = torch.where(torch.isfinite(top), top, torch.zeros((), dtype=top.dtype))
        w = torch.exp(scores - top) * mask
        w = w / w.sum(-1, keepdim=True).clamp_min(torch.finfo(w.dtype).tiny)
        return w, self.mlp2(e)

    def forward(self, self_state: torch.Tensor, rows: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """Value ``[..., 1]`` of ``self_state [..., 6]``, ``rows [..., N, 13]``, ``mask [..., N]``."""
        if self_state.shape[-1] != SELF_STATE_DIM or rows.shape[-1] != JOINT_STATE_DIM:
            raise ValueError(
                f"expected self_state [..., {SELF_STATE_DIM}] and rows [..., N, {JOINT_STATE_DIM}], "
                f"got {tuple(self_state.shape)} and {tuple(rows.shape)}"
            )
        w, h = self.attention_weights(rows, mask)
        crowd = (w.unsqueeze(-1) * h).sum(-2)
        return self.mlp3(torch.cat([self_state, crowd], -1))
