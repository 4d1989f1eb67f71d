"""Planner checkpoints: the shipped value-net weights (``planner.pt``).

Schema ``torchrl_daecrit.planner`` v1: the value net's name, its constructor
kwargs (``net_kwargs``) and weights, the defense it was trained with (or None),
and metadata (recipe, commit, validation numbers). :func:`load_planner`
rebuilds the net and never returns a half-loaded model; :func:`load_planner_into`
loads into an existing net, all or nothing.

A file's ``net_kwargs`` are checked against :data:`NET_KWARGS` (known keys,
sizes ``1..MAX_WIDTH``) *before* a net is built, so a corrupt or hostile file
cannot make the loader allocate a huge network.

Evaluation reads planners through this module only; the resumable training
state (``train_state.pt``) lives in :mod:`torchrl_daecrit.training.checkpoints`.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from tensordict.nn import TensorDictModule

from ..checkpoint_io import atomic_save, check_state_dict, checked_load, load_state_into
from ..errors import ConfigError
from .registry import make_value_net

__all__ = [
    "PLANNER_SCHEMA",
    "VERSION",
    "NET_KWARGS",
    "MAX_WIDTH",
    "check_net_kwargs",
    "save_planner",
    "load_planner",
    "load_planner_into",
    "check_planner_for",
]

PLANNER_SCHEMA = "torchrl_daecrit.planner"
VERSION = 1

#: Largest layer width (LSTM hidden size, MLP size) a checkpoint may ask for.
MAX_WIDTH = 4096
#: Largest number of layers in one MLP size list.
MAX_LAYERS = 16
_LSTM = {"hidden": "width", "dims": "widths", "chunk": "chunk"}
#: The constructor kwargs each value net accepts from a checkpoint, and their kind.
NET_KWARGS: dict[str, dict[str, str]] = {
    "crit_lstm": dict(_LSTM),
    "lstm_rl": dict(_LSTM),
    "sarl": {"mlp1_dims": "widths", "mlp2_dims": "widths", "attention_dims": "widths", "mlp3_dims": "widths"},
    "cadrl": {"dims": "widths", "far": "distance"},
}


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def check_net_kwargs(net: str, kwargs: Any, where: str = "net_kwargs") -> dict:
    """Return ``kwargs`` if they are safe constructor kwargs of value net ``net``; else ConfigError.

    Known keys only (:data:`NET_KWARGS`); widths are integers in ``1..MAX_WIDTH``,
    size lists have ``1..MAX_LAYERS`` such widths, ``chunk`` is in
    ``1..2**20``, ``far`` is a finite distance in ``(0, 1e4]``. The message names
    the key and the value.
    """
    if net not in NET_KWARGS:
        raise ConfigError(f"{where}: unknown value net {net!r}; valid: {', '.join(NET_KWARGS)}")
    if not isinstance(kwargs, dict):
        raise ConfigError(f"{where} must be a mapping of constructor arguments, got {kwargs!r}")
    schema = NET_KWARGS[net]
    for key, value in kwargs.items():
        if key not in schema:
            raise ConfigError(f"{where}: unknown key {key!r} for the {net} net; valid: {', '.join(schema)}")
        kind, bad = schema[key], None
        if kind == "width" and not (_is_int(value) and 1 <= value <= MAX_WIDTH):
            bad = f"an integer in [1, {MAX_WIDTH}]"
        elif kind == "widths" and not (isinstance(value, (list, tuple)) and 1 <= len(value) <= MAX_LAYERS
                                       and all(_is_int(v) and 1 <= v <= MAX_WIDTH for v in value)):
            bad = f"a list of 1..{MAX_LAYERS} integers, each in [1, {MAX_WIDTH}]"
        elif kind == "chunk" and not (_is_int(value) and 1 <= value <= 2**20):
            bad = "an integer in [1, 1048576]"
        elif kind == "distance" and not (isinstance(value, (int, float)) and not isinstance(value, bool)
                                         and math.isfinite(value) and 0 < value <= 1e4):
            bad = "a finite number in (0, 10000]"
        if bad is not None:
            raise ConfigError(f"{where}: {key!r}={value!r} for the {net} net must be {bad}")
    return kwargs


def save_planner(path, value_net: TensorDictModule, net: str, defense: dict | None = None,
                 net_kwargs: dict | None = None, meta: dict | None = None) -> Path:
    """Write ``value_net``'s weights (with ``net``, ``net_kwargs``, ``defense`` and ``meta``) atomically."""
    payload = {
        "schema": PLANNER_SCHEMA,
        "version": VERSION,
        "config": {"net": net, "net_kwargs": dict(net_kwargs or {}), "defense": defense},
        "state_dict": {k: v.detach().clone() for k, v in value_net.state_dict().items()},
        "meta": dict(meta or {}),
    }
    return atomic_save(payload, path)


def load_planner(path) -> tuple[TensorDictModule, dict[str, Any]]:
    """Rebuild the value net of a planner checkpoint; returns ``(value_net, payload)``.

    Raises ``FileNotFoundError`` / ``ConfigError`` (naming the file) for a missing,
    truncated, foreign or mismatched file, or unsafe ``net_kwargs``; a net is
    only returned fully loaded.
    """
    payload = checked_load(path, PLANNER_SCHEMA, VERSION, required=("config", "state_dict"))
    cfg = payload["config"]
    if not isinstance(cfg, dict) or not isinstance(cfg.get("net_kwargs", {}), dict):
        raise ConfigError(f"checkpoint {str(path)!r} has a malformed config {cfg!r}")
    kwargs = cfg.get("net_kwargs", {})
    check_net_kwargs(cfg.get("net"), kwargs, where=f"checkpoint {str(path)!r} net_kwargs")
    try:
        net = make_value_net(cfg["net"], **kwargs)
    except (KeyError, TypeError, ValueError) as err:
        raise ConfigError(f"checkpoint {str(path)!r} names an unusable value net: {err}") from err
    load_state_into(net, payload["state_dict"], path, what=f"the {cfg['net']} network")
    net.eval()
    return net, payload


def _what(payload: dict) -> str:
    net = payload["config"].get("net") if isinstance(payload["config"], dict) else None
    return f"this value net (the file holds a {net!r} net)"


def check_planner_for(value_net: TensorDictModule, path) -> dict[str, Any]:
    """Read a planner checkpoint and check it fits ``value_net`` (every key, shape, dtype); copies nothing.

    Returns the payload; raises as :func:`load_planner_into` would.
    """
    payload = checked_load(path, PLANNER_SCHEMA, VERSION, required=("config", "state_dict"))
    check_state_dict(value_net, payload["state_dict"], path, what=_what(payload))
    return payload


def load_planner_into(value_net: TensorDictModule, path) -> dict[str, Any]:
    """Load a planner checkpoint's weights into an existing ``value_net``, all or nothing.

    The file is fully read and checked (schema, version, every key, shape and
    dtype) before any weight is copied: on any error ``value_net`` is unchanged.
    Returns the payload.
    """
    payload = checked_load(path, PLANNER_SCHEMA, VERSION, required=("config", "state_dict"))
    load_state_into(value_net, payload["state_dict"], path, what=_what(payload))
    return payload
