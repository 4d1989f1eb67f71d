"""A random mixture of attacks, e.g. the DAE's training attacks [Sec. V, VII-A]."""
from __future__ import annotations

import dataclasses
import math
from typing import Literal, Sequence

import torch
from torchrl.data import Categorical

from ..errors import ConfigError
from .base import PositionAttack
from .context import AttackContext
from .biased import Biased
from .percentage import Percentage
from .zero import ZeroReplacement

__all__ = ["AttackMixture", "dae_training_mixture"]


class AttackMixture(PositionAttack):
    """One attack of a list drawn at random for each entry or each episode.

    The mixture's own schedule decides *when* and *which obstacles*; the
    sub-attacks contribute only their :meth:`corrupt` formula (their schedules and
    generators are not used: all draws come from the mixture's generator).

    Args:
        attacks: the candidate attacks (:class:`PositionAttack` instances).
        weights: selection probabilities (non-negative, positive sum; default
            uniform), normalised internally.
        per: ``"sample"`` draws an attack independently for every obstacle-step
            entry; ``"episode"`` draws one per robot view and episode (state key
            ``"<state_prefix>_choice"``, ``[*b, 1]`` int64).
        allow_held_out: a mixture is a training mixture by default and refuses
            the held-out attacks (``PositionAttack.held_out``, e.g. ``slow_drift``;
            :data:`~torchrl_daecrit.attacks.registry.HELD_OUT`); ``True`` admits
            them (an evaluation-only mixture).
        **schedule: :class:`~torchrl_daecrit.attacks.base.PositionAttack` options.

    >>> import torch
    >>> from torchrl_daecrit.attacks import Percentage, ZeroReplacement
    >>> mix = AttackMixture([Percentage(2.0), ZeroReplacement()], weights=[0.0, 1.0])
    >>> mix.apply_tensors(torch.tensor([[1.0, 2.0]]))[0].tolist()
    [[0.0, 0.0]]
    """

    name = "mixture"

    def __init__(
        self,
        attacks: Sequence[PositionAttack],
        weights: Sequence[float] | None = None,
        per: Literal["sample", "episode"] = "sample",
        allow_held_out: bool = False,
        **schedule,
    ) -> None:
        attacks = tuple(attacks)
        if not attacks or not all(isinstance(a, PositionAttack) for a in attacks):
            raise ConfigError(f"attacks must be a non-empty list of PositionAttack, got {attacks!r}")
        if weights is None:
            weights = [1.0] * len(attacks)
        weights = [float(w) for w in weights]
        if len(weights) != len(attacks):
            raise ConfigError(f"weights {weights} must have one entry per attack ({len(attacks)})")
        if not all(math.isfinite(w) and w >= 0 for w in weights) or sum(weights) <= 0:
            raise ConfigError(f"weights {weights} must be finite, >= 0 and have a positive sum")
        if per not in ("sample", "episode"):
            raise ConfigError(f"per={per!r} is not allowed; use 'sample' or 'episode'")
        held = [a.name for a in attacks if a.held_out]
        if held and not allow_held_out:
            raise ConfigError(
                f"attacks {held} are held out from training (never seen by any training mixture); "
                "pass allow_held_out=True for an evaluation-only mixture"
            )
        self.attacks = attacks  # a tuple: not registered as sub-modules
        total = sum(weights)
        self.weights = tuple(w / total for w in weights)
        self.per = per
        self.held_out = bool(held)
        cum = torch.tensor(self.weights, dtype=torch.float64).cumsum(0)
        self._bounds = cum[:-1].float()
        super().__init__(**schedule)

    @property
    def choice_key(self) -> str:
        return f"{self.state_prefix}_choice"

    def _draw_choice(self, shape, device) -> torch.Tensor:
        u = torch.rand(shape, generator=self.generator)
        return torch.bucketize(u, self._bounds, right=True).clamp_max(len(self.attacks) - 1).to(device)

    def reads(self) -> tuple[str, ...]:
        out: list[str] = []
        for a in self.attacks:
            out += [k for k in a.in_keys if k not in out]
        return tuple(out)

    def writes_velocity(self) -> bool:
        return any(a.writes_velocity() for a in self.attacks)

    def needs_history(self) -> bool:
        return any(a.needs_history() for a in self.attacks)

    def state_specs(self, pos_spec) -> dict:
        specs = {}
        if self.per == "episode":
            shape = torch.Size([*pos_spec.shape[:-2], 1])
            specs[self.choice_key] = Categorical(n=len(self.attacks), shape=shape, dtype=torch.int64, device=pos_spec.device)
        for a in self.attacks:
            specs.update(a.state_specs(pos_spec))
        return specs

    def init_state(self, pos, true_pos, ctx) -> dict:
        state = {}
        if self.per == "episode":
            state[self.choice_key] = self._draw_choice((*pos.shape[:-2], 1), pos.device)
        for a in self.attacks:
            state.update(a.init_state(pos, true_pos, ctx))
        return state

    def advance_state(self, pos, true_pos, ctx) -> dict:
        state = {}
        for a in self.attacks:
            state.update(a.advance_state(pos, true_pos, ctx))
        return state

    def corrupt(self, pos: torch.Tensor, true_pos: torch.Tensor, ctx: AttackContext):
        news, apps, vels = [], [], []
        for a in self.attacks:
            sub = dataclasses.replace(ctx, new_vel=None)
            new, app = a._corrupt_checked(pos, true_pos, sub)
            news.append(new)
            apps.append(app)
            vels.append(sub.new_vel)
        if self.per == "episode":
            choice = ctx.state[self.choice_key].expand(ctx.mask.shape)
        else:
            choice = self._draw_choice(ctx.mask.shape, pos.device)
        idx = choice.unsqueeze(0)
        new_pos = torch.stack(news).gather(0, idx.unsqueeze(-1).expand(1, *pos.shape))[0]
        applicable = torch.stack(apps).gather(0, idx)[0]
        if any(v is not None for v in vels) and ctx.vel is not None:
            v = torch.stack([ctx.vel if v is None else v for v in vels])
            ctx.new_vel = v.gather(0, idx.unsqueeze(-1).expand(1, *ctx.vel.shape))[0]
        return new_pos, applicable

    def _repr_args(self) -> str:
        inner = ", ".join(f"{type(a).__name__}({a._repr_args()})" for a in self.attacks)
        return f"[{inner}], weights={[round(w, 4) for w in self.weights]}, per={self.per!r}"


def dae_training_mixture(seed: int | None = None, per: Literal["sample", "episode"] = "sample", **schedule) -> AttackMixture:
    """The DAE's training attacks (Sec. VII-A): Biased(1), Percentage(2), ZeroReplacement.

    Drawn uniformly per sample by default (docs/attacks.md, "Mixtures"). Like every
    :class:`AttackMixture` it refuses the held-out attacks.
    """
    return AttackMixture([Biased(1.0), Percentage(2.0), ZeroReplacement()], per=per, seed=seed, **schedule)
