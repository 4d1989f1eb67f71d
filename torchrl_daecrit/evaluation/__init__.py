"""Evaluation protocol, metrics and paper tables."""
from __future__ import annotations

from .config import EvalConfig, parse_obstacle_range
from .metrics import ErrorMeter
from .protocol import evaluate, make_cases, make_eval_env, run_cases
from .stack import attack_seed, make_stack, stack_transforms

__all__ = ["EvalConfig", "ErrorMeter", "attack_seed", "evaluate", "make_cases", "make_eval_env", "make_stack",
           "parse_obstacle_range", "run_cases", "stack_transforms"]
