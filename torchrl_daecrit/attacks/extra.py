"""Attacks that no training code has seen (issue 9): held out from every training mixture.

They are deliberately NOT in :data:`torchrl_daecrit.attacks.registry.ATTACKS`
(the registry that recipes and the DAE's training mixture draw from); use
:data:`EXTRA_ATTACKS` / :func:`make_extra_attack`. Each one corrupts positions
only (the paper's threat model, §III-B); velocities stay untouched.

==================  ================================================================
``slow_drift``      ``p + rate * (t - start + 1) * u``: a ramp of ``rate`` m/step in a
                    per-episode random unit direction ``u`` (walks a filter away)
``freeze``          the last position received before the attack window (a stuck or
                    replayed frame: the obstacle seems to stop)
``ghost_offset``    ``p + offset * u``: a constant offset in a per-episode random
                    direction; the received track moves exactly with the received
                    velocity (a velocity-consistent spoof)
``repel``           ``p + distance * (p - r) / |p - r|``: every obstacle is pushed
                    radially away from the robot ``r`` (free space looks larger)
==================  ================================================================
"""
from __future__ import annotations

import math

import torch
from torchrl.data import Unbounded

from .. import keys as K
from .base import AttackContext, PositionAttack

__all__ = ["EXTRA_ATTACKS", "Freeze", "GhostOffset", "Repel", "SlowDrift", "make_extra_attack", "random_unit"]


def _non_negative(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
        raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
    return float(value)


def random_unit(shape: torch.Size, generator: torch.Generator, dtype, device) -> torch.Tensor:
    """``[*shape, 2]`` unit vectors with uniform angles, from ``generator``."""
    angle = torch.rand(tuple(shape), generator=generator, dtype=torch.float64) * (2 * math.pi)
    return torch.stack([angle.cos(), angle.sin()], -1).to(dtype).to(device)


class _DirectionAttack(PositionAttack):
    """Base of the attacks with one random unit direction per entry and episode (state key)."""

    @property
    def direction_key(self) -> str:
        return f"{self.state_prefix}_direction"

    def _extra_state_specs(self, pos_spec) -> dict:
        return {self.direction_key: Unbounded(shape=pos_spec.shape, dtype=pos_spec.dtype, device=pos_spec.device)}

    def _init_extra_state(self, pos, true_pos, ctx) -> dict:
        return {self.direction_key: random_unit(pos.shape[:-1], ctx.generator, pos.dtype, pos.device)}


class SlowDrift(_DirectionAttack):
    """``p~_t = p_t + rate * (t - start_step + 1) * u`` (a ramp; unseen attack).

    Args:
        rate: drift per step (m, >= 0); 0.05 m/step = 0.2 m/s by default.
        **schedule: :class:`~torchrl_daecrit.attacks.base.PositionAttack` options.

    Without a tensordict (``apply_tensors``) the step is taken as ``start_step``.
    """

    name = "slow_drift"

    def __init__(self, rate: float = 0.05, **schedule) -> None:
        value = _non_negative("SlowDrift rate", rate)
        super().__init__(**schedule)
        self.rate = value

    def _repr_args(self) -> str:
        return f"rate={self.rate!r}"

    def corrupt(self, pos: torch.Tensor, true_pos: torch.Tensor, ctx: AttackContext) -> torch.Tensor:
        start = self.schedule.start_step
        step = None if ctx.td is None else ctx.td.get(K.STEP_COUNT, None)
        if step is None:
            k = torch.ones(pos.shape[:-1], dtype=pos.dtype, device=pos.device)
        else:
            k = (step.reshape(*pos.shape[:-2], 1).to(pos.dtype) - start + 1).clamp_min(0).expand(pos.shape[:-1])
        return pos + self.rate * k.unsqueeze(-1) * ctx.state[self.direction_key]


class GhostOffset(_DirectionAttack):
    """``p~_t = p_t + offset * u``, ``u`` fixed per entry and episode (velocity-consistent spoof).

    Args:
        offset: the offset norm (m, >= 0).
        **schedule: :class:`~torchrl_daecrit.attacks.base.PositionAttack` options.
    """

    name = "ghost_offset"

    def __init__(self, offset: float = 1.0, **schedule) -> None:
        value = _non_negative("GhostOffset offset", offset)
        super().__init__(**schedule)
        self.offset = value

    def _repr_args(self) -> str:
        return f"offset={self.offset!r}"

    def corrupt(self, pos: torch.Tensor, true_pos: torch.Tensor, ctx: AttackContext) -> torch.Tensor:
        return pos + self.offset * ctx.state[self.direction_key]


class Freeze(PositionAttack):
    """``p~_t`` = the last position received before the entry was first attacked (a stuck frame).

    State ``"<prefix>_frozen"`` ``[*b, N, 2]``: the received position of the last
    unattacked step (the reset observation when the attack starts at step 1).
    """

    name = "freeze"

    @property
    def frozen_key(self) -> str:
        return f"{self.state_prefix}_frozen"

    def _extra_state_specs(self, pos_spec) -> dict:
        return {self.frozen_key: Unbounded(shape=pos_spec.shape, dtype=pos_spec.dtype, device=pos_spec.device)}

    def _init_extra_state(self, pos, true_pos, ctx) -> dict:
        return {self.frozen_key: pos.clone()}

    def _advance_extra_state(self, pos, true_pos, ctx) -> dict:
        frozen = ctx.state[self.frozen_key]
        return {self.frozen_key: torch.where(ctx.active.unsqueeze(-1), frozen, pos)}

    def corrupt(self, pos: torch.Tensor, true_pos: torch.Tensor, ctx: AttackContext) -> torch.Tensor:
        return ctx.state[self.frozen_key]


class Repel(PositionAttack):
    """``p~ = p + distance * (p - r) / |p - r|`` with ``r`` the robot position (``ROBOT_STATE``).

    An obstacle exactly at the robot position is left unchanged (no direction).

    Args:
        distance: how far every obstacle is pushed away from the robot (m, >= 0).
        **schedule: :class:`~torchrl_daecrit.attacks.base.PositionAttack` options.

    Raises:
        KeyError: used without ``ROBOT_STATE`` (e.g. through ``apply_tensors``).
    """

    name = "repel"

    def __init__(self, distance: float = 1.0, **schedule) -> None:
        value = _non_negative("Repel distance", distance)
        super().__init__(**schedule)
        self.distance = value

    def _repr_args(self) -> str:
        return f"distance={self.distance!r}"

    def corrupt(self, pos: torch.Tensor, true_pos: torch.Tensor, ctx: AttackContext) -> torch.Tensor:
        robot = None if ctx.td is None else ctx.td.get(K.ROBOT_STATE, None)
        if robot is None:
            raise KeyError(f"Repel needs {K.ROBOT_STATE!r} (the robot position) in the tensordict")
        rel = pos - robot[..., None, K.RS_PX : K.RS_PY + 1].to(pos.dtype)
        norm = torch.linalg.vector_norm(rel, dim=-1, keepdim=True)
        unit = torch.where(norm > 0, rel / norm.clamp_min(1e-12), torch.zeros_like(rel))
        return pos + self.distance * unit


#: The unseen attacks by name (separate from the training registry on purpose).
EXTRA_ATTACKS: dict[str, type[PositionAttack]] = {
    "slow_drift": SlowDrift,
    "freeze": Freeze,
    "ghost_offset": GhostOffset,
    "repel": Repel,
}


def make_extra_attack(name: str, start: int = 1, end: int | None = None, targets="all", probability: float = 1.0,
                      seed: int | None = None, **options) -> PositionAttack:
    """Builds an unseen attack by name (``options`` go to its constructor, e.g. ``rate=0.02``).

    Raises:
        ValueError: unknown name (the message lists the valid ones).
    """
    if name not in EXTRA_ATTACKS:
        raise ValueError(f"unknown extra attack {name!r}; valid names: {', '.join(EXTRA_ATTACKS)}")
    return EXTRA_ATTACKS[name](start_step=start, end_step=end, targets=targets, probability=probability, seed=seed,
                               **options)
