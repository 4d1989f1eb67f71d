"""Helpers shared by the defense fits (:mod:`.fit_dae`, :mod:`.fit_pid_piper`, :mod:`.fit_stage`)."""
from __future__ import annotations

import torch

__all__ = ["seeded_init", "strip_logs"]


def seeded_init(module_factory, seed: int):
    """Builds a module with weights drawn from ``seed`` without touching the global RNG state."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return module_factory()


def strip_logs(report: dict, keep_every: int = 5) -> dict:
    """The sidecar keeps a thinned loss log (every ``keep_every``-th entry) to stay small."""
    out = dict(report)
    out["runs"] = [{**r, "log": r["log"][::keep_every] + r["log"][-1:]} for r in report["runs"]]
    return out
