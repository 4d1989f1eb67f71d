"""Identification and calibration of the deployable defense on clean ORCA data.

From clean obstacle trajectories (``training/orca_data.py``, (p_t, v_t) per
obstacle) this fits, by least squares (numpy ``lstsq``),

    p_t = A p_{t-1} + B v_t + c          (the CURRENT velocity, the one that moved it)

and calibrates the gate of :class:`~torchrl_daecrit.defenses.deployable.GatedDeadReckoning`
on the validation trajectories:

* ``tau = max(tau_safety * q_{tau_quantile}(one-step residual), tau_min)``;
* ``leash = max(leash_safety * max open-loop drift, leash_min)``, where the
  drift is ``max_t |track_t - p_t|`` of the model run open loop from each
  trajectory's first position (pure dead reckoning, as the defense does under
  a persistent attack).

For comparison the report also gives the residual of the same fit with the
previous velocity v_{t-1} (the DAE's and SSR's input, §V / §VII-D).

Run it with ``daecrit train recipes/deployable.yaml`` (a ``stage: dae`` recipe
with ``model: deployable``; :mod:`.fit_stage`).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch

from ..defenses.deployable import DEFAULT_GAIN, DeadReckoningModel
from .orca_data import OrcaData

__all__ = ["DeployableFitConfig", "current_velocity_pairs", "fit_deployable", "open_loop_drift"]


@dataclass
class DeployableFitConfig:
    """Calibration rules (our choices; the minima are physical floors in metres).

    ``tau_min`` keeps the gate above float32 rounding at planner scale; ``leash_min``
    bounds what a sub-threshold attacker can move the estimate (well under the
    0.3 m agent radius).
    """

    tau_quantile: float = 0.999
    tau_safety: float = 10.0
    tau_min: float = 0.01
    leash_safety: float = 10.0
    leash_min: float = 0.05
    gain: float = DEFAULT_GAIN


def current_velocity_pairs(data: OrcaData, previous: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(p_{t-1}, v, p_t) ``[M, 2]`` float64 arrays from the trajectories, t >= 1.

    Args:
        data: clean ORCA data with per-obstacle trajectories.
        previous: use v_{t-1} instead of the current v_t.
    """
    pp, vv, pn = [], [], []
    for tr in data.trajectories:
        if tr.shape[0] < 2:
            continue
        tr = tr.double().numpy()
        pp.append(tr[:-1, 0:2])
        vv.append(tr[:-1, 2:4] if previous else tr[1:, 2:4])
        pn.append(tr[1:, 0:2])
    if not pp:
        raise ValueError("the ORCA data holds no trajectory with >= 2 states; collect more samples")
    return np.concatenate(pp), np.concatenate(vv), np.concatenate(pn)


def _lstsq(p_prev: np.ndarray, v: np.ndarray, p_next: np.ndarray) -> np.ndarray:
    X = np.concatenate([p_prev, v, np.ones((len(p_prev), 1))], 1)
    theta, *_ = np.linalg.lstsq(X, p_next, rcond=None)  # [5, 2]
    return theta


def _residual(theta: np.ndarray, p_prev, v, p_next) -> np.ndarray:
    X = np.concatenate([p_prev, v, np.ones((len(p_prev), 1))], 1)
    return np.linalg.norm(X @ theta - p_next, axis=1)


def _stats(res: np.ndarray) -> dict:
    return {"mean": float(res.mean()), "p99": float(np.quantile(res, 0.99)),
            "p999": float(np.quantile(res, 0.999)), "max": float(res.max()), "samples": int(len(res))}


def open_loop_drift(model: DeadReckoningModel, data: OrcaData) -> np.ndarray:
    """Per trajectory, ``max_t |track_t - p_t|`` of the model run open loop from p_0 (m)."""
    out = []
    for tr in data.trajectories:
        if tr.shape[0] < 2:
            continue
        p, v = tr[:, 0:2].double(), tr[:, 2:4].double()
        track, worst = p[0], 0.0
        for t in range(1, p.shape[0]):
            track = model.predict(track, v[t])
            worst = max(worst, float(torch.linalg.vector_norm(track - p[t])))
        out.append(worst)
    return np.asarray(out)


def fit_deployable(train: OrcaData, val: OrcaData,
                   cfg: DeployableFitConfig = DeployableFitConfig()) -> tuple[DeadReckoningModel, dict]:
    """Least-squares model on ``train``, gate and leash calibrated on ``val``.

    Returns:
        (model, report) with the identified A, B, c, residual and drift stats, and
        the same residuals for the previous-velocity model.
    """
    theta = _lstsq(*current_velocity_pairs(train))
    A, B, c = theta[0:2].T, theta[2:4].T, theta[4]
    res_val = _residual(theta, *current_velocity_pairs(val))
    theta_prev = _lstsq(*current_velocity_pairs(train, previous=True))
    res_prev = _residual(theta_prev, *current_velocity_pairs(val, previous=True))
    tau = max(cfg.tau_safety * float(np.quantile(res_val, cfg.tau_quantile)), cfg.tau_min)
    probe = DeadReckoningModel(A, B, c, tau=tau, gain=cfg.gain, leash=cfg.leash_min)
    drift = open_loop_drift(probe, val)
    leash = max(cfg.leash_safety * float(drift.max()), cfg.leash_min)
    model = DeadReckoningModel(A, B, c, tau=tau, gain=cfg.gain, leash=leash)
    summary = {"A": model.A.tolist(), "B": model.B.tolist(), "c": model.c.tolist(), "tau": tau, "gain": cfg.gain,
               "leash": leash, "val_residual": _stats(res_val), "val_open_loop_drift_max": float(drift.max())}
    report = {"config": asdict(cfg), "summary": summary,
              "val_residual_current_velocity": _stats(res_val),
              "val_residual_previous_velocity": _stats(res_prev),
              "previous_velocity_model": {"A": theta_prev[0:2].T.tolist(), "B": theta_prev[2:4].T.tolist(),
                                          "c": theta_prev[4].tolist()},
              "val_open_loop_drift": {"mean": float(drift.mean()), "max": float(drift.max()),
                                      "trajectories": int(len(drift))}}
    return model, report
