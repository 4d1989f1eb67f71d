"""Crit-LSTM value network (Sec. VI-B, Eq. 12; Alg. 1 l. 24-26; ref. [9]).

``LSTM(13 -> 50)`` with ``h0 = c0 = 0`` over the obstacle rows sorted by collision
criticality (most critical last, ``models.criticality``), then the MLP
``[self 6 ++ h 50] -> 150 -> 100 -> 100 -> 1`` (ReLU). This is CrowdNav's
LSTM-RL network (``ValueNetwork1``) with another sort key (docs/design.md
§4-5); ``SortedLSTMValue`` takes the key as an argument and ``LSTMRLValue``
(``lstm_rl.py``) is the distance-ordered variant.

Masking: the ordering puts the real rows first and the padding rows after them;
the net reads the LSTM output at the last real row, and the LSTM runs only as many
steps as the longest sequence of each length-sorted chunk. An LSTM is causal, so the padding rows (zeroed beforehand) cannot change the
value, and neither can the input order of the obstacles. With no real obstacle
the hidden state is ``h0 = 0``, so the value is ``MLP([self, 0])``: finite.
"""
from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from ..geometry import JOINT_STATE_DIM, SELF_STATE_DIM
from .cadrl import mlp
from .criticality import order_rows

__all__ = ["SortedLSTMValue", "CritLSTMValue"]


class SortedLSTMValue(nn.Module):
    """LSTM over sorted, masked obstacle rows followed by a value MLP.

    Args:
        order: ``"criticality"`` (Crit-LSTM) or ``"distance"`` (LSTM-RL).
        hidden: LSTM hidden size (50).
        dims: MLP sizes after ``[self_state, h]`` (150, 100, 100, 1).
        chunk: the LSTM kernel runs over at most this many sequences at a time
            (same result; keeps the working set in cache, docs/benchmarks.md).
    """

    def __init__(
        self,
        order: str = "criticality",
        hidden: int = 50,
        dims: Sequence[int] = (150, 100, 100, 1),
        chunk: int = 1024,
    ):
        super().__init__()
        if dims[-1] != 1:
            raise ValueError(f"the last MLP size must be 1 (a value), got dims={tuple(dims)}")
        if hidden < 1:
            raise ValueError(f"hidden must be >= 1, got {hidden}")
        if chunk < 1:
            raise ValueError(f"chunk must be >= 1 sequences, got {chunk}")
        self.chunk = int(chunk)
        self.order = order
        self._order_fn = order_rows(order)
        self.hidden = hidden
        self.lstm = nn.LSTM(JOINT_STATE_DIM, hidden)  # sequence-first: [N, batch, 13]
        self.mlp = mlp(SELF_STATE_DIM + hidden, dims)

    def encode(self, rows: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """Final hidden state ``[..., hidden]`` after the sorted real rows (0 if none)."""
        lead, n = rows.shape[:-2], rows.shape[-2]
        if n == 0:
            return rows.new_zeros(*lead, self.hidden)
        seq, length = self._sorted_sequences(rows, mask)
        return self._encode_sorted(seq, length).reshape(*lead, self.hidden)

    def _sorted_sequences(self, rows: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Sorted rows sequence-first ``[N, M, 13]`` (real rows first, zeros after) and lengths ``[M]``."""
        lead, n = rows.shape[:-2], rows.shape[-2]
        mask = mask.bool().expand(*lead, n)
        rows = torch.where(mask.unsqueeze(-1), rows, torch.zeros((), dtype=rows.dtype))
        idx = self._order_fn(rows, mask)
        # Sorted rows, sequence-first [N, M, 13], gathered in one op.
        flat = rows.reshape(-1, n, JOINT_STATE_DIM).transpose(0, 1)
        idx = idx.reshape(-1, n).t()
        seq = flat.gather(0, idx.unsqueeze(-1).expand(-1, -1, JOINT_STATE_DIM))
        return seq, mask.reshape(-1, n).sum(-1)

    def _encode_sorted(self, seq: torch.Tensor, length: torch.Tensor) -> torch.Tensor:
        """``[M, hidden]`` of sorted sequences ``seq [N, M, 13]`` with ``length [M]`` real rows."""
        # Length buckets: sequences sorted by length, each chunk runs only as many LSTM steps as
        # its longest member (the steps after a sequence's last real row never reach its output).
        uniform = bool(length.min() == length.max())
        order = None if uniform else torch.argsort(length, descending=True, stable=True)
        seq_s, len_s = (seq, length) if order is None else (seq[:, order], length[order])
        h = torch.cat([self._last_output(s, l) for s, l in zip(seq_s.split(self.chunk, 1), len_s.split(self.chunk))])
        if order is not None:
            h = h[torch.argsort(order)]  # back to the input order
        return torch.where((length > 0).unsqueeze(-1), h, torch.zeros((), dtype=h.dtype))

    # Training path (training.learner): the sort key is a function of the state alone (criticality or
    # distance of the rows, no weights), so the sorted sequences are built once per stored state and
    # an update batch runs only the LSTM and the MLP, with the same arithmetic as ``forward``.
    def prepare_inputs(self, self_state: torch.Tensor, rows: torch.Tensor, mask: torch.Tensor) -> dict:
        """Weight-free inputs of :meth:`value_from_inputs` for ``[M]`` states: ``self_state [M, 6]``,
        the sorted rows batch-first ``seq [M, N, 13]`` and ``length [M]``."""
        n = rows.shape[-2]
        if n == 0:
            return {"self_state": self_state, "seq": rows, "length": mask.sum(-1)}
        seq, length = self._sorted_sequences(rows, mask)
        return {"self_state": self_state, "seq": seq.transpose(0, 1), "length": length}

    def value_from_inputs(self, self_state: torch.Tensor, seq: torch.Tensor, length: torch.Tensor) -> torch.Tensor:
        """``forward`` on :meth:`prepare_inputs`' output (rows of ``[M]`` states): value ``[M, 1]``."""
        if seq.shape[-2] == 0:
            h = seq.new_zeros(seq.shape[0], self.hidden)
        else:
            h = self._encode_sorted(seq.transpose(0, 1), length)
        return self.mlp(torch.cat([self_state, h], -1))

    def _last_output(self, seq: torch.Tensor, length: torch.Tensor) -> torch.Tensor:
        """Output at each sequence's last real row, running ``max(length)`` LSTM steps."""
        steps = max(int(length.max()), 1)
        out, _ = self.lstm(seq[:steps])  # [steps, m, hidden], h0 = c0 = 0
        last = (length - 1).clamp_min(0)
        return out.gather(0, last.view(1, -1, 1).expand(1, -1, self.hidden)).squeeze(0)

    def forward(self, self_state: torch.Tensor, rows: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """Value ``[..., 1]`` of ``self_state [..., 6]``, ``rows [..., N, 13]``, ``mask [..., N]``."""
        if self_state.shape[-1] != SELF_STATE_DIM or rows.shape[-1] != JOINT_STATE_DIM:
            raise ValueError(
                f"expected self_state [..., {SELF_STATE_DIM}] and rows [..., N, {JOINT_STATE_DIM}], "
                f"got {tuple(self_state.shape)} and {tuple(rows.shape)}"
            )
        return self.mlp(torch.cat([self_state, self.encode(rows, mask)], -1))


class CritLSTMValue(SortedLSTMValue):
    """Crit-LSTM: rows in criticality order (most critical fed last)."""

    def __init__(self, hidden: int = 50, dims: Sequence[int] = (150, 100, 100, 1), chunk: int = 1024):
        super().__init__(order="criticality", hidden=hidden, dims=dims, chunk=chunk)
