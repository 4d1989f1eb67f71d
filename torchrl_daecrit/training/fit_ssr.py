"""The SSR fit: least-squares identification of the obstacle dynamics on clean ORCA data (numpy)."""
from __future__ import annotations

import torch

from ..defenses.ssr import SSRModel
from .orca_data import OrcaData

__all__ = ["fit_ssr"]


def fit_ssr(train: OrcaData, val: OrcaData) -> tuple[SSRModel, dict]:
    """Least-squares identification of p_t = A p_{t-1} + B v_{t-1} + c; residual stats on train and val."""
    model, train_stats = SSRModel.fit(train.p_prev, train.v_prev, train.p)
    with torch.no_grad():
        res = torch.linalg.vector_norm(model.predict(val.p_prev.double(), val.v_prev.double()) - val.p.double(), dim=-1)
    val_stats = {"residual_mean": float(res.mean()), "residual_p99": float(torch.quantile(res, 0.99)),
                 "residual_max": float(res.max()), "samples": len(val)}
    return model, {"train": train_stats, "val": val_stats, "A": model.A.tolist(), "B": model.B.tolist(),
                   "c": model.c.tolist()}
