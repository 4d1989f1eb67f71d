"""Atomic, ``weights_only`` checkpoint files shared by every component.

A checkpoint is ``torch.save`` of a plain dict carrying ``"schema"`` and
``"version"`` fields; files are written to a temp file in the same folder, then
``os.replace``-d, so a crash leaves either the old or the new file, never a half
one. Loading uses ``torch.load(..., weights_only=True)``; every error names the file.
"""
from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any

import torch

__all__ = ["atomic_save", "checked_load"]


def atomic_save(payload: dict[str, Any], path: str | os.PathLike) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            torch.save(payload, fh)
            fh.flush()
            os.fsync(fh.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def checked_load(path: str | os.PathLike, schema: str, version: int, required: tuple[str, ...] = ()) -> dict[str, Any]:
    """Load a checkpoint and check its schema, version and required keys."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint file not found: {str(path)!r}")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:
        raise ValueError(f"cannot read checkpoint {str(path)!r} (truncated or not a torch.save file): {err}") from err
    if not isinstance(payload, dict) or "schema" not in payload:
        raise ValueError(f"{str(path)!r} is not a torchrl_daecrit checkpoint (no schema field)")
    if payload["schema"] != schema:
        raise ValueError(f"checkpoint {str(path)!r} has schema {payload['schema']!r}, expected {schema!r}")
    if payload.get("version") != version:
        raise ValueError(f"checkpoint {str(path)!r} has version {payload.get('version')!r} of {schema!r}; this code reads {version}")
    missing = [k for k in required if k not in payload]
    if missing:
        raise ValueError(f"checkpoint {str(path)!r} lacks the fields {missing}")
    return payload
