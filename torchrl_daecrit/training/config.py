"""Training recipes of every stage: YAML with typed defaults and ``key=value`` overrides.

One loader for all recipes, :func:`load_config` (what ``daecrit train RECIPE``
runs): it reads the YAML safely (plain values only), picks the stage from the
recipe's ``stage`` key and validates the recipe with that stage's schema:

* value training (no ``stage`` key, or ``stage: value``): nested keys of
  :data:`DEFAULTS`, dotted overrides (``rl.episodes=500``), run by
  :class:`~torchrl_daecrit.training.value_rl.ValueTrainer`;
* defense fits (``stage: dae``; ``model`` dae, ssr, pid_piper, deployable or robust):
  the flat keys of :data:`FIT_DEFAULTS`, run by
  :func:`~torchrl_daecrit.training.fit_stage.run_fit`.

Every key must exist in the stage's defaults (an unknown key is an error naming
it); values are checked against the default's type (numbers must be finite),
the stage's ranges and choices, then its cross-key rules. Every error is one
:class:`~torchrl_daecrit.errors.ConfigError` line naming the key, the value and
what is allowed: malformed YAML, a recipe that is not a mapping and Python tags
included. The resolved config is saved beside the run's outputs.

Defaults are the paper's / CrowdNav's settings (Algorithm 1, Sec. VII-A);
recipes that deviate say so in a comment.
"""
from __future__ import annotations

import copy
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from ..errors import ConfigError

__all__ = ["DEFAULTS", "FIT_DEFAULTS", "FIT_MODELS", "SENSING_FITS", "NETS", "STAGES", "Recipe", "apply_overrides", "load_config",
           "load_recipe", "read_recipe", "validate_config", "validate_fit_config"]

NETS = ("crit_lstm", "lstm_rl", "sarl", "cadrl")

DEFAULTS: dict[str, Any] = {
    "name": "run",
    "net": "crit_lstm",
    "seed": 0,
    # torch intra-op threads of the training process (imitation, updates, validation; the async sampler
    # thread keeps one). 1 (default): a seeded run is bit-for-bit reproducible. N > 1 spreads each GEMM
    # over N cores: the same maths, values equal to float rounding only (docs/training.md "Speed")
    "threads": 1,
    "env": {
        "obstacles": [1, 10],
        "batch": 32,  # parallel episodes collected by the Collector
        "scenario": "circle_crossing",
        "robot_visible": False,
        # learned robots per episode, sharing the value net (Algorithm 2; docs/teams.md): each
        # robot's transitions go into the replay memory, the others are agents of its joint state;
        # a list [K1, K2, ...] is a curriculum: equal shares of rl.episodes with K1, then K2, ...
        "robots": 1,
    },
    # sensing of the training env (docs/sensing.md): a preset, a mapping, or a list of presets
    # for domain randomisation (row b of the batched env uses entry b mod len); validation runs ideal
    "sensing": "ideal",
    # the behaviour policy's one-step lookahead (docs/planner.md "Lookahead modes"): received (the
    # deployable planner, Algorithm 1) or a PRIVILEGED mode that reads ground truth while acting
    # (CrowdNav trains with query_env on); validation and the final evaluation use the same mode
    "lookahead": "received",
    # teams (env.robots > 1): the robots decide in index order, each one's lookahead seeing the earlier
    # robots' chosen velocities (planning.intent, docs/teams.md); validation and the final evaluation too
    "shared_intent": False,
    # attacks on the training env's received positions (docs/training.md "Attacks in the loop"):
    # "none", a training attack name or a list of them (one drawn per episode and robot view, or per
    # entry with per: sample; "none" in the list gives clean episodes), Table II's parameters, all
    # obstacles from step `start`; the held-out attacks are refused; validation runs clean
    "attack": {"names": "none", "per": "episode", "start": 1},
    "defense": {  # frozen defense transform in the loop (DAE-X models)
        "name": "none",
        "checkpoint": None,
        "history": "oracle",
        # further constructor options of the defense (e.g. the robust tracker's white_fuse, reconfirm,
        # rollback, mix_first_fix: docs/robust-estimator.md); validation and the final evaluation use them too
        "options": {},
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
        # sampling (env + lookahead) in a thread beside the updates, policy refreshed after each
        # batch's updates (bounded lag, docs/training.md); false = strictly synchronous (reproducible)
        "async": False,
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
    "threads": (1, 256),
    "env.batch": (1, 1024),
    "imitation.episodes": (0, None),
    "imitation.epochs": (0, None),
    "imitation.lr": (0.0, None),
    "imitation.batch_size": (1, None),
    "imitation.safety_space": (0.0, 1.0),
    "rl.episodes": (0, None),
    "attack.start": (0, None),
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
    "lookahead": ("received", "true_reward", "simulator", "simulator_clean"),
    "env.scenario": ("circle_crossing", "square_crossing"),
    "defense.name": ("none", "dae", "kalman", "ssr", "pid_piper", "delorean", "deployable", "robust"),
    "attack.per": ("episode", "sample"),
    "defense.history": ("oracle", "recursive", "received"),
}
_NULLABLE = {"defense.checkpoint", "init.checkpoint"}
#: Keys whose value must be strictly greater than the range's lower bound.
_POSITIVE = {"imitation.lr", "rl.lr"}
#: Defenses that load a checkpoint file.
_DEFENSES_WITH_CHECKPOINT = ("dae", "kalman", "ssr", "pid_piper", "deployable", "robust")
#: Keys whose value is a free mapping of options (checked by _check_options, not against defaults).
_FREE_MAPPINGS = {"defense.options"}
#: Defense options a dedicated key sets (``defense.options`` may not set them again).
_DEFENSE_KEYS = {"checkpoint": "defense.checkpoint", "history": "defense.history", "sensing": "sensing"}
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")

#: Keys of a defense-fit recipe (``stage: dae``) and their defaults.
FIT_DEFAULTS: dict[str, Any] = {
    "stage": "dae",
    "name": None,  # run name (TensorBoard experiment); default: the model
    "model": "dae",  # dae | ssr | pid_piper | kalman | deployable | robust
    "out": None,  # checkpoint path (required)
    "samples": 138_500,  # training samples (paper: 138,500)
    "val_samples": 20_000,
    "data_seed": 0,  # env seed of the training episodes; validation uses data_seed + 1
    "seeds": None,  # model seeds (dae: 5, pid_piper: 3)
    "updates": None,  # optimizer updates per seed (dae: 500, pid_piper: 2000)
    "activation": "leaky_relu",  # DAE hidden activation
    "standardise": True,  # DAE input standardisation
    "tensorboard": None,  # TensorBoard folder for the losses
    # sensing preset of the fit data (docs/sensing-defenses.md): dae/ssr/pid_piper/kalman learn from
    # the received values with true targets; ideal = exact data, the paper's fits
    "sensing": "ideal",
    "dae_history": "oracle",  # DAE history inputs: oracle (true p_{t-1}, v_{t-1}) | sensed (received)
    # the data's episodes: obstacle range, and who drives the robots (docs/teams.md): robot_planner
    # None = the ORCA robot (the paper); a planner checkpoint = `robots` learned robots running it,
    # every robot's view giving samples (the other robots' motion is in the data)
    "obstacles": [1, 10],
    "robots": 1,
    "robot_planner": None,
    # robust only (docs/robust-estimator.md, design item 13): carry a per-episode velocity bias in the
    # filter state (x = (p, v, b)) for presets that have one, instead of folding it into sigma_vel
    "velocity_bias_state": False,
}
#: Models a fit recipe can name.
FIT_MODELS = ("dae", "ssr", "pid_piper", "kalman", "deployable", "robust")
#: Fits that learn from the received values of a ``sensing`` preset (docs/sensing-defenses.md).
SENSING_FITS = ("dae", "ssr", "pid_piper", "kalman")
#: ``stage:`` values of a recipe: value training (also: no ``stage`` key) and the defense fits.
STAGES = ("value", "dae")


@dataclass(frozen=True)
class _Schema:
    """One stage's keys: defaults (their types), ranges, choices, nullable keys and their types."""

    defaults: dict
    ranges: dict
    choices: dict
    nullable: dict  # path -> the type of a non-null value
    positive: frozenset = field(default_factory=frozenset)


_VALUE = _Schema(DEFAULTS, _RANGES, _CHOICES, {k: str for k in _NULLABLE}, frozenset(_POSITIVE))
_FIT = _Schema(
    FIT_DEFAULTS,
    ranges={"samples": (1, None), "val_samples": (1, None), "data_seed": (0, _MAX_SEED - 1), "seeds": (1, None),
            "updates": (1, None), "robots": (1, 16)},
    # sensing: the preset names of sensing.PRESETS (run_fit checks them with check_sensing too)
    choices={"stage": ("dae",), "model": FIT_MODELS, "sensing": ("ideal", "lidar", "radar", "broadcast"),
             "dae_history": ("oracle", "sensed")},
    nullable={"name": str, "out": str, "seeds": int, "updates": int, "tensorboard": str, "robot_planner": str},
)


def _walk(cfg: dict, defaults: dict, prefix: str = ""):
    for key, value in cfg.items():
        path = f"{prefix}{key}"
        if key not in defaults:
            valid = ", ".join(f"{prefix}{k}" for k in defaults)
            raise ConfigError(f"unknown config key {path!r}; valid keys here: {valid}")
        default = defaults[key]
        if isinstance(default, dict) and path not in _FREE_MAPPINGS:
            if not isinstance(value, dict):
                raise ConfigError(f"config key {path!r} must be a mapping, got {value!r}")
            yield from _walk(value, default, path + ".")
        else:
            yield path, value, default


def _check_training_attacks(value: Any) -> Any:
    """``attack.names``: ``"none"``, a training attack name, or a non-empty list of them (no held-out attack)."""
    from ..attacks import ATTACKS, HELD_OUT, TRAINING_ATTACKS

    items = value if isinstance(value, list) else [value]
    if not items or not all(isinstance(n, str) for n in items):
        raise ConfigError(f"config key 'attack.names'={value!r} must be an attack name or a non-empty list of them")
    valid = ", ".join(sorted(TRAINING_ATTACKS))
    for n in items:
        if n not in ATTACKS:
            raise ConfigError(f"config key 'attack.names': unknown attack {n!r}; valid: {valid}")
        if n in HELD_OUT:
            raise ConfigError(f"config key 'attack.names': attack {n!r} is held out from training (evaluation only); "
                              f"training attacks: {valid}")
    return list(value) if isinstance(value, list) else value


def _check_options(path: str, value: Any) -> dict:
    """``defense.options``: a mapping of constructor option names to plain values (the defense checks them when the
    recipe's stack is built, ``envs.check_defense``); options a dedicated key sets are refused."""
    if not isinstance(value, dict):
        raise ConfigError(f"config key {path!r} must be a mapping of option names to values, got {value!r}")
    for k, v in value.items():
        if not (isinstance(k, str) and k.isidentifier()):
            raise ConfigError(f"config key {path!r}: {k!r} is not an option name (a string like 'white_fuse')")
        if k in _DEFENSE_KEYS:
            raise ConfigError(f"config key {path!r}: option {k!r} is set by config key {_DEFENSE_KEYS[k]!r}; use that key")
        if not (v is None or isinstance(v, (bool, int, float, str))):
            raise ConfigError(f"config key '{path}.{k}'={v!r} must be a plain value (number, bool, string or null)")
    return dict(value)


def _check_robots(value: Any) -> Any:
    """``env.robots``: K in [1, 16], or a non-empty list of them (a curriculum over K)."""
    items = value if isinstance(value, list) else [value]
    if not items or any(isinstance(k, bool) or not isinstance(k, int) or not 1 <= k <= 16 for k in items):
        raise ConfigError(f"config key 'env.robots'={value!r} must be an integer in [1, 16] or a non-empty list of them "
                          "(a curriculum over K)")
    return list(value) if isinstance(value, list) else value


def _check_value(path: str, value: Any, default: Any, schema: _Schema = _VALUE) -> Any:
    if path == "sensing" and schema is _VALUE:
        from ..sensing import check_sensing

        try:
            return check_sensing(value)
        except ConfigError as err:
            raise ConfigError(f"config key 'sensing'={value!r}: {err}") from None
    if path == "env.robots" and schema is _VALUE:
        return _check_robots(value)
    if path == "attack.names" and schema is _VALUE:
        return _check_training_attacks(value)
    if path in _FREE_MAPPINGS and schema is _VALUE:
        return _check_options(path, value)
    if path in schema.nullable:
        if value is None:
            return None
        if default is None:  # the type a set value must have
            default = {str: "", int: 0}[schema.nullable[path]]
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ConfigError(f"config key {path!r} must be true or false, got {value!r}")
    elif isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"config key {path!r} must be an integer, got {value!r}")
    elif isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"config key {path!r} must be a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise ConfigError(f"config key {path!r} must be a finite number, got {value!r}")
    elif isinstance(default, list):
        if not (isinstance(value, list) and len(value) == 2 and all(isinstance(v, int) and not isinstance(v, bool) for v in value)):
            raise ConfigError(f"config key {path!r} must be a [LO, HI] pair of integers, got {value!r}")
        if not 0 <= value[0] <= value[1] <= 64:
            raise ConfigError(f"config key {path!r}={value!r} needs 0 <= LO <= HI <= 64")
    elif isinstance(default, str):
        if not isinstance(value, str) or not value:
            raise ConfigError(f"config key {path!r} must be a non-empty string, got {value!r}")
        if path == "name" and not _NAME.fullmatch(value):
            raise ConfigError(f"config key 'name'={value!r} must be a plain run name (letters, digits, '_', '.', '-'; "
                              "it names the folder runs/NAME)")
    if path in schema.choices and value not in schema.choices[path]:
        raise ConfigError(f"config key {path!r}={value!r} is not allowed; valid: {', '.join(schema.choices[path])}")
    if path in schema.ranges:
        lo, hi = schema.ranges[path]
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            raise ConfigError(f"config key {path!r}={value!r} is out of range [{lo}, {'inf' if hi is None else hi}]")
        if path in schema.positive and not value > lo:
            raise ConfigError(f"config key {path!r}={value!r} must be > {lo}")
    return value


def _check_combination(cfg: dict) -> None:
    """Rules between keys of a resolved value-training config (one ConfigError naming the keys and values)."""
    from ..evaluation.config import check_scene_capacity

    scenario = cfg["env"]["scenario"]
    robots = max(cfg["env"]["robots"]) if isinstance(cfg["env"]["robots"], list) else cfg["env"]["robots"]
    for key in ("env.obstacles", "validation.obstacles"):
        head, tail = key.split(".")
        what = f"config key {key!r}={cfg[head][tail]!r}" + (f" with 'env.robots'={robots}" if robots > 1 else "")
        check_scene_capacity(scenario, cfg[head][tail][1], robots, what=what)
    from ..planning.lookahead import NEXT_STATE_MODES

    if cfg["lookahead"] in NEXT_STATE_MODES and (robots > 1 or cfg["env"]["robot_visible"]):
        raise ConfigError(f"config key 'lookahead'={cfg['lookahead']!r} (PRIVILEGED) needs one robot that the obstacles "
                          f"do not see; got 'env.robots'={cfg['env']['robots']!r}, "
                          f"'env.robot_visible'={cfg['env']['robot_visible']!r}")
    if cfg["shared_intent"] and cfg["lookahead"] != "received":
        raise ConfigError(f"config key 'shared_intent'=true needs 'lookahead'='received', got {cfg['lookahead']!r}")
    rl = cfg["rl"]
    if rl["batch_size"] > rl["capacity"]:
        raise ConfigError(f"config key 'rl.batch_size'={rl['batch_size']} is larger than 'rl.capacity'={rl['capacity']}: "
                          "the replay memory could never fill a batch; need batch_size <= capacity")
    init = cfg["init"]["checkpoint"]
    if init is not None and cfg["imitation"]["episodes"] > 0:
        raise ConfigError(f"config key 'init.checkpoint'={init!r} replaces the imitation stage, but "
                          f"'imitation.episodes'={cfg['imitation']['episodes']}; set imitation.episodes=0 to fine-tune")
    d = cfg["defense"]
    if d["checkpoint"] is not None and d["name"] not in _DEFENSES_WITH_CHECKPOINT:
        raise ConfigError(f"config key 'defense.checkpoint'={d['checkpoint']!r} is not used by defense.name={d['name']!r}; "
                          f"only {', '.join(_DEFENSES_WITH_CHECKPOINT)} load one")


def _check_fit_combination(cfg: dict) -> None:
    """Rules of a resolved fit config: a writable ``.pt`` output that is not some other file; the data keys."""
    if cfg["sensing"] != "ideal" and cfg["model"] not in SENSING_FITS:
        raise ConfigError(f"config key 'sensing'={cfg['sensing']!r} is not used by model={cfg['model']!r}; "
                          f"only {', '.join(SENSING_FITS)} fit on sensed data")
    if cfg["velocity_bias_state"] and cfg["model"] != "robust":
        raise ConfigError(f"config key 'velocity_bias_state' is only used by model='robust', got model={cfg['model']!r}")
    if cfg["dae_history"] != "oracle" and cfg["model"] != "dae":
        raise ConfigError(f"config key 'dae_history'={cfg['dae_history']!r} is only used by model='dae', "
                          f"got model={cfg['model']!r}")
    if cfg["robots"] > 1 and cfg["robot_planner"] is None:
        raise ConfigError(f"config key 'robots'={cfg['robots']} needs 'robot_planner' (a planner checkpoint that "
                          "drives the learned robots); the ORCA robot is a single robot")
    if cfg["robot_planner"] is not None and cfg["model"] in ("pid_piper", "deployable", "robust"):
        raise ConfigError(f"config key 'robot_planner'={cfg['robot_planner']!r} is not used by model "
                          f"{cfg['model']!r} (it fits on per-obstacle trajectories of ORCA-robot episodes); "
                          "use it with dae, ssr or kalman")
    if cfg["robot_planner"] is not None and not Path(cfg["robot_planner"]).is_file():
        raise FileNotFoundError(f"config key 'robot_planner'={cfg['robot_planner']!r}: no such planner checkpoint")
    if cfg["out"] is None:
        raise ConfigError("config key 'out' (the checkpoint path) is missing: set out: PATH.pt in the recipe "
                          "or the override out=PATH.pt")
    out = Path(cfg["out"])
    if out.suffix != ".pt" or out.is_dir():
        raise ConfigError(f"config key 'out'={cfg['out']!r} must be a .pt checkpoint file path")
    if out.exists():
        try:
            head = out.read_bytes()[:4]
        except OSError as err:
            raise ConfigError(f"config key 'out'={cfg['out']!r} cannot be read: {err}") from None
        if head != b"PK\x03\x04":  # torch.save's zip format: refuse to overwrite anything else
            raise ConfigError(f"config key 'out'={cfg['out']!r} exists and is not a torch checkpoint; "
                              "refusing to overwrite it")


def _merge(base: dict, upd: dict) -> dict:
    out = copy.deepcopy(base)
    for k, v in upd.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _validate(cfg: dict, schema: _Schema) -> dict:
    for path, value, default in _walk(cfg, schema.defaults):
        _check_value(path, value, default, schema)
    resolved = _merge(schema.defaults, cfg)
    for path, value, default in _walk(resolved, schema.defaults):
        parent = resolved
        *head, last = path.split(".")
        for h in head:
            parent = parent[h]
        parent[last] = _check_value(path, value, default, schema)
    return resolved


def validate_config(cfg: dict) -> dict:
    """Check every key and value of a value-training config against :data:`DEFAULTS`; return it resolved."""
    resolved = _validate(cfg, _VALUE)
    _check_combination(resolved)
    return resolved


def validate_fit_config(cfg: dict) -> dict:
    """Check a defense-fit config against :data:`FIT_DEFAULTS`; return it resolved."""
    resolved = _validate(cfg, _FIT)
    _check_fit_combination(resolved)
    return resolved


def apply_overrides(cfg: dict, overrides: list[str], defaults: dict = DEFAULTS) -> dict:
    """Apply ``dotted.key=value`` strings (values parsed as YAML scalars) to a copy of ``cfg``."""
    cfg = copy.deepcopy(cfg)
    for item in overrides:
        if not isinstance(item, str) or "=" not in item:
            raise ConfigError(f"override {item!r} must look like key=value (e.g. rl.episodes=500)")
        path, raw = item.split("=", 1)
        path = path.strip()
        try:
            value = yaml.safe_load(raw)
        except yaml.YAMLError:
            raise ConfigError(f"override {item!r}: cannot parse value {raw!r} (plain YAML values only)") from None
        node, defs = cfg, defaults
        parts = path.split(".")
        for i, p in enumerate(parts[:-1]):
            if p not in defs or not isinstance(defs[p], dict):
                raise ConfigError(f"unknown config key {path!r} in override {item!r}")
            defs = defs[p]
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                where = ".".join(parts[: i + 1])
                raise ConfigError(f"config key {where!r} must be a mapping, got {node!r} (override {item!r})")
        free = ".".join(parts[:-1]) in _FREE_MAPPINGS and defaults is DEFAULTS  # e.g. defense.options.rollback=12
        if parts[-1] not in defs and not free:
            raise ConfigError(f"unknown config key {path!r} in override {item!r}")
        node[parts[-1]] = value
    return cfg


def _yaml_problem(err: yaml.YAMLError) -> str:
    """One line on a YAML error: the problem and where (PyYAML's own text spans several lines)."""
    problem = getattr(err, "problem", None) or type(err).__name__
    mark = getattr(err, "problem_mark", None)
    where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
    return f"{where}{' '.join(str(problem).split())}"


def read_recipe(path: str | Path) -> dict:
    """The YAML mapping of a recipe file, read safely; ConfigError (one line) for anything else.

    Plain YAML values only: a ``!!python/...`` tag, invalid YAML or a top-level
    list, string or number is refused naming the file. An empty file is ``{}``.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"recipe file not found: {str(path)!r}")
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(f"recipe {str(path)!r} cannot be read: {err}") from None
    try:
        raw = yaml.safe_load(text)
    except yaml.constructor.ConstructorError as err:
        raise ConfigError(f"recipe {str(path)!r} uses a YAML tag this loader refuses (plain values only): "
                          f"{_yaml_problem(err)}") from None
    except yaml.YAMLError as err:
        raise ConfigError(f"recipe {str(path)!r} is not valid YAML ({_yaml_problem(err)})") from None
    if raw is None:
        return {}
    if not isinstance(raw, dict):
        raise ConfigError(f"recipe {str(path)!r} must be a mapping of keys, got a {type(raw).__name__}: {raw!r:.60}")
    bad = [k for k in raw if not isinstance(k, str)]
    if bad:
        raise ConfigError(f"recipe {str(path)!r} has a non-text key {bad[0]!r}")
    return raw


@dataclass(frozen=True)
class Recipe:
    """A validated recipe: its ``stage`` (one of :data:`STAGES`), the resolved ``config``, and where it came from."""

    stage: str
    config: dict
    path: str
    overrides: tuple[str, ...] = ()


def load_config(path: str | Path, overrides: list[str] = ()) -> Recipe:
    """Read a recipe of any stage, apply ``overrides``, validate: the one guarded loader.

    Raises:
        FileNotFoundError: no such file.
        ConfigError: anything wrong with the file, its keys and values or the
            overrides (one line naming the bad value).
    """
    raw = read_recipe(path)
    stage = raw.get("stage", "value")
    if stage not in STAGES:
        raise ConfigError(f"recipe {str(path)!r}: config key 'stage'={stage!r} is not allowed; valid: "
                          f"{', '.join(STAGES)} (no stage key: value training)")
    overrides = tuple(overrides)
    if stage == "dae":
        return Recipe(stage, validate_fit_config(apply_overrides(raw, list(overrides), FIT_DEFAULTS)), str(path),
                      overrides)
    raw.pop("stage", None)
    return Recipe(stage, validate_config(apply_overrides(raw, list(overrides))), str(path), overrides)


def load_recipe(path: str | Path, overrides: list[str] = ()) -> dict:
    """A value-training recipe's resolved config (:func:`load_config`; a fit recipe is a ConfigError)."""
    recipe = load_config(path, overrides)
    if recipe.stage != "value":
        raise ConfigError(f"recipe {str(path)!r} is a defense-fit recipe (stage: {recipe.stage}), "
                          "not a value-training one")
    return recipe.config
