"""The base of the sensing transforms: :class:`SensingTransform`.

Real robots fuse onboard LiDAR/radar with communication to get the other agents'
states (paper Sec. III-A); those measurements are noisy, late or missing. A
sensing transform turns the env's exact received observation into such a
measurement *before* the attacks (docs/sensing.md). Like the attacks
(docs/attacks.md) every sensing transform

* acts on ``OBS_POS`` / ``OBS_VEL`` in both reset and step outputs, real rows
  (``OBS_MASK``) only, never on ``ROBOT_STATE`` or the ground-truth keys;
* draws all randomness from its own seeded ``torch.Generator`` (:meth:`manual_seed`),
  a full ``[*b, N, ...]`` draw per observation so the stream does not depend on the mask;
* keeps per-episode state under declared state keys (:meth:`state_specs`,
  :meth:`init_state`, :meth:`advance_state`, :attr:`state_keys`), drawn fresh at
  reset and carried from step to step;
* declares what it reads and writes (``in_keys`` / ``out_keys``, no inverse keys).

A missing measurement (dropout, out of range) is written as NaN in its
``OBS_POS`` / ``OBS_VEL`` row and ``False`` in ``keys.OBS_DETECTED``
(:attr:`SensingTransform.drops`).
"""
from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase
from torchrl.data import Binary, Composite

from .. import keys as K
from ..errors import ConfigError
from ..stateful_transform import SeededStateTransform, ShapeOnlySpec

__all__ = ["SensingTransform"]


class SensingTransform(SeededStateTransform):
    """Base transform of the sensing models (docs/sensing.md).

    Subclasses implement :meth:`sense`. Args:
        seed: seed of the transform's own generator (``None``: a random seed).
        state_prefix: prefix of its state keys (default ``"sensing_<name>"``);
            two transforms of one class in a stack need different prefixes.
    """

    #: Short name; the default state-key prefix.
    name: str = "sensing"
    #: True when it can mark entries missing (then it writes ``OBS_DETECTED``).
    drops: bool = False
    #: Keys :meth:`sense` reads besides ``OBS_POS``, ``OBS_VEL``, ``OBS_MASK``.
    reads: tuple[str, ...] = ()

    def __init__(self, *, seed: int | None = None, state_prefix: str | None = None) -> None:
        self.state_prefix = state_prefix or f"sensing_{self.name}"
        self.generator = torch.Generator()
        in_keys = [K.OBS_POS, K.OBS_VEL, K.OBS_MASK, *self.reads]
        out_keys = [K.OBS_POS, K.OBS_VEL, *self.state_keys]
        if self.drops:
            in_keys.append(K.OBS_DETECTED)
            out_keys.append(K.OBS_DETECTED)
        super().__init__(in_keys=in_keys, out_keys=out_keys, in_keys_inv=[], out_keys_inv=[])
        self.manual_seed(seed)

    # ------------------------------------------------------------------ API
    def sense(self, pos: torch.Tensor, vel: torch.Tensor, mask: torch.Tensor, td: TensorDictBase, state: dict):
        """Return ``(pos, vel, missing)`` after this sensing stage.

        ``pos``/``vel`` ``[*b, N, 2]``, ``mask`` ``[*b, N]`` bool (real rows), ``td``
        the tensordict (read only the declared :attr:`reads`), ``state`` the
        per-episode state. ``missing`` is ``None`` or ``[*b, N]`` bool (entries not
        measured at this step). Only real rows of the outputs are used.
        """
        raise NotImplementedError(f"{type(self).__name__} must implement sense(pos, vel, mask, td, state)")

    def state_specs(self, pos_spec) -> dict:
        """Specs of the per-episode state (key -> spec), from the ``OBS_POS`` spec."""
        return {}

    def init_state(self, pos: torch.Tensor, vel: torch.Tensor, mask: torch.Tensor) -> dict:
        """Per-episode state at reset (or when missing offline)."""
        return {}

    def advance_state(self, pos: torch.Tensor, vel: torch.Tensor, state: dict) -> dict:
        """State to store after this observation (``pos``/``vel`` as received by this stage)."""
        return {}

    def needs_history(self) -> bool:
        """True when the state is a history a fresh state cannot stand in for (refused offline without it)."""
        return False

    @property
    def state_keys(self) -> list[str]:
        return list(self.state_specs(ShapeOnlySpec()).keys())

    def randn(self, like: torch.Tensor) -> torch.Tensor:
        """Standard normal noise shaped like ``like`` from the transform's generator."""
        return torch.randn(like.shape, generator=self.generator, dtype=like.dtype).to(like.device)

    def rand(self, shape, device) -> torch.Tensor:
        """Uniform [0, 1) noise of ``shape`` from the transform's generator."""
        return torch.rand(shape, generator=self.generator).to(device)

    # ------------------------------------------------------------ application
    def _update_observation(self, td: TensorDictBase, reset: bool, offline: bool = False) -> TensorDictBase:
        pos = td.get(K.OBS_POS)
        vel = td.get(K.OBS_VEL)
        mask = td.get(K.OBS_MASK, None)
        if mask is None:
            mask = torch.ones(pos.shape[:-1], dtype=torch.bool, device=pos.device)
        keys = self.state_keys
        if not reset and all(k in td.keys() for k in keys):
            state = {k: td.get(k) for k in keys}
        else:
            if offline and keys and self.needs_history():
                raise ConfigError(
                    f"{self!r} needs its state keys {keys} to be applied outside an env (e.g. to replay-buffer "
                    "samples of a rollout recorded with it); the tensordict has none of them"
                )
            state = self.init_state(pos, vel, mask)
        new_pos, new_vel, missing = self.sense(pos, vel, mask, td, state)
        m3 = mask.unsqueeze(-1)
        if missing is not None:
            missing = missing & mask
            nan = torch.full_like(new_pos, math.nan)
            new_pos = torch.where(missing.unsqueeze(-1), nan, new_pos)
            new_vel = torch.where(missing.unsqueeze(-1), nan, new_vel)
        td.set(K.OBS_POS, torch.where(m3, new_pos, pos))
        td.set(K.OBS_VEL, torch.where(m3, new_vel, vel))
        if self.drops:
            detected = td.get(K.OBS_DETECTED, None)
            detected = mask.clone() if detected is None else detected & mask
            if missing is not None:
                detected = detected & ~missing
            td.set(K.OBS_DETECTED, detected)
        for k, v in {**state, **self.advance_state(pos, vel, state)}.items():
            td.set(k, v)
        return td

    # --------------------------------------------------------- torchrl hooks (SeededStateTransform)
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Apply to a tensordict outside an env (e.g. replay-buffer samples) as a step."""
        return self._update_observation(tensordict, reset=False, offline=True)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        pos_spec = observation_spec[K.OBS_POS]
        shape = pos_spec.shape[:-1]
        if self.drops and K.OBS_DETECTED not in observation_spec.keys():
            observation_spec[K.OBS_DETECTED] = Binary(n=shape[-1], shape=shape, dtype=torch.bool,
                                                      device=pos_spec.device)
        for k, spec in self.state_specs(pos_spec).items():
            observation_spec[k] = spec
        return observation_spec

    def _repr_args(self) -> str:
        return ""

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self._repr_args()})"
