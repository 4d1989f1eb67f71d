"""SSR: a software sensor from system identification [§VII-D; ref. 29 (Choi et al., RAID 2020)].

Adaptation (docs/defenses.md, SSR), per obstacle track inside one robot:

* model: p_t = A p_{t-1} + B v_{t-1} + c, identified by least squares on clean
  ORCA data (numpy ``lstsq``; the paper used MATLAB's System Identification
  Toolbox for the same 2-state model);
* software sensor: the model's one-step prediction from the defense's previous
  output (re-seeded by the sensor while trusted, open loop during recovery),
  with the received velocity as input;
* monitor: the residual e_t = ||p̃_t − p̂^model_t|| accumulated over the last
  ``window`` steps; recovery starts when the sum exceeds ``threshold`` (1.0 m,
  the paper's value) and ends after ``off_steps`` consecutive steps with the sum
  below ``off_threshold``;
* in recovery the model prediction replaces the received position.
"""
from __future__ import annotations

import os

import numpy as np
import torch

from torchrl_daecrit.defenses.base import DefenseInput, PositionDefense
from torchrl_daecrit.defenses.checkpoint import load_checkpoint, save_checkpoint
from torchrl_daecrit.errors import ConfigError

__all__ = ["SSRDefense", "SSRModel", "SSR_SCHEMA", "SSR_VERSION"]

SSR_SCHEMA = "torchrl_daecrit.ssr"
SSR_VERSION = 1


class SSRModel:
    """Discrete state-space model p_t = A p_{t-1} + B v_{t-1} + c (2-D).

    Args:
        A: ``[2, 2]``; B: ``[2, 2]``; c: ``[2]`` (array-likes).
    """

    def __init__(self, A, B, c=None) -> None:
        self.A = torch.as_tensor(A, dtype=torch.float64).reshape(2, 2).clone()
        self.B = torch.as_tensor(B, dtype=torch.float64).reshape(2, 2).clone()
        c = torch.zeros(2) if c is None else c
        self.c = torch.as_tensor(c, dtype=torch.float64).reshape(2).clone()
        for name, v in (("A", self.A), ("B", self.B), ("c", self.c)):
            if not torch.isfinite(v).all():
                raise ConfigError(f"SSRModel {name} must be finite, got {v.tolist()}")

    @classmethod
    def kinematic(cls, dt: float = 0.25) -> SSRModel:
        """The model before fitting: A = I, B = dt I, c = 0."""
        return cls(torch.eye(2), dt * torch.eye(2))

    @classmethod
    def fit(cls, p_prev, v_prev, p_next) -> tuple[SSRModel, dict]:
        """Least-squares identification on clean samples ``[M, 2]`` each.

        Returns:
            (model, stats) with stats = residual mean / p99 / max (m) on the fit data.
        """
        p_prev, v_prev, p_next = (np.asarray(x, dtype=np.float64).reshape(-1, 2) for x in (p_prev, v_prev, p_next))
        if not (len(p_prev) == len(v_prev) == len(p_next)) or len(p_prev) < 5:
            raise ConfigError(
                f"SSRModel.fit needs >= 5 aligned samples, got {len(p_prev)}, {len(v_prev)}, {len(p_next)}"
            )
        X = np.concatenate([p_prev, v_prev, np.ones((len(p_prev), 1))], 1)
        theta, *_ = np.linalg.lstsq(X, p_next, rcond=None)  # [5, 2]
        model = cls(theta[0:2].T, theta[2:4].T, theta[4])
        res = np.linalg.norm(X @ theta - p_next, axis=1)
        stats = {"residual_mean": float(res.mean()), "residual_p99": float(np.quantile(res, 0.99)),
                 "residual_max": float(res.max()), "samples": int(len(res))}
        return model, stats

    def predict(self, p: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
        """A p + B v + c for ``[..., 2]`` tensors (in their dtype)."""
        A, B, c = (x.to(p.dtype).to(p.device) for x in (self.A, self.B, self.c))
        return p @ A.T + v @ B.T + c

    def state_dict(self) -> dict[str, torch.Tensor]:
        return {"A": self.A, "B": self.B, "c": self.c}

    def save(self, path: str | os.PathLike, meta: dict | None = None) -> None:
        save_checkpoint(path, schema=SSR_SCHEMA, version=SSR_VERSION, config={}, state_dict=self.state_dict(),
                        meta=meta)

    @classmethod
    def load(cls, path: str | os.PathLike) -> SSRModel:
        payload = load_checkpoint(path, schema=SSR_SCHEMA, version=SSR_VERSION)
        sd = payload["state_dict"]
        try:
            return cls(sd["A"], sd["B"], sd["c"])
        except (KeyError, RuntimeError, ValueError) as err:
            raise ConfigError(f"checkpoint {str(path)!r} does not hold an SSR model (A, B, c): {err}") from err

    def __repr__(self) -> str:
        return f"SSRModel(A={self.A.tolist()}, B={self.B.tolist()}, c={self.c.tolist()})"


class SSRDefense(PositionDefense):
    """Software-sensor recovery with an accumulated-residual monitor.

    Args:
        model: the identified :class:`SSRModel` (default: kinematic A=I, B=dt I).
        threshold: T_on, recovery when the windowed residual sum exceeds it (m); paper: 1.
        window: number of steps the residual is accumulated over.
        off_threshold: T_off < T_on; leave recovery after ``off_steps``
            consecutive steps with the windowed sum below it.
        off_steps: K, see ``off_threshold``.
        dt, max_abs, state_prefix: see :class:`PositionDefense`.

    State: ``ssr_residuals [*b, N, window]`` (ring buffer, newest at index
    ``t mod window``), ``ssr_recovery`` bool, ``ssr_safe`` int64 counter.
    ``DEFENSE_ACTIVE`` marks entries in recovery (or with a missing measurement).
    """

    default_prefix = "ssr"

    def __init__(
        self,
        model: SSRModel | None = None,
        *,
        threshold: float = 1.0,
        window: int = 10,
        off_threshold: float = 0.5,
        off_steps: int = 3,
        **kwargs,
    ) -> None:
        if not threshold > 0:
            raise ConfigError(f"threshold must be > 0, got {threshold!r}")
        if not 0 <= off_threshold < threshold:
            raise ConfigError(f"off_threshold must be in [0, threshold={threshold}), got {off_threshold!r}")
        if int(window) < 1:
            raise ConfigError(f"window must be >= 1, got {window!r}")
        if int(off_steps) < 1:
            raise ConfigError(f"off_steps must be >= 1, got {off_steps!r}")
        self.window = int(window)
        super().__init__(**kwargs)
        self.model = SSRModel.kinematic(self.dt) if model is None else model
        self.threshold = float(threshold)
        self.off_threshold = float(off_threshold)
        self.off_steps = int(off_steps)

    @classmethod
    def from_checkpoint(cls, path: str | os.PathLike, **kwargs) -> SSRDefense:
        return cls(SSRModel.load(path), **kwargs)

    def state_shapes(self):
        return {"residuals": ((self.window,), None), "recovery": ((), torch.bool), "safe": ((), torch.int64)}

    def init_state(self, inp: DefenseInput, est):
        shape = inp.mask.shape
        return {
            "residuals": torch.zeros(*shape, self.window, dtype=est.dtype, device=est.device),
            "recovery": torch.zeros(shape, dtype=torch.bool, device=est.device),
            "safe": torch.zeros(shape, dtype=torch.int64, device=est.device),
        }

    def advance_state(self, inp: DefenseInput, state):
        pred = self.model.predict(state["prev_est"], state["prev_vel"])
        err = torch.linalg.vector_norm(inp.pos - pred, dim=-1)
        err = torch.where(inp.valid, err, torch.zeros_like(err))  # a missing measurement adds no evidence
        slot = torch.remainder(inp.t, self.window)
        residuals = state["residuals"].scatter(-1, slot.unsqueeze(-1), err.unsqueeze(-1).to(state["residuals"].dtype))
        total = residuals.sum(-1)
        recovery = state["recovery"]
        enter = ~recovery & (total > self.threshold)
        safe = torch.where(recovery & (total < self.off_threshold), state["safe"] + 1, torch.zeros_like(state["safe"]))
        leave = recovery & (safe >= self.off_steps)
        recovery = (recovery | enter) & ~leave
        safe = torch.where(recovery, safe, torch.zeros_like(safe))
        use_model = recovery | ~inp.valid
        est = torch.where(use_model.unsqueeze(-1), pred, inp.pos)
        return est, use_model & inp.mask, {"residuals": residuals, "recovery": recovery & inp.mask, "safe": safe}

    def __repr__(self) -> str:
        return (f"SSRDefense(threshold={self.threshold}, window={self.window}, "
                f"off_threshold={self.off_threshold}, off_steps={self.off_steps})")
