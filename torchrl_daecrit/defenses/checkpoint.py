"""Small checkpoint files of the learned defenses (DAE, SSR model, PID-Piper LSTM).

A checkpoint is ``torch.save`` of a plain dict ``{"schema", "version", "config",
"state_dict"}`` (plus optional ``"meta"``) so that it loads with
``torch.load(..., weights_only=True)``. The file handling is
:mod:`torchrl_daecrit.checkpoint_io`'s (atomic writes, checked loads, all-or-nothing
``load_state_dict``); this module keeps the defenses' call signatures. Every
load error names the file.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import torch

from torchrl_daecrit import checkpoint_io

__all__ = ["load_checkpoint", "load_state_into", "save_checkpoint", "write_json_atomic"]


def save_checkpoint(
    path: str | os.PathLike,
    *,
    schema: str,
    version: int,
    config: dict[str, Any],
    state_dict: dict[str, torch.Tensor],
    meta: dict[str, Any] | None = None,
) -> Path:
    """Writes a checkpoint dict atomically and returns its path.

    Args:
        path: destination file.
        schema: the kind of checkpoint, e.g. ``"torchrl_daecrit.dae"``.
        version: schema version (an int).
        config: constructor arguments (plain python values only).
        state_dict: tensors to restore.
        meta: optional plain-python metadata (validation numbers, command).
    """
    payload = {
        "schema": schema,
        "version": int(version),
        "config": dict(config),
        "state_dict": {k: v.detach().cpu().clone() for k, v in state_dict.items()},
        "meta": dict(meta or {}),
    }
    return checkpoint_io.atomic_save(payload, path)


def load_checkpoint(path: str | os.PathLike, *, schema: str, version: int) -> dict[str, Any]:
    """Loads and validates a checkpoint written by :func:`save_checkpoint`.

    Raises:
        FileNotFoundError: the file does not exist.
        ValueError: the file is truncated/corrupt, not a checkpoint dict, or
            of another schema/version; the message names the file.
    """
    return checkpoint_io.checked_load(path, schema, version, required=("config", "state_dict"))


def load_state_into(module: torch.nn.Module, state_dict: dict[str, torch.Tensor], path: str | os.PathLike) -> None:
    """``module.load_state_dict(state_dict)`` with an error that names the file; all or nothing."""
    checkpoint_io.load_state_into(module, state_dict, path)


def write_json_atomic(path: str | os.PathLike, payload: dict) -> Path:
    """Writes ``payload`` as indented JSON via a temp file + ``os.replace``."""
    return checkpoint_io.atomic_write_json(path, payload, indent=2)
