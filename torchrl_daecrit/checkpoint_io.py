"""Atomic, ``weights_only`` checkpoint files shared by every component.

A checkpoint is ``torch.save`` of a plain dict carrying ``"schema"`` and
``"version"`` fields (and, for models, the constructor ``"config"`` next to the
``"state_dict"``). Files are written to a temp file in the same folder, flushed
and ``fsync``-ed, then ``os.replace``-d, so a crash leaves either the old or the
new file, never a half one (:func:`atomic_save`, :func:`atomic_write_text`,
:func:`atomic_write_json`); the temp file is removed on any exception, and
:func:`remove_stale_temps` clears those a killed process left behind. Loading uses ``torch.load(..., weights_only=True)``
(:func:`checked_load`: no arbitrary unpickling), and :func:`load_state_into`
checks every key, shape and value before it copies anything, so a mismatched
file never leaves a half-loaded module. Every error names the file; an unusable
file is a :class:`~torchrl_daecrit.errors.ConfigError` (a ``ValueError``).
"""
from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any, Callable, Mapping

import torch

from .errors import ConfigError

__all__ = [
    "atomic_save",
    "atomic_write_json",
    "atomic_write_text",
    "checked_load",
    "check_state_dict",
    "load_state_into",
    "remove_stale_temps",
    "TEMP_SUFFIX",
]

#: Suffix of the temp files of an atomic write (``.NAME.<random>.tmp`` beside ``NAME``).
TEMP_SUFFIX = ".tmp"


def _default_mode() -> int:
    """rw for everyone the umask allows (``mkstemp`` creates files 0600)."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


def _temp_prefix(name: str) -> str:
    return f".{name}."


def _atomic_write(path: str | os.PathLike, write: Callable, binary: bool) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=_temp_prefix(path.name), suffix=TEMP_SUFFIX, dir=path.parent)
    replaced = False
    try:
        try:
            fh = os.fdopen(fd, "wb" if binary else "w")
        except BaseException:
            os.close(fd)
            raise
        with fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, _default_mode())
        os.replace(tmp, path)
        replaced = True
    finally:
        if not replaced:  # any exception, KeyboardInterrupt included: no temp file left behind
            try:
                os.unlink(tmp)
            except FileNotFoundError:
                pass
    return path


def remove_stale_temps(folder: str | os.PathLike, names: tuple[str, ...]) -> list[Path]:
    """Delete the temp files an atomic write of ``folder/NAME`` (NAME in ``names``) left behind.

    A process killed mid-write (SIGKILL, power loss) cannot clean up its
    ``.NAME.*.tmp`` file; call this when a run folder is (re)opened by its only
    writer. Returns the removed paths.
    """
    folder = Path(folder)
    removed = []
    if not folder.is_dir():
        return removed
    for name in names:
        for tmp in folder.glob(f"{_temp_prefix(name)}*{TEMP_SUFFIX}"):
            if tmp.is_file():
                tmp.unlink(missing_ok=True)
                removed.append(tmp)
    return removed


def atomic_save(payload: dict[str, Any], path: str | os.PathLike) -> Path:
    """``torch.save(payload)`` to ``path`` atomically; returns the path."""
    return _atomic_write(path, lambda fh: torch.save(payload, fh), binary=True)


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` to ``path`` atomically (temp file + ``os.replace``)."""
    return _atomic_write(path, lambda fh: fh.write(text), binary=False)


def atomic_write_json(path: str | os.PathLike, data: Any, indent: int | None = 2) -> Path:
    """Write ``data`` as JSON (plus a final newline) to ``path`` atomically."""
    return atomic_write_text(path, json.dumps(data, indent=indent) + "\n")


def checked_load(path: str | os.PathLike, schema: str, version: int, required: tuple[str, ...] = ()) -> dict[str, Any]:
    """Load a checkpoint with ``weights_only=True`` and check its schema, version and fields.

    Args:
        path: the file.
        schema: the expected ``"schema"`` value, e.g. ``"torchrl_daecrit.planner"``.
        version: the ``"version"`` this code reads.
        required: further top-level fields that must be present.

    Raises:
        FileNotFoundError: no such file.
        ConfigError: truncated or not a ``torch.save`` file, a pickle that is not
            plain tensors/containers, another schema or version, or missing fields;
            the message names the file.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint file not found: {str(path)!r}")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # truncated zip, foreign pickles, ...
        raise ConfigError(f"cannot read checkpoint {str(path)!r} {_explain(err)}") from err
    fields = ("schema", "version", *required)
    missing = [k for k in fields if k not in payload] if isinstance(payload, dict) else list(fields)
    if missing:
        raise ConfigError(
            f"checkpoint {str(path)!r} is not a torchrl_daecrit checkpoint dict with keys {'/'.join(fields)} "
            f"(missing: {', '.join(missing)})"
        )
    if payload["schema"] != schema:
        raise ConfigError(f"checkpoint {str(path)!r} has schema {payload['schema']!r}, expected {schema!r}")
    if payload["version"] != version:
        raise ConfigError(
            f"checkpoint {str(path)!r} has version {payload['version']!r} of {schema!r}, this code reads version {version}"
        )
    return payload


def _explain(err: Exception) -> str:
    """One line on why ``torch.load`` failed (its weights-only message spans a screen)."""
    text = str(err)
    if "Weights only load failed" in text:
        detail = next((ln.split("error:", 1)[1].strip() for ln in text.splitlines() if "WeightsUnpickler error" in ln),
                      "")
        detail = detail.split(". Please use")[0]
        return f"(it holds Python objects that a weights_only load refuses to run: {detail or type(err).__name__})"
    first = text.strip().splitlines()[0] if text.strip() else type(err).__name__
    return f"(truncated or not a torch.save file): {first}"


def check_state_dict(module: torch.nn.Module, state_dict: Any, path: str | os.PathLike, what: str | None = None) -> None:
    """Raise ``ConfigError`` naming ``path`` unless ``state_dict`` fits ``module`` exactly.

    Checks the type, the key set (nothing missing, nothing unexpected), every
    tensor's shape, that weights the module holds as floats are floats in the
    file too (an integer tensor would load silently truncated) and finite;
    copies nothing.
    """
    what = what or type(module).__name__
    head = f"checkpoint {str(path)!r} does not match {what}"
    if not isinstance(state_dict, Mapping) or not all(isinstance(v, torch.Tensor) for v in state_dict.values()):
        raise ConfigError(f"{head}: its state_dict is not a mapping of tensors")
    own = module.state_dict()
    missing = sorted(set(own) - set(state_dict))
    unexpected = sorted(set(state_dict) - set(own))
    if missing or unexpected:
        raise ConfigError(f"{head}: missing keys {missing[:5]}, unexpected keys {unexpected[:5]}")
    for k, ref in own.items():
        got = state_dict[k]
        if tuple(got.shape) != tuple(ref.shape):
            raise ConfigError(f"{head}: {k!r} has shape {tuple(got.shape)}, the model needs {tuple(ref.shape)}")
        if ref.is_floating_point() and not got.is_floating_point():
            raise ConfigError(f"{head}: {k!r} has dtype {got.dtype}, the model needs floating-point weights ({ref.dtype})")
        if got.is_floating_point() and not bool(torch.isfinite(got).all()):
            raise ConfigError(f"{head}: {k!r} holds NaN/inf weights")


def load_state_into(module: torch.nn.Module, state_dict: Any, path: str | os.PathLike, what: str | None = None) -> None:
    """``module.load_state_dict(state_dict, strict=True)`` -- all or nothing.

    :func:`check_state_dict` runs first, so on any mismatch ``module`` is left
    exactly as it was and the ``ConfigError`` names ``path``.
    """
    check_state_dict(module, state_dict, path, what)
    try:
        module.load_state_dict(state_dict, strict=True)
    except RuntimeError as err:  # pragma: no cover - dtype casts the checks above cannot foresee
        raise ConfigError(f"checkpoint {str(path)!r} does not match {what or type(module).__name__}: {err}") from err
