"""Kalman filter with the SSR-identified model as its dynamics [§VII-D; ref. 53].

Per obstacle: state x = p (2-D), measurement z = p̃_t (received), control
u = (v_{t-1}, 1) (received velocity and a constant for the offset c):
predict x = F x + B u, P = F P Fᵀ + Q; update with H = I and measurement
noise R (filterpy's Joseph-form covariance update). Output p̂_t = x.

Defaults: F = I, B = [dt I | 0] (kinematics) until an SSR model is given
(``KalmanDefense.from_ssr``). **Calibration, not a paper setting:** Q = 0.07 I,
R = I, P0 = 0.01 I. With R = I (the variance of the N(0, I) attack per axis),
Q ≈ 0.05–0.07 I reproduces the paper's KF correction error 0.417 (our
simulator's value: docs/benchmarks.md, docs/defenses.md); the principled Q (the
sys-id residual covariance, ≈2e-4 I) would filter far more strongly.

Two backends over the same tensordict state (``kf_mean`` ``[*b, N, 2]`` and
``kf_cov`` ``[*b, N, 2, 2]``, float64): ``"torch"`` (batched, default) and
``"filterpy"`` (one ``filterpy.kalman.KalmanFilter`` per entry; the reference
the tests hold the torch path against, to 1e-5). A missing (non-finite)
measurement skips the update (prediction only).

**Identified noise (optional).** ``daecrit train recipes/sensing/kalman_PRESET.yaml``
(:mod:`torchrl_daecrit.training.fit_kalman`) identifies the dynamics and Q, R from
ORCA data under a sensing preset and writes a :class:`KalmanModel` checkpoint
(schema ``torchrl_daecrit.kalman``). :meth:`KalmanDefense.from_checkpoint` (what
``make_defense("kalman", checkpoint=...)`` and ``defense_checkpoint`` use) takes
either file: an SSR checkpoint gives the dynamics with the hand-set Q, R above
(the default), a Kalman checkpoint its own dynamics, Q and R. An explicit
``Q=``/``R=`` option overrides the file's (docs/sensing-defenses.md).
"""
from __future__ import annotations

import os
from typing import Literal

import numpy as np
import torch
from filterpy.kalman import KalmanFilter

from torchrl_daecrit.defenses.base import DefenseInput, PositionDefense
from torchrl_daecrit.defenses.checkpoint import load_checkpoint, save_checkpoint
from torchrl_daecrit.defenses.ssr import SSRModel
from torchrl_daecrit.errors import ConfigError

__all__ = ["KalmanDefense", "KalmanModel", "DEFAULT_Q", "DEFAULT_R", "DEFAULT_P0", "KALMAN_SCHEMA", "KALMAN_VERSION"]

KALMAN_SCHEMA = "torchrl_daecrit.kalman"
KALMAN_VERSION = 1

#: Calibrated process noise (× I), see the module docstring.
DEFAULT_Q = 0.07
#: Measurement noise (× I): the per-axis variance of the N(0, I) biased attack.
DEFAULT_R = 1.0
#: Initial covariance (× I).
DEFAULT_P0 = 0.01


def _as_cov(value, name: str) -> torch.Tensor:
    t = torch.as_tensor(value, dtype=torch.float64)
    if t.ndim == 0:
        t = t * torch.eye(2, dtype=torch.float64)
    if t.shape != (2, 2) or not torch.isfinite(t).all():
        raise ConfigError(f"{name} must be a finite scalar or a 2x2 matrix, got {value!r}")
    if not torch.allclose(t, t.T) or torch.linalg.eigvalsh(t).min() < 0:
        raise ConfigError(f"{name} must be symmetric positive semi-definite, got {t.tolist()}")
    return t


class KalmanModel:
    """Identified Kalman-filter model: dynamics (an :class:`SSRModel`), process noise Q, measurement noise R.

    Written by :func:`torchrl_daecrit.training.fit_kalman.fit_kalman`; Q and R are
    ``2x2`` (float64), checked like the defense's (finite, symmetric PSD).
    """

    def __init__(self, dynamics: SSRModel, Q, R) -> None:
        if not isinstance(dynamics, SSRModel):
            raise ConfigError(f"KalmanModel dynamics must be an SSRModel, got {type(dynamics).__name__}")
        self.dynamics = dynamics
        self.Q = _as_cov(Q, "Q")
        self.R = _as_cov(R, "R")

    def state_dict(self) -> dict[str, torch.Tensor]:
        return {**self.dynamics.state_dict(), "Q": self.Q, "R": self.R}

    def save(self, path: str | os.PathLike, meta: dict | None = None) -> None:
        save_checkpoint(path, schema=KALMAN_SCHEMA, version=KALMAN_VERSION, config={},
                        state_dict=self.state_dict(), meta=meta)

    @classmethod
    def load(cls, path: str | os.PathLike) -> KalmanModel:
        payload = load_checkpoint(path, schema=KALMAN_SCHEMA, version=KALMAN_VERSION)
        sd = payload["state_dict"]
        try:
            return cls(SSRModel(sd["A"], sd["B"], sd["c"]), sd["Q"], sd["R"])
        except (KeyError, RuntimeError, ValueError, ConfigError) as err:
            raise ConfigError(f"checkpoint {str(path)!r} does not hold a Kalman model (A, B, c, Q, R): {err}") from err

    def __repr__(self) -> str:
        return f"KalmanModel(Q={self.Q.tolist()}, R={self.R.tolist()})"


class KalmanDefense(PositionDefense):
    """Always-on Kalman filter over the received positions.

    Args:
        model: the dynamics (an :class:`SSRModel`; default kinematic A = I, B = dt I).
        Q: process noise, scalar (× I) or 2x2 (default :data:`DEFAULT_Q`, a calibration).
        R: measurement noise, scalar or 2x2 (default :data:`DEFAULT_R`).
        P0: initial covariance at reset, scalar or 2x2 (default :data:`DEFAULT_P0`).
        backend: ``"torch"`` (batched) or ``"filterpy"`` (reference loop).
        dt, max_abs, state_prefix: see :class:`PositionDefense`.

    Examples:
        >>> defense = KalmanDefense.from_ssr("checkpoints/ssr.pt")
    """

    default_prefix = "kf"

    def __init__(
        self,
        model: SSRModel | None = None,
        *,
        Q=DEFAULT_Q,
        R=DEFAULT_R,
        P0=DEFAULT_P0,
        backend: Literal["torch", "filterpy"] = "torch",
        **kwargs,
    ) -> None:
        if backend not in ("torch", "filterpy"):
            raise ConfigError(f"backend must be 'torch' or 'filterpy', got {backend!r}")
        super().__init__(**kwargs)
        self.model = SSRModel.kinematic(self.dt) if model is None else model
        self.Q = _as_cov(Q, "Q")
        self.R = _as_cov(R, "R")
        self.P0 = _as_cov(P0, "P0")
        self.backend = backend

    @classmethod
    def from_ssr(cls, path: str | os.PathLike, **kwargs) -> KalmanDefense:
        """Uses the SSR model stored at ``path`` (``checkpoints/ssr.pt``) as dynamics."""
        return cls(SSRModel.load(path), **kwargs)

    @classmethod
    def from_checkpoint(cls, path: str | os.PathLike, **kwargs) -> KalmanDefense:
        """An SSR checkpoint (dynamics; hand-set Q, R) or a :class:`KalmanModel` one (dynamics, Q, R).

        Explicit ``Q=``/``R=`` keyword options override the file's values.
        """
        try:
            km = KalmanModel.load(path)
        except ConfigError as kalman_err:  # another schema (an SSR file), or unreadable
            try:
                return cls.from_ssr(path, **kwargs)
            except ConfigError as ssr_err:
                raise ConfigError(f"{ssr_err}; read as a Kalman file: {kalman_err}") from None
        kwargs.setdefault("Q", km.Q)
        kwargs.setdefault("R", km.R)
        return cls(km.dynamics, **kwargs)

    @property
    def F(self) -> torch.Tensor:
        return self.model.A

    @property
    def B_aug(self) -> torch.Tensor:
        """``[2, 3]`` control matrix for u = (v, 1): ``[B | c]``."""
        return torch.cat([self.model.B, self.model.c.unsqueeze(-1)], -1)

    def state_shapes(self):
        return {"mean": ((2,), torch.float64), "cov": ((2, 2), torch.float64)}

    def init_state(self, inp: DefenseInput, est):
        cov = self.P0.to(est.device).expand(*inp.mask.shape, 2, 2).clone()
        return {"mean": est.to(torch.float64), "cov": cov}

    def advance_state(self, inp: DefenseInput, state):
        if self.backend == "torch":
            mean, cov = self._torch_step(state["mean"], state["cov"], state["prev_vel"], inp.pos, inp.valid)
        else:
            mean, cov = self._filterpy_step(state["mean"], state["cov"], state["prev_vel"], inp.pos, inp.valid)
        keep = inp.mask.unsqueeze(-1)
        mean = torch.where(keep, mean, state["mean"])
        cov = torch.where(keep.unsqueeze(-1), cov, state["cov"])
        bad = ~(torch.isfinite(mean).all(-1) & torch.isfinite(cov).flatten(-2).all(-1))
        if bad.any():  # cannot happen for finite inputs; never emit NaN
            fallback = (state["prev_est"] + self.dt * state["prev_vel"]).to(torch.float64)
            mean = torch.where(bad.unsqueeze(-1), fallback, mean)
            cov = torch.where(bad[..., None, None], self.P0.to(cov.device).expand_as(cov), cov)
        return mean.to(inp.pos.dtype), inp.mask.clone(), {"mean": mean, "cov": cov}

    def _torch_step(self, mean, cov, vel, z, valid):
        F, B, Q, R = (m.to(mean.device) for m in (self.F, self.B_aug, self.Q, self.R))
        u = torch.cat([vel.to(torch.float64), torch.ones_like(vel[..., :1], dtype=torch.float64)], -1)
        x = mean @ F.T + u @ B.T
        P = F @ cov @ F.T + Q
        S = P + R
        K = torch.linalg.solve(S, P).mT  # P Sᵀ⁻¹ = P S⁻¹ (S, P symmetric)
        y = z.to(torch.float64) - x
        x_post = x + (K @ y.unsqueeze(-1)).squeeze(-1)
        I_K = torch.eye(2, dtype=torch.float64, device=mean.device) - K
        P_post = I_K @ P @ I_K.mT + K @ R @ K.mT
        upd = valid.unsqueeze(-1)
        return torch.where(upd, x_post, x), torch.where(upd.unsqueeze(-1), P_post, P)

    def _filterpy_step(self, mean, cov, vel, z, valid):
        flat_m = mean.reshape(-1, 2).cpu().numpy()
        flat_P = cov.reshape(-1, 2, 2).cpu().numpy()
        flat_v = vel.reshape(-1, 2).to(torch.float64).cpu().numpy()
        flat_z = z.reshape(-1, 2).to(torch.float64).cpu().numpy()
        flat_ok = valid.reshape(-1).cpu().numpy()
        out_m, out_P = np.empty_like(flat_m), np.empty_like(flat_P)
        F, B, Q, R = (m.numpy() for m in (self.F, self.B_aug, self.Q, self.R))
        for i in range(len(flat_m)):
            kf = KalmanFilter(dim_x=2, dim_z=2, dim_u=3)
            kf.F, kf.B, kf.H, kf.Q, kf.R = F, B, np.eye(2), Q, R
            kf.x = flat_m[i].reshape(2, 1).copy()
            kf.P = flat_P[i].copy()
            kf.predict(u=np.array([[flat_v[i, 0]], [flat_v[i, 1]], [1.0]]))
            if flat_ok[i]:
                kf.update(flat_z[i].reshape(2, 1))
            out_m[i], out_P[i] = kf.x.reshape(2), kf.P
        return (torch.from_numpy(out_m).reshape(mean.shape).to(mean.device),
                torch.from_numpy(out_P).reshape(cov.shape).to(cov.device))

    def __repr__(self) -> str:
        q, r = self.Q.diagonal().tolist(), self.R.diagonal().tolist()
        return f"KalmanDefense(Q={q}, R={r}, backend={self.backend!r})"
