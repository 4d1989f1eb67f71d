"""Domain randomisation over sensing presets: :class:`SensingMixture` (one preset per env row; docs/sensing.md)."""
from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from torch import nn
from torchrl.data import Binary, Composite
from torchrl.envs.transforms import Transform

from .. import keys as K
from ..errors import ConfigError
from .base import SensingTransform

__all__ = ["SensingMixture"]


class SensingMixture(Transform):
    """Row ``b`` of the leading batch dim gets member ``b % P`` (``P`` members), for the whole run.

    Every member (a list of :class:`~.base.SensingTransform`, empty for ``ideal``)
    runs on every row, with its own state keys (distinct prefixes) and generators;
    ``OBS_POS`` / ``OBS_VEL`` / ``OBS_DETECTED`` of row ``b`` are taken from member
    ``b % P``. A batched training env of ``B`` rows thus trains on each preset in
    about ``B / P`` of its rows (:func:`~.presets.make_sensing` with a list).

    Args:
        members: the members' transform lists.
        names: a label per member (for ``repr``).
    """

    def __init__(self, members: Sequence[Sequence[SensingTransform]], names: Sequence[str] | None = None) -> None:
        members = [list(m) for m in members]
        if not members:
            raise ConfigError("a sensing mixture needs at least one preset")
        self.names = list(names) if names is not None else [f"member{j}" for j in range(len(members))]
        flat = [t for m in members for t in m]
        state = [k for t in flat for k in t.state_keys]
        if len(set(state)) != len(state):
            raise ConfigError(f"sensing mixture members share state keys {sorted(state)}; give them distinct prefixes")
        self.drops = any(t.drops for t in flat)
        in_keys = [K.OBS_POS, K.OBS_VEL, K.OBS_MASK]
        for t in flat:
            in_keys += [k for k in t.in_keys if k not in in_keys]
        out_keys = [K.OBS_POS, K.OBS_VEL, *state, *([K.OBS_DETECTED] if self.drops else [])]
        super().__init__(in_keys=in_keys, out_keys=out_keys, in_keys_inv=[], out_keys_inv=[])
        self.members = nn.ModuleList([nn.ModuleList(m) for m in members])

    @property
    def state_keys(self) -> list[str]:
        return [k for m in self.members for t in m for k in t.state_keys]

    def needs_history(self) -> bool:
        return any(t.needs_history() for m in self.members for t in m)

    def clone(self) -> SensingMixture:
        return SensingMixture([[t.clone() for t in m] for m in self.members], self.names)

    def _merge(self, td: TensorDictBase, outs: list[TensorDictBase]) -> TensorDictBase:
        pos = td.get(K.OBS_POS)
        mask = td.get(K.OBS_MASK, None)
        if mask is None:
            mask = torch.ones(pos.shape[:-1], dtype=torch.bool, device=pos.device)
        rows = torch.arange(pos.shape[0], device=pos.device) % len(outs)
        merged = {K.OBS_POS: pos, K.OBS_VEL: td.get(K.OBS_VEL)}
        if self.drops:
            merged[K.OBS_DETECTED] = td.get(K.OBS_DETECTED, mask)
        for j, out in enumerate(outs):
            for k in list(merged):
                v = out.get(k, merged[k] if k != K.OBS_DETECTED else mask)
                sel = (rows == j).reshape(-1, *([1] * (v.dim() - 1)))
                merged[k] = torch.where(sel, v, merged[k])
        for k, v in merged.items():
            td.set(k, v)
        for m, out in zip(self.members, outs):
            for t in m:
                for k in t.state_keys:
                    td.set(k, out.get(k))
        return td

    def _run(self, td: TensorDictBase, apply) -> TensorDictBase:
        outs = []
        for m in self.members:
            out = td.clone(False)  # shallow: the members set new tensors, never write in place
            for t in m:
                out = apply(t, out)
            outs.append(out)
        return self._merge(td, outs)

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return self._run(next_tensordict, lambda t, x: t._call(x))

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return self._run(tensordict_reset, lambda t, x: t._reset(tensordict, x))

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        return self._run(next_tensordict, lambda t, x: t._step(tensordict, x))

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return self._run(tensordict, lambda t, x: t.forward(x))

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        for m in self.members:
            for t in m:
                observation_spec = t.transform_observation_spec(observation_spec)
        if self.drops and K.OBS_DETECTED not in observation_spec.keys():
            shape = observation_spec[K.OBS_POS].shape[:-1]
            observation_spec[K.OBS_DETECTED] = Binary(n=shape[-1], shape=shape, dtype=torch.bool)
        return observation_spec

    def __repr__(self) -> str:
        return f"SensingMixture({', '.join(self.names)})"
