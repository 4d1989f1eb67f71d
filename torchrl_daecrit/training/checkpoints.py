"""Planner checkpoints (shipped weights) and resumable training state.

* ``planner.pt`` (schema ``torchrl_daecrit.planner`` v1): the value net's name,
  constructor kwargs and weights, the defense it was trained with (or None), and
  metadata (recipe, commit, validation numbers). :func:`load_planner` rebuilds the
  net and never returns a half-loaded model.
* ``train_state.pt`` (schema ``torchrl_daecrit.train_state`` v1): everything
  :class:`~torchrl_daecrit.training.value_rl.ValueTrainer` needs to resume: the
  online and target nets, the optimizer, the replay buffer contents and write
  cursor, the epsilon schedule and its generator, the target-update counter, the
  episode counters (so the env's seeded episode stream continues) and torch's RNG.
  Episodes in flight when the process died are lost (at most one checkpoint
  interval of work).
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
from tensordict.nn import TensorDictModule

from ..checkpoint_io import atomic_save, check_state_dict, checked_load, load_state_into
from ..models.registry import make_value_net

__all__ = [
    "PLANNER_SCHEMA",
    "TRAIN_STATE_SCHEMA",
    "save_planner",
    "load_planner",
    "load_planner_into",
    "save_train_state",
    "load_train_state",
]

PLANNER_SCHEMA = "torchrl_daecrit.planner"
TRAIN_STATE_SCHEMA = "torchrl_daecrit.train_state"
VERSION = 1


def save_planner(path, value_net: TensorDictModule, net: str, defense: dict | None = None,
                 net_kwargs: dict | None = None, meta: dict | None = None) -> Path:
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

    Raises ``FileNotFoundError`` / ``ValueError`` (naming the file) for a missing,
    truncated, foreign or mismatched file; a net is only returned fully loaded.
    """
    payload = checked_load(path, PLANNER_SCHEMA, VERSION, required=("config", "state_dict"))
    cfg = payload["config"]
    if not isinstance(cfg, dict) or not isinstance(cfg.get("net_kwargs", {}), dict):
        raise ValueError(f"checkpoint {str(path)!r} has a malformed config {cfg!r}")
    try:
        net = make_value_net(cfg["net"], **cfg.get("net_kwargs", {}))
    except (KeyError, TypeError, ValueError) as err:
        raise ValueError(f"checkpoint {str(path)!r} names an unusable value net: {err}") from err
    load_state_into(net, payload["state_dict"], path, what=f"the {cfg['net']} network")
    net.eval()
    return net, payload


def load_planner_into(value_net: TensorDictModule, path) -> dict[str, Any]:
    """Load a planner checkpoint's weights into an existing ``value_net``, all or nothing.

    The file is fully read and checked (schema, version, every key and shape)
    before any weight is copied: on any error ``value_net`` is unchanged.
    Returns the payload.
    """
    payload = checked_load(path, PLANNER_SCHEMA, VERSION, required=("config", "state_dict"))
    net = payload["config"].get("net") if isinstance(payload["config"], dict) else None
    load_state_into(value_net, payload["state_dict"], path, what=f"this value net (the file holds a {net!r} net)")
    return payload


def save_train_state(path, *, config, state, value_net, loss, optimizer, replay, explorer, updater_counter) -> Path:
    target = {k: v.detach().clone() for k, v in loss.target_value_network_params.flatten_keys(".").items()}
    payload = {
        "schema": TRAIN_STATE_SCHEMA,
        "version": VERSION,
        "config": config,
        "state": state,
        "value_net": value_net.state_dict(),
        "target_params": target,
        "optimizer": optimizer.state_dict(),
        "replay": replay.state_dict() if len(replay) else None,
        "explorer": {"steps_done": explorer.steps_done, "eps": explorer.epsilon, "generator": explorer.generator.get_state()},
        "updater_counter": int(updater_counter),
        "torch_rng": torch.get_rng_state(),
    }
    return atomic_save(payload, path)


def load_train_state(path, value_net: TensorDictModule | None = None) -> dict[str, Any]:
    """Read ``train_state.pt``; with ``value_net``, also check its weights fit that net (nothing is copied)."""
    payload = checked_load(
        path, TRAIN_STATE_SCHEMA, VERSION,
        required=("config", "state", "value_net", "target_params", "optimizer", "replay", "explorer",
                  "updater_counter", "torch_rng"),
    )
    if value_net is not None:
        net = payload["config"].get("net") if isinstance(payload["config"], dict) else None
        check_state_dict(value_net, payload["value_net"], path, what=f"this run's value net (the file holds a {net!r} net)")
    return payload
