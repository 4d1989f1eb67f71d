"""PID-Piper: an LSTM feed-forward predictor with a CUSUM monitor [§VII-D; ref. 30 (Dash et al., DSN 2021)].

Adaptation (docs/defenses.md, PID-Piper), per obstacle track inside one robot:

* predictor: ``LSTM(input 4, hidden 5)`` + ``Linear(5, 2)`` over the last
  ``H = 10`` (p, v) pairs (positions from the defense's own output history,
  velocities as received), predicting p_t. The inputs are taken relative to
  the newest position p_{t-1} and the output is an increment:
  p̂_t = p_{t-1} + dt · f(history) (translation invariance; our choice);
* monitor: r_t = ||p̃_t − p̂_t||, CUSUM S ← max(0, S + r_t − b); recovery when
  S > τ (τ = 1 m, b = the 99th percentile of r on clean data at t >= 2, fitted);
  in recovery the prediction replaces the received position; back when
  r_t < b + 0.1 (and S is cleared).

At reset the history is filled with copies of the first (p, v) — the fit uses
the same padding for the first steps of each trajectory.
"""
from __future__ import annotations

import os

import torch
from torch import nn

from torchrl_daecrit.defenses.base import DefenseInput, PositionDefense
from torchrl_daecrit.defenses.checkpoint import load_checkpoint, load_state_into, save_checkpoint
from torchrl_daecrit.errors import ConfigError

__all__ = ["PIDPiperDefense", "PIDPiperLSTM", "PID_PIPER_SCHEMA", "PID_PIPER_VERSION"]

PID_PIPER_SCHEMA = "torchrl_daecrit.pid_piper"
PID_PIPER_VERSION = 1


class PIDPiperLSTM(nn.Module):
    """p̂_t from the last ``history`` (p, v) pairs ``[..., H, 4]`` (oldest first).

    Args:
        hidden: LSTM hidden size (paper: 5).
        history: H, the window length (10).
        dt: step (s) scaling the predicted increment.
    """

    def __init__(self, hidden: int = 5, history: int = 10, dt: float = 0.25) -> None:
        super().__init__()
        if int(hidden) < 1 or int(history) < 1 or not dt > 0:
            raise ConfigError(f"hidden and history must be >= 1 and dt > 0, got {hidden!r}, {history!r}, {dt!r}")
        self.hidden, self.history, self.dt = int(hidden), int(history), float(dt)
        self.lstm = nn.LSTM(input_size=4, hidden_size=self.hidden, batch_first=True)
        self.head = nn.Linear(self.hidden, 2)
        #: CUSUM drift b (m): 99th percentile of the clean one-step residual, set by the fit.
        self.register_buffer("drift", torch.tensor(0.05))

    @property
    def config(self) -> dict:
        return {"hidden": self.hidden, "history": self.history, "dt": self.dt}

    def forward(self, pos: torch.Tensor, vel: torch.Tensor) -> torch.Tensor:
        """``pos``, ``vel``: ``[..., H, 2]`` (oldest first) -> p̂_t ``[..., 2]``."""
        lead = pos.shape[:-2]
        last = pos[..., -1:, :]
        x = torch.cat([pos - last, vel], -1).reshape(-1, pos.shape[-2], 4)
        out, _ = self.lstm(x)
        inc = self.head(out[:, -1]).reshape(*lead, 2)
        return last.squeeze(-2) + self.dt * inc

    def save(self, path: str | os.PathLike, meta: dict | None = None) -> None:
        save_checkpoint(path, schema=PID_PIPER_SCHEMA, version=PID_PIPER_VERSION, config=self.config,
                        state_dict=self.state_dict(), meta=meta)

    @classmethod
    def load(cls, path: str | os.PathLike) -> PIDPiperLSTM:
        payload = load_checkpoint(path, schema=PID_PIPER_SCHEMA, version=PID_PIPER_VERSION)
        try:
            model = cls(**payload["config"])
        except (TypeError, ValueError) as err:
            raise ConfigError(
                f"checkpoint {str(path)!r} has an invalid PID-Piper config {payload['config']!r}: {err}"
            ) from err
        load_state_into(model, payload["state_dict"], path)
        return model.eval()


class PIDPiperDefense(PositionDefense):
    """LSTM prediction + CUSUM switch.

    Args:
        model: a fitted :class:`PIDPiperLSTM` (frozen).
        tau: CUSUM threshold τ (m), default 1.0.
        drift: CUSUM drift b (m); default the model's fitted ``drift``.
        release: leave recovery when r_t < b + release (default 0.1).
        dt, max_abs, state_prefix: see :class:`PositionDefense`.

    State: ``pidp_hist_pos`` / ``pidp_hist_vel`` ``[*b, N, H, 2]`` (oldest first),
    ``pidp_cusum`` ``[*b, N]``, ``pidp_recovery`` bool.
    """

    default_prefix = "pidp"

    def __init__(self, model: PIDPiperLSTM, *, tau: float = 1.0, drift: float | None = None,
                 release: float = 0.1, **kwargs) -> None:
        if not isinstance(model, PIDPiperLSTM):
            raise ConfigError(f"model must be a PIDPiperLSTM, got {type(model).__name__}")
        if not tau > 0 or not release >= 0:
            raise ConfigError(f"tau must be > 0 and release >= 0, got tau={tau!r}, release={release!r}")
        self.history = model.history
        super().__init__(**kwargs)
        self.model = model
        self.model.requires_grad_(False)
        self.tau = float(tau)
        self.drift = float(model.drift) if drift is None else float(drift)
        if not self.drift >= 0:
            raise ConfigError(f"drift must be >= 0, got {self.drift!r}")
        self.release = float(release)

    @classmethod
    def from_checkpoint(cls, path: str | os.PathLike, **kwargs) -> PIDPiperDefense:
        return cls(PIDPiperLSTM.load(path), **kwargs)

    def state_shapes(self):
        H = self.history
        return {"hist_pos": ((H, 2), None), "hist_vel": ((H, 2), None),
                "cusum": ((), None), "recovery": ((), torch.bool)}

    def init_state(self, inp: DefenseInput, est):
        H = self.history
        return {
            "hist_pos": est.unsqueeze(-2).expand(*est.shape[:-1], H, 2).clone(),
            "hist_vel": inp.vel.unsqueeze(-2).expand(*est.shape[:-1], H, 2).clone(),
            "cusum": torch.zeros(inp.mask.shape, dtype=est.dtype, device=est.device),
            "recovery": torch.zeros(inp.mask.shape, dtype=torch.bool, device=est.device),
        }

    def advance_state(self, inp: DefenseInput, state):
        dtype = next(self.model.parameters()).dtype
        with torch.no_grad():
            pred = self.model(state["hist_pos"].to(dtype), state["hist_vel"].to(dtype)).to(inp.pos.dtype)
        fallback = state["prev_est"] + self.dt * state["prev_vel"]
        pred = torch.where(torch.isfinite(pred), pred, fallback)
        r = torch.linalg.vector_norm(inp.pos - pred, dim=-1)
        r = torch.where(inp.valid, r, torch.zeros_like(r))
        cusum = (state["cusum"] + r - self.drift).clamp_min(0.0)
        recovery = state["recovery"]
        leave = recovery & inp.valid & (r < self.drift + self.release)
        recovery = (recovery | (cusum > self.tau)) & ~leave
        cusum = torch.where(leave, torch.zeros_like(cusum), cusum)
        use_model = recovery | ~inp.valid
        est = torch.where(use_model.unsqueeze(-1), pred, inp.pos)
        hist_pos = torch.cat([state["hist_pos"][..., 1:, :], est.unsqueeze(-2)], -2)
        hist_vel = torch.cat([state["hist_vel"][..., 1:, :], inp.vel.unsqueeze(-2)], -2)
        return est, use_model & inp.mask, {"hist_pos": hist_pos, "hist_vel": hist_vel,
                                           "cusum": cusum, "recovery": recovery & inp.mask}

    def __repr__(self) -> str:
        return f"PIDPiperDefense(tau={self.tau}, drift={self.drift:.4f}, release={self.release})"
