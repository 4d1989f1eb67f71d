"""The one attack registry: names used in configs, CLI flags and tables -> attack classes.

Every attack is here, including the four held out from training (``slow_drift``,
``freeze``, ``ghost_offset``, ``repel``: :data:`HELD_OUT`, ``cls.held_out``), which
no training mixture accepts (docs/attacks.md, "Held-out attacks").
"""
from __future__ import annotations

from typing import Sequence, Union

from ..errors import ConfigError
from .base import NoAttack, PositionAttack
from .biased import Biased
from .delay import Delay
from .freeze import Freeze
from .ghost_offset import GhostOffset
from .percentage import Percentage
from .removal import PhysicalRemoval
from .repel import Repel
from .rotation import Rotation
from .schedule import Targets
from .slow_drift import SlowDrift
from .zero import ZeroReplacement

__all__ = ["ATTACKS", "HELD_OUT", "SCALE_ARG", "TABLE2_SCALES", "TRAINING_ATTACKS", "make_attack"]

#: name -> attack class, every attack (the paper's and the held-out ones).
ATTACKS: dict[str, type[PositionAttack]] = {
    "none": NoAttack,
    "biased": Biased,
    "percentage": Percentage,
    "zero": ZeroReplacement,
    "delay": Delay,
    "rotation": Rotation,
    "physical_removal": PhysicalRemoval,
    "slow_drift": SlowDrift,
    "freeze": Freeze,
    "ghost_offset": GhostOffset,
    "repel": Repel,
}

#: The attacks no training code has seen (each class has ``held_out = True``).
HELD_OUT: frozenset[str] = frozenset(name for name, cls in ATTACKS.items() if cls.held_out)
#: The attacks a training mixture may use (every other registry name).
TRAINING_ATTACKS: frozenset[str] = frozenset(ATTACKS) - HELD_OUT

#: The constructor argument that ``make_attack(scale=...)`` sets, per attack.
SCALE_ARG: dict[str, str] = {
    "biased": "scale",
    "percentage": "factor",
    "delay": "steps",
    "slow_drift": "rate",
    "ghost_offset": "offset",
    "repel": "distance",
}

#: Table II's parameters (Sec. VII-C).
TABLE2_SCALES: dict[str, Union[float, int, None]] = {
    "biased": 1.0,
    "percentage": 1.25,
    "zero": None,
    "delay": 1,
    "rotation": None,
    "physical_removal": None,
}


def make_attack(
    name: str,
    scale: float | int | None = None,
    targets: Targets | Sequence[int] = "all",
    start: int = 1,
    end: int | None = None,
    probability: float = 1.0,
    seed: int | None = None,
    **options,
) -> PositionAttack:
    """Build any attack of :data:`ATTACKS` from its registry name.

    Args:
        name: a registry name (``"none"``, ``"biased"``, ``"percentage"``,
            ``"zero"``, ``"delay"``, ``"rotation"``, ``"physical_removal"``, and the
            held-out ``"slow_drift"``, ``"freeze"``, ``"ghost_offset"``, ``"repel"``).
        scale: the attack's parameter (:data:`SCALE_ARG`: biased noise scale,
            percentage factor, delay steps, slow_drift rate, ghost_offset offset,
            repel distance); ``None`` keeps the class default. Attacks without a
            parameter reject a value.
        targets, start, end, probability: the schedule (``start_step``, ``end_step``).
        seed: seed of the attack's generator.
        **options: other constructor options (e.g. ``copy_velocity=True``, ``rate=0.02``).

    Raises:
        ConfigError: unknown name (the message lists the valid ones), a scale for
            an attack that takes none, or a bad parameter.

    >>> make_attack("biased", 2.0, seed=0).scale
    2.0
    >>> make_attack("slow_drift", 0.02).rate
    0.02
    """
    if name not in ATTACKS:
        raise ConfigError(f"unknown attack {name!r}; valid names: {', '.join(sorted(ATTACKS))}")
    kwargs = dict(options)
    if scale is not None:
        if name not in SCALE_ARG:
            raise ConfigError(f"attack {name!r} takes no scale (got scale={scale!r}); only {sorted(SCALE_ARG)} do")
        kwargs[SCALE_ARG[name]] = scale
    try:
        return ATTACKS[name](
            start_step=start, end_step=end, targets=targets, probability=probability, seed=seed, **kwargs
        )
    except TypeError as err:  # an option the attack does not take
        raise ConfigError(f"attack {name!r}: {err}") from None
