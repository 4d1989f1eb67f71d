"""The PID-Piper fit: its LSTM predictor by MSE on ORCA data, several seeds, best on validation.

The windows are the *received* (p, v) of each trajectory and the target the
*true* p_t: the truth for exact data (``sensing: ideal``), the sensed stream
under a sensing preset (docs/sensing-defenses.md). A window with a missing
received entry (dropped, out of range) is left out of the fit and of the
validation numbers.

The CUSUM drift b is the 99th percentile of the (attack-free) validation residual at
t >= 2 (t = 1 is a start-up transient: the obstacles start from rest, v_0 = 0).
"""
from __future__ import annotations

import time
from dataclasses import asdict, dataclass

import torch

from ..defenses.pid_piper import PIDPiperLSTM
from .fit_common import seeded_init
from .orca_data import OrcaData

__all__ = ["PIDPiperFitConfig", "fit_pid_piper", "pid_piper_windows"]


@dataclass
class PIDPiperFitConfig:
    """Hyper-parameters of the PID-Piper predictor fit (our choices; the paper gives hidden 5 only)."""

    hidden: int = 5
    history: int = 10
    updates: int = 2000
    batch_size: int = 256
    lr: float = 0.01
    seeds: int = 3
    first_seed: int = 0
    log_every: int = 50


def pid_piper_windows(data: OrcaData, history: int = 10) -> tuple[torch.Tensor, ...]:
    """(hist_pos ``[M, H, 2]``, hist_vel ``[M, H, 2]``, target p_t ``[M, 2]``, t ``[M]``) for t >= 1.

    The history is the received (p, v) (:attr:`OrcaData.received_trajectories`),
    the target the true p_t. Steps before t = 0 repeat the first state, as the
    defense's reset does. Windows with a non-finite (missing) entry are dropped.
    """
    hp, hv, tgt, ts = [], [], [], []
    offs = torch.arange(-history, 0)
    for tr, rec in zip(data.trajectories, data.received_trajectories):
        T = tr.shape[0]
        if T < 2:
            continue
        t = torch.arange(1, T)
        idx = (t.unsqueeze(1) + offs).clamp_min(0)  # [T-1, H]
        hp.append(rec[idx, 0:2])
        hv.append(rec[idx, 2:4])
        tgt.append(tr[1:, 0:2])
        ts.append(t)
    hp, hv, tgt, ts = torch.cat(hp), torch.cat(hv), torch.cat(tgt), torch.cat(ts)
    if data.sensed_trajectories is None:
        return hp, hv, tgt, ts
    ok = torch.isfinite(hp).all(-1).all(-1) & torch.isfinite(hv).all(-1).all(-1)
    return hp[ok], hv[ok], tgt[ok], ts[ok]


def fit_pid_piper(train: OrcaData, val: OrcaData, cfg: PIDPiperFitConfig = PIDPiperFitConfig(),
                  logger=None) -> tuple[PIDPiperLSTM, dict]:
    """Fits the LSTM predictor by MSE over ``cfg.seeds`` seeds; keeps the best validation error."""
    hp, hv, tgt, _ = pid_piper_windows(train, cfg.history)
    vhp, vhv, vtgt, vt = pid_piper_windows(val, cfg.history)
    runs, best, best_val = [], None, float("inf")
    for s in range(cfg.first_seed, cfg.first_seed + cfg.seeds):
        t0 = time.perf_counter()
        model = seeded_init(lambda: PIDPiperLSTM(cfg.hidden, cfg.history, 0.25), s)
        g = torch.Generator().manual_seed(20_000 + s)
        opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
        sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, cfg.updates)
        log = []
        for u in range(cfg.updates):
            idx = torch.randint(len(tgt), (cfg.batch_size,), generator=g)
            loss = (model(hp[idx], hv[idx]) - tgt[idx]).pow(2).sum(-1).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
            if u % cfg.log_every == 0 or u == cfg.updates - 1:
                log.append({"update": u, "mse": loss.item()})
                if logger is not None:
                    logger.log_scalar(f"pid_piper/seed{s}/mse", loss.item(), step=u)
        model.eval()
        with torch.no_grad():
            r = torch.linalg.vector_norm(model(vhp, vhv) - vtgt, dim=-1)
        # b excludes t = 1: obstacles start from rest (v_0 = 0), a start-up transient of ~0.15 m
        steady = r[vt >= 2]
        val_err = {"mean": float(r.mean()), "p99": float(torch.quantile(r, 0.99)), "max": float(r.max()),
                   "p99_t_ge_2": float(torch.quantile(steady, 0.99))}
        runs.append({"seed": s, "val": val_err, "seconds": time.perf_counter() - t0, "log": log})
        if val_err["mean"] < best_val:
            best, best_val = model, val_err["mean"]
            best.drift.fill_(val_err["p99_t_ge_2"])
    report = {"config": asdict(cfg), "windows": {"train": len(tgt), "val": len(vtgt)}, "best_seed": min(runs, key=lambda r: r["val"]["mean"])["seed"],
              "best_val_mean": best_val, "drift_b": float(best.drift), "runs": runs}
    return best, report
