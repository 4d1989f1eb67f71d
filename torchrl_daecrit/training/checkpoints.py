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

from ..checkpoint_io import atomic_save, checked_load
from ..models.registry import make_value_net

__all__ = [
    "PLANNER_SCHEMA",
    "TRAIN_STATE_SCHEMA",
    "save_planner",
    "load_planner",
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
    """Rebuild the value net of a planner checkpoint; returns ``(value_net, payload)``."""
    payload = checked_load(path, PLANNER_SCHEMA, VERSION, required=("config", "state_dict"))
    cfg = payload["config"]
    try:
        net = make_value_net(cfg["net"], **cfg.get("net_kwargs", {}))
    except (KeyError, TypeError, ValueError) as err:
        raise ValueError(f"checkpoint {str(path)!r} names an unusable value net: {err}") from err
    try:
        net.load_state_dict(payload["state_dict"], strict=True)
    except RuntimeError as err:
        raise ValueError(f"checkpoint {str(path)!r} does not match the {cfg['net']} network: {err}") from err
    net.eval()
    return net, payload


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


def load_train_state(path) -> dict[str, Any]:
    return checked_load(
        path, TRAIN_STATE_SCHEMA, VERSION,
        required=("state", "value_net", "target_params", "optimizer", "replay", "explorer", "updater_counter", "torch_rng"),
    )
