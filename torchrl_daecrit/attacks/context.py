"""What an attack's :meth:`~torchrl_daecrit.attacks.base.PositionAttack.corrupt` may read.

An :class:`AttackContext` exposes only the keys the attack declares in its
``in_keys`` (docs/attacks.md, "Writing a new attack"): reading any other key is
an error, so TorchRL's view of what a transform reads is the truth.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping

import torch

from .. import keys as K

__all__ = ["AttackContext"]

_MISSING = object()


@dataclass
class AttackContext:
    """The inputs of one :meth:`PositionAttack.corrupt` call besides ``pos`` and ``true_pos``.

    Attributes:
        mask: ``[*b, N]`` bool, real obstacles (``OBS_MASK``).
        active: ``[*b, N]`` bool, entries scheduled for attack at this step (the
            output is only used there).
        generator: the attack's seeded generator; draw all randomness from it.
        inputs: the declared input tensors found in the tensordict (key -> tensor).
        declared: the attack's ``in_keys``; :meth:`get` refuses any other key.
        state: the attack's per-episode state tensors (keyed by state key).
        new_vel: an attack may set it to replace ``OBS_VEL`` on the attacked entries.
    """

    mask: torch.Tensor
    active: torch.Tensor
    generator: torch.Generator
    inputs: Mapping[str, torch.Tensor] = field(default_factory=dict)
    declared: frozenset = frozenset()
    state: dict = field(default_factory=dict)
    new_vel: torch.Tensor | None = None

    def get(self, key: str, default=_MISSING) -> torch.Tensor:
        """The declared input ``key``.

        Raises:
            KeyError: ``key`` is not among the attack's ``in_keys`` (a bug of the
                attack: declare it), or it is declared but missing and no
                ``default`` is given.
        """
        if key not in self.declared:
            raise KeyError(
                f"the attack reads {key!r}, which is not in its in_keys {sorted(self.declared)}; "
                "declare it (PositionAttack.reads)"
            )
        value = self.inputs.get(key)
        if value is None:
            if default is _MISSING:
                raise KeyError(f"this attack needs {key!r} in the tensordict, which is missing")
            return default
        return value

    @property
    def true_prev_pos(self) -> torch.Tensor | None:
        """``TRUE_PREV_POS`` ``[*b, N, 2]`` or ``None`` (must be declared)."""
        return self.get(K.TRUE_PREV_POS, None)

    @property
    def vel(self) -> torch.Tensor | None:
        """Received velocities ``OBS_VEL`` or ``None`` (must be declared)."""
        return self.get(K.OBS_VEL, None)

    def randn(self, like: torch.Tensor) -> torch.Tensor:
        """Standard normal noise shaped like ``like``, from the attack's generator."""
        return torch.randn(like.shape, generator=self.generator, dtype=like.dtype).to(like.device)

    def rand(self, shape, device) -> torch.Tensor:
        """Uniform [0, 1) noise of ``shape``, from the attack's generator."""
        return torch.rand(shape, generator=self.generator).to(device)
