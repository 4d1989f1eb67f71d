"""Delorean: replay-based recovery from a window of trusted states [§VII-D; ref. 20 (Dash et al.)].

Adaptation (docs/defenses.md, Delorean): per obstacle, a ring buffer
keeps the last ``window`` (10, paper) position increments p_t − p_{t−1} of
trusted steps. While the obstacle is under attack, the output replays them in
chronological order (oldest first, cyclically), starting from the last trusted
position: p̂_t = p̂_{t−1} + Δ_buf[k mod n] at the k-th replayed step.

**Oracle (as in the paper, which simulates Delorean's detection and diagnosis):**
an entry is under attack when ``attack_start <= t <= attack_end`` (the attacked
step range, constructor arguments; default 10..20, Table III) and the attack
transform marked it in ``ATTACK_MASK`` at this step, or it was already being
replayed at the previous step (the replay is latched until the window ends).
Without an ``ATTACK_MASK`` key every real obstacle in the range counts as
attacked. ``attack_start=None`` / ``attack_end=None`` leave that side open.
A real robot has neither the window nor the mask.
"""
from __future__ import annotations

import torch

from torchrl_daecrit import keys
from torchrl_daecrit.defenses.base import DefenseInput, PositionDefense
from torchrl_daecrit.errors import ConfigError

__all__ = ["DeloreanDefense"]


class DeloreanDefense(PositionDefense):
    """Replays buffered trusted motion inside the oracle attack window.

    Args:
        window: number of trusted increments kept (paper: 10).
        attack_start: first attacked step (inclusive) or None (open).
        attack_end: last attacked step (inclusive) or None (open).
        dt, max_abs, state_prefix: see :class:`PositionDefense`.

    State: ``delorean_incs [*b, N, window, 2]`` (ring buffer), ``delorean_count``
    (valid increments, <= window), ``delorean_head`` (next write slot),
    ``delorean_replay`` (bool, replaying at the previous step), ``delorean_k``
    (steps replayed so far).
    """

    default_prefix = "delorean"
    oracle_keys = (keys.ATTACK_MASK,)

    def __init__(self, window: int = 10, *, attack_start: int | None = 10, attack_end: int | None = 20,
                 **kwargs) -> None:
        if int(window) < 1:
            raise ConfigError(f"window must be >= 1, got {window!r}")
        if attack_start is not None and attack_end is not None and attack_end < attack_start:
            raise ConfigError(f"attack_end ({attack_end}) must be >= attack_start ({attack_start})")
        self.window = int(window)
        super().__init__(**kwargs)
        self.attack_start = attack_start
        self.attack_end = attack_end

    def state_shapes(self):
        return {"incs": ((self.window, 2), None), "count": ((), torch.int64), "head": ((), torch.int64),
                "replay": ((), torch.bool), "k": ((), torch.int64)}

    def init_state(self, inp: DefenseInput, est):
        shape = inp.mask.shape
        zeros_i = torch.zeros(shape, dtype=torch.int64, device=est.device)
        return {"incs": torch.zeros(*shape, self.window, 2, dtype=est.dtype, device=est.device),
                "count": zeros_i, "head": zeros_i.clone(),
                "replay": torch.zeros(shape, dtype=torch.bool, device=est.device), "k": zeros_i.clone()}

    def under_attack(self, inp: DefenseInput, was_replaying: torch.Tensor) -> torch.Tensor:
        """The oracle: ``[*b, N]`` bool, True where the entry is to be replayed."""
        in_window = torch.ones_like(inp.mask)
        if self.attack_start is not None:
            in_window &= inp.t >= self.attack_start
        if self.attack_end is not None:
            in_window &= inp.t <= self.attack_end
        attacked = inp.get(keys.ATTACK_MASK, None)
        attacked = torch.ones_like(inp.mask) if attacked is None else attacked.to(torch.bool).reshape(inp.mask.shape)
        return inp.mask & in_window & (attacked | was_replaying)

    def advance_state(self, inp: DefenseInput, state):
        prev, W = state["prev_est"], self.window
        replay = self.under_attack(inp, state["replay"])
        count, head, k, incs = state["count"], state["head"], state["k"], state["incs"]
        # replayed increment: the (k mod n)-th oldest buffered one
        n = count.clamp_min(1)
        oldest = torch.remainder(head - count, W)
        idx = torch.remainder(oldest + torch.remainder(k, n), W)
        inc = incs.gather(-2, idx[..., None, None].expand(*idx.shape, 1, 2)).squeeze(-2)
        inc = torch.where((count > 0).unsqueeze(-1), inc, torch.zeros_like(inc))
        replayed = prev + inc
        fallback = prev + self.dt * state["prev_vel"]
        trusted = ~replay & inp.valid
        est = torch.where(replay.unsqueeze(-1), replayed, torch.where(trusted.unsqueeze(-1), inp.pos, fallback))
        # buffer the increment of a trusted step that follows a trusted step
        push = trusted & ~state["replay"]
        new_inc = inp.pos - prev
        slot = head.unsqueeze(-1).unsqueeze(-1).expand(*head.shape, 1, 2)
        written = incs.scatter(-2, slot, new_inc.unsqueeze(-2))
        incs = torch.where(push[..., None, None], written, incs)
        head = torch.where(push, torch.remainder(head + 1, W), head)
        count = torch.where(push, (count + 1).clamp_max(W), count)
        k = torch.where(replay, k + 1, torch.zeros_like(k))
        active = replay | (~inp.valid & inp.mask)
        return est, active, {"incs": incs, "count": count, "head": head, "replay": replay, "k": k}

    def __repr__(self) -> str:
        return f"DeloreanDefense(window={self.window}, attack=[{self.attack_start}, {self.attack_end}])"
