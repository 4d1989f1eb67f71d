"""LSTM-RL value network (ref. [37] as adapted by CrowdNav ``lstm_rl.py``; Table IV).

The Crit-LSTM network with CrowdNav's order: obstacles sorted by decreasing
distance, the closest fed last. Masking and the zero-obstacle value are those of
``SortedLSTMValue`` (``h = h0 = 0`` without obstacles).
"""
from __future__ import annotations

from collections.abc import Sequence

from .crit_lstm import SortedLSTMValue

__all__ = ["LSTMRLValue"]


class LSTMRLValue(SortedLSTMValue):
    """LSTM-RL: rows in decreasing distance (closest last)."""

    def __init__(self, hidden: int = 50, dims: Sequence[int] = (150, 100, 100, 1), chunk: int = 1024):
        super().__init__(order="distance", hidden=hidden, dims=dims, chunk=chunk)
