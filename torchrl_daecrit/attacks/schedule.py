"""When and on which obstacles an attack acts: :class:`AttackSchedule` and target selection.

Shared by every attack (Sec. VII-B, VII-C, VII-D; docs/attacks.md, "The schedule").
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal, Sequence, Union

import torch

from .. import keys as K
from ..errors import ConfigError

__all__ = ["AttackSchedule", "Targets", "nearest_to_robot"]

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
    Sec. VII-D; docs/attacks.md).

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
            raise ConfigError(f"start_step must be an int >= 0, got {self.start_step!r}")
        if self.end_step is not None:
            if not _is_int(self.end_step):
                raise ConfigError(f"end_step must be an int or None, got {self.end_step!r}")
            if self.end_step < self.start_step:
                raise ConfigError(
                    f"end_step={self.end_step} is before start_step={self.start_step}; "
                    "end_step must be >= start_step (inclusive) or None"
                )
        p = self.probability
        if isinstance(p, bool) or not isinstance(p, (int, float)) or not (0.0 <= float(p) <= 1.0):
            raise ConfigError(f"probability must be a number in [0, 1], got {p!r}")
        t = self.targets
        if isinstance(t, str):
            if t not in ("all", "nearest"):
                raise ConfigError(f"targets={t!r} is not allowed; use 'all', 'nearest', an int k >= 1 or a list of ids")
        elif _is_int(t):
            if t < 1:
                raise ConfigError(f"targets={t} must be >= 1 (the number of attacked obstacles)")
        else:
            try:
                ids = tuple(t)
            except TypeError:
                raise ConfigError(f"targets={t!r} is not allowed; use 'all', 'nearest', an int k >= 1 or a list of ids") from None
            if not ids or not all(_is_int(i) and i >= 0 for i in ids) or len(set(ids)) != len(ids):
                raise ConfigError(f"targets={t!r} must be a non-empty list of distinct obstacle ids >= 0")
            object.__setattr__(self, "targets", ids)
            object.__setattr__(self, "_ids", ids)

    @property
    def per_episode(self) -> bool:
        """True when targets are drawn once per episode (an int k)."""
        return _is_int(self.targets)

    def check_num_obstacles(self, n: int) -> None:
        """Raise :class:`~torchrl_daecrit.errors.ConfigError` if the targets cannot exist among ``n`` padded rows."""
        if _is_int(self.targets) and self.targets > n:
            raise ConfigError(f"targets={self.targets} is larger than the number of obstacle rows N={n}")
        if self._ids is not None and max(self._ids) >= n:
            raise ConfigError(f"target id {max(self._ids)} is out of range for N={n} obstacle rows (ids 0..{n - 1})")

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
