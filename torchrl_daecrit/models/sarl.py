"""SARL value network (ref. [10]; CrowdNav ``sarl.py``; Table IV of the paper).

Per row ``e_i = mlp1(row_i)`` (13 -> 150 -> 100, ReLU on the last layer too),
``h_i = mlp2(e_i)`` (100 -> 100 -> 50); attention scores
``s_i = attention([e_i, mean_j e_j])`` (200 -> 100 -> 100 -> 1); weights are the
softmax of ``s`` over the real rows; crowd feature ``c = sum_i w_i h_i``; value
``mlp3([self_state, c])`` (56 -> 150 -> 100 -> 100 -> 1).

CrowdNav masks by ``s_i != 0``, which does not mask padding rows; here an explicit
mask is used for the mean, the softmax and the sum. With no real obstacle the
weights are all zero, ``c = 0`` and the value is ``mlp3([self, 0])``: finite.

Speed: the per-row layers are memory-bound on a large batch (the lookahead values
B x 81 states at once: at B = 256 and 10 obstacles every [rows, 100] activation is
~80 MB, so each bias copy, GEMM and ReLU streams it through memory). ``forward``
therefore runs the states in chunks of at most ``chunk_rows`` obstacle rows (the
activations stay in cache) and applies the ReLUs in place. Each state's arithmetic
is unchanged: a chunk is the same computation on fewer states (docs/benchmarks.md).

Padding: where some obstacle slots are padding (a training batch with 1..10 real obstacles
in 10 slots, a scene with fewer obstacles than slots), the per-row layers run on the real
rows only and their outputs are put back in their slots, with zeros in the padding ones.
The padding rows' terms were exact zeros in the mean, the softmax and the weighted sum,
so every sum adds the same terms in the same order (docs/benchmarks.md, "SARL's padding").
"""
from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from ..geometry import JOINT_STATE_DIM, SELF_STATE_DIM
from .cadrl import mlp

__all__ = ["SARLValue"]

#: Obstacle rows per chunk of ``SARLValue.forward`` (a [rows, 150] float32 activation of ~1.2 MB).
CHUNK_ROWS = 2048


class SARLValue(nn.Module):
    """Self-attention value net with an explicit padding mask.

    Args:
        mlp1_dims, mlp2_dims, attention_dims, mlp3_dims: layer sizes (CrowdNav's defaults).
        chunk_rows: obstacle rows per chunk of a large batch (speed only; module docstring).
    """

    def __init__(
        self,
        mlp1_dims: Sequence[int] = (150, 100),
        mlp2_dims: Sequence[int] = (100, 50),
        attention_dims: Sequence[int] = (100, 100, 1),
        mlp3_dims: Sequence[int] = (150, 100, 100, 1),
        chunk_rows: int = CHUNK_ROWS,
    ):
        super().__init__()
        if isinstance(chunk_rows, bool) or not isinstance(chunk_rows, int) or chunk_rows < 1:
            raise ValueError(f"chunk_rows must be a positive int, got {chunk_rows!r}")
        self.chunk_rows = chunk_rows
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
        e = _mlp_(self.mlp1, rows)
        count = mask.sum(-1, keepdim=True).clamp_min(1).unsqueeze(-1).to(e.dtype)
        mean = (e * m).sum(-2, keepdim=True) / count
        # attention([e_i, mean]) with its first layer split: the mean half is computed once per scene.
        first, d = self.attention[0], e.shape[-1]
        pre = nn.functional.linear(e, first.weight[:, :d], first.bias) + nn.functional.linear(mean, first.weight[:, d:])
        scores = _mlp_(self.attention[1:], pre).squeeze(-1)
        scores = scores.masked_fill(~mask, float("-inf"))
        top = scores.amax(-1, keepdim=True) if scores.shape[-1] else scores.new_zeros(*scores.shape[:-1], 1)
        top = torch.where(torch.isfinite(top), top, torch.zeros((), dtype=top.dtype))
        w = torch.exp(scores - top) * mask
        w = w / w.sum(-1, keepdim=True).clamp_min(torch.finfo(w.dtype).tiny)
        return w, _mlp_(self.mlp2, e)

    def forward(self, self_state: torch.Tensor, rows: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """Value ``[..., 1]`` of ``self_state [..., 6]``, ``rows [..., N, 13]``, ``mask [..., N]``."""
        if self_state.shape[-1] != SELF_STATE_DIM or rows.shape[-1] != JOINT_STATE_DIM:
            raise ValueError(
                f"expected self_state [..., {SELF_STATE_DIM}] and rows [..., N, {JOINT_STATE_DIM}], "
                f"got {tuple(self_state.shape)} and {tuple(rows.shape)}"
            )
        lead, n = rows.shape[:-2], rows.shape[-2]
        states = lead.numel()
        per_chunk = max(1, self.chunk_rows // max(n, 1))
        if states <= per_chunk:
            return self._value(self_state, rows, mask)
        # Flatten the batch dims and value the states chunk by chunk (module docstring).
        self_state = self_state.expand(*lead, SELF_STATE_DIM).reshape(states, SELF_STATE_DIM)
        mask = mask.expand(rows.shape[:-1]).reshape(states, n)
        rows = rows.reshape(states, n, JOINT_STATE_DIM)
        out = torch.cat(
            [
                self._value(self_state[i : i + per_chunk], rows[i : i + per_chunk], mask[i : i + per_chunk])
                for i in range(0, states, per_chunk)
            ]
        )
        return out.reshape(*lead, 1)

    def _value(self, self_state: torch.Tensor, rows: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        full = mask.bool().expand(rows.shape[:-1])
        if rows.shape[-2] > 1 and not bool(full.all()):
            return self._value_real_rows(self_state, rows, full)
        w, h = self.attention_weights(rows, mask)
        crowd = (w.unsqueeze(-1) * h).sum(-2)
        return self.mlp3(torch.cat([self_state, crowd], -1))

    def _value_real_rows(self, self_state: torch.Tensor, rows: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """``_value`` with the per-row layers run on the real rows only (module docstring, "Padding").

        The padding rows' terms are exact zeros in the masked mean, the softmax and the weighted sum, so
        they are left out of the row layers and put back as zeros where the sums are taken: every sum
        adds the same terms in the same order as the padded computation.
        """
        lead, n = rows.shape[:-2], rows.shape[-2]
        mask = mask.reshape(-1, n)
        rows = rows.reshape(-1, n, rows.shape[-1])
        real = mask.nonzero(as_tuple=True)  # (state, slot) of every real row
        e_real = _mlp_(self.mlp1, rows[real])  # [R, 100]
        e = e_real.new_zeros(*mask.shape, e_real.shape[-1]).index_put(real, e_real)
        m = mask.unsqueeze(-1)
        count = mask.sum(-1, keepdim=True).clamp_min(1).unsqueeze(-1).to(e.dtype)
        mean = (e * m).sum(-2, keepdim=True) / count  # [S, 1, 100]
        first, d = self.attention[0], e.shape[-1]
        pre = (nn.functional.linear(e_real, first.weight[:, :d], first.bias)
               + nn.functional.linear(mean, first.weight[:, d:])[real[0], 0])
        s_real = _mlp_(self.attention[1:], pre).squeeze(-1)  # [R]
        scores = s_real.new_full(mask.shape, float("-inf")).index_put(real, s_real)
        top = scores.amax(-1, keepdim=True)
        top = torch.where(torch.isfinite(top), top, torch.zeros((), dtype=top.dtype))
        w = torch.exp(scores - top) * mask
        w = w / w.sum(-1, keepdim=True).clamp_min(torch.finfo(w.dtype).tiny)
        h_real = _mlp_(self.mlp2, e_real)  # [R, 50]
        h = h_real.new_zeros(*mask.shape, h_real.shape[-1]).index_put(real, h_real)
        crowd = (w.unsqueeze(-1) * h).sum(-2)
        self_state = self_state.expand(*lead, self_state.shape[-1]).reshape(-1, self_state.shape[-1])
        return self.mlp3(torch.cat([self_state, crowd], -1)).reshape(*lead, 1)


def _mlp_(layers: nn.Sequential, x: torch.Tensor) -> torch.Tensor:
    """``layers(x)`` for a Linear/ReLU stack (``cadrl.mlp``), each ReLU in place: the same values, one
    buffer fewer. A ReLU only ever sees a tensor made here (a layer's output, or ``pre`` for the
    ReLU that starts ``attention[1:]``), never a caller's input."""
    for layer in layers:
        x = torch.relu_(x) if isinstance(layer, nn.ReLU) else layer(x)
    return x
