"""Planner factory for evaluation: a name (+ checkpoint) -> (policy, env action mode)."""
from __future__ import annotations

from ..envs.orca import OrcaPolicy
from .config import EvalConfig

__all__ = ["make_planner"]


def make_planner(cfg: EvalConfig):
    """Return ``(policy, action_mode)`` for ``cfg.planner``.

    ``orca`` is CrowdNav's ORCA robot (velocity actions, safety space 0 as in
    CrowdNav's test.py).
    """
    if cfg.planner == "orca":
        return OrcaPolicy(safety_space=0.0), "velocity"
    raise ValueError(f"planner {cfg.planner!r} needs the learned-planner stack, which is not available yet")
