"""The position-defense transform interface and the identity defense [§V, §VII-D].

A defense sits after the attack transforms and before the planner. At every
observation (reset and step) it

1. copies the received obstacle positions ``OBS_POS`` to ``RECEIVED_POS``;
2. computes corrected positions from the received positions, the (trusted)
   received velocities ``OBS_VEL``, the mask ``OBS_MASK``, the step index
   ``STEP_COUNT`` and its own per-obstacle state;
3. writes them into ``OBS_POS`` (padding rows are left untouched) and marks in
   ``DEFENSE_ACTIVE`` the entries whose output is a model prediction rather
   than the received value (always-on defenses such as the DAE or the Kalman
   filter mark every real entry; switching defenses mark their recovery mode);
4. stores its state (previous estimate, filter moments, residual
   accumulators, histories) as tensordict keys ``<prefix>_<name>`` that are
   declared in the observation spec, so TorchRL's reset merge
   (``where(~_reset, old, new)``) keeps non-reset rows across partial resets and
   the state travels with batching, collectors and replay buffers.

Leading dims are generic: ``[B]`` (single robot) or ``[B, K]`` (each robot keeps
its own view and state). Non-finite or huge received positions (``|p| >
max_abs``) are treated as missing measurements: for a known track the defense
falls back to its prediction and never emits NaN/inf.

At reset (``t = 0``) there is no history: every defense passes the received
positions through and initialises its state from them (the protocols attack from
the second step on). Swapping a stateful defense mid-episode needs a reset; a
defense that finds no state keys at a step initialises itself from the current
observation.

**Unknown tracks** (docs/defenses.md, "Unknown tracks"). The base class keeps a
per-entry ``known`` state: at reset an entry is known iff it is real and valid.
An entry with no known track (missing at reset: a sensing dropout or range
limit, docs/sensing.md, or a NaN/inf/huge first value) has no position to
predict from; it is output as NaN in ``OBS_POS`` (absent, as the planners'
feature pipeline treats a non-finite row), never as a made-up position such as
the origin, is marked in ``DEFENSE_ACTIVE`` and keeps NaN in ``prev_est``. Its
first valid measurement (re)acquires it: the output is that measurement (as at a
clean reset) and the subclass state of that entry is rebuilt with
``init_state(inp, est)``. A known track never becomes unknown.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Mapping

import torch
from tensordict import TensorDictBase
from torchrl.data import Binary, Composite, Unbounded
from torchrl.envs.transforms import Transform

from torchrl_daecrit import keys
from torchrl_daecrit.errors import ConfigError

__all__ = ["DefenseInput", "NoDefense", "PositionDefense"]


@dataclass
class DefenseInput:
    """One observation as a defense sees it (all tensors ``[*b, N, ...]``).

    Attributes:
        received: the received positions, unmodified (may hold NaN/inf).
        pos: the received positions with invalid entries replaced by zeros.
        valid: ``[*b, N]`` bool, real entry with a finite, bounded position.
        vel: received velocities, non-finite or huge (``> max_speed``) values replaced by zeros.
        mask: ``[*b, N]`` bool, real entries (False for padding).
        t: ``[*b, N]`` int64, the step index of this observation.
        inputs: the declared input tensors found in the tensordict (key -> tensor).
        declared: the defense's ``in_keys``; :meth:`get` refuses any other key.
    """

    received: torch.Tensor
    pos: torch.Tensor
    valid: torch.Tensor
    vel: torch.Tensor
    mask: torch.Tensor
    t: torch.Tensor
    inputs: Mapping[str, torch.Tensor] = field(default_factory=dict)
    declared: frozenset = frozenset()

    def get(self, key: str, default=None) -> torch.Tensor | None:
        """The declared input ``key`` as found in the tensordict (``default`` when absent).

        Raises:
            KeyError: ``key`` is not among the defense's ``in_keys`` (a bug of the
                defense: declare it in ``oracle_keys`` or ``reads``).
        """
        if key not in self.declared:
            raise KeyError(
                f"the defense reads {key!r}, which is not in its in_keys {sorted(self.declared)}; declare it"
            )
        value = self.inputs.get(key)
        return default if value is None else value


class PositionDefense(Transform):
    """Base class of the obstacle-position defenses (one transform interface).

    Subclasses implement :meth:`state_shapes` (shapes of their own state),
    :meth:`init_state` (at reset) and :meth:`advance_state` (at a step); the
    state hooks share their names with the attacks' (``state_specs``,
    ``init_state``, ``advance_state``, ``state_keys``; docs/defenses.md). The base
    class keeps two common state entries, ``prev_est`` (the previous output) and
    ``prev_vel`` (the previous received velocity), handles the bookkeeping keys,
    padding, non-finite inputs, the declared ``in_keys`` / ``out_keys`` (no
    inverse keys) and the spec. A defense reads only its declared inputs
    (:meth:`DefenseInput.get`).

    Args:
        dt: the simulation step (s), 0.25 in CrowdNav.
        max_abs: received positions with a coordinate beyond this (m) are
            treated as missing measurements, like NaN/inf.
        state_prefix: prefix of the state keys (default: the class's
            ``default_prefix``); change it to stack two defenses of one kind.
    """

    default_prefix: str = "defense"
    #: Received velocity components beyond this (m/s) are treated like NaN (replaced by 0),
    #: so a hostile 1e30 m/s cannot drive predictions, residuals or filter moments to inf.
    max_speed: float = 1e3
    #: Extra observation keys read (ground-truth oracles must be listed here).
    oracle_keys: tuple[str, ...] = ()

    def __init__(self, *, dt: float = 0.25, max_abs: float = 1e6, state_prefix: str | None = None) -> None:
        if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not (math.isfinite(dt) and dt > 0):
            raise ConfigError(f"dt must be a positive finite number of seconds, got {dt!r}")
        if isinstance(max_abs, bool) or not isinstance(max_abs, (int, float)) or not max_abs > 0:
            raise ConfigError(f"max_abs must be a number > 0, got {max_abs!r}")
        prefix = self.default_prefix if state_prefix is None else state_prefix
        if not isinstance(prefix, str) or not prefix.isidentifier():
            raise ConfigError(f"state_prefix must be an identifier-like string, got {prefix!r}")
        self.dt = float(dt)
        self.max_abs = float(max_abs)
        self.state_prefix = prefix
        in_keys = [keys.OBS_POS, keys.OBS_VEL, keys.OBS_MASK, keys.STEP_COUNT, *self.oracle_keys]
        out_keys = [keys.OBS_POS, keys.RECEIVED_POS, keys.DEFENSE_ACTIVE, *self.state_keys]
        super().__init__(in_keys=in_keys, out_keys=out_keys, in_keys_inv=[], out_keys_inv=[])

    # ------------------------------------------------------------------ state
    def state_shapes(self) -> dict[str, tuple[tuple[int, ...], torch.dtype | None]]:
        """Subclass state: ``name -> (shape after [*b, N], dtype)``; dtype None = positions' dtype."""
        return {}

    def _all_state_tail(self) -> dict[str, tuple[tuple[int, ...], torch.dtype | None]]:
        return {"prev_est": ((2,), None), "prev_vel": ((2,), None), "known": ((), torch.bool), **self.state_shapes()}

    def state_specs(self, pos_spec) -> dict:
        """Specs of every state key (key -> spec) for an ``OBS_POS`` spec ``[*b, N, 2]``."""
        n_shape = pos_spec.shape[:-1]
        out = {}
        for name, (tail, dtype) in self._all_state_tail().items():
            dtype = pos_spec.dtype if dtype is None else dtype
            shape = torch.Size([*n_shape, *tail])
            if dtype == torch.bool:
                spec = Binary(n=shape[-1], shape=shape, dtype=torch.bool, device=pos_spec.device)
            else:
                spec = Unbounded(shape=shape, dtype=dtype, device=pos_spec.device)
            out[self.state_key(name)] = spec
        return out

    def state_key(self, name: str) -> str:
        """The tensordict key of state entry ``name``."""
        return f"{self.state_prefix}_{name}"

    @property
    def state_keys(self) -> list[str]:
        """All tensordict keys this defense keeps its state under."""
        return [self.state_key(n) for n in self._all_state_tail()]

    def init_state(self, inp: DefenseInput, est: torch.Tensor) -> dict[str, torch.Tensor]:
        """Subclass state at reset, given the (pass-through) estimate ``est``.

        Also called at a step to (re)acquire the entries that had no known track and now have a
        valid measurement; only those entries of its result are used. At reset ``est`` is NaN on
        the real entries without a valid measurement (unknown tracks, module docstring).
        """
        return {}

    def advance_state(
        self, inp: DefenseInput, state: dict[str, torch.Tensor]
    ) -> tuple[torch.Tensor, torch.Tensor, dict[str, torch.Tensor]]:
        """One step: returns ``(estimate [*b,N,2], active [*b,N], new subclass state)``."""
        raise NotImplementedError(f"{type(self).__name__} must implement advance_state(inp, state)")

    # ------------------------------------------------------------------ core
    def _input(self, td: TensorDictBase) -> DefenseInput:
        received = td.get(keys.OBS_POS)
        mask = td.get(keys.OBS_MASK).to(torch.bool)
        vel = td.get(keys.OBS_VEL)
        vel = torch.where(torch.isfinite(vel) & (vel.abs() <= self.max_speed), vel, torch.zeros_like(vel))
        finite = torch.isfinite(received).all(-1) & (received.abs() <= self.max_abs).all(-1)
        valid = mask & finite
        pos = torch.where(valid.unsqueeze(-1), received, torch.zeros_like(received))
        step = td.get(keys.STEP_COUNT, None)
        if step is None:
            t = torch.zeros(mask.shape, dtype=torch.int64, device=mask.device)
        else:
            t = step.reshape(*mask.shape[:-1], 1).to(torch.int64).expand(mask.shape)
        inputs = {k: v for k in self.in_keys if (v := td.get(k, None)) is not None}
        return DefenseInput(received, pos, valid, vel, mask, t, inputs, frozenset(self.in_keys))

    def _read_state(self, td: TensorDictBase) -> dict[str, torch.Tensor] | None:
        state = {}
        for name in self._all_state_tail():
            value = td.get(self.state_key(name), None)
            if value is None:
                return None
            state[name] = value
        return state

    def _defend(self, td: TensorDictBase, state: dict[str, torch.Tensor] | None) -> TensorDictBase:
        inp = self._input(td)
        mask3 = inp.mask.unsqueeze(-1)
        nan = torch.full_like(inp.pos, math.nan)
        if state is None:
            known = inp.valid.clone()
            # an unknown real entry has no position (NaN); padding rows keep today's zeros
            est = torch.where((inp.mask & ~known).unsqueeze(-1), nan, inp.pos)
            active = inp.mask & ~inp.valid
            new_state = self.init_state(inp, est)
        else:
            was_known = (state["known"].to(torch.bool) & inp.mask
                         & torch.isfinite(state["prev_est"]).all(-1))
            est, active, new_state = self.advance_state(inp, state)
            # A known track coasts on prev + dt * v where the defense gives no finite estimate; if even
            # that is not finite (prev_est is finite for a known track, so only an overflow), it holds
            # its last estimate: never zeros (a phantom at the origin), never unknown.
            fallback = state["prev_est"] + self.dt * state["prev_vel"]
            fallback = torch.where(torch.isfinite(fallback), fallback, state["prev_est"])
            bad = ~torch.isfinite(est).all(-1)
            est = torch.where(bad.unsqueeze(-1), fallback, est)
            active = active | bad
            # (Re)acquisition: an unknown entry with a valid measurement starts as at a clean reset.
            acquire = ~was_known & inp.valid
            if bool(acquire.any()):
                fresh = self.init_state(inp, inp.pos)
                for name, value in fresh.items():
                    pick = acquire.reshape(*acquire.shape, *([1] * (value.dim() - acquire.dim())))
                    new_state[name] = torch.where(pick, value, new_state[name])
                est = torch.where(acquire.unsqueeze(-1), inp.pos, est)
                active = active & ~acquire
            known = was_known | acquire
            est = torch.where((inp.mask & ~known).unsqueeze(-1), nan, est)
            active = active | (inp.mask & ~known)
        active = active & inp.mask
        out = torch.where(mask3, est.to(inp.received.dtype), inp.received)
        td.set(keys.RECEIVED_POS, inp.received.clone())
        td.set(keys.OBS_POS, out)
        td.set(keys.DEFENSE_ACTIVE, active)
        new_state["prev_est"] = torch.where(mask3, est, torch.zeros_like(est)).to(inp.received.dtype)
        new_state["prev_vel"] = inp.vel
        new_state["known"] = known & inp.mask
        for name in self._all_state_tail():
            td.set(self.state_key(name), new_state[name])
        return td

    # ------------------------------------------------------------ Transform
    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return self._defend(tensordict_reset, None)

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        return self._defend(next_tensordict, self._read_state(tensordict))

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return self._defend(next_tensordict, self._read_state(next_tensordict))

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Offline use: advances from the state keys found in ``tensordict`` (initialises if absent)."""
        return self._call(tensordict)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        pos_spec = observation_spec[keys.OBS_POS]
        n_shape = pos_spec.shape[:-1]
        device = pos_spec.device
        observation_spec[keys.RECEIVED_POS] = Unbounded(shape=pos_spec.shape, dtype=pos_spec.dtype, device=device)
        observation_spec[keys.DEFENSE_ACTIVE] = Binary(
            n=n_shape[-1], shape=n_shape, dtype=torch.bool, device=device
        )
        for key, spec in self.state_specs(pos_spec).items():
            observation_spec[key] = spec
        return observation_spec

    def __repr__(self) -> str:
        return f"{type(self).__name__}(prefix={self.state_prefix!r})"


class NoDefense(PositionDefense):
    """The identity defense: received positions pass through unchanged.

    It still writes the bookkeeping keys, and only non-finite or huge received
    positions are replaced (by ``prev + dt * v``), so a planner never sees NaN
    for a known track (an unknown one is NaN, absent: module docstring).
    """

    default_prefix = "nodef"

    def advance_state(self, inp, state):
        pred = state["prev_est"] + self.dt * state["prev_vel"]
        est = torch.where(inp.valid.unsqueeze(-1), inp.pos, pred)
        return est, inp.mask & ~inp.valid, {}
