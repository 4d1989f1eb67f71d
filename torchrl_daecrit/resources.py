"""The files the package ships: trained weights (``checkpoints/``) and recipes (``recipes/``).

One resolver for every shipped file, so that a source checkout, an editable install
and a wheel installed anywhere find the same files:

* in a wheel (``pip install .``) the repository's top-level ``checkpoints/`` and
  ``recipes/`` are installed as package data ``torchrl_daecrit/checkpoints`` and
  ``torchrl_daecrit/recipes`` (``pyproject.toml`` maps them into the package);
* in a source checkout or an editable install they are read where they are, at the
  repository root beside the package.

Both are found through :mod:`importlib.resources` from the installed package, never
from the working directory. See docs/design.md ("Shipped files").
"""
from __future__ import annotations

import hashlib
import os
from importlib import resources
from pathlib import Path

from .errors import ConfigError

__all__ = ["SHIPPED_KINDS", "shipped_dir", "shipped_file", "recipe_path", "shipped_recipes", "file_sha256",
           "weights_entry"]

#: The folders of shipped files.
SHIPPED_KINDS = ("checkpoints", "recipes")


def shipped_dir(kind: str) -> Path:
    """The folder of the shipped ``kind`` (``"checkpoints"`` or ``"recipes"``).

    Raises:
        ValueError: ``kind`` is not one of :data:`SHIPPED_KINDS` (a bug of the caller).
        FileNotFoundError: neither the installed package data nor a checkout has it.
    """
    if kind not in SHIPPED_KINDS:
        raise ValueError(f"unknown kind of shipped file {kind!r}; valid: {', '.join(SHIPPED_KINDS)}")
    package = Path(os.fspath(resources.files("torchrl_daecrit")))
    for folder in (package / kind, package.parent / kind):  # wheel data, then the checkout's root
        if folder.is_dir():
            return folder
    raise FileNotFoundError(f"the shipped {kind}/ folder is missing: neither {str(package / kind)!r} (installed "
                            f"package data) nor {str(package.parent / kind)!r} (source checkout) exists")


def shipped_file(name: str) -> Path:
    """Path of the shipped weight file ``name`` (e.g. ``"dae.pt"``, ``"crit_lstm.json"``); not checked for existence."""
    return shipped_dir("checkpoints") / name


def shipped_recipes() -> list[str]:
    """Names (without ``.yaml``) of the shipped recipes, sorted."""
    root = shipped_dir("recipes")
    return sorted(p.relative_to(root).with_suffix("").as_posix() for p in root.rglob("*.yaml"))


def recipe_path(name: str | os.PathLike) -> Path:
    """The recipe file ``name`` names: an existing path as given, else the shipped recipe of that name.

    ``recipes/crit_lstm_fast.yaml``, ``crit_lstm_fast.yaml`` and ``crit_lstm_fast`` all name
    the shipped ``crit_lstm_fast`` recipe when no such file exists from the working directory;
    a file that exists always wins.

    Raises:
        ConfigError: neither a file nor a shipped recipe (the message lists the shipped ones).
    """
    given = Path(name)
    if given.is_file():
        return given
    parts = given.parts[1:] if given.parts[:1] == ("recipes",) else given.parts
    if parts and not given.is_absolute() and ".." not in parts:
        rel = Path(*parts)
        candidate = shipped_dir("recipes") / (rel if rel.suffix in (".yaml", ".yml") else rel.with_suffix(".yaml"))
        if candidate.is_file():
            return candidate
    raise ConfigError(f"recipe {str(name)!r} is neither a file nor a shipped recipe; shipped: "
                      f"{', '.join(shipped_recipes())}")


def file_sha256(path: str | os.PathLike | None) -> str | None:
    """SHA-256 hex digest of a file, or ``None`` for ``None`` or a missing file."""
    if path is None or not Path(path).is_file():
        return None
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def weights_entry(path: str | os.PathLike | None) -> dict | None:
    """``{"path": resolved path, "sha256": digest}`` of a weight file, ``None`` for no file."""
    if path is None:
        return None
    return {"path": str(Path(path).resolve()), "sha256": file_sha256(path)}
