"""Resumable training state (``train_state.pt``).

Schema ``torchrl_daecrit.train_state`` v1: everything
:class:`~torchrl_daecrit.training.value_rl.ValueTrainer` needs to resume: the
online and target nets, the optimizer, the replay buffer contents and write
cursor, the epsilon schedule and its generator, the target-update counter, the
episode counters (so the env's seeded episode stream continues) and torch's RNG.
Episodes in flight when the process died are lost (at most one checkpoint
interval of work).

The replay storage is saved up to its filled length only (:func:`trim_replay`;
a ``LazyTensorStorage`` holds ``capacity`` rows from its first write on) and
padded back to the buffer's capacity on load (:func:`pad_replay`), so the
restored buffer holds the same rows, length and cursor.

Planner checkpoints (``planner.pt``) are :mod:`torchrl_daecrit.models.checkpoints`.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
from tensordict.nn import TensorDictModule

from ..checkpoint_io import atomic_save, check_state_dict, checked_load

__all__ = ["TRAIN_STATE_SCHEMA", "VERSION", "save_train_state", "load_train_state", "trim_replay", "pad_replay"]

TRAIN_STATE_SCHEMA = "torchrl_daecrit.train_state"
VERSION = 1


def _map_rows(tree: Any, fn) -> Any:
    """``fn`` on every tensor of a nested state dict; containers keep their type and ``_metadata``
    (a TensorDict state dict is an ``OrderedDict`` whose ``_metadata`` holds the batch size)."""
    if isinstance(tree, dict):
        out = type(tree)((k, _map_rows(v, fn)) for k, v in tree.items())
        if hasattr(tree, "_metadata"):
            out._metadata = tree._metadata
        return out
    return fn(tree) if isinstance(tree, torch.Tensor) else tree


def trim_replay(replay_state: dict) -> dict:
    """A replay buffer ``state_dict`` whose storage keeps only its first ``_len`` rows."""
    storage = replay_state["_storage"]
    n = int(storage["_len"])
    return {**replay_state, "_storage": {**storage, "_storage": _map_rows(storage["_storage"], lambda t: t[:n].clone())}}


def pad_replay(replay_state: dict, capacity: int) -> dict:
    """Inverse of :func:`trim_replay`: storage rows padded with zeros back to ``capacity``."""
    storage = replay_state["_storage"]
    n = int(storage["_len"])
    if not isinstance(storage.get("_storage"), dict) or not 0 <= n <= capacity:
        raise ValueError(f"its replay memory holds {n} rows, more than this run's rl.capacity={capacity}")

    def pad(t: torch.Tensor) -> torch.Tensor:
        if t.shape[0] == capacity:
            return t
        if t.shape[0] != n:
            raise ValueError(f"its replay memory has {t.shape[0]} rows where its length says {n}")
        out = torch.zeros((capacity, *t.shape[1:]), dtype=t.dtype)
        out[:n] = t
        return out

    return {**replay_state, "_storage": {**storage, "_storage": _map_rows(storage["_storage"], pad)}}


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
        "replay": trim_replay(replay.state_dict()) if len(replay) else None,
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
