"""The Kalman fit: the filter's dynamics and its noise covariances Q, R identified from ORCA data.

The filter (:class:`~torchrl_daecrit.defenses.kalman.KalmanDefense`) tracks the
true position x = p with the control u = (received v_{t-1}, 1) and measures the
received p~_t. So from the (sensed) data:

* dynamics: p_t = A p_{t-1} + B v~_{t-1} + c by least squares, with the *true*
  p_{t-1}, p_t and the *received* v~_{t-1} (what the filter's prediction gets);
* Q: the covariance of that model's residual p_t - (A p_{t-1} + B v~_{t-1} + c)
  on the training data (the process noise the prediction really makes,
  velocity noise included);
* R: the covariance of p~_t - p_t over the measured samples (the sensor's
  position noise; missing measurements are left out, as the filter skips them).

For exact data (``sensing: ideal``) R is 0 and Q the dynamics residual (about
2e-4 I): a filter that trusts every measurement. Q and R describe the *sensor*,
not an attacker: the hand-set R = I of the defense is the variance of the
N(0, I) attack (kalman.py). Both are reported on validation too. Written as a
:class:`~torchrl_daecrit.defenses.kalman.KalmanModel` checkpoint; load it with
``make_defense("kalman", checkpoint=PATH)`` (docs/sensing-defenses.md).
"""
from __future__ import annotations

import torch

from ..defenses.kalman import KalmanModel
from ..defenses.ssr import SSRModel
from .orca_data import OrcaData

__all__ = ["fit_kalman", "kalman_fit_samples"]


def kalman_fit_samples(data: OrcaData) -> dict[str, torch.Tensor]:
    """The dynamics samples (true p_{t-1}, received v_{t-1}, true p_t) and the measurement errors p~_t - p_t.

    Keys ``p_prev``, ``v_prev``, ``p`` (rows with a received v_{t-1}) and ``meas_err``
    (rows with a received p_t), float64.
    """
    _, r_vel, r_p = data.received
    ok_v, ok_p = data.sensed_ok("v_prev"), data.sensed_ok("p")
    return {"p_prev": data.p_prev[ok_v].double(), "v_prev": r_vel[ok_v].double(), "p": data.p[ok_v].double(),
            "meas_err": (r_p[ok_p] - data.p[ok_p]).double()}


def _cov(x: torch.Tensor) -> torch.Tensor:
    """``[2, 2]`` covariance (about the mean, symmetric) of ``[M, 2]`` samples; 0 for fewer than 2."""
    if len(x) < 2:
        return torch.zeros(2, 2, dtype=torch.float64)
    c = torch.cov(x.T)
    return (c + c.T) / 2


def _noise(model: SSRModel, s: dict) -> dict:
    res = model.predict(s["p_prev"], s["v_prev"]) - s["p"]
    return {"Q": _cov(res), "R": _cov(s["meas_err"]), "residual_mean": float(res.norm(dim=-1).mean()),
            "meas_err_mean": float(s["meas_err"].norm(dim=-1).mean()) if len(s["meas_err"]) else 0.0,
            "dynamics_samples": len(res), "measurement_samples": len(s["meas_err"])}


def fit_kalman(train: OrcaData, val: OrcaData) -> tuple[KalmanModel, dict]:
    """Identifies the dynamics, Q and R (module docstring) on ``train``; the same statistics on ``val``."""
    s = kalman_fit_samples(train)
    dynamics, dyn_stats = SSRModel.fit(s["p_prev"], s["v_prev"], s["p"])
    fit = _noise(dynamics, s)
    model = KalmanModel(dynamics, fit["Q"], fit["R"])
    val_stats = _noise(dynamics, kalman_fit_samples(val))
    plain = lambda d: {k: (v.tolist() if torch.is_tensor(v) else v) for k, v in d.items()}  # noqa: E731
    report = {"train": {**plain(fit), "dynamics": dyn_stats}, "val": plain(val_stats), "A": dynamics.A.tolist(),
              "B": dynamics.B.tolist(), "c": dynamics.c.tolist(), "Q": model.Q.tolist(), "R": model.R.tolist()}
    return model, report
