"""The SSR fit: least-squares identification of the obstacle dynamics on ORCA data (numpy).

What it identifies: p_t = A p_{t-1} + B v_{t-1} + c with the regressors taken from
the *received* history (p_{t-1}, v_{t-1}) and the *true* p_t as target. With
exact data (``sensing: ideal``, the paper's setting, §VII-D) the received
history is the truth and this is the obstacles' one-step dynamics. Under a
sensing preset it is the best linear one-step predictor of the true position
from what the robot received -- what the SSR defense runs on (its previous
output, the received position while trusted, and the received velocity), not
the noise-free dynamics: noisy regressors shrink A, B towards the data mean
(errors in variables). Samples with a missing received p_{t-1} or v_{t-1} are
left out (docs/sensing-defenses.md).
"""
from __future__ import annotations

import torch

from ..defenses.ssr import SSRModel
from .orca_data import OrcaData

__all__ = ["fit_ssr", "ssr_fit_samples"]


def ssr_fit_samples(data: OrcaData) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``(received p_{t-1}, received v_{t-1}, true p_t)`` of the samples with both received values present."""
    ok = data.sensed_ok("p_prev", "v_prev")
    r_prev, r_vel, _ = data.received
    return r_prev[ok], r_vel[ok], data.p[ok]


def fit_ssr(train: OrcaData, val: OrcaData) -> tuple[SSRModel, dict]:
    """Least-squares identification of p_t = A p_{t-1} + B v_{t-1} + c (module docstring); residual stats on train and val."""
    model, train_stats = SSRModel.fit(*ssr_fit_samples(train))
    vp, vv, vt = ssr_fit_samples(val)
    with torch.no_grad():
        res = torch.linalg.vector_norm(model.predict(vp.double(), vv.double()) - vt.double(), dim=-1)
    val_stats = {"residual_mean": float(res.mean()), "residual_p99": float(torch.quantile(res, 0.99)),
                 "residual_max": float(res.max()), "samples": len(vt)}
    return model, {"train": train_stats, "val": val_stats, "A": model.A.tolist(), "B": model.B.tolist(),
                   "c": model.c.tolist()}
