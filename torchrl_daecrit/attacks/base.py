"""Position deception attacks as TorchRL transforms: base class and schedule.

The threat model of the paper (Sec. III, Sec. VII-A/C): an adversary corrupts the
*received* positions of the other agents (``keys.OBS_POS``, world frame) while the
robot's own state and the velocities stay trusted. Every attack here is a
:class:`PositionAttack` transform that

* corrupts ``OBS_POS`` in both reset and step outputs (``_reset`` and ``_call``),
* never touches ``ROBOT_STATE`` or the ground-truth keys (``keys.TRUTH_KEYS``),
* never touches padding rows (``OBS_MASK`` False),
* follows an :class:`AttackSchedule` (start/end step, targets, per-step
  probability) decided from the ``STEP_COUNT`` of the observation it corrupts,
* ORs the entries it corrupted into ``keys.ATTACK_MASK`` (``[*b, N]`` bool).

A new attack only implements :meth:`PositionAttack.corrupt` (example in the
class docstring and in ``docs/attacks.md``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal, Sequence, Union

import torch
from tensordict import TensorDictBase
from torchrl.data import Binary, Composite
from torchrl.envs.transforms import Transform

from .. import keys as K

__all__ = [
    "AttackContext",
    "AttackSchedule",
    "NoAttack",
    "PositionAttack",
    "attack_strength",
    "Targets",
]

#: ``"all"`` real obstacles, ``"nearest"`` (the real obstacle nearest the robot,
#: re-chosen every step), an ``int`` k (k obstacles drawn per episode) or explicit ids.
Targets = Union[Literal["all", "nearest"], int, Sequence[int]]


def _is_int(x) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


@dataclass(frozen=True)
class AttackSchedule:
    """When and on which obstacles an attack acts (shared by all attacks).

    An observation with step index ``t = STEP_COUNT`` (0 at reset) is attacked when
    ``start_step <= t <= end_step`` (``end_step=None``: until termination). The
    default ``start_step=1`` is the paper's "from the second time step" (Sec. VII-B);
    Table III uses ``targets=1, start_step=10, end_step=20`` (steps, inclusive;
    notes/literature.md Sec. 4.6).

    Args:
        start_step: first attacked step index (>= 0).
        end_step: last attacked step index, inclusive, or ``None``.
        targets: which obstacles of each robot's view are attacked:
            ``"all"`` every real obstacle; ``"nearest"`` the real obstacle whose
            true position is nearest the robot, re-chosen every step; an ``int`` k:
            ``min(k, count)`` distinct real obstacles drawn uniformly at each
            episode start (``count`` = real obstacles of that episode, so
            ``targets=1`` attacks one obstacle even in a one-obstacle scene); a
            sequence of obstacle ids (row indices of ``OBS_POS``; ids that are
            padding in an episode are skipped). An int or id must be ``< N``, the
            padded obstacle count.
        probability: per-step probability that a scheduled target entry is
            attacked (drawn independently per robot view, obstacle and step).
    """

    start_step: int = 1
    end_step: int | None = None
    targets: Targets = "all"
    probability: float = 1.0
    _ids: tuple[int, ...] | None = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not _is_int(self.start_step) or self.start_step < 0:
            raise ValueError(f"start_step must be an int >= 0, got {self.start_step!r}")
        if self.end_step is not None:
            if not _is_int(self.end_step):
                raise ValueError(f"end_step must be an int or None, got {self.end_step!r}")
            if self.end_step < self.start_step:
                raise ValueError(
                    f"end_step={self.end_step} is before start_step={self.start_step}; "
                    "end_step must be >= start_step (inclusive) or None"
                )
        p = self.probability
        if isinstance(p, bool) or not isinstance(p, (int, float)) or not (0.0 <= float(p) <= 1.0):
            raise ValueError(f"probability must be a number in [0, 1], got {p!r}")
        t = self.targets
        if isinstance(t, str):
            if t not in ("all", "nearest"):
                raise ValueError(f"targets={t!r} is not allowed; use 'all', 'nearest', an int k >= 1 or a list of ids")
        elif _is_int(t):
            if t < 1:
                raise ValueError(f"targets={t} must be >= 1 (the number of attacked obstacles)")
        else:
            try:
                ids = tuple(t)
            except TypeError:
                raise ValueError(f"targets={t!r} is not allowed; use 'all', 'nearest', an int k >= 1 or a list of ids") from None
            if not ids or not all(_is_int(i) and i >= 0 for i in ids) or len(set(ids)) != len(ids):
                raise ValueError(f"targets={t!r} must be a non-empty list of distinct obstacle ids >= 0")
            object.__setattr__(self, "targets", ids)
            object.__setattr__(self, "_ids", ids)

    @property
    def per_episode(self) -> bool:
        """True when targets are drawn once per episode (an int k)."""
        return _is_int(self.targets)

    def check_num_obstacles(self, n: int) -> None:
        """Raise ``ValueError`` if the targets cannot exist among ``n`` padded rows."""
        if _is_int(self.targets) and self.targets > n:
            raise ValueError(f"targets={self.targets} is larger than the number of obstacle rows N={n}")
        if self._ids is not None and max(self._ids) >= n:
            raise ValueError(f"target id {max(self._ids)} is out of range for N={n} obstacle rows (ids 0..{n - 1})")

    def in_window(self, step: torch.Tensor) -> torch.Tensor:
        """``[*b, 1]`` bool: whether observations with this ``STEP_COUNT`` are attacked."""
        ok = step >= self.start_step
        if self.end_step is not None:
            ok = ok & (step <= self.end_step)
        return ok

    def draw_episode_targets(self, mask: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
        """``[*b, N]`` bool: ``min(k, count)`` real obstacles per robot view, uniformly."""
        k = int(self.targets)
        scores = torch.rand(mask.shape, generator=generator).to(mask.device)
        scores = torch.where(mask, scores, torch.full_like(scores, 2.0))  # padding sorts last
        rank = scores.argsort(-1).argsort(-1)
        return (rank < k) & mask

    def static_targets(self, mask: torch.Tensor) -> torch.Tensor:
        """``[*b, N]`` bool for ``"all"`` and explicit ids (no randomness)."""
        if self._ids is None:
            return mask.clone()
        sel = torch.zeros(mask.shape[-1], dtype=torch.bool, device=mask.device)
        sel[list(self._ids)] = True
        return mask & sel

    def draw_step(self, shape: torch.Size, generator: torch.Generator, device) -> torch.Tensor | None:
        """Per-entry Bernoulli(probability) draw, or ``None`` when probability is 1."""
        if self.probability >= 1.0:
            return None
        return (torch.rand(shape, generator=generator) < self.probability).to(device)


def nearest_to_robot(robot_state: torch.Tensor, true_pos: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """``[*b, N]`` bool: the real obstacle nearest the robot (none without obstacles).

    NaN/inf distances rank last; the robot position is ``ROBOT_STATE[..., :2]``.
    """
    if mask.shape[-1] == 0:  # no obstacle rows
        return torch.zeros_like(mask)
    d = torch.linalg.vector_norm(true_pos - robot_state[..., None, K.RS_PX : K.RS_PY + 1], dim=-1)
    big = torch.finfo(d.dtype).max
    d = torch.where(mask, d.nan_to_num(nan=big, posinf=big), torch.full_like(d, math.inf))
    idx = d.argmin(-1, keepdim=True)
    out = torch.zeros_like(mask)
    out.scatter_(-1, idx, True)
    return out & mask


@dataclass
class AttackContext:
    """What :meth:`PositionAttack.corrupt` may read besides ``pos`` and ``true_pos``.

    Attributes:
        mask: ``[*b, N]`` bool, real obstacles (``OBS_MASK``).
        active: ``[*b, N]`` bool, entries scheduled for attack at this step (the
            output is only used there).
        generator: the attack's seeded generator; draw all randomness from it.
        true_prev_pos: ``TRUE_PREV_POS`` ``[*b, N, 2]`` or ``None``.
        vel: received velocities ``OBS_VEL`` or ``None``.
        td: the tensordict being transformed (``None`` in :meth:`apply_tensors`).
        state: the attack's per-episode state tensors (keyed by state key).
        new_vel: an attack may set it to replace ``OBS_VEL`` on the attacked entries.
    """

    mask: torch.Tensor
    active: torch.Tensor
    generator: torch.Generator
    true_prev_pos: torch.Tensor | None = None
    vel: torch.Tensor | None = None
    td: TensorDictBase | None = None
    state: dict = field(default_factory=dict)
    new_vel: torch.Tensor | None = None

    def randn(self, like: torch.Tensor) -> torch.Tensor:
        """Standard normal noise shaped like ``like``, from the attack's generator."""
        return torch.randn(like.shape, generator=self.generator, dtype=like.dtype).to(like.device)

    def rand(self, shape, device) -> torch.Tensor:
        """Uniform [0, 1) noise of ``shape``, from the attack's generator."""
        return torch.rand(shape, generator=self.generator).to(device)

    def require(self, name: str) -> torch.Tensor:
        """Return the context field ``name`` or raise ``KeyError`` naming it."""
        value = getattr(self, name)
        if value is None:
            raise KeyError(f"this attack needs {name!r} (a {name} tensor or tensordict key), which is missing")
        return value


class PositionAttack(Transform):
    """Base transform of the position deception attacks [Sec. VII-A, VII-C].

    Subclasses implement :meth:`corrupt` (one method). The base class handles the
    schedule, the padding mask, ``ATTACK_MASK`` bookkeeping, per-episode state
    kept as tensordict keys (so torchrl's partial-reset merge keeps it), and the
    plain-tensor entry point :meth:`apply_tensors`.

    Args:
        start_step, end_step, targets, probability: the :class:`AttackSchedule`.
        seed: seed of the attack's own ``torch.Generator`` (``None``: a random seed).
        state_prefix: prefix of the state keys this attack writes (default
            ``"attack_<name>"``); give two composed attacks of the same class
            different prefixes.

    Keys read: ``OBS_POS``, ``OBS_MASK``, ``STEP_COUNT``, ``TRUE_POS``,
    ``TRUE_PREV_POS``, ``OBS_VEL``, ``ROBOT_STATE`` (robot position, only for
    ``targets="nearest"``). Keys written: ``OBS_POS``, ``ATTACK_MASK`` (ORed with an
    existing one), the attack's state keys, and ``OBS_VEL`` only when an attack
    sets ``ctx.new_vel``.

    An entry counts as attacked (``ATTACK_MASK`` True) when the attack was applied
    to it, even if the value happens not to change (e.g. a delay of a standing
    obstacle); this is the set the paper's attack strength is averaged over.

    A new attack implements one method:

    >>> import torch
    >>> from torchrl_daecrit.attacks import PositionAttack
    >>> class Mirror(PositionAttack):
    ...     '''Reflects every received position through the origin.'''
    ...     name = "mirror"
    ...     def corrupt(self, pos, true_pos, ctx):
    ...         return -pos
    >>> new, applied = Mirror().apply_tensors(torch.tensor([[1.0, 2.0]]))
    >>> new.tolist(), applied.tolist()
    ([[-1.0, -2.0]], [True])

    Use it like any transform: ``TransformedEnv(env, Mirror(start_step=10, targets=1))``.
    """

    #: Registry name; also the default state-key prefix.
    name: str = "attack"

    def __init__(
        self,
        *,
        start_step: int = 1,
        end_step: int | None = None,
        targets: Targets = "all",
        probability: float = 1.0,
        seed: int | None = None,
        state_prefix: str | None = None,
    ) -> None:
        super().__init__()
        self.schedule = AttackSchedule(start_step, end_step, targets, probability)
        self.state_prefix = state_prefix or f"attack_{self.name}"
        self.generator = torch.Generator()
        self.manual_seed(seed)

    # ------------------------------------------------------------------ API
    def corrupt(self, pos: torch.Tensor, true_pos: torch.Tensor, ctx: AttackContext):
        """Return the received positions ``[*b, N, 2]`` after the attack.

        Args:
            pos: received positions before this attack (``OBS_POS``).
            true_pos: true positions (``TRUE_POS``; ``pos`` when absent).
            ctx: :class:`AttackContext` (mask, generator, previous true position, ...).

        Returns:
            ``new_pos``, or ``(new_pos, applicable)`` where ``applicable`` ``[*b, N]``
            bool marks the entries the attack can act on (the rest stay unchanged
            and are not marked attacked). Only ``ctx.active`` entries are used.
        """
        raise NotImplementedError(f"{type(self).__name__} must implement corrupt(pos, true_pos, ctx)")

    def manual_seed(self, seed: int | None) -> PositionAttack:
        """Re-seed the attack's generator (``None``: a fresh random seed)."""
        if seed is None:
            self.generator.seed()
        else:
            self.generator.manual_seed(int(seed))
        return self

    def apply_tensors(
        self,
        pos: torch.Tensor,
        *,
        true_pos: torch.Tensor | None = None,
        true_prev_pos: torch.Tensor | None = None,
        vel: torch.Tensor | None = None,
        mask: torch.Tensor | None = None,
        generator: torch.Generator | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Attack plain tensors: every real entry, no schedule and no targets.

        For building training data outside an env (e.g. the DAE's attacked inputs,
        Sec. V / VII-A). Shapes: ``pos`` ``[*b, N, 2]`` (or ``[N, 2]``), ``mask``
        ``[*b, N]`` (default all True).

        Returns:
            ``(new_pos, applied)``: the corrupted positions (unchanged where not
            applied) and the ``[*b, N]`` bool mask of attacked entries.
        """
        if mask is None:
            mask = torch.ones(pos.shape[:-1], dtype=torch.bool, device=pos.device)
        ctx = AttackContext(
            mask=mask,
            active=mask,
            generator=generator if generator is not None else self.generator,
            true_prev_pos=true_prev_pos,
            vel=vel,
        )
        true = pos if true_pos is None else true_pos
        ctx.state = self._init_extra_state(pos, true, ctx)
        new_pos, applied = self._corrupt_checked(pos, true, ctx)
        return torch.where(applied[..., None], new_pos, pos), applied

    # -------------------------------------------------------- extra state hooks
    def _extra_state_specs(self, pos_spec) -> dict:
        """Specs of per-episode state beyond the targets (override with the two below)."""
        return {}

    def _init_extra_state(self, pos: torch.Tensor, true_pos: torch.Tensor, ctx: AttackContext) -> dict:
        """Per-episode state at reset (or when missing), from the current observation."""
        return {}

    def _advance_extra_state(self, pos: torch.Tensor, true_pos: torch.Tensor, ctx: AttackContext) -> dict:
        """State to store after this observation (``ctx.state`` holds the old one).

        Entries not returned keep their value from ``ctx.state``.
        """
        return {}

    # ------------------------------------------------------------- internals
    @property
    def targets_key(self) -> str:
        return f"{self.state_prefix}_targets"

    def _own_state_specs(self, pos_spec) -> dict:
        """Schedule state: the per-episode targets (int k only)."""
        if not self.schedule.per_episode:
            return {}
        shape = pos_spec.shape[:-1]
        return {self.targets_key: Binary(n=shape[-1], shape=shape, dtype=torch.bool, device=pos_spec.device)}

    def state_keys(self) -> list[str]:
        """Tensordict keys of this attack's per-episode state (declared in the spec)."""
        cached = self.__dict__.get("_state_keys_cache")
        if cached is None:
            dummy = _ShapeOnly()
            cached = list(self._own_state_specs(dummy)) + list(self._extra_state_specs(dummy))
            self.__dict__["_state_keys_cache"] = cached
        return cached

    def _corrupt_checked(self, pos, true_pos, ctx) -> tuple[torch.Tensor, torch.Tensor]:
        out = self.corrupt(pos, true_pos, ctx)
        if isinstance(out, tuple):
            new_pos, applicable = out
            applied = ctx.active & applicable
        else:
            new_pos, applied = out, ctx.active
        return new_pos, applied

    def _attack_td(self, td: TensorDictBase, reset: bool) -> TensorDictBase:
        pos = td.get(K.OBS_POS, None)
        if pos is None:
            if self.missing_tolerance:
                return td
            raise KeyError(f"{type(self).__name__}: key {K.OBS_POS!r} not found in the tensordict")
        n = pos.shape[-2]
        self.schedule.check_num_obstacles(n)
        mask = td.get(K.OBS_MASK, None)
        if mask is None:
            mask = torch.ones(pos.shape[:-1], dtype=torch.bool, device=pos.device)
        true_pos = td.get(K.TRUE_POS, None)
        true_pos = pos if true_pos is None else true_pos
        step = td.get(K.STEP_COUNT, None)
        if step is None:
            raise KeyError(f"{type(self).__name__}: key {K.STEP_COUNT!r} (the step index t) is needed for the schedule")
        ctx = AttackContext(
            mask=mask,
            active=mask,  # set below
            generator=self.generator,
            true_prev_pos=td.get(K.TRUE_PREV_POS, None),
            vel=td.get(K.OBS_VEL, None),
            td=td,
        )
        keys = self.state_keys()
        have_state = not reset and all(k in td.keys() for k in keys)
        if have_state:
            ctx.state = {k: td.get(k) for k in keys}
        else:
            ctx.state = self._fresh_state(pos, true_pos, ctx)
        ctx.active = self._active(step, mask, true_pos, ctx)
        new_pos, applied = self._corrupt_checked(pos, true_pos, ctx)
        td.set(K.OBS_POS, torch.where(applied[..., None], new_pos, pos))
        if ctx.new_vel is not None and ctx.vel is not None:
            td.set(K.OBS_VEL, torch.where(applied[..., None], ctx.new_vel, ctx.vel))
        prev_mask = td.get(K.ATTACK_MASK, None)
        td.set(K.ATTACK_MASK, applied if prev_mask is None else (prev_mask | applied))
        for k, v in {**ctx.state, **self._advance_extra_state(pos, true_pos, ctx)}.items():
            td.set(k, v)
        return td

    def _fresh_state(self, pos, true_pos, ctx) -> dict:
        state = {}
        if self.schedule.per_episode:
            state[self.targets_key] = self.schedule.draw_episode_targets(ctx.mask, self.generator)
        state.update(self._init_extra_state(pos, true_pos, ctx))
        return state

    def _active(self, step, mask, true_pos, ctx) -> torch.Tensor:
        sched = self.schedule
        if sched.per_episode:
            targets = ctx.state[self.targets_key] & mask
        elif sched.targets == "nearest":
            robot = ctx.td.get(K.ROBOT_STATE, None) if ctx.td is not None else None
            if robot is None:
                raise KeyError(f"targets='nearest' needs {K.ROBOT_STATE!r} (the robot position)")
            targets = nearest_to_robot(robot, true_pos, mask)
        else:
            targets = sched.static_targets(mask)
        active = targets & sched.in_window(step)
        draw = sched.draw_step(mask.shape, self.generator, mask.device)
        return active if draw is None else active & draw

    # --------------------------------------------------------- torchrl hooks
    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return self._attack_td(next_tensordict, reset=False)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        # Fresh state for every row; torchrl merges where(~_reset, old, new) afterwards.
        return self._attack_td(tensordict_reset, reset=True)

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        # Carry the per-episode state of time t into the observation at t+1.
        for k in self.state_keys():
            if k not in next_tensordict.keys():
                v = tensordict.get(k, None)
                if v is not None:
                    next_tensordict.set(k, v)
        return self._call(next_tensordict)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Attack a tensordict outside an env (e.g. replay-buffer samples) as a step."""
        return self._attack_td(tensordict, reset=False)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        pos_spec = observation_spec[K.OBS_POS]
        self.schedule.check_num_obstacles(pos_spec.shape[-2])
        shape = pos_spec.shape[:-1]
        if K.ATTACK_MASK not in observation_spec.keys():
            observation_spec[K.ATTACK_MASK] = Binary(n=shape[-1], shape=shape, dtype=torch.bool, device=pos_spec.device)
        for k, spec in {**self._own_state_specs(pos_spec), **self._extra_state_specs(pos_spec)}.items():
            observation_spec[k] = spec
        return observation_spec

    def _repr_args(self) -> str:
        """Constructor arguments beyond the schedule, for ``repr``."""
        return ""

    def __repr__(self) -> str:
        s = self.schedule
        head = self._repr_args()
        return (
            f"{type(self).__name__}({head + ', ' if head else ''}start_step={s.start_step}, "
            f"end_step={s.end_step}, targets={s.targets!r}, probability={s.probability})"
        )


class _ShapeOnly:
    """Stand-in spec used only to list state-key names."""

    shape = torch.Size([1, 1, 2])
    device = None
    dtype = torch.float32


class NoAttack(PositionAttack):
    """The identity attack ("none"): writes an all-False ``ATTACK_MASK``."""

    name = "none"

    def corrupt(self, pos, true_pos, ctx):
        return pos, torch.zeros_like(ctx.mask)


def attack_strength(
    td: TensorDictBase, pos_key: str | None = None, mask: str | torch.Tensor = K.ATTACK_MASK
) -> tuple[torch.Tensor, torch.Tensor]:
    """Sum and count of ``||p_received - p_true||`` over attacked entries.

    The paper's attack strength (Sec. VII-C, Table II) is ``sum / count``,
    aggregated over any number of tensordicts (steps, episodes, sets).

    Args:
        td: tensordict with ``TRUE_POS``, ``mask_key`` and the received positions.
        pos_key: received-position key; default ``RECEIVED_POS`` when present (a
            defense has rewritten ``OBS_POS``), else ``OBS_POS``.
        mask: entries to average over, a key (default ``ATTACK_MASK``; ``OBS_MASK``
            averages over all real entries) or a ``[*b, N]`` bool tensor.

    Returns:
        ``(sum, count)`` as 0-d float64 / int64 tensors; non-finite distances
        (NaN/inf inputs) are left out of both.
    """
    if pos_key is None:
        pos_key = K.RECEIVED_POS if K.RECEIVED_POS in td.keys() else K.OBS_POS
    err = torch.linalg.vector_norm(td.get(pos_key).double() - td.get(K.TRUE_POS).double(), dim=-1)
    sel = (td.get(mask) if isinstance(mask, str) else mask) & torch.isfinite(err)
    return torch.where(sel, err, torch.zeros_like(err)).sum(), sel.sum()
