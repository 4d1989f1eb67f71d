"""Evaluation configuration, validated up front (every bad value named with what is allowed)."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from ..envs.crowd import MAX_OBSTACLES
from ..envs.scenarios import CASE_MODES, SCENARIOS

__all__ = ["EvalConfig", "PLANNERS", "DAE_HISTORIES", "parse_obstacle_range"]

PLANNERS = ("orca", "crit_lstm", "lstm_rl", "sarl", "cadrl")
DAE_HISTORIES = ("oracle", "recursive", "received")


def parse_obstacle_range(text: str | tuple[int, int] | list[int]) -> tuple[int, int]:
    """``"1-10"`` / ``"5"`` / ``(1, 10)`` -> ``(1, 10)``; ValueError naming the text otherwise."""
    if isinstance(text, (tuple, list)):
        if len(text) != 2:
            raise ValueError(f"obstacles must be LO-HI, got {text!r}")
        lo, hi = text
    else:
        parts = str(text).split("-")
        try:
            nums = [int(p) for p in parts]
        except ValueError:
            raise ValueError(f"obstacles must be LO-HI with whole numbers (e.g. 1-10), got {text!r}") from None
        if len(nums) == 1:
            nums = nums * 2
        if len(nums) != 2:
            raise ValueError(f"obstacles must be LO-HI (e.g. 1-10), got {text!r}")
        lo, hi = nums
    if not (0 <= lo <= hi <= MAX_OBSTACLES):
        raise ValueError(f"obstacles {lo}-{hi} invalid: need 0 <= LO <= HI <= {MAX_OBSTACLES}")
    return int(lo), int(hi)


def _choice(key: str, value: Any, allowed) -> None:
    if value not in allowed:
        raise ValueError(f"{key}={value!r} is not allowed; valid: {', '.join(map(str, allowed))}")


def _int_at_least(key: str, value: Any, low: int) -> None:
    if not isinstance(value, int) or isinstance(value, bool) or value < low:
        raise ValueError(f"{key}={value!r} must be an integer >= {low}")


@dataclass
class EvalConfig:
    """One evaluation: planner (+ checkpoint), defense, attack and the test-set protocol.

    Test case ``(seed, set, case)`` is a pure function of its indices
    (:func:`torchrl_daecrit.envs.test_case`), disjoint from training episodes.
    """

    planner: str = "orca"
    checkpoint: str | None = None
    defense: str = "none"
    defense_checkpoint: str | None = None
    dae_history: str = "oracle"
    attack: str = "none"
    attack_scale: float | None = None
    attack_targets: str | int = "all"
    attack_start: int = 1
    attack_end: int | None = None
    attack_probability: float = 1.0
    obstacles: tuple[int, int] = (1, 10)
    scenario: str = "circle_crossing"
    robots: int = 1
    sets: int = 1
    cases: int = 200
    seed: int = 0
    robot_visible: bool = False
    case_mode: str = "ours"
    per_case: bool = False
    max_steps: int = 200
    extra: dict = field(default_factory=dict)

    def __post_init__(self):
        self.validate()

    def validate(self) -> None:
        _choice("planner", self.planner, PLANNERS)
        from ..attacks.registry import ATTACKS

        _choice("attack", self.attack, tuple(ATTACKS))
        if self.defense != "none":  # the defenses package imports filterpy (slow): only when needed
            from ..defenses.registry import DEFENSE_NAMES

            _choice("defense", self.defense, DEFENSE_NAMES)
        _choice("dae_history", self.dae_history, DAE_HISTORIES)
        _choice("scenario", self.scenario, SCENARIOS)
        _choice("case_mode", self.case_mode, CASE_MODES)
        self.obstacles = parse_obstacle_range(self.obstacles)
        _int_at_least("robots", self.robots, 1)
        _int_at_least("sets", self.sets, 1)
        _int_at_least("cases", self.cases, 1)
        _int_at_least("seed", self.seed, 0)
        _int_at_least("attack_start", self.attack_start, 0)
        _int_at_least("max_steps", self.max_steps, 1)
        if self.attack_end is not None:
            _int_at_least("attack_end", self.attack_end, 0)
            if self.attack_end < self.attack_start:
                raise ValueError(f"attack_end={self.attack_end} is before attack_start={self.attack_start}")
        if not (0.0 <= float(self.attack_probability) <= 1.0):
            raise ValueError(f"attack_probability={self.attack_probability!r} must be within [0, 1]")
        if self.attack_scale is not None and not float(self.attack_scale) >= 0:
            raise ValueError(f"attack_scale={self.attack_scale!r} must be >= 0")
        if isinstance(self.attack_targets, str) and self.attack_targets not in ("all", "nearest"):
            try:
                self.attack_targets = int(self.attack_targets)
            except ValueError:
                raise ValueError(
                    f"attack_targets={self.attack_targets!r} must be 'all', 'nearest' or a positive integer"
                ) from None
        if isinstance(self.attack_targets, int) and self.attack_targets < 1:
            raise ValueError(f"attack_targets={self.attack_targets!r} must be 'all', 'nearest' or a positive integer")

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["obstacles"] = list(self.obstacles)
        return d
