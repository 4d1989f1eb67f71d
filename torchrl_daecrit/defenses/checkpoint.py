"""Small checkpoint files of the learned defenses (DAE, SSR model, PID-Piper LSTM).

A checkpoint is ``torch.save`` of a plain dict ``{"schema", "version", "config",
"state_dict"}`` (plus optional ``"meta"``) so that it loads with
``torch.load(..., weights_only=True)``. Files are written atomically (temp file in
the same folder, then ``os.replace``). Every load error names the file.
"""
from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

import torch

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
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        "schema": schema,
        "version": int(version),
        "config": dict(config),
        "state_dict": {k: v.detach().cpu().clone() for k, v in state_dict.items()},
        "meta": dict(meta or {}),
    }
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            torch.save(payload, fh)
        os.chmod(tmp, _default_mode())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def _default_mode() -> int:
    """rw for everyone the umask allows (mkstemp creates files 0600)."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


def load_checkpoint(path: str | os.PathLike, *, schema: str, version: int) -> dict[str, Any]:
    """Loads and validates a checkpoint written by :func:`save_checkpoint`.

    Raises:
        FileNotFoundError: the file does not exist.
        ValueError: the file is truncated/corrupt, not a checkpoint dict, or
            of another schema/version; the message names the file.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint file not found: {str(path)!r}")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # truncated zip, pickle errors, ...
        raise ValueError(
            f"cannot read checkpoint {str(path)!r} (truncated or not a torch.save file): {err}"
        ) from err
    if not isinstance(payload, dict) or not {"schema", "version", "config", "state_dict"} <= set(payload):
        raise ValueError(
            f"checkpoint {str(path)!r} is not a torchrl_daecrit checkpoint dict with keys "
            "schema/version/config/state_dict"
        )
    if payload["schema"] != schema:
        raise ValueError(
            f"checkpoint {str(path)!r} has schema {payload['schema']!r}, expected {schema!r}"
        )
    if payload["version"] != version:
        raise ValueError(
            f"checkpoint {str(path)!r} has version {payload['version']!r} of {schema!r}, "
            f"this code reads version {version}"
        )
    return payload


def load_state_into(module: torch.nn.Module, state_dict: dict[str, torch.Tensor], path: str | os.PathLike) -> None:
    """``module.load_state_dict(state_dict)`` with an error that names the file."""
    try:
        module.load_state_dict(state_dict, strict=True)
    except RuntimeError as err:
        raise ValueError(f"checkpoint {str(path)!r} does not match {type(module).__name__}: {err}") from err


def write_json_atomic(path: str | os.PathLike, payload: dict) -> Path:
    """Writes ``payload`` as indented JSON via a temp file + ``os.replace``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as fh:
            json.dump(payload, fh, indent=2)
            fh.write("\n")
        os.chmod(tmp, _default_mode())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path
