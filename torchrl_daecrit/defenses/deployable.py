"""A deployable defense: residual-gated dead reckoning on trusted velocities (beyond the paper).

The paper's DAE needs the obstacle's clean previous state (an oracle, §V and
docs/defenses.md). This defense uses only what a robot has: the received
positions and velocities over time, its own past estimates and the mask.

Threat model of the paper (§III-B): the adversary corrupts positions, the
velocities stay trusted. In the simulator an obstacle's received velocity at t
is the one that moved it from p_{t-1} to p_t, so the model (identified by least
squares on clean ORCA data, ``training/fit_deployable.py``)

    track_t = A track_{t-1} + B v_t + c        (A ≈ I, B ≈ Δt I, c ≈ 0)

dead-reckons exactly from the first, clean observation (attacks start at the
second step, §VII-B). Per obstacle the estimate is ``p̂_t = track_t + corr_t``:

* **gate**: the residual r_t = p̃_t − (track_t + corr_{t−1}) is tested against
  ``tau`` (calibrated on clean data); an inconsistent, non-finite or huge
  received position is rejected and the prediction is kept;
* **bounded gain**: an accepted one moves the correction by ``gain · r_t``;
* **leash**: ``|corr_t| <= leash``, so a sub-threshold slow-drift attacker can
  move the estimate by at most ``leash`` (a gain alone would follow it with a
  lag, see docs/deployable-defense.md);
* **no re-anchoring**: ``track`` is anchored once, at an entry's first valid
  observation, and never re-seeded from a received position; the one
  exception is a bounded, confirmed jump at a stop event (``stop_radius``):
  a finished robot moves on its terminal step but reports v = 0.

Non-finite or huge velocities fall back to the entry's last valid velocity.
The defense never reads a ``TRUE_*`` key. What it cannot handle (attacks from
step 0, attacks that also corrupt velocities) is measured in
docs/deployable-defense.md.
"""
from __future__ import annotations

import math
import os

import torch

from torchrl_daecrit import keys
from torchrl_daecrit.defenses.base import DefenseInput, PositionDefense
from torchrl_daecrit.defenses.checkpoint import load_checkpoint, save_checkpoint
from torchrl_daecrit.errors import ConfigError

__all__ = [
    "DEPLOYABLE_SCHEMA",
    "DEPLOYABLE_VERSION",
    "DeadReckoningModel",
    "GatedDeadReckoning",
]

DEPLOYABLE_SCHEMA = "torchrl_daecrit.deployable"
DEPLOYABLE_VERSION = 1

#: Defaults before calibration (the fit writes calibrated values into the checkpoint).
DEFAULT_TAU = 0.01
DEFAULT_GAIN = 0.5
DEFAULT_LEASH = 0.05
DEFAULT_MAX_SPEED = 100.0
DEFAULT_STOP_RADIUS = 0.25


def _positive(name: str, value, *, upper: float | None = None) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise ConfigError(f"{name} must be a finite number > 0, got {value!r}")
    if upper is not None and value > upper:
        raise ConfigError(f"{name} must be <= {upper}, got {value!r}")
    return float(value)


class DeadReckoningModel:
    """The identified motion model track_t = A track_{t-1} + B v_t + c and the gate calibration.

    Args:
        A, B: ``[2, 2]`` array-likes; c: ``[2]`` (default 0).
        tau: gate on the residual norm (m).
        gain: correction gain of an accepted measurement, in (0, 1].
        leash: bound on the correction norm (m).
    """

    def __init__(self, A, B, c=None, *, tau: float = DEFAULT_TAU, gain: float = DEFAULT_GAIN,
                 leash: float = DEFAULT_LEASH) -> None:
        self.A = torch.as_tensor(A, dtype=torch.float64).reshape(2, 2).clone()
        self.B = torch.as_tensor(B, dtype=torch.float64).reshape(2, 2).clone()
        self.c = torch.as_tensor(torch.zeros(2) if c is None else c, dtype=torch.float64).reshape(2).clone()
        for name, v in (("A", self.A), ("B", self.B), ("c", self.c)):
            if not torch.isfinite(v).all():
                raise ConfigError(f"DeadReckoningModel {name} must be finite, got {v.tolist()}")
        self.tau = _positive("tau", tau)
        self.gain = _positive("gain", gain, upper=1.0)
        self.leash = _positive("leash", leash)

    @classmethod
    def kinematic(cls, dt: float = 0.25, **kwargs) -> DeadReckoningModel:
        """A = I, B = dt I, c = 0 (the model before identification)."""
        return cls(torch.eye(2), dt * torch.eye(2), **kwargs)

    def predict(self, p: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
        """A p + B v + c for ``[..., 2]`` tensors (computed in float64)."""
        A, B, c = (x.to(p.device) for x in (self.A, self.B, self.c))
        return p.to(torch.float64) @ A.T + v.to(torch.float64) @ B.T + c

    @property
    def config(self) -> dict:
        return {"tau": self.tau, "gain": self.gain, "leash": self.leash}

    def state_dict(self) -> dict[str, torch.Tensor]:
        return {"A": self.A, "B": self.B, "c": self.c}

    def save(self, path: str | os.PathLike, meta: dict | None = None) -> None:
        """Writes a checkpoint (atomic) loadable by :meth:`load`."""
        save_checkpoint(path, schema=DEPLOYABLE_SCHEMA, version=DEPLOYABLE_VERSION, config=self.config,
                        state_dict=self.state_dict(), meta=meta)

    @classmethod
    def load(cls, path: str | os.PathLike) -> DeadReckoningModel:
        """Reads a checkpoint written by :meth:`save`; errors name the file."""
        payload = load_checkpoint(path, schema=DEPLOYABLE_SCHEMA, version=DEPLOYABLE_VERSION)
        sd, cfg = payload["state_dict"], payload["config"]
        try:
            return cls(sd["A"], sd["B"], sd["c"], **cfg)
        except (KeyError, TypeError, RuntimeError, ValueError) as err:
            raise ConfigError(f"checkpoint {str(path)!r} does not hold a dead-reckoning model: {err}") from err

    def __repr__(self) -> str:
        return (f"DeadReckoningModel(A={self.A.tolist()}, B={self.B.tolist()}, c={self.c.tolist()}, "
                f"tau={self.tau}, gain={self.gain}, leash={self.leash})")


class GatedDeadReckoning(PositionDefense):
    """Residual-gated dead reckoning with a bounded, leashed correction (no oracle).

    Args:
        model: the identified :class:`DeadReckoningModel` (default: kinematic,
            uncalibrated defaults ``tau=0.01, gain=0.5, leash=0.05``).
        max_speed: received velocities with a component beyond this (m/s), or
            non-finite ones, are replaced by the entry's last valid velocity.
        stop_radius: at a stop event (a velocity of exactly 0 after a non-zero
            one) a rejected received position within ``stop_radius`` (+ tau)
            of the prediction becomes a candidate jump of the track, applied
            if the next observation confirms it (still v = 0, same offset
            within tau). In the env a finished robot moves on its terminal step
            but reports v = 0, so that displacement is never reported. Default
            0.25 m = dt x the agents' v_pref (1 m/s); 0 disables. An attacker
            can use it once per stop, by at most ``stop_radius``.
        dt, max_abs, state_prefix: see :class:`PositionDefense`.

    State (prefix ``gdr``): ``track`` (float64 dead-reckoned position),
    ``corr`` (float64 correction), ``vel`` (last valid velocity), ``anchored``
    (bool, the track has been seeded by a valid observation), ``pend`` /
    ``pend_on`` (a stop-event candidate jump awaiting confirmation).
    ``DEFENSE_ACTIVE`` marks the entries whose received position was rejected.

    Examples:
        >>> defense = GatedDeadReckoning.from_checkpoint("checkpoints/deployable.pt")
    """

    default_prefix = "gdr"

    def __init__(self, model: DeadReckoningModel | None = None, *, max_speed: float = DEFAULT_MAX_SPEED,
                 stop_radius: float = DEFAULT_STOP_RADIUS, **kwargs) -> None:
        super().__init__(**kwargs)
        if model is not None and not isinstance(model, DeadReckoningModel):
            raise ConfigError(f"model must be a DeadReckoningModel, got {type(model).__name__}")
        if (isinstance(stop_radius, bool) or not isinstance(stop_radius, (int, float))
                or not math.isfinite(stop_radius) or stop_radius < 0):
            raise ConfigError(f"stop_radius must be a finite number >= 0 (m; 0 disables), got {stop_radius!r}")
        self.model = DeadReckoningModel.kinematic(self.dt) if model is None else model
        self.max_speed = _positive("max_speed", max_speed)
        self.stop_radius = float(stop_radius)

    @classmethod
    def from_checkpoint(cls, path: str | os.PathLike, **kwargs) -> GatedDeadReckoning:
        """Builds the defense from a checkpoint written by ``training/fit_deployable.py``."""
        return cls(DeadReckoningModel.load(path), **kwargs)

    def state_shapes(self):
        return {"track": ((2,), torch.float64), "corr": ((2,), torch.float64), "vel": ((2,), None),
                "anchored": ((), torch.bool), "pend": ((2,), torch.float64), "pend_on": ((), torch.bool)}

    def _velocity(self, inp: DefenseInput, last: torch.Tensor | None) -> torch.Tensor:
        raw = inp.get(keys.OBS_VEL)
        ok = torch.isfinite(raw).all(-1) & (raw.abs() <= self.max_speed).all(-1)
        fallback = torch.zeros_like(raw) if last is None else last.to(raw.dtype)
        return torch.where(ok.unsqueeze(-1), raw, fallback)

    def init_state(self, inp: DefenseInput, est):
        vel = self._velocity(inp, None)
        zeros = torch.zeros_like(est, dtype=torch.float64)
        return {"track": est.to(torch.float64), "corr": zeros, "vel": vel, "anchored": inp.valid.clone(),
                "pend": zeros.clone(), "pend_on": torch.zeros_like(inp.valid)}

    def advance_state(self, inp: DefenseInput, state):
        m = self.model
        vel = self._velocity(inp, state["vel"])
        anchored = state["anchored"]
        track = m.predict(state["track"], vel)
        corr = state["corr"]
        recv = inp.pos.to(torch.float64)
        resid = recv - (track + corr)
        res_n = torch.linalg.vector_norm(resid, dim=-1)
        ok = inp.valid & anchored
        standing = (vel == 0).all(-1)
        # A stop confirmed: the candidate jump of the previous step holds again, with v still 0.
        pend = state["pend"]
        confirm = state["pend_on"] & standing & ok
        confirm = confirm & (torch.linalg.vector_norm(resid - pend, dim=-1) <= m.tau)
        track = torch.where(confirm.unsqueeze(-1), track + pend, track)
        resid = torch.where(confirm.unsqueeze(-1), resid - pend, resid)
        res_n = torch.where(confirm, torch.linalg.vector_norm(resid, dim=-1), res_n)
        accept = ok & (res_n <= m.tau)
        # A stop event (v_t = 0 after v != 0): the last displacement may be unreported (module docstring);
        # a jump of at most stop_radius becomes a candidate, applied only if the next step confirms it.
        stop = standing & (state["vel"] != 0).any(-1) & ok & ~accept & (res_n <= self.stop_radius + m.tau)
        pend = torch.where(stop.unsqueeze(-1), resid, torch.zeros_like(resid))
        new_corr = corr + m.gain * resid
        norm = torch.linalg.vector_norm(new_corr, dim=-1, keepdim=True)
        new_corr = new_corr * torch.clamp(m.leash / norm.clamp_min(1e-300), max=1.0)
        corr = torch.where(accept.unsqueeze(-1), new_corr, corr)
        # An entry seen validly for the first time anchors the track (never again afterwards).
        anchor = inp.valid & ~anchored
        track = torch.where(anchor.unsqueeze(-1), recv, track)
        corr = torch.where(anchor.unsqueeze(-1), torch.zeros_like(corr), corr)
        # Non-finite state cannot arise from finite inputs; guard anyway (never emit NaN).
        bad = ~(torch.isfinite(track).all(-1) & torch.isfinite(corr).all(-1))
        if bad.any():
            fallback = (state["prev_est"] + self.dt * vel).to(torch.float64)
            track = torch.where(bad.unsqueeze(-1), fallback, track)
            corr = torch.where(bad.unsqueeze(-1), torch.zeros_like(corr), corr)
        est = (track + corr).to(inp.pos.dtype)
        active = inp.mask & ~(accept | anchor)
        return est, active, {"track": track, "corr": corr, "vel": vel, "anchored": anchored | anchor,
                             "pend": pend, "pend_on": stop}

    def __repr__(self) -> str:
        m = self.model
        return (f"GatedDeadReckoning(tau={m.tau}, gain={m.gain}, leash={m.leash}, max_speed={self.max_speed}, "
                f"stop_radius={self.stop_radius})")
