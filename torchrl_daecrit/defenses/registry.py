"""Defense names for CLI flags and recipes: ``make_defense(name, **kw)``.

``--defense none|dae|kalman|ssr|pid_piper|delorean|deployable|robust``. Learned defenses load the
shipped checkpoints in ``checkpoints/`` (found by :mod:`torchrl_daecrit.resources`) unless ``checkpoint=`` names another
file; ``checkpoint=None`` means no checkpoint (Kalman/SSR/deployable then use the
kinematic model A = I, B = dt I; the DAE and PID-Piper need one).
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

from torchrl_daecrit.defenses.base import NoDefense, PositionDefense
from torchrl_daecrit.defenses.dae import DAEDefense
from torchrl_daecrit.defenses.delorean import DeloreanDefense
from torchrl_daecrit.defenses.deployable import GatedDeadReckoning
from torchrl_daecrit.defenses.kalman import KalmanDefense
from torchrl_daecrit.defenses.pid_piper import PIDPiperDefense
from torchrl_daecrit.defenses.robust import RobustTracker
from torchrl_daecrit.defenses.ssr import SSRDefense
from torchrl_daecrit.resources import shipped_file
from torchrl_daecrit.errors import ConfigError

__all__ = ["DEFENSE_NAMES", "SHIPPED_CHECKPOINTS", "defense_weights_file", "make_defense", "shipped_checkpoint"]

#: name -> the shipped checkpoint file it loads by default.
SHIPPED_CHECKPOINTS = {"dae": "dae.pt", "kalman": "ssr.pt", "ssr": "ssr.pt", "pid_piper": "pid_piper.pt",
                       "deployable": "deployable.pt", "robust": "robust.pt"}
DEFENSE_NAMES = ("none", "dae", "kalman", "ssr", "pid_piper", "delorean", "deployable", "robust")
_DEFAULT = "shipped"


def shipped_checkpoint(name: str) -> Path:
    """Path of the shipped checkpoint used by defense ``name``."""
    if name not in SHIPPED_CHECKPOINTS:
        raise ValueError(f"defense {name!r} has no checkpoint; those with one: {sorted(SHIPPED_CHECKPOINTS)}")
    return shipped_file(SHIPPED_CHECKPOINTS[name])


def defense_weights_file(name: str, checkpoint: str | Path | None = None) -> Path | None:
    """The weight file defense ``name`` loads: ``checkpoint`` if given, else the shipped one.

    ``None`` for ``"none"`` and for defenses without weights (Delorean); not checked for existence.
    """
    if name == "none":
        return None
    if checkpoint:
        return Path(checkpoint)
    return shipped_checkpoint(name) if name in SHIPPED_CHECKPOINTS else None


def make_defense(name: str, checkpoint: str | Path | None = _DEFAULT, **kwargs: Any) -> PositionDefense:
    """Builds a defense by name.

    Args:
        name: one of :data:`DEFENSE_NAMES`.
        checkpoint: file to load for dae/kalman/ssr/pid_piper/deployable (default: the
            shipped one), or None for none.
        **kwargs: passed to the defense's constructor (e.g. ``history="recursive"``
            for the DAE, ``Q=0.05`` for the Kalman filter).

    Raises:
        ConfigError: unknown name (the message lists the valid ones).
    """
    if name not in DEFENSE_NAMES:
        raise ConfigError(f"unknown defense {name!r}; valid names: {', '.join(DEFENSE_NAMES)}")
    if checkpoint == _DEFAULT:
        checkpoint = shipped_checkpoint(name) if name in SHIPPED_CHECKPOINTS else None
    if name == "none":
        return NoDefense(**kwargs)
    if name == "delorean":
        return DeloreanDefense(**kwargs)
    if name == "kalman":
        # an SSR file (dynamics, hand-set Q/R) or a fitted Kalman file (dynamics, Q, R): kalman.py
        return KalmanDefense(**kwargs) if checkpoint is None else KalmanDefense.from_checkpoint(checkpoint, **kwargs)
    if name == "ssr":
        return SSRDefense(**kwargs) if checkpoint is None else SSRDefense.from_checkpoint(checkpoint, **kwargs)
    if name == "deployable":
        if checkpoint is None:
            return GatedDeadReckoning(**kwargs)
        return GatedDeadReckoning.from_checkpoint(checkpoint, **kwargs)
    if name == "robust":  # fitted noise table per sensing preset (sensing= picks the row)
        if checkpoint is None:
            raise ConfigError("defense 'robust' needs its fitted table (checkpoints/robust.pt), got checkpoint=None")
        return RobustTracker.from_checkpoint(checkpoint, **kwargs)
    if checkpoint is None:
        raise ConfigError(f"defense {name!r} is learned and needs a checkpoint file, got checkpoint=None")
    if name == "dae":
        return DAEDefense.from_checkpoint(checkpoint, **kwargs)
    return PIDPiperDefense.from_checkpoint(checkpoint, **kwargs)
