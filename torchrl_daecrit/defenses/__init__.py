"""Defenses against position deception attacks, as swappable TorchRL transforms [§V, §VII-D].

Swap in one line: ``defense=KalmanDefense()`` instead of
``defense=DAEDefense.from_checkpoint("checkpoints/dae.pt")``, or by name with
:func:`make_defense` (``none|dae|kalman|ssr|pid_piper|delorean|deployable|robust``).
"""
from __future__ import annotations

from torchrl_daecrit.defenses.base import DefenseInput, NoDefense, PositionDefense
from torchrl_daecrit.defenses.dae import DAE, DAEDefense, dae_loss
from torchrl_daecrit.defenses.delorean import DeloreanDefense
from torchrl_daecrit.defenses.deployable import DeadReckoningModel, GatedDeadReckoning
from torchrl_daecrit.defenses.kalman import KalmanDefense
from torchrl_daecrit.defenses.pid_piper import PIDPiperDefense, PIDPiperLSTM
from torchrl_daecrit.defenses.robust import RobustParams, RobustTracker
from torchrl_daecrit.defenses.registry import DEFENSE_NAMES, make_defense, shipped_checkpoint
from torchrl_daecrit.defenses.ssr import SSRDefense, SSRModel

__all__ = [
    "DAE",
    "DAEDefense",
    "DeadReckoningModel",
    "DEFENSE_NAMES",
    "DefenseInput",
    "DeloreanDefense",
    "GatedDeadReckoning",
    "KalmanDefense",
    "NoDefense",
    "PIDPiperDefense",
    "PIDPiperLSTM",
    "PositionDefense",
    "RobustParams",
    "RobustTracker",
    "SSRDefense",
    "SSRModel",
    "dae_loss",
    "make_defense",
    "shipped_checkpoint",
]
