"""Per-step correction error and attack strength (paper Sec. VII-C, Table II; Sec. VII-D, Table III).

The one implementation, used by :func:`~.protocol.run_cases` and the measurement
scripts. On every observation the planner acts on, with ``p`` the true position
(``TRUE_POS``), ``p_hat`` the position the planner sees (``OBS_POS``, after the
defense) and ``p~`` the received one (``RECEIVED_POS`` when a defense rewrote
``OBS_POS``, else ``OBS_POS``):

* ``correction_error``: mean ``||p_hat - p||`` over the attacked entries;
* ``correction_error_all``: mean ``||p_hat - p||`` over all selected real entries;
* ``attack_strength``: mean ``||p~ - p||`` over the attacked entries;
* ``attack_strength_all``: mean ``||p~ - p||`` over all selected real entries.

Each mean is ``sum / count`` accumulated over steps, episodes and sets;
distances are computed in the observation dtype and summed in float64,
non-finite distances (NaN/inf inputs) are left out of both sum and count.
"""
from __future__ import annotations

import torch
from tensordict import TensorDictBase

from .. import keys as K

__all__ = ["ERROR_METRICS", "ErrorMeter", "distance", "sum_count", "ratio"]

#: The metrics an :class:`ErrorMeter` accumulates, in :meth:`ErrorMeter.result` order.
ERROR_METRICS = ("correction_error", "correction_error_all", "attack_strength", "attack_strength_all")


def distance(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """``||a - b||`` over the last (x, y) dim, in the inputs' dtype."""
    return torch.linalg.vector_norm(a - b, dim=-1)


def sum_count(err: torch.Tensor, sel: torch.Tensor) -> tuple[float, int]:
    """Float64 sum and count of ``err`` over ``sel``, finite entries only."""
    sel = sel & torch.isfinite(err)
    return float(err[sel].double().sum()), int(sel.sum())


def ratio(total: float, count: int) -> float | None:
    """``total / count``; None when nothing was counted."""
    return (total / count) if count else None


class ErrorMeter:
    """Accumulates the :data:`ERROR_METRICS` sums and counts over observations.

    >>> meter = ErrorMeter()
    >>> meter.update(td)            # doctest: +SKIP
    >>> meter.result()["attack_strength"]  # doctest: +SKIP
    """

    def __init__(self):
        self.sums: dict[str, list] = {m: [0.0, 0] for m in ERROR_METRICS}

    def update(self, td: TensorDictBase, active: torch.Tensor | None = None, sel: torch.Tensor | None = None) -> None:
        """Add one observation ``td`` (any leading dims ``[*b]``, ``N`` obstacle rows).

        Args:
            td: holds ``OBS_POS``, ``TRUE_POS``, ``OBS_MASK``, optionally
                ``RECEIVED_POS`` and ``ATTACK_MASK`` (absent: nothing attacked).
            active: ``[*r]`` bool, the robots that still act (``td``'s leading dims
                are reshaped to ``[*r]``); None: all.
            sel: ``[*r, N]`` bool, the entries to count (default ``OBS_MASK``, the real rows).
        """
        mask = td[K.OBS_MASK]
        lead = tuple(active.shape) if active is not None else tuple(mask.shape[:-1])
        if sel is None:
            sel = mask.reshape(*lead, -1)
        if active is not None:
            sel = sel & active.unsqueeze(-1)
        truth = td[K.TRUE_POS].reshape(*lead, -1, 2)
        est = td[K.OBS_POS].reshape(*lead, -1, 2)
        received = td.get(K.RECEIVED_POS, td[K.OBS_POS]).reshape(*lead, -1, 2)
        attacked = td.get(K.ATTACK_MASK, torch.zeros_like(mask)).reshape(*lead, -1) & sel
        err = distance(est, truth)
        strength = distance(received, truth)
        for name, e, m in (("correction_error", err, attacked), ("correction_error_all", err, sel),
                           ("attack_strength", strength, attacked), ("attack_strength_all", strength, sel)):
            a, n = sum_count(e, m)
            acc = self.sums[name]
            acc[0] += a
            acc[1] += n

    def count(self, name: str) -> int:
        """Entries counted for metric ``name``."""
        return self.sums[name][1]

    def result(self) -> dict[str, float | None]:
        """``{metric: mean}`` (None where nothing was counted)."""
        return {m: ratio(*self.sums[m]) for m in ERROR_METRICS}
