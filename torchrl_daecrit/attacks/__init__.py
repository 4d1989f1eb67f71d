"""Position deception attacks as composable TorchRL transforms [Sec. VII-A, VII-C].

See ``docs/attacks.md``. Each attack corrupts the received obstacle positions
(``keys.OBS_POS``) under a shared :class:`AttackSchedule` and records
``keys.ATTACK_MASK``; :func:`attack_strength` aggregates the paper's strength.
"""
from __future__ import annotations

from .base import AttackContext, AttackSchedule, NoAttack, PositionAttack, attack_strength
from .biased import Biased
from .delay import Delay
from .mixture import AttackMixture, dae_training_mixture
from .percentage import Percentage
from .registry import ATTACKS, TABLE2_SCALES, make_attack
from .removal import PhysicalRemoval
from .rotation import Rotation
from .zero import ZeroReplacement

__all__ = [
    "ATTACKS",
    "AttackContext",
    "AttackMixture",
    "AttackSchedule",
    "Biased",
    "Delay",
    "NoAttack",
    "Percentage",
    "PhysicalRemoval",
    "PositionAttack",
    "Rotation",
    "TABLE2_SCALES",
    "ZeroReplacement",
    "attack_strength",
    "dae_training_mixture",
    "make_attack",
]
