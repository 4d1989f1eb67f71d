"""Evaluation configuration, validated up front (every bad value named with what is allowed)."""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from ..envs.crowd import MAX_OBSTACLES
from ..envs.scenarios import CASE_MODES, SCENARIOS
from ..errors import ConfigError

__all__ = ["EvalConfig", "PLANNERS", "DAE_HISTORIES", "SCENE_CAPACITY", "check_scene_capacity", "parse_obstacle_range",
           "parse_options", "dae_history_label", "privileged_reads"]

PLANNERS = ("orca", "crit_lstm", "lstm_rl", "sarl", "cadrl")
DAE_HISTORIES = ("oracle", "recursive", "received")
#: Most agents besides robot 0 (other robots + obstacles) a scenario can place.
#: Circle crossing's rejection sampling (radius 4, separation 0.8 m) caps it at 20,
#: below the count where placement starts failing (docs/benchmarks.md).
SCENE_CAPACITY = {"circle_crossing": 20, "square_crossing": MAX_OBSTACLES}


def privileged_reads(config: Mapping) -> list[str]:
    """What an evaluation config (an ``EvalConfig.to_dict()``) reads that a deployed robot does not have.

    Empty for a deployable config. Otherwise one phrase per PRIVILEGED input, for the notes of the
    result files: a lookahead mode other than ``received`` (the true next state, docs/planner.md
    "Lookahead modes"), the DAE's ``oracle`` history (the true previous state, the paper's setting,
    Sec. V) and Delorean's attack window and mask (the attacker's schedule, as the paper simulates it,
    Sec. VII-D).

    >>> privileged_reads({"defense": "dae", "dae_history": "oracle"})
    ["DAE history 'oracle' (the true previous state)"]
    >>> privileged_reads({"defense": "dae", "dae_history": "received", "lookahead": "received"})
    []
    """
    out = []
    lookahead = config.get("lookahead", "received")
    if lookahead != "received":
        out.append(f"lookahead {lookahead!r} (the true next state)")
    if config.get("defense") == "dae" and config.get("dae_history", "oracle") == "oracle":
        out.append("DAE history 'oracle' (the true previous state)")
    if config.get("defense") == "delorean":
        out.append("Delorean's attack window and mask (the attacker's schedule)")
    return out


def dae_history_label(history: str) -> str:
    """A DAE history mode as tables, figures and notes show it: ``oracle`` is marked PRIVILEGED."""
    return f"{history} (PRIVILEGED)" if history == "oracle" else history


#: Defenses that read a checkpoint file (``defense_checkpoint`` is meaningless for the others).
_DEFENSES_WITHOUT_CHECKPOINT = ("none", "delorean")


def check_scene_capacity(scenario: str, obstacles_hi: int, robots: int = 1, what: str | None = None) -> None:
    """ConfigError unless ``robots - 1 + obstacles_hi`` agents fit the scenario (:data:`SCENE_CAPACITY`).

    ``what`` names the offending setting in the message (default ``obstacles``/``robots``).
    """
    cap = SCENE_CAPACITY.get(scenario)
    n = robots - 1 + obstacles_hi
    if cap is not None and n > cap:
        what = what or f"obstacles up to {obstacles_hi} with robots={robots}"
        raise ConfigError(
            f"{what} puts up to {n} other agents in scenario {scenario!r}, which places at most {cap}; "
            f"use fewer (or scenario 'square_crossing', up to {SCENE_CAPACITY['square_crossing']})"
        )


def parse_obstacle_range(text: str | tuple[int, int] | list[int]) -> tuple[int, int]:
    """``"1-10"`` / ``"5"`` / ``(1, 10)`` -> ``(1, 10)``; ConfigError naming the text otherwise."""
    if isinstance(text, (tuple, list)):
        if len(text) != 2:
            raise ConfigError(f"obstacles must be LO-HI, got {text!r}")
        lo, hi = text
    else:
        parts = str(text).split("-")
        try:
            nums = [int(p) for p in parts]
        except ValueError:
            raise ConfigError(f"obstacles must be LO-HI with whole numbers (e.g. 1-10), got {text!r}") from None
        if len(nums) == 1:
            nums = nums * 2
        if len(nums) != 2:
            raise ConfigError(f"obstacles must be LO-HI (e.g. 1-10), got {text!r}")
        lo, hi = nums
    if not (0 <= lo <= hi <= MAX_OBSTACLES):
        raise ConfigError(f"obstacles {lo}-{hi} invalid: need 0 <= LO <= HI <= {MAX_OBSTACLES}")
    return int(lo), int(hi)


def parse_options(pairs: list[str] | None, flag: str = "--attack-option") -> dict:
    """``["copy_velocity=true", "rate=0.02"]`` -> ``{"copy_velocity": True, "rate": 0.02}`` (values YAML-parsed).

    ConfigError naming ``flag`` and the pair for a pair without ``=``, an empty key,
    an unparsable value or a key given twice.
    """
    import yaml

    out: dict = {}
    for pair in pairs or []:
        key, sep, text = str(pair).partition("=")
        key = key.strip()
        if not sep or not key:
            raise ConfigError(f"{flag} {pair!r} must be KEY=VALUE (e.g. copy_velocity=true)")
        if key in out:
            raise ConfigError(f"{flag} {pair!r} sets {key!r} a second time")
        try:
            out[key] = yaml.safe_load(text) if text.strip() else None
        except yaml.YAMLError:
            raise ConfigError(f"{flag} {pair!r}: the value {text!r} is not valid YAML") from None
    return out


def _choice(key: str, value: Any, allowed) -> None:
    if value not in allowed:
        raise ConfigError(f"{key}={value!r} is not allowed; valid: {', '.join(map(str, allowed))}")


def _int_at_least(key: str, value: Any, low: int) -> None:
    if not isinstance(value, int) or isinstance(value, bool) or value < low:
        raise ConfigError(f"{key}={value!r} must be an integer >= {low}")


def _number(key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{key}={value!r} must be a number")
    return float(value)


def _bool(key: str, value: Any) -> None:
    if not isinstance(value, bool):
        raise ConfigError(f"{key}={value!r} must be true or false")


def _path_or_none(key: str, value: Any) -> None:
    if value is not None and not (isinstance(value, str) and value) and not hasattr(value, "__fspath__"):
        raise ConfigError(f"{key}={value!r} must be a file path or None")


#: Option keys that have their own EvalConfig field (the options may not set them twice).
_ATTACK_FIELD_KEYS = {"scale": "attack_scale", "targets": "attack_targets", "start": "attack_start",
                      "end": "attack_end", "probability": "attack_probability", "seed": "seed"}
_DEFENSE_FIELD_KEYS = {"checkpoint": "defense_checkpoint", "history": "dae_history"}


def _options(key: str, value: Any, fields: dict[str, str]) -> dict:
    """A copy of ``value`` if it is a mapping with identifier-like str keys that no field already sets."""
    if not isinstance(value, Mapping):
        raise ConfigError(f"{key}={value!r} must be a mapping of option names to values")
    for k in value:
        if not (isinstance(k, str) and k.isidentifier()):
            raise ConfigError(f"{key} key {k!r} must be an option name (a string like 'copy_velocity')")
        if k in fields:
            raise ConfigError(f"{key} key {k!r} is set by {fields[k]}; use that field instead")
    return dict(value)


@dataclass
class EvalConfig:
    """One evaluation: planner (+ checkpoint), defense, attack and the test-set protocol.

    Test case ``(seed, set, case)`` is a pure function of its indices
    (:func:`torchrl_daecrit.envs.test_case`), disjoint from training episodes.
    ``attack_options`` / ``defense_options`` are further keyword options of the
    attack / defense constructor (e.g. ``{"copy_velocity": True}``, ``{"Q": 0.05}``);
    keys that have their own field (``scale``, ``start``, ``checkpoint``, ``history``, ...)
    are rejected. ``sensing`` is a sensing preset name or mapping (docs/sensing.md;
    default ``"ideal"``: exact observations). The env is built by :func:`~.stack.eval_stack_kwargs`.
    ``lookahead`` is the planner's lookahead mode (``planning.lookahead.LOOKAHEAD_MODES``):
    ``"received"`` (default, deployable) or a PRIVILEGED mode that reads ground truth
    (docs/planner.md "Lookahead modes"); ``to_dict`` omits it when it is the default.
    ``shared_intent`` makes a team's robots decide in priority order, each seeing the earlier
    ones' chosen velocities (``planning.intent.SharedIntentPolicy``, docs/teams.md); omitted
    from ``to_dict`` when False. With the DAE it also puts ``announced_rows = robots - 1`` into
    ``defense_options`` (the teammates' announced velocities, ``evaluation.stack.team_defense_options``)
    unless they set it, so result files and cell keys record it. ``orca_backend`` picks the ORCA
    implementation of the obstacles and of the ORCA planner (``"pyrvo"``, the RVO2 reference and
    default, omitted from ``to_dict``; ``"torch"``, docs/env.md).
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
    attack_options: dict = field(default_factory=dict)
    defense_options: dict = field(default_factory=dict)
    extra: dict = field(default_factory=dict)
    sensing: Any = "ideal"
    lookahead: str = "received"
    orca_backend: str = "pyrvo"
    shared_intent: bool = False

    def __post_init__(self):
        self.validate()

    def validate(self) -> None:
        _choice("planner", self.planner, PLANNERS)
        from .stack import attack_names

        _choice("attack", self.attack, attack_names())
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
                raise ConfigError(f"attack_end={self.attack_end} is before attack_start={self.attack_start}")
        if not (0.0 <= _number("attack_probability", self.attack_probability) <= 1.0):
            raise ConfigError(f"attack_probability={self.attack_probability!r} must be within [0, 1]")
        if self.attack_scale is not None:
            from ..attacks.registry import SCALE_ARG

            if not (_number("attack_scale", self.attack_scale) >= 0 and math.isfinite(self.attack_scale)):
                raise ConfigError(f"attack_scale={self.attack_scale!r} must be a finite number >= 0")
            if self.attack not in SCALE_ARG:
                raise ConfigError(
                    f"attack_scale={self.attack_scale!r} is not allowed with attack={self.attack!r}; "
                    f"only {', '.join(sorted(SCALE_ARG))} take a scale"
                )
        _bool("robot_visible", self.robot_visible)
        _bool("per_case", self.per_case)
        _bool("shared_intent", self.shared_intent)
        from ..envs.orca import check_orca_backend

        check_orca_backend(self.orca_backend)
        if self.shared_intent and self.planner == "orca":
            raise ConfigError("shared_intent=True is not used by planner 'orca'; only the learned planners "
                              f"({', '.join(PLANNERS[1:])}) share their chosen actions")
        if self.shared_intent and self.lookahead != "received":
            raise ConfigError(f"shared_intent=True needs lookahead='received', got lookahead={self.lookahead!r}")
        self.attack_options = _options("attack_options", self.attack_options, _ATTACK_FIELD_KEYS)
        delorean = {"attack_start": "attack_start", "attack_end": "attack_end"} if self.defense == "delorean" else {}
        self.defense_options = _options("defense_options", self.defense_options, {**_DEFENSE_FIELD_KEYS, **delorean})
        from .stack import team_defense_options  # with shared intent the DAE reads the teammates' announcements

        self.defense_options = {**team_defense_options(self.defense, self.robots, self.shared_intent),
                                **self.defense_options}
        if not isinstance(self.extra, dict):
            raise ConfigError(f"extra={self.extra!r} must be a mapping")
        from ..sensing import check_sensing

        self.sensing = check_sensing(self.sensing)
        _path_or_none("checkpoint", self.checkpoint)
        _path_or_none("defense_checkpoint", self.defense_checkpoint)
        if self.checkpoint is not None and self.planner == "orca":
            raise ConfigError(f"checkpoint={str(self.checkpoint)!r} is not used by planner 'orca'; "
                             f"only the learned planners ({', '.join(PLANNERS[1:])}) load one")
        if self.defense_checkpoint is not None and self.defense in _DEFENSES_WITHOUT_CHECKPOINT:
            raise ConfigError(f"defense_checkpoint={str(self.defense_checkpoint)!r} is not used by defense "
                             f"{self.defense!r}; only defenses with weights load one")
        check_scene_capacity(self.scenario, self.obstacles[1], self.robots)
        self._check_lookahead()
        if isinstance(self.attack_targets, str) and self.attack_targets not in ("all", "nearest"):
            try:
                self.attack_targets = int(self.attack_targets)
            except ValueError:
                raise ConfigError(
                    f"attack_targets={self.attack_targets!r} must be 'all', 'nearest' or a positive integer"
                ) from None
        if isinstance(self.attack_targets, int) and self.attack_targets < 1:
            raise ConfigError(f"attack_targets={self.attack_targets!r} must be 'all', 'nearest' or a positive integer")

    def _check_lookahead(self) -> None:
        from ..planning.lookahead import NEXT_STATE_MODES, check_lookahead

        check_lookahead(self.lookahead)
        if self.lookahead != "received" and self.planner == "orca":
            raise ConfigError(f"lookahead={self.lookahead!r} is not used by planner 'orca'; "
                              f"only the learned planners ({', '.join(PLANNERS[1:])}) look ahead")
        if self.lookahead in NEXT_STATE_MODES and (self.robot_visible or self.robots > 1):
            raise ConfigError(f"lookahead={self.lookahead!r} needs robot_visible=False and robots=1 (got robot_visible="
                              f"{self.robot_visible}, robots={self.robots}): the simulator's next step would depend "
                              "on the robots' actions")

    def to_dict(self) -> dict:
        """JSON-ready fields; ``attack_options`` / ``defense_options`` only when set and ``sensing``
        only when not ``"ideal"``, so the dicts (and the cell keys hashed from them) of configs
        without them stay as they were."""
        d = dataclasses.asdict(self)
        d["obstacles"] = list(self.obstacles)
        for k in ("attack_options", "defense_options"):
            if not d[k]:
                del d[k]
        if d["sensing"] == "ideal":
            del d["sensing"]
        if d["lookahead"] == "received":  # the default: cell keys and results stay as they were
            del d["lookahead"]
        if not d["shared_intent"]:
            del d["shared_intent"]
        if d["orca_backend"] == "pyrvo":
            del d["orca_backend"]
        return d
