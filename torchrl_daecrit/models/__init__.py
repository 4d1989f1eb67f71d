"""Value networks of the paper and its baselines (DESIGN.md Sec. 5) and the row orderings."""
from __future__ import annotations

from .cadrl import CADRLValue, mlp
from .crit_lstm import CritLSTMValue, SortedLSTMValue
from .criticality import ORDERINGS, criticality, criticality_order, distance_order
from .lstm_rl import LSTMRLValue
from .registry import VALUE_NETS, make_value_net
from .sarl import SARLValue

__all__ = [
    "CADRLValue",
    "CritLSTMValue",
    "LSTMRLValue",
    "SARLValue",
    "SortedLSTMValue",
    "VALUE_NETS",
    "make_value_net",
    "criticality",
    "criticality_order",
    "distance_order",
    "ORDERINGS",
    "mlp",
]
