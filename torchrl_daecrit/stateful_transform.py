"""The TorchRL plumbing shared by the seeded, per-episode-stateful observation transforms.

Attacks (``attacks.PositionAttack``) and sensing models (``sensing.SensingTransform``)
both rewrite the received observation with their own seeded ``torch.Generator``
and keep per-episode state as tensordict keys declared in the observation spec
(so TorchRL's partial-reset merge keeps the rows it does not reset). This module
holds that contract once: the three TorchRL hooks, seeding and an independent
``clone``. A subclass implements ``_update_observation(td, reset)`` and lists
its ``state_keys``; tests/transform_contract.py checks every subclass.
"""
from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase
from torchrl.data import Unbounded
from torchrl.envs.transforms import Transform

from .errors import ConfigError

__all__ = [
    "SeededStateTransform",
    "ShapeOnlySpec",
    "copy_generator",
    "history_fill",
    "history_push",
    "history_spec",
    "non_negative",
]


def non_negative(name: str, value, *, positive: bool = False) -> float:
    """``float(value)`` for a finite number >= 0 (> 0 with ``positive``), else ConfigError naming it."""
    ok = not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value)
    if not ok or value < 0 or (positive and value == 0):
        raise ConfigError(f"{name} must be a finite number {'> 0' if positive else '>= 0'}, got {value!r}")
    return float(value)


def copy_generator(g: torch.Generator) -> torch.Generator:
    """A new generator in the same state as ``g`` (same device)."""
    new = torch.Generator(device=g.device)
    new.set_state(g.get_state())
    return new


def history_spec(pos_spec, steps: int) -> Unbounded:
    """Spec of a ``steps``-deep history of ``[*b, N, 2]`` values: ``[*b, steps, N, 2]``, index 0 = newest."""
    shape = pos_spec.shape
    hist = torch.Size([*shape[:-2], steps, *shape[-2:]])
    return Unbounded(shape=hist, dtype=pos_spec.dtype, device=pos_spec.device)


def history_fill(x: torch.Tensor, steps: int) -> torch.Tensor:
    """A history whose every entry is ``x`` (``[*b, N, 2]`` -> ``[*b, steps, N, 2]``), e.g. at reset."""
    return x.unsqueeze(-3).expand(*x.shape[:-2], steps, *x.shape[-2:]).clone()


def history_push(hist: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """``x`` becomes the newest entry of ``hist``; the oldest one drops out."""
    return torch.cat([x.unsqueeze(-3), hist[..., :-1, :, :]], dim=-3)


class ShapeOnlySpec:
    """Stand-in ``OBS_POS`` spec, used only to list the names of a transform's state keys."""

    shape = torch.Size([1, 1, 2])
    device = None
    dtype = torch.float32


class SeededStateTransform(Transform):
    """Base of the observation transforms with a seeded generator and per-episode state keys.

    Subclasses set ``self.generator = torch.Generator()`` before calling
    :meth:`manual_seed`, implement ``_update_observation(td, reset) -> td``
    (``reset=True`` at an env reset: draw fresh state) and expose ``state_keys``
    (the tensordict keys of their state, declared in ``transform_observation_spec``).
    """

    generator: torch.Generator

    def _update_observation(self, tensordict: TensorDictBase, reset: bool) -> TensorDictBase:
        raise NotImplementedError(f"{type(self).__name__} must implement _update_observation(tensordict, reset)")

    def manual_seed(self, seed: int | None):
        """Re-seed the generator (``None``: a fresh random seed); returns ``self``."""
        if seed is None:
            self.generator.seed()
        else:
            self.generator.manual_seed(int(seed))
        return self

    def clone(self):
        """An independent copy: same parameters, its own generator in the same state."""
        other = super().clone()
        other.generator = copy_generator(self.generator)
        return other

    # --------------------------------------------------------- torchrl hooks
    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return self._update_observation(next_tensordict, reset=False)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        # Fresh state for every row; torchrl merges where(~_reset, old, new) afterwards.
        return self._update_observation(tensordict_reset, reset=True)

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        # Carry the per-episode state of time t into the observation at t+1.
        for k in self.state_keys:
            if k not in next_tensordict.keys():
                v = tensordict.get(k, None)
                if v is not None:
                    next_tensordict.set(k, v)
        return self._call(next_tensordict)
