"""Position deception attacks as TorchRL transforms: :class:`PositionAttack` and :class:`NoAttack`.

The threat model of the paper (Sec. III, Sec. VII-A/C): an adversary corrupts the
*received* positions of the other agents (``keys.OBS_POS``, world frame) while the
robot's own state and the velocities stay trusted. Every attack here is a
:class:`PositionAttack` transform that

* corrupts ``OBS_POS`` in both reset and step outputs (``_reset`` and ``_call``),
* never touches ``ROBOT_STATE`` or the ground-truth keys (``keys.TRUTH_KEYS``),
* never touches padding rows (``OBS_MASK`` False),
* follows an :class:`~torchrl_daecrit.attacks.schedule.AttackSchedule` (start/end
  step, targets, per-step probability) decided from the ``STEP_COUNT`` of the
  observation it corrupts,
* ORs the entries it corrupted into ``keys.ATTACK_MASK`` (``[*b, N]`` bool),
* declares what it reads and writes in ``in_keys`` / ``out_keys`` (no inverse
  keys): an attack reads only its declared inputs (through
  :class:`~torchrl_daecrit.attacks.context.AttackContext`).

A new attack only implements :meth:`PositionAttack.corrupt` (example in the
class docstring and in ``docs/attacks.md``).
"""
from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.data import Binary, Composite

from .. import keys as K
from ..errors import ConfigError
from ..stateful_transform import SeededStateTransform, ShapeOnlySpec
from .context import AttackContext
from .schedule import AttackSchedule, Targets, nearest_to_robot

__all__ = ["NoAttack", "PositionAttack"]

#: What every attack reads (``TRUE_POS`` defaults to ``OBS_POS`` and ``OBS_MASK`` to all True when absent).
BASE_IN_KEYS = (K.OBS_POS, K.OBS_MASK, K.STEP_COUNT, K.TRUE_POS)




class PositionAttack(SeededStateTransform):
    """Base transform of the position deception attacks [Sec. VII-A, VII-C].

    Subclasses implement :meth:`corrupt` (one method). The base class handles the
    schedule, the padding mask, ``ATTACK_MASK`` bookkeeping, per-episode state
    kept as tensordict keys (so torchrl's partial-reset merge keeps it), the
    declared keys and the plain-tensor entry point :meth:`apply_tensors`.

    Args:
        start_step, end_step, targets, probability: the :class:`AttackSchedule`.
        seed: seed of the attack's own ``torch.Generator`` (``None``: a random seed).
        state_prefix: prefix of the state keys this attack writes (default
            ``"attack_<name>"``); give two composed attacks of the same class
            different prefixes.

    Keys read (``in_keys``): ``OBS_POS``, ``OBS_MASK``, ``STEP_COUNT``, ``TRUE_POS``,
    ``ROBOT_STATE`` for ``targets="nearest"``, and what :meth:`reads` adds
    (``TRUE_PREV_POS`` for a one-step delay, ``OBS_VEL`` where the attack
    rewrites velocities, ...). Keys written (``out_keys``): ``OBS_POS``,
    ``ATTACK_MASK`` (ORed with an existing one), the attack's :attr:`state_keys`,
    and ``OBS_VEL`` when :meth:`writes_velocity`. A subclass sets the attributes
    these depend on before calling ``super().__init__``.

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
    #: True for the attacks no training code has seen (refused by every training mixture).
    held_out: bool = False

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
        self.schedule = AttackSchedule(start_step, end_step, targets, probability)
        self.state_prefix = state_prefix or f"attack_{self.name}"
        self.generator = torch.Generator()
        in_keys = list(BASE_IN_KEYS)
        if self.schedule.targets == "nearest":
            in_keys.append(K.ROBOT_STATE)
        in_keys += [k for k in self.reads() if k not in in_keys]
        out_keys = [K.OBS_POS, K.ATTACK_MASK, *self.state_keys]
        if self.writes_velocity():
            out_keys.append(K.OBS_VEL)
        super().__init__(in_keys=in_keys, out_keys=out_keys, in_keys_inv=[], out_keys_inv=[])
        self.manual_seed(seed)

    # ------------------------------------------------------------------ API
    def corrupt(self, pos: torch.Tensor, true_pos: torch.Tensor, ctx: AttackContext):
        """Return the received positions ``[*b, N, 2]`` after the attack.

        Args:
            pos: received positions before this attack (``OBS_POS``).
            true_pos: true positions (``TRUE_POS``; ``pos`` when absent).
            ctx: :class:`AttackContext` (mask, generator, declared inputs, state).

        Returns:
            ``new_pos``, or ``(new_pos, applicable)`` where ``applicable`` ``[*b, N]``
            bool marks the entries the attack can act on (the rest stay unchanged
            and are not marked attacked). Only ``ctx.active`` entries are used.
        """
        raise NotImplementedError(f"{type(self).__name__} must implement corrupt(pos, true_pos, ctx)")

    def reads(self) -> tuple[str, ...]:
        """Keys :meth:`corrupt` reads beyond the base ones (``ctx.get`` refuses the others)."""
        return ()

    def writes_velocity(self) -> bool:
        """Whether :meth:`corrupt` may set ``ctx.new_vel`` (then ``OBS_VEL`` is an out_key)."""
        return False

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
        ``[*b, N]`` (default all True). ``true_prev_pos`` and ``vel`` are seen by
        attacks that declare ``TRUE_PREV_POS`` / ``OBS_VEL``.

        Returns:
            ``(new_pos, applied)``: the corrupted positions (unchanged where not
            applied) and the ``[*b, N]`` bool mask of attacked entries.
        """
        if mask is None:
            mask = torch.ones(pos.shape[:-1], dtype=torch.bool, device=pos.device)
        true = pos if true_pos is None else true_pos
        given = {K.OBS_POS: pos, K.OBS_MASK: mask, K.TRUE_POS: true, K.TRUE_PREV_POS: true_prev_pos, K.OBS_VEL: vel}
        ctx = AttackContext(
            mask=mask,
            active=mask,
            generator=generator if generator is not None else self.generator,
            inputs={k: v for k, v in given.items() if v is not None and k in self.in_keys},
            declared=frozenset(self.in_keys),
        )
        ctx.state = self.init_state(pos, true, ctx)
        new_pos, applied = self._corrupt_checked(pos, true, ctx)
        return torch.where(applied[..., None], new_pos, pos), applied

    # ------------------------------------------------------------- state hooks
    def state_specs(self, pos_spec) -> dict:
        """Specs of the attack's own per-episode state (key -> spec), from the ``OBS_POS`` spec.

        Override together with :meth:`init_state` and :meth:`advance_state`; the
        schedule's own state (the per-episode targets) is added by the base class.
        """
        return {}

    def init_state(self, pos: torch.Tensor, true_pos: torch.Tensor, ctx: AttackContext) -> dict:
        """Per-episode state at reset (or when missing), from the current observation."""
        return {}

    def advance_state(self, pos: torch.Tensor, true_pos: torch.Tensor, ctx: AttackContext) -> dict:
        """State to store after this observation (``ctx.state`` holds the old one).

        Entries not returned keep their value from ``ctx.state``.
        """
        return {}

    def needs_history(self) -> bool:
        """True when the state carries history that a fresh state cannot stand in for.

        Such an attack refuses :meth:`forward` on a tensordict without its state
        keys (e.g. replay-buffer samples of an unattacked rollout).
        """
        return False

    @property
    def targets_key(self) -> str:
        return f"{self.state_prefix}_targets"

    @property
    def state_keys(self) -> list[str]:
        """Tensordict keys of this attack's per-episode state (declared in the spec)."""
        cached = self.__dict__.get("_state_keys_cache")
        if cached is None:
            dummy = ShapeOnlySpec()
            cached = list(self._schedule_state_specs(dummy)) + list(self.state_specs(dummy))
            self.__dict__["_state_keys_cache"] = cached
        return cached

    # ------------------------------------------------------------- internals
    def _schedule_state_specs(self, pos_spec) -> dict:
        """Schedule state: the per-episode targets (int k only)."""
        if not self.schedule.per_episode:
            return {}
        shape = pos_spec.shape[:-1]
        return {self.targets_key: Binary(n=shape[-1], shape=shape, dtype=torch.bool, device=pos_spec.device)}

    def _corrupt_checked(self, pos, true_pos, ctx) -> tuple[torch.Tensor, torch.Tensor]:
        out = self.corrupt(pos, true_pos, ctx)
        if isinstance(out, tuple):
            new_pos, applicable = out
            applied = ctx.active & applicable
        else:
            new_pos, applied = out, ctx.active
        return new_pos, applied

    def _update_observation(self, td: TensorDictBase, reset: bool, offline: bool = False) -> TensorDictBase:
        pos = td.get(K.OBS_POS, None)
        if pos is None:
            if self.missing_tolerance:
                return td
            raise KeyError(f"{type(self).__name__}: key {K.OBS_POS!r} not found in the tensordict")
        n = pos.shape[-2]
        self.schedule.check_num_obstacles(n)
        inputs = {k: v for k in self.in_keys if (v := td.get(k, None)) is not None}
        mask = inputs.get(K.OBS_MASK)
        if mask is None:
            mask = torch.ones(pos.shape[:-1], dtype=torch.bool, device=pos.device)
        true_pos = inputs.get(K.TRUE_POS, pos)
        step = inputs.get(K.STEP_COUNT)
        if step is None:
            raise KeyError(f"{type(self).__name__}: key {K.STEP_COUNT!r} (the step index t) is needed for the schedule")
        ctx = AttackContext(
            mask=mask,
            active=mask,  # set below
            generator=self.generator,
            inputs=inputs,
            declared=frozenset(self.in_keys),
        )
        keys = self.state_keys
        have_state = not reset and all(k in td.keys() for k in keys)
        if have_state:
            ctx.state = {k: td.get(k) for k in keys}
        else:
            if offline and self.needs_history():
                raise ConfigError(
                    f"{self!r} needs its state keys {keys} to be applied outside an env (e.g. to replay-buffer "
                    "samples of a rollout recorded with it); the tensordict has none of them"
                )
            ctx.state = self._fresh_state(pos, true_pos, ctx)
        ctx.active = self._active(step, mask, true_pos, ctx)
        new_pos, applied = self._corrupt_checked(pos, true_pos, ctx)
        td.set(K.OBS_POS, torch.where(applied[..., None], new_pos, pos))
        if ctx.new_vel is not None:
            vel = ctx.vel
            if vel is not None:
                td.set(K.OBS_VEL, torch.where(applied[..., None], ctx.new_vel, vel))
        prev_mask = td.get(K.ATTACK_MASK, None)
        td.set(K.ATTACK_MASK, applied if prev_mask is None else (prev_mask | applied))
        for k, v in {**ctx.state, **self.advance_state(pos, true_pos, ctx)}.items():
            td.set(k, v)
        return td

    def _fresh_state(self, pos, true_pos, ctx) -> dict:
        state = {}
        if self.schedule.per_episode:
            state[self.targets_key] = self.schedule.draw_episode_targets(ctx.mask, self.generator)
        state.update(self.init_state(pos, true_pos, ctx))
        return state

    def _active(self, step, mask, true_pos, ctx) -> torch.Tensor:
        sched = self.schedule
        if sched.per_episode:
            targets = ctx.state[self.targets_key] & mask
        elif sched.targets == "nearest":
            robot = ctx.get(K.ROBOT_STATE, None)
            if robot is None:
                raise KeyError(f"targets='nearest' needs {K.ROBOT_STATE!r} (the robot position)")
            targets = nearest_to_robot(robot, true_pos, mask)
        else:
            targets = sched.static_targets(mask)
        active = targets & sched.in_window(step)
        draw = sched.draw_step(mask.shape, self.generator, mask.device)
        return active if draw is None else active & draw

    # --------------------------------------------------------- torchrl hooks (SeededStateTransform)
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Attack a tensordict outside an env (e.g. replay-buffer samples) as a step.

        The state keys found in ``tensordict`` are used; without them the state is
        drawn fresh, except for attacks whose state is a history
        (:meth:`needs_history`), which raise :class:`~torchrl_daecrit.errors.ConfigError`.
        """
        return self._update_observation(tensordict, reset=False, offline=True)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        pos_spec = observation_spec[K.OBS_POS]
        self.schedule.check_num_obstacles(pos_spec.shape[-2])
        shape = pos_spec.shape[:-1]
        if K.ATTACK_MASK not in observation_spec.keys():
            observation_spec[K.ATTACK_MASK] = Binary(n=shape[-1], shape=shape, dtype=torch.bool, device=pos_spec.device)
        for k, spec in {**self._schedule_state_specs(pos_spec), **self.state_specs(pos_spec)}.items():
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



class NoAttack(PositionAttack):
    """The identity attack ("none"): writes an all-False ``ATTACK_MASK``."""

    name = "none"

    def corrupt(self, pos, true_pos, ctx):
        return pos, torch.zeros_like(ctx.mask)
