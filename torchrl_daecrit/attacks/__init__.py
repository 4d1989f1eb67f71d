"""Position deception attacks as composable TorchRL transforms [Sec. VII-A, VII-C].

See ``docs/attacks.md``. Each attack corrupts the received obstacle positions
(``keys.OBS_POS``) under a shared :class:`AttackSchedule` and records
``keys.ATTACK_MASK``; :data:`ATTACKS` is the one registry (``make_attack`` builds
any of them; :data:`HELD_OUT` marks those no training mixture may use).
"""
from __future__ import annotations

from .base import NoAttack, PositionAttack
from .biased import Biased
from .context import AttackContext
from .delay import Delay
from .freeze import Freeze
from .ghost_offset import GhostOffset
from .mixture import AttackMixture, dae_training_mixture
from .percentage import Percentage
from .registry import ATTACKS, HELD_OUT, SCALE_ARG, TABLE2_SCALES, TRAINING_ATTACKS, make_attack
from .removal import PhysicalRemoval
from .repel import Repel
from .rotation import Rotation
from .schedule import AttackSchedule
from .slow_drift import SlowDrift
from .zero import ZeroReplacement

__all__ = [
    "ATTACKS",
    "AttackContext",
    "AttackMixture",
    "AttackSchedule",
    "Biased",
    "Delay",
    "Freeze",
    "GhostOffset",
    "HELD_OUT",
    "NoAttack",
    "Percentage",
    "PhysicalRemoval",
    "PositionAttack",
    "Repel",
    "Rotation",
    "SCALE_ARG",
    "SlowDrift",
    "TABLE2_SCALES",
    "TRAINING_ATTACKS",
    "ZeroReplacement",
    "dae_training_mixture",
    "make_attack",
]
