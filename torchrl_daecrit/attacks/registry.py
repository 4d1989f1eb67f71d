"""Attack names used in configs and tables -> attack classes (DESIGN Sec. 6)."""
from __future__ import annotations

from typing import Sequence, Union

from .base import NoAttack, PositionAttack, Targets
from .biased import Biased
from .delay import Delay
from .percentage import Percentage
from .removal import PhysicalRemoval
from .rotation import Rotation
from .zero import ZeroReplacement

__all__ = ["ATTACKS", "SCALE_ARG", "TABLE2_SCALES", "make_attack"]

ATTACKS: dict[str, type[PositionAttack]] = {
    "none": NoAttack,
    "biased": Biased,
    "percentage": Percentage,
    "zero": ZeroReplacement,
    "delay": Delay,
    "rotation": Rotation,
    "physical_removal": PhysicalRemoval,
}

#: The constructor argument that ``make_attack(scale=...)`` sets, per attack.
SCALE_ARG: dict[str, str] = {"biased": "scale", "percentage": "factor", "delay": "steps"}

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
    """Build an attack from its registry name.

    Args:
        name: one of :data:`ATTACKS` (``"none"``, ``"biased"``, ``"percentage"``,
            ``"zero"``, ``"delay"``, ``"rotation"``, ``"physical_removal"``).
        scale: the attack's parameter (biased: noise scale; percentage: factor;
            delay: steps); ``None`` keeps the class default. Attacks without a
            parameter reject a value.
        targets, start, end, probability: the schedule (``start_step``, ``end_step``).
        seed: seed of the attack's generator.
        **options: other constructor options (e.g. ``copy_velocity=True``).

    >>> make_attack("biased", 2.0, seed=0).scale
    2.0
    """
    if name not in ATTACKS:
        raise ValueError(f"unknown attack {name!r}; valid names: {', '.join(sorted(ATTACKS))}")
    kwargs = dict(options)
    if scale is not None:
        if name not in SCALE_ARG:
            raise ValueError(f"attack {name!r} takes no scale (got scale={scale!r}); only {sorted(SCALE_ARG)} do")
        kwargs[SCALE_ARG[name]] = scale
    return ATTACKS[name](
        start_step=start, end_step=end, targets=targets, probability=probability, seed=seed, **kwargs
    )
