"""Action set (re-exported from :mod:`torchrl_daecrit.actions`), one-step-lookahead policy and
epsilon-greedy exploration (Sec. VI-A, Eqs. 10-11; Sec. VII-A; docs/planner.md, with the
PRIVILEGED lookahead modes that read ground truth)."""
from __future__ import annotations

from ..actions import holonomic_action_set, num_actions
from .exploration import EpsilonGreedy, linear_epsilon, with_exploration
from .lookahead import LOOKAHEAD_MODES, PRIVILEGED_MODES, LookaheadPolicy

__all__ = [
    "holonomic_action_set",
    "num_actions",
    "LookaheadPolicy",
    "LOOKAHEAD_MODES",
    "PRIVILEGED_MODES",
    "EpsilonGreedy",
    "linear_epsilon",
    "with_exploration",
]
