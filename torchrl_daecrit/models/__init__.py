"""Value networks of the paper and its baselines (Sec. VI-B; Table IV), their shared
input pipeline (``features``) and the row orderings."""
from __future__ import annotations

from .cadrl import CADRLValue, mlp
from .crit_lstm import CritLSTMValue, SortedLSTMValue
from .criticality import ORDERINGS, criticality, criticality_order, distance_order
from .features import MAX_RADIUS, MAX_REL_POS, MAX_SPEED, JointStateFeatures, sanitize_obstacles
from .lstm_rl import LSTMRLValue
from .registry import VALUE_NETS, make_value_model, make_value_net
from .sarl import SARLValue

__all__ = [
    "CADRLValue",
    "CritLSTMValue",
    "LSTMRLValue",
    "SARLValue",
    "SortedLSTMValue",
    "VALUE_NETS",
    "make_value_net",
    "make_value_model",
    "JointStateFeatures",
    "sanitize_obstacles",
    "MAX_REL_POS",
    "MAX_SPEED",
    "MAX_RADIUS",
    "criticality",
    "criticality_order",
    "distance_order",
    "ORDERINGS",
    "mlp",
]
