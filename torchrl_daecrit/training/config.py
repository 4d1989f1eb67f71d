"""Training recipes: nested YAML with typed defaults, dotted ``key=value`` overrides.

Every key of a recipe must exist in :data:`DEFAULTS` (an unknown key is an error
naming it); values are checked against the default's type (numbers must be
finite), the ranges in :data:`_RANGES` and the choices in :data:`_CHOICES`; then
the cross-key rules (:func:`_check_combination`). Every error is one
``ValueError`` naming the key, the value and what is allowed. The resolved
config is saved beside the run's outputs.

Defaults are the paper's / CrowdNav's settings (Algorithm 1, Sec. VII-A,
crowdnav-anchor.md Sec. 1.7); recipes that deviate say so in a comment.
"""
from __future__ import annotations

import copy
import math
import re
from pathlib import Path
from typing import Any

import yaml

__all__ = ["DEFAULTS", "load_recipe", "apply_overrides", "validate_config", "NETS"]

NETS = ("crit_lstm", "lstm_rl", "sarl", "cadrl")

DEFAULTS: dict[str, Any] = {
    "name": "run",
    "net": "crit_lstm",
    "seed": 0,
    "env": {
        "obstacles": [1, 10],
        "batch": 32,  # parallel episodes collected by the Collector
        "scenario": "circle_crossing",
        "robot_visible": False,
    },
    "defense": {  # frozen defense transform in the loop (DAE-X models)
        "name": "none",
        "checkpoint": None,
        "history": "oracle",
    },
    "init": {  # warm start: a planner checkpoint replaces the imitation stage (fine-tuning)
        "checkpoint": None,
    },
    "imitation": {
        "episodes": 3000,
        "epochs": 50,
        "lr": 0.01,
        "batch_size": 100,
        "safety_space": 0.15,
    },
    "rl": {
        "episodes": 30000,
        "lr": 0.001,
        "momentum": 0.9,
        "batch_size": 100,
        "batches_per_episode": 100,
        "target_update": 50,  # episodes
        "eps_start": 0.5,
        "eps_end": 0.1,
        "eps_decay": 4000,  # episodes
        "capacity": 100000,
        "store_timeouts": False,  # Algorithm 1 drops timeout episodes
    },
    "validation": {
        "every": 1000,  # episodes; 0 = never
        "cases": 200,
        "seed": 9001,
        "obstacles": [1, 10],
    },
    "checkpoint": {"every": 500},  # episodes
    "final_eval": {"cases": 500, "seed": 9002},
}

#: Seeds feed ``torch.manual_seed`` / ``torch.Generator.manual_seed`` (plus small offsets).
_MAX_SEED = 2**31 - 1
_RANGES = {
    "seed": (0, _MAX_SEED),
    "env.batch": (1, 1024),
    "imitation.episodes": (0, None),
    "imitation.epochs": (0, None),
    "imitation.lr": (0.0, None),
    "imitation.batch_size": (1, None),
    "imitation.safety_space": (0.0, 1.0),
    "rl.episodes": (0, None),
    "rl.lr": (0.0, None),
    "rl.momentum": (0.0, 1.0),
    "rl.batch_size": (1, None),
    "rl.batches_per_episode": (0, None),
    "rl.target_update": (1, None),
    "rl.eps_start": (0.0, 1.0),
    "rl.eps_end": (0.0, 1.0),
    "rl.eps_decay": (0, None),
    "rl.capacity": (1, None),
    "validation.every": (0, None),
    "validation.cases": (1, None),
    "validation.seed": (0, _MAX_SEED),
    "checkpoint.every": (1, None),
    "final_eval.cases": (0, None),
    "final_eval.seed": (0, _MAX_SEED),
}
_CHOICES = {
    "net": NETS,
    "env.scenario": ("circle_crossing", "square_crossing"),
    "defense.name": ("none", "dae", "kalman", "ssr", "pid_piper", "delorean"),
    "defense.history": ("oracle", "recursive", "received"),
}
_NULLABLE = {"defense.checkpoint", "init.checkpoint"}
#: Keys whose value must be strictly greater than the range's lower bound.
_POSITIVE = {"imitation.lr", "rl.lr"}
#: Defenses that load a checkpoint file.
_DEFENSES_WITH_CHECKPOINT = ("dae", "kalman", "ssr", "pid_piper", "deployable")
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")


def _walk(cfg: dict, defaults: dict, prefix: str = ""):
    for key, value in cfg.items():
        path = f"{prefix}{key}"
        if key not in defaults:
            valid = ", ".join(f"{prefix}{k}" for k in defaults)
            raise ValueError(f"unknown config key {path!r}; valid keys here: {valid}")
        default = defaults[key]
        if isinstance(default, dict):
            if not isinstance(value, dict):
                raise ValueError(f"config key {path!r} must be a mapping, got {value!r}")
            yield from _walk(value, default, path + ".")
        else:
            yield path, value, default


def _check_value(path: str, value: Any, default: Any) -> Any:
    if value is None and path in _NULLABLE:
        return None
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ValueError(f"config key {path!r} must be true or false, got {value!r}")
    elif isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"config key {path!r} must be an integer, got {value!r}")
    elif isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"config key {path!r} must be a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise ValueError(f"config key {path!r} must be a finite number, got {value!r}")
    elif isinstance(default, list):
        if not (isinstance(value, list) and len(value) == 2 and all(isinstance(v, int) and not isinstance(v, bool) for v in value)):
            raise ValueError(f"config key {path!r} must be a [LO, HI] pair of integers, got {value!r}")
        if not 0 <= value[0] <= value[1] <= 64:
            raise ValueError(f"config key {path!r}={value!r} needs 0 <= LO <= HI <= 64")
    elif isinstance(default, str) or (default is None and path in _NULLABLE):
        if not isinstance(value, str) or not value:
            raise ValueError(f"config key {path!r} must be a non-empty string, got {value!r}")
        if path == "name" and not _NAME.fullmatch(value):
            raise ValueError(f"config key 'name'={value!r} must be a plain run name (letters, digits, '_', '.', '-'; "
                             "it names the folder runs/NAME)")
    if path in _CHOICES and value not in _CHOICES[path]:
        raise ValueError(f"config key {path!r}={value!r} is not allowed; valid: {', '.join(_CHOICES[path])}")
    if path in _RANGES:
        lo, hi = _RANGES[path]
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            raise ValueError(f"config key {path!r}={value!r} is out of range [{lo}, {'inf' if hi is None else hi}]")
        if path in _POSITIVE and not value > lo:
            raise ValueError(f"config key {path!r}={value!r} must be > {lo}")
    return value


def _check_combination(cfg: dict) -> None:
    """Rules between keys of a resolved config (one ValueError naming the keys and values)."""
    from ..evaluation.config import check_scene_capacity

    scenario = cfg["env"]["scenario"]
    for key in ("env.obstacles", "validation.obstacles"):
        head, tail = key.split(".")
        check_scene_capacity(scenario, cfg[head][tail][1], 1, what=f"config key {key!r}={cfg[head][tail]!r}")
    rl = cfg["rl"]
    if rl["batch_size"] > rl["capacity"]:
        raise ValueError(f"config key 'rl.batch_size'={rl['batch_size']} is larger than 'rl.capacity'={rl['capacity']}: "
                         "the replay memory could never fill a batch; need batch_size <= capacity")
    init = cfg["init"]["checkpoint"]
    if init is not None and cfg["imitation"]["episodes"] > 0:
        raise ValueError(f"config key 'init.checkpoint'={init!r} replaces the imitation stage, but "
                         f"'imitation.episodes'={cfg['imitation']['episodes']}; set imitation.episodes=0 to fine-tune")
    d = cfg["defense"]
    if d["checkpoint"] is not None and d["name"] not in _DEFENSES_WITH_CHECKPOINT:
        raise ValueError(f"config key 'defense.checkpoint'={d['checkpoint']!r} is not used by defense.name={d['name']!r}; "
                         f"only {', '.join(_DEFENSES_WITH_CHECKPOINT)} load one")


def _merge(base: dict, upd: dict) -> dict:
    out = copy.deepcopy(base)
    for k, v in upd.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def validate_config(cfg: dict) -> dict:
    """Check every key and value against :data:`DEFAULTS`; return the full resolved config."""
    for path, value, default in _walk(cfg, DEFAULTS):
        _check_value(path, value, default)
    resolved = _merge(DEFAULTS, cfg)
    for path, value, default in _walk(resolved, DEFAULTS):
        parent = resolved
        *head, last = path.split(".")
        for h in head:
            parent = parent[h]
        parent[last] = _check_value(path, value, default)
    _check_combination(resolved)
    return resolved


def apply_overrides(cfg: dict, overrides: list[str]) -> dict:
    """Apply ``dotted.key=value`` strings (values parsed as YAML scalars)."""
    cfg = copy.deepcopy(cfg)
    for item in overrides:
        if "=" not in item:
            raise ValueError(f"override {item!r} must look like key=value (e.g. rl.episodes=500)")
        path, raw = item.split("=", 1)
        try:
            value = yaml.safe_load(raw)
        except yaml.YAMLError:
            raise ValueError(f"override {item!r}: cannot parse value {raw!r}") from None
        node, defaults = cfg, DEFAULTS
        parts = path.split(".")
        for p in parts[:-1]:
            if p not in defaults or not isinstance(defaults[p], dict):
                raise ValueError(f"unknown config key {path!r} in override {item!r}")
            defaults = defaults[p]
            node = node.setdefault(p, {})
        if parts[-1] not in defaults:
            raise ValueError(f"unknown config key {path!r} in override {item!r}")
        node[parts[-1]] = value
    return cfg


def load_recipe(path: str | Path, overrides: list[str] = ()) -> dict:
    """Read a YAML recipe, apply overrides, validate; returns the resolved config."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"recipe file not found: {str(path)!r}")
    try:
        raw = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as err:
        raise ValueError(f"recipe {str(path)!r} is not valid YAML: {err}") from None
    if not isinstance(raw, dict):
        raise ValueError(f"recipe {str(path)!r} must be a mapping of keys, got {type(raw).__name__}")
    raw.pop("stage", None)  # the stage selector is read by the CLI
    return validate_config(apply_overrides(raw, list(overrides)))
