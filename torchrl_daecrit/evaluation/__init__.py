"""Evaluation protocol, metrics and paper tables."""
from __future__ import annotations

from .config import EvalConfig, parse_obstacle_range
from .protocol import evaluate, make_cases, make_eval_env, run_cases

__all__ = ["EvalConfig", "evaluate", "make_cases", "make_eval_env", "parse_obstacle_range", "run_cases"]
