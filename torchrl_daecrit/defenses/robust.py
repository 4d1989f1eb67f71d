"""A robust tracker: a gated constant-velocity Kalman filter for noisy sensing and early attacks (beyond the paper).

The ``deployable`` defense (docs/deployable-defense.md) rests on exact
velocities and a clean first fix. Under sensing noise (docs/sensing.md) its
0.01 m gate rejects honest measurements, and an attack from step 0 corrupts the
one fix it anchors on. This defense (``--defense robust``,
docs/robust-estimator.md) drops both assumptions. Per obstacle (and per robot
view), in float64, batched in torch:

* **filter**: a constant-velocity Kalman filter, state x = (p, v),
  p_t = p_{t-1} + dt v_t (the simulator's integration, so exact velocities
  give exact dead reckoning), process noise from the per-step velocity change
  (sigma_acc, fitted on clean ORCA trajectories), measurement noise
  R = diag(sigma_pos², sigma_vel²) of the sensing preset; velocity first
  (trusted by the threat model, Sec. III-B, but checked against the agents'
  physical limits), then position;
* **gate**: the position innovation's Mahalanobis distance d² against a
  chi-square threshold (99.9 %, raised to the innovation statistics of
  unattacked fit episodes, :mod:`torchrl_daecrit.training.fit_robust`),
  Huber-weighted update inside the gate, and an innovation-bias test (EWMA of
  whitened innovations) that rejects a slow drift the gate alone would follow;
* **tentative tracks**: a track is confirmed after ``confirm`` consecutive
  accepted measurements. While it is tentative, the rejected measurements feed
  a challenger hypothesis; a challenger that gathers ``confirm`` mutually
  consistent measurements replaces the tentative track (a corrupted first fix is
  re-acquired). A confirmed track is never replaced (an attack from step >= 1
  cannot capture it);
* **conservative fallback**: a tentative track that keeps rejecting while the
  rejected residuals look like white noise (lag-1 autocorrelation below 0.5)
  hands over to a running average of the dead-reckoned received positions (a
  white-noise attack from step 0 averages out);
* **uncertainty to the planner**: ``OBS_RADIUS`` is inflated by
  ``radius_k * sigma`` (capped at ``radius_cap``), sigma the output's position
  SD; ``OBS_VEL`` is the filtered velocity;
* **missing detections** (``OBS_DETECTED`` False, NaN/inf/huge values): the
  filter coasts on its prediction, its covariance grows;
* **options** (off by default; docs/robust-estimator.md, design items 10-14):
  ``white_fuse`` (fuse a zero-mean noise attack with its measured spread),
  ``reconfirm`` (a lost track is not captured where an attack meets the truth),
  ``rollback`` (dead-reckoned anchors undo a drift the gate followed),
  ``mix_first_fix`` (weigh a possibly attacked first fix against the average
  of what followed), and a per-track velocity bias in the state when the
  table's ``sigma_bias`` > 0.

It never reads a ``TRUE_*`` key and is not told which attack runs or when.
"""
from __future__ import annotations

import math
import os
from collections.abc import Mapping

import torch
from tensordict import TensorDictBase
from torchrl.data import Composite, Unbounded

from torchrl_daecrit import keys
from torchrl_daecrit.defenses.base import DefenseInput, PositionDefense
from torchrl_daecrit.defenses.checkpoint import load_checkpoint, save_checkpoint
from torchrl_daecrit.errors import ConfigError

__all__ = ["CHI2_2_999", "ROBUST_SCHEMA", "ROBUST_VERSION", "RobustParams", "RobustTracker", "load_param_table",
           "save_param_table"]

ROBUST_SCHEMA = "torchrl_daecrit.robust"
ROBUST_VERSION = 1
#: chi-square quantile, 2 degrees of freedom, 99.9 % (= -2 ln 0.001).
CHI2_2_999 = -2.0 * math.log(0.001)
#: Huber threshold on the innovation's Mahalanobis distance (chi-square 2 dof, 95 %).
HUBER = math.sqrt(-2.0 * math.log(0.05))
#: Floors of the noise SDs (m, m/s): keep the gate above float32 rounding at planner scale.
SIGMA_POS_FLOOR = 1e-3
SIGMA_VEL_FLOOR = 1e-3
#: The agents' preferred speed (m/s, CrowdNav v_pref); measured speeds beyond ``V_MAX_FACTOR`` x it are impossible.
V_PREF = 1.0
V_MAX_FACTOR = 2.0
#: Position variance (m²) of an entry with no fix yet.
NO_FIX_VAR = 1e4
#: ``white_fuse``: the received positions' spread (per-axis variance around the fallback average) must exceed
#: this many times the sensor's sigma_pos² before a white scatter counts as a noise attack (3 SD per axis).
WHITE_SPREAD = 9.0
#: ``white_fuse``: received positions needed before the scatter's whiteness is trusted (the lag-1 statistic
#: of the first residuals is biased towards "white" by its zero start), and the largest lag-1
#: autocorrelation that counts as white (an EWMA of white residuals scatters about 0 with SD ~0.2; a
#: deterministic attack's residuals sit near 1).
WHITE_MIN_N = 8
WHITE_LAG1 = 0.25
#: The largest lag-1 autocorrelation of the fallback average's residuals that counts as white noise for the
#: fallback (design item 7), the re-acquisition (item 6) and, once engaged, ``white_fuse`` (its hysteresis).
LAG1_WHITE = 0.5
_PARAM_NAMES = ("sigma_pos", "sigma_vel", "sigma_acc", "gate", "dv_max", "bias_gate", "sigma_bias")
#: The columns of a table written before ``sigma_bias`` existed (read with ``sigma_bias = 0``).
_PARAM_NAMES_V1 = _PARAM_NAMES[:6]


def _number(name: str, value, *, low: float = 0.0, strict: bool = True) -> float:
    ok = not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value)
    if not ok or value < low or (strict and value == low):
        raise ConfigError(f"{name} must be a finite number {'>' if strict else '>='} {low}, got {value!r}")
    return float(value)


class RobustParams:
    """The noise model of one sensing preset.

    Args:
        sigma_pos: position measurement SD per axis (m).
        sigma_vel: velocity measurement SD per axis (m/s).
        sigma_acc: SD per axis of the velocity change over one step (m/s), the process noise.
        gate: threshold on the position innovation's d² (>= the chi-square 99.9 % value).
        dv_max: largest plausible change of the measured velocity over one step (m/s);
            a larger one is treated as a missing velocity.
        bias_gate: threshold of the innovation-bias statistic (the EWMA of whitened
            innovations, scaled to chi-square 2 dof under honest white noise).
        sigma_bias: SD per axis of a constant per-track velocity bias (m/s; the sensing presets'
            ``velocity_bias``). When > 0 the filter carries the bias b in its state, x = (p, v, b),
            and reads a measured velocity as v + b (design item 13); 0 (the default) keeps x = (p, v).
    """

    def __init__(self, sigma_pos: float, sigma_vel: float, sigma_acc: float, gate: float = CHI2_2_999,
                 dv_max: float = 2.0 * V_MAX_FACTOR * V_PREF, bias_gate: float = CHI2_2_999,
                 sigma_bias: float = 0.0) -> None:
        self.sigma_pos = max(_number("sigma_pos", sigma_pos, strict=False), SIGMA_POS_FLOOR)
        self.sigma_vel = max(_number("sigma_vel", sigma_vel, strict=False), SIGMA_VEL_FLOOR)
        self.sigma_acc = _number("sigma_acc", sigma_acc)
        self.gate = _number("gate", gate)
        self.dv_max = _number("dv_max", dv_max)
        self.bias_gate = _number("bias_gate", bias_gate)
        self.sigma_bias = _number("sigma_bias", sigma_bias, strict=False)

    def as_list(self) -> list[float]:
        return [getattr(self, n) for n in _PARAM_NAMES]

    def as_dict(self) -> dict[str, float]:
        """``{column: value}`` in the table's column order."""
        return {n: getattr(self, n) for n in _PARAM_NAMES}

    @classmethod
    def from_list(cls, values) -> RobustParams:
        return cls(*[float(v) for v in values])

    def __eq__(self, other) -> bool:
        return isinstance(other, RobustParams) and self.as_list() == other.as_list()

    def __repr__(self) -> str:
        return "RobustParams(" + ", ".join(f"{n}={getattr(self, n):.6g}" for n in _PARAM_NAMES) + ")"


def _whiten(y, S):
    """``L⁻¹ y`` for ``S = L Lᵀ`` (Cholesky): the innovation ``y`` whitened by its covariance; ``|w|² = yᵀ S⁻¹ y``."""
    return torch.linalg.solve_triangular(torch.linalg.cholesky(S), y.unsqueeze(-1), upper=False).squeeze(-1)


def _position_update(x, P, y, S, where):
    """Kalman update of the state ``(x, P)`` by the position innovation ``y`` of covariance ``S``, where ``where``."""
    K = torch.linalg.solve(S, P[..., :2, :]).mT  # [.., 4, 2] = P Hᵀ S⁻¹
    x_new = x + (K @ y.unsqueeze(-1)).squeeze(-1)
    P_new = P - K @ P[..., :2, :]
    return (torch.where(where.unsqueeze(-1), x_new, x),
            torch.where(where[..., None, None], 0.5 * (P_new + P_new.mT), P))


def save_param_table(path: str | os.PathLike, table: Mapping[str, RobustParams], meta: dict | None = None) -> None:
    """Writes ``{preset: RobustParams}`` as one checkpoint (atomic; float64 tensor, exact reload)."""
    names = list(table)
    values = torch.tensor([table[n].as_list() for n in names], dtype=torch.float64)
    save_checkpoint(path, schema=ROBUST_SCHEMA, version=ROBUST_VERSION,
                    config={"presets": names, "columns": list(_PARAM_NAMES)}, state_dict={"params": values},
                    meta=meta)


def load_param_table(path: str | os.PathLike) -> dict[str, RobustParams]:
    """Reads a table written by :func:`save_param_table`; errors name the file."""
    payload = load_checkpoint(path, schema=ROBUST_SCHEMA, version=ROBUST_VERSION)
    try:
        names, values = payload["config"]["presets"], payload["state_dict"]["params"]
        columns = list(payload["config"]["columns"])
        if columns not in (list(_PARAM_NAMES), list(_PARAM_NAMES_V1)) or values.shape != (len(names), len(columns)):
            raise ValueError(f"columns {payload['config']['columns']} / shape {tuple(values.shape)}")
        return {n: RobustParams.from_list(values[i].tolist()) for i, n in enumerate(names)}
    except (KeyError, TypeError, ValueError, AttributeError) as err:
        raise ConfigError(f"checkpoint {str(path)!r} does not hold a robust-tracker table: {err}") from err


class RobustTracker(PositionDefense):
    """Gated, Huber-weighted constant-velocity Kalman tracker with re-acquisition (no oracle).

    Args:
        params: the noise model (:class:`RobustParams`); default: the ``sensing``
            entry of ``table``.
        table: ``{preset: RobustParams}`` (:func:`load_param_table`).
        sensing: the sensing preset name (or a mapping with a ``preset`` key, or a
            list: the entry with the largest ``sigma_pos`` is used, conservative).
        confirm: consecutive accepted measurements that confirm a track (k).
        reacquire: consecutive mutually consistent rejected measurements (a challenger
            chain) that replace a tentative track whose fix was contradicted.
        reacquire_window: last step index at which a re-acquisition may happen.
        radius_k, radius_cap: ``OBS_RADIUS += min(radius_k * sigma, radius_cap)``
            (m); ``radius_k=0`` leaves the radii unchanged.
        bias_alpha: EWMA rate of the innovation-bias test.
        white_fuse: when an entry's received positions scatter around the fallback average like
            white noise far wider than the sensor's (a zero-mean noise attack, which still
            carries the position), fuse every measurement with R set to that measured spread
            instead of gating it against the sensor's R (docs/robust-estimator.md, design
            item 10). Off by default, so the documented tables stay as measured.
        reconfirm: after ``confirm`` consecutive rejections the track is *lost*: it then accepts
            a measurement again only once ``reconfirm`` consecutive ones pass the gate (a
            deterministic attack that passes close to the truth for a step or two is not
            let in). 0 (the default) turns this off.
        rollback: keep dead-reckoned anchors of the estimate for this many steps (L). A confirmed
            track's received position must agree (d² <= ``gate``) with the oldest anchor, carried
            forward by the received velocities; one that does not is rejected, and a track whose
            own prediction has left that anchor rolls back to it (docs/robust-estimator.md, design
            item 12: a slow drift that passed the gate step by step). 0 (the default) turns this off.
        mix_first_fix: for a tentative track amid a wide white scatter (a noise attack), output the
            posterior mixture of "the first fix was clean" (the track) and "the first fix was one more
            attacked sample" (the fallback average of every received position), weighted by how far
            the fix lies from the positions received after it; a fix far outside their scatter (a
            consistent offset from step 1) is kept (design item 14). Off by default.
        dt, max_abs, state_prefix: see :class:`PositionDefense`.

    State (prefix ``rt``): ``x`` [n], ``P`` [n, n] (the filter; n = 4, or 6 with a velocity bias), ``hits`` /
    ``miss`` (consecutive accepted / not accepted), ``confirmed``, ``ch`` /
    ``ch_hits`` (the challenger), ``bias`` (the EWMA of whitened innovations),
    ``avg`` / ``avg_n`` / ``avg_var`` / ``avg_e`` / ``avg_c`` (the fallback average,
    its residual scale, last residual and lag-1 covariance), ``sigma`` (output SD); with the options,
    ``wm`` (white-fuse mode), ``lost`` / ``rej`` / ``rehits`` (reconfirm), ``an`` / ``an_var`` (the anchors),
    ``o_mean`` / ``o_n`` / ``o_m2`` (the positions received after the first fix: mix_first_fix).
    ``DEFENSE_ACTIVE`` marks entries whose received position was not accepted.
    """

    default_prefix = "rt"

    def __init__(self, params: RobustParams | None = None, *, table: Mapping[str, RobustParams] | None = None,
                 sensing="ideal", confirm: int = 3, reacquire: int = 6, reacquire_window: int = 20,
                 radius_k: float = 2.0, radius_cap: float = 0.3, bias_alpha: float = 0.1, white_fuse: bool = False,
                 reconfirm: int = 0, rollback: int = 0, mix_first_fix: bool = False, **kwargs) -> None:
        if not isinstance(white_fuse, bool):
            raise ConfigError(f"white_fuse must be true or false, got {white_fuse!r}")
        if not isinstance(mix_first_fix, bool):
            raise ConfigError(f"mix_first_fix must be true or false, got {mix_first_fix!r}")
        if isinstance(reconfirm, bool) or not isinstance(reconfirm, int) or not 0 <= reconfirm <= 100:
            raise ConfigError(f"reconfirm must be an int in [0, 100] (steps; 0 = off), got {reconfirm!r}")
        if isinstance(rollback, bool) or not isinstance(rollback, int) or not (rollback == 0 or 2 <= rollback <= 100):
            raise ConfigError(f"rollback must be 0 (off) or an int in [2, 100] (steps), got {rollback!r}")
        if params is None:
            params = self._pick(table, sensing)
        if not isinstance(params, RobustParams):
            raise ConfigError(f"params must be RobustParams, got {type(params).__name__}")
        self.white_fuse = white_fuse  # before the base class reads the state keys
        self.reconfirm = reconfirm
        self.rollback = rollback
        self.mix_first_fix = mix_first_fix
        self.params = params  # (its sigma_bias sets the state size)
        super().__init__(**kwargs)
        if isinstance(confirm, bool) or not isinstance(confirm, int) or not 1 <= confirm <= 100:
            raise ConfigError(f"confirm must be an int in [1, 100] (steps), got {confirm!r}")
        if isinstance(reacquire, bool) or not isinstance(reacquire, int) or not 1 <= reacquire <= 100:
            raise ConfigError(f"reacquire must be an int in [1, 100] (steps), got {reacquire!r}")
        self.confirm = confirm
        self.reacquire = reacquire
        if isinstance(reacquire_window, bool) or not isinstance(reacquire_window, int) or reacquire_window < 0:
            raise ConfigError(f"reacquire_window must be an int >= 0 (steps), got {reacquire_window!r}")
        self.reacquire_window = reacquire_window
        self.radius_k = _number("radius_k", radius_k, strict=False)
        self.radius_cap = _number("radius_cap", radius_cap, strict=False)
        self.bias_alpha = _number("bias_alpha", bias_alpha)
        if self.bias_alpha > 1:
            raise ConfigError(f"bias_alpha must be in (0, 1], got {bias_alpha!r}")
        # Extra inputs (detections, radii) and outputs (filtered velocity, inflated radius).
        self.in_keys = [*self.in_keys, keys.OBS_RADIUS, keys.OBS_DETECTED]
        self.out_keys = [*self.out_keys, keys.OBS_VEL, keys.OBS_RADIUS]

    @property
    def n_state(self) -> int:
        """Filter state size: 4, x = (p, v), or 6, x = (p, v, b) with a velocity bias (``sigma_bias > 0``)."""
        return 6 if self.params.sigma_bias > 0 else 4

    def _vel_rows(self, M):
        """``H_v M``: the rows of ``M`` [.., n, k] that a measured velocity sees (v, or v + b)."""
        return M[..., 2:4, :] if self.n_state == 4 else M[..., 2:4, :] + M[..., 4:6, :]

    def _forget_bias(self, x, P, where):
        """Where ``where``: b back to its prior N(0, sigma_bias² I), independent of (p, v + b), which are kept."""
        sb2 = self.params.sigma_bias ** 2
        T = torch.eye(6, dtype=x.dtype, device=x.device)
        T[2, 4] = T[3, 5] = 1.0
        T[4, 4] = T[5, 5] = 0.0  # (p, v, b) -> (p, v + b, 0)
        prior = torch.zeros(6, 6, dtype=x.dtype, device=x.device)
        for i in (2, 3):  # then v = (v + b) - b with b ~ N(0, sb2): var(v) += sb2, cov(v, b) = -sb2
            prior[i, i] = prior[i + 2, i + 2] = sb2
            prior[i, i + 2] = prior[i + 2, i] = -sb2
        x_new = x @ T.mT
        P_new = T @ P @ T.mT + prior
        return (torch.where(where.unsqueeze(-1), x_new, x), torch.where(where[..., None, None], P_new, P))

    @staticmethod
    def _pick(table, sensing) -> RobustParams:
        if table is None:
            raise ConfigError("RobustTracker needs params= or table= (checkpoints/robust.pt, make_defense('robust'))")
        if isinstance(sensing, (list, tuple)):
            picks = [RobustTracker._pick(table, s) for s in sensing]
            return max(picks, key=lambda p: p.sigma_pos)
        name = sensing.get("preset", "ideal") if isinstance(sensing, Mapping) else sensing
        name = "ideal" if name is None else name
        if name not in table:
            raise ConfigError(f"no fitted robust-tracker parameters for sensing {name!r}; fitted: {', '.join(table)}")
        return table[name]

    @classmethod
    def from_checkpoint(cls, path: str | os.PathLike, **kwargs) -> RobustTracker:
        """Builds the tracker from a table written by ``training/fit_robust.py``."""
        return cls(table=load_param_table(path), **kwargs)

    # ------------------------------------------------------------------ state
    def state_shapes(self):
        f, i, b = torch.float64, torch.int64, torch.bool
        n = self.n_state
        return {"x": ((n,), f), "P": ((n, n), f), "hits": ((), i), "miss": ((), i), "confirmed": ((), b),
                "ch": ((2,), f), "ch_hits": ((), i), "starts": ((), i), "jw": ((), b), "bias": ((2,), f),
                "avg": ((2,), f), "avg_n": ((), f),
                "avg_var": ((), f), "avg_e": ((2,), f), "avg_c": ((), f), "sigma": ((), f),
                **({"wm": ((), b)} if self.white_fuse else {}),
                **({"lost": ((), b), "rej": ((), i), "rehits": ((), i)} if self.reconfirm else {}),
                **({"an": ((self.rollback, 2), f), "an_var": ((self.rollback,), f)} if self.rollback else {}),
                **({"o_mean": ((2,), f), "o_n": ((), f), "o_m2": ((), f)} if self.mix_first_fix else {})}

    def _measure(self, inp: DefenseInput):
        """(z_p, p_ok, z_v, v_ok) in float64; missing / non-finite / impossible entries are not ok."""
        det = inp.get(keys.OBS_DETECTED)
        det = inp.mask if det is None else det.to(torch.bool) & inp.mask
        raw_v = inp.get(keys.OBS_VEL)
        v_lim = V_MAX_FACTOR * V_PREF
        v_ok = det & torch.isfinite(raw_v).all(-1) & (torch.linalg.vector_norm(
            torch.nan_to_num(raw_v, nan=0.0, posinf=1e30, neginf=-1e30).double(), dim=-1) <= v_lim)
        z_v = torch.where(v_ok.unsqueeze(-1), torch.nan_to_num(raw_v).double(),
                          torch.zeros_like(raw_v, dtype=torch.float64))
        return inp.pos.double(), inp.valid & det, z_v, v_ok

    def _fresh(self, z_p, z_v, v_ok):
        p = self.params
        shape = z_p.shape[:-1]
        if self.n_state == 4:
            x = torch.cat([z_p, z_v], -1)
            var = torch.tensor([p.sigma_pos ** 2] * 2 + [p.sigma_vel ** 2] * 2, dtype=torch.float64,
                               device=z_p.device)
            P = torch.diag_embed(var.expand(*shape, 4)).clone()
        else:  # v = z_v - b - noise with the bias unknown: var(v) = sigma_vel² + sigma_bias², cov(v, b) = -sigma_bias²
            x = torch.cat([z_p, z_v, torch.zeros_like(z_v)], -1)
            sb2 = p.sigma_bias ** 2
            var = torch.tensor([p.sigma_pos ** 2] * 2 + [p.sigma_vel ** 2 + sb2] * 2 + [sb2] * 2,
                               dtype=torch.float64, device=z_p.device)
            P = torch.diag_embed(var.expand(*shape, 6)).clone()
            for i in (2, 3):
                P[..., i, i + 2] = P[..., i + 2, i] = torch.where(v_ok, torch.full_like(P[..., i, i], -sb2),
                                                                  torch.zeros_like(P[..., i, i]))
        # No velocity measured: the prior speed spread of the agents (v_pref per axis).
        P[..., 2, 2] = torch.where(v_ok, P[..., 2, 2], torch.full_like(P[..., 2, 2], V_PREF ** 2))
        P[..., 3, 3] = torch.where(v_ok, P[..., 3, 3], torch.full_like(P[..., 3, 3], V_PREF ** 2))
        return x, P

    def init_state(self, inp: DefenseInput, est):
        z_p, p_ok, z_v, v_ok = self._measure(inp)
        x, P = self._fresh(z_p, z_v, v_ok)
        # Not measured at reset: no position information (the first valid measurement takes over).
        pos_diag = torch.zeros(self.n_state, self.n_state, dtype=torch.bool, device=P.device)
        pos_diag[0, 0] = pos_diag[1, 1] = True
        unseen = (~p_ok)[..., None, None] & pos_diag
        P = torch.where(unseen, torch.full_like(P, NO_FIX_VAR), P)
        shape = inp.mask.shape
        f64 = dict(dtype=torch.float64, device=z_p.device)
        i64 = dict(dtype=torch.int64, device=z_p.device)
        return {"x": x, "P": P, "hits": p_ok.to(torch.int64), "miss": (~p_ok).to(torch.int64),
                "confirmed": torch.zeros(shape, dtype=torch.bool, device=z_p.device),
                "ch": torch.zeros(*shape, 2, **f64), "ch_hits": torch.zeros(shape, **i64),
                "starts": torch.zeros(shape, **i64), "jw": torch.zeros(shape, dtype=torch.bool, device=z_p.device),
                "bias": torch.zeros(*shape, 2, **f64), "avg": z_p.clone(), "avg_n": p_ok.to(torch.float64),
                "avg_var": torch.full(shape, self.params.sigma_pos ** 2, **f64),
                "avg_e": torch.zeros(*shape, 2, **f64), "avg_c": torch.zeros(shape, **f64),
                "sigma": torch.where(p_ok, torch.full(shape, self.params.sigma_pos, **f64),
                                     torch.full(shape, math.sqrt(NO_FIX_VAR), **f64)),
                **({"wm": torch.zeros(shape, dtype=torch.bool, device=z_p.device)} if self.white_fuse else {}),
                **({"lost": torch.zeros(shape, dtype=torch.bool, device=z_p.device),
                    "rej": torch.zeros(shape, **i64), "rehits": torch.zeros(shape, **i64)} if self.reconfirm else {}),
                **({"an": x[..., None, :2].expand(*shape, self.rollback, 2).clone(),
                    "an_var": P[..., None, 0, 0].expand(*shape, self.rollback).clone()} if self.rollback else {}),
                **({"o_mean": z_p.clone(), "o_n": torch.zeros(shape, **f64), "o_m2": torch.zeros(shape, **f64)}
                   if self.mix_first_fix else {})}

    # ------------------------------------------------------------------ filter
    def step_filter(self, state: dict, z_p, p_ok, z_v, v_ok, t=None) -> tuple[torch.Tensor, dict, dict]:
        """One filter step on float64 measurements; returns ``(estimate [..,2], new state, diagnostics)``.

        ``t`` (``[..]`` int, optional) is the step index; re-acquisition needs ``t <= reacquire_window``.

        Diagnostics: ``nis`` (the position innovation's d² before gating), ``accept``, ``tested``
        (a position was measured and the prior was usable).
        """
        p, dt = self.params, self.dt
        dev = z_p.device
        x, P = state["x"], state["P"]
        # --- predict: v_t = v_{t-1} + w, p_t = p_{t-1} + dt v_t (G = [dt I; I]); a velocity bias b is constant
        ns = self.n_state
        F = torch.eye(ns, dtype=torch.float64, device=dev)
        F[0, 2] = F[1, 3] = dt
        eye = torch.eye(2, dtype=torch.float64, device=dev)
        G = torch.cat([dt * eye, eye, *([torch.zeros(2, 2, dtype=torch.float64, device=dev)] if ns == 6 else [])])
        Q = p.sigma_acc ** 2 * (G @ G.T)
        x = x @ F.T
        P = F @ P @ F.T + Q
        # Physical limit on the state's speed.
        speed = torch.linalg.vector_norm(x[..., 2:4], dim=-1, keepdim=True)
        v_cap = V_MAX_FACTOR * V_PREF
        scale = torch.clamp(v_cap / speed.clamp_min(1e-12), max=1.0)
        x = torch.cat([x[..., :2], x[..., 2:4] * scale, x[..., 4:]], -1)
        # The received velocity with the estimated bias removed (dead reckoning below uses it).
        z_v_true = z_v if ns == 4 else z_v - x[..., 4:6]
        # --- velocity update (bounded acceleration: a jump beyond dv_max + 4 SD is ignored)
        HP = self._vel_rows(P)  # H_v P: [.., 2, n]
        Pvv = P[..., 2:4, 2:4] if ns == 4 else self._vel_rows(HP.mT).mT  # H_v P H_vᵀ
        dv = z_v - self._vel_rows(x.unsqueeze(-1)).squeeze(-1)
        v_ok = v_ok & (torch.linalg.vector_norm(dv, dim=-1) <= p.dv_max + 4 * math.sqrt(2) * p.sigma_vel)
        R_v = p.sigma_vel ** 2 * torch.eye(2, dtype=torch.float64, device=dev)
        S_v = Pvv + R_v
        K_v = torch.linalg.solve(S_v, HP).mT  # [.., n, 2] = P Hᵀ S⁻¹
        x_v = x + (K_v @ dv.unsqueeze(-1)).squeeze(-1)
        P_v = P - K_v @ HP
        vu = v_ok.unsqueeze(-1)
        x = torch.where(vu, x_v, x)
        P = torch.where(vu.unsqueeze(-1), P_v, P)
        P = 0.5 * (P + P.mT)
        # --- position innovation, gate, bias test
        R_p = p.sigma_pos ** 2 * torch.eye(2, dtype=torch.float64, device=dev)
        S = P[..., :2, :2] + R_p
        y = z_p - x[..., :2]
        w = _whiten(y, S)  # whitened innovation
        nis = (w * w).sum(-1)
        a = self.bias_alpha
        w_clip = w * torch.clamp(3.0 / torch.linalg.vector_norm(w, dim=-1, keepdim=True).clamp_min(1e-12), max=1.0)
        bias = torch.where(p_ok.unsqueeze(-1), (1 - a) * state["bias"] + a * w_clip, (1 - a) * state["bias"])
        bias_stat = (bias * bias).sum(-1) * ((2 - a) / a)
        biased = bias_stat > p.bias_gate
        accept = p_ok & (nis <= p.gate) & ~biased
        white_mode = torch.zeros_like(accept)
        if self.white_fuse:
            # A track whose received positions (around the fallback average, up to t-1, at least
            # WHITE_MIN_N of them) scatter like white noise far wider than the sensor's: a zero-mean noise
            # attack. Its measurements still locate the obstacle, with the spread measured on them, so every
            # one is fused with that R (gated by it) instead of the sensor's. Deterministic attacks leave
            # correlated residuals and stay rejected.
            # Hysteresis: a track in this mode stays in it while the lag-1 autocorrelation is below LAG1_WHITE.
            lag1 = torch.where(state["wm"], torch.full_like(state["avg_var"], LAG1_WHITE),
                               torch.full_like(state["avg_var"], WHITE_LAG1))
            white_mode = ((state["avg_n"] >= WHITE_MIN_N) & (state["avg_c"] < lag1 * state["avg_var"])
                          & (state["avg_var"] > WHITE_SPREAD * p.sigma_pos ** 2))
            accept = accept & ~white_mode
        roll = contra = torch.zeros_like(accept)
        anchor_d2 = torch.zeros_like(nis)
        if self.rollback:
            # Anchors: the estimate of each of the last L steps, carried forward by the received velocity
            # (the filter's where none was received). The simulator integrates p_t = p_{t-1} + dt v_t, so an
            # honest position agrees with every anchor within its dead-reckoning spread, whatever the
            # obstacle's manoeuvres; a drift that the gate followed step by step does not agree with the
            # oldest. A confirmed track rejects such a measurement; if its own prediction has left the
            # anchor too (it followed the drift), it rolls back to the anchor, velocity from the sensor.
            use_zv = v_ok.unsqueeze(-1)
            v_dr = torch.where(use_zv, z_v_true, x[..., 2:4])
            v_var = torch.where(v_ok, torch.full_like(nis, p.sigma_vel ** 2), 0.5 * (P[..., 2, 2] + P[..., 3, 3]))
            an = state["an"] + dt * v_dr.unsqueeze(-2)
            an_var = state["an_var"] + dt ** 2 * v_var.unsqueeze(-1)
            a0, a0_var = an[..., 0, :], an_var[..., 0]
            r_meas = torch.where(white_mode, state["avg_var"], torch.full_like(nis, p.sigma_pos ** 2))
            anchor_d2 = ((z_p - a0) ** 2).sum(-1) / (a0_var + r_meas)
            contra = p_ok & state["confirmed"] & (anchor_d2 > p.gate)
            var_x = 0.5 * (P[..., 0, 0] + P[..., 1, 1])
            roll = contra & (((x[..., :2] - a0) ** 2).sum(-1) > HUBER ** 2 * (a0_var + var_x))
            accept = accept & ~contra
            x = torch.where(roll.unsqueeze(-1), torch.cat([a0, v_dr, x[..., 4:]], -1), x)
            P_roll = torch.zeros_like(P)
            P_roll[..., 0, 0] = P_roll[..., 1, 1] = a0_var
            P_roll[..., 2, 2] = P_roll[..., 3, 3] = v_var
            P_roll[..., 4:, 4:] = P[..., 4:, 4:]
            P = torch.where(roll[..., None, None], P_roll, P)
        held = torch.zeros_like(accept)
        if self.reconfirm:
            # A lost track (``confirm`` rejections in a row) takes measurements again only after
            # ``reconfirm`` consecutive ones passed the gate; a missing measurement does not break the run.
            gated = accept
            rehits = torch.where(gated, state["rehits"] + 1,
                                 torch.where(p_ok, torch.zeros_like(state["rehits"]), state["rehits"]))
            accept = gated & (~state["lost"] | (rehits >= self.reconfirm))
            held = gated & ~accept
            rej = torch.where(p_ok & ~gated, state["rej"] + 1,
                              torch.where(gated, torch.zeros_like(state["rej"]), state["rej"]))
            lost = torch.where(accept, torch.zeros_like(state["lost"]), state["lost"] | (rej >= self.confirm))
        # Huber weight: inside the gate, beyond HUBER, the measurement counts as if noisier.
        d = nis.sqrt()
        inflate = torch.clamp(d / HUBER, min=1.0)
        x, P = _position_update(x, P, y, P[..., :2, :2] + R_p * inflate[..., None, None], accept)
        fused = torch.zeros_like(accept)
        if self.white_fuse:
            S_w = P[..., :2, :2] + state["avg_var"][..., None, None] * eye
            w_w = _whiten(y, S_w)
            fused = p_ok & white_mode & ~contra & ((w_w * w_w).sum(-1) <= p.gate)
            x, P = _position_update(x, P, y, S_w, fused)
        # --- track management: confirmation, challenger, re-acquisition
        confirmed = state["confirmed"]
        hits = torch.where(accept, state["hits"] + 1,
                           torch.where(confirmed, state["hits"], torch.zeros_like(state["hits"])))
        miss = torch.where(accept, torch.zeros_like(state["miss"]), state["miss"] + 1)
        confirmed = confirmed | (hits >= self.confirm)
        if ns == 6:
            # A bias has no process noise, so what it learned from positions is kept for ever: a track that
            # accepted attacked positions (a static zero point near the truth reads as a bias equal to the
            # velocity) would dead-reckon on that bias after losing them. When a track is lost (``confirm``
            # steps in a row without an accepted position) the bias goes back to its prior; v + b, the
            # quantity the velocity sensor measures, is kept.
            forget = (miss >= self.confirm) & (state["miss"] < self.confirm)
            x, P = self._forget_bias(x, P, forget)
        reject = p_ok & ~accept & ~held  # a held measurement passed the gate: it starts no challenger
        # The challenger is its chain's first measurement, dead-reckoned (not averaged): a static point
        # (zero) or a wrong-scale copy drifts away from it linearly in the chain's length.
        ch_pred = state["ch"] + dt * x[..., 2:4]
        n_c = state["ch_hits"].to(torch.float64).clamp_min(1.0)
        var_c = 2 * p.sigma_pos ** 2 + n_c * (P[..., 2, 2].clamp_min(0) * dt ** 2 + (p.sigma_acc * dt) ** 2)
        ch_d2 = ((z_p - ch_pred) ** 2).sum(-1) / var_c
        ch_cons = reject & (state["ch_hits"] > 0) & (ch_d2 <= p.gate)
        ch = torch.where(ch_cons.unsqueeze(-1), ch_pred, torch.where(reject.unsqueeze(-1), z_p, ch_pred))
        ch_hits = torch.where(ch_cons, state["ch_hits"] + 1,
                              torch.where(reject, torch.ones_like(state["ch_hits"]),
                                          torch.where(accept, torch.zeros_like(state["ch_hits"]), state["ch_hits"])))
        # Chains started since the main track's last accepted measurement. A chain that starts right
        # after the track's fix (starts == 1) is the ambiguous case "clean fix, then a consistent offset"
        # (a ghost from step 1): the earlier fix wins. Only a chain that follows contradicted junk
        # (starts >= 2: the fix was already followed by inconsistent measurements) re-acquires.
        new_chain = reject & ~ch_cons
        starts = torch.where(accept, torch.zeros_like(state["starts"]), state["starts"] + new_chain.to(torch.int64))
        # Whether the measurements before the current chain looked like white noise (latched at its start).
        junk_white = torch.where(new_chain, state["avg_c"] < LAG1_WHITE * state["avg_var"], state["jw"] & ~accept)
        # --- fallback average of the dead-reckoned received positions (white-noise attacks from step 0)
        avg = state["avg"] + dt * x[..., 2:4]
        n = state["avg_n"] + p_ok.to(torch.float64)
        e = z_p - avg
        upd = p_ok.unsqueeze(-1)
        avg = torch.where(upd, avg + e / n.clamp_min(1.0).unsqueeze(-1), avg)
        e2 = 0.5 * (e * e).sum(-1)
        b = 0.2
        avg_var = torch.where(p_ok, (1 - b) * state["avg_var"] + b * e2, state["avg_var"])
        avg_c = torch.where(p_ok, (1 - b) * state["avg_c"] + b * 0.5 * (e * state["avg_e"]).sum(-1), state["avg_c"])
        avg_e = torch.where(upd, e, state["avg_e"])
        white = avg_c < LAG1_WHITE * avg_var
        sd_avg = (avg_var / n.clamp_min(1.0)).clamp_min(0).sqrt()
        # Re-acquire only when the measurements before the chain looked like white noise around the
        # challenger (a burst of noise from step 0 that has ended): a deterministic attack (zero,
        # percentage, an offset on an obstacle that stops) leaves correlated residuals and keeps the fix.
        ch_gap = ((avg - ch) ** 2).sum(-1) / (sd_avg ** 2 + var_c).clamp_min(1e-300)
        swap = ~confirmed & (ch_hits >= self.reacquire) & (starts >= 2) & junk_white & (ch_gap <= p.gate)
        if t is not None:  # re-acquisition only early in the episode (a later static obstacle under a
            swap = swap & (t <= self.reacquire_window)  # zero attack would form a consistent chain)
        P_new = torch.zeros_like(P)  # a fresh position fix, the track's velocity (and bias) block kept
        P_new[..., 0, 0] = P_new[..., 1, 1] = p.sigma_pos ** 2
        P_new[..., 2:, 2:] = P[..., 2:, 2:]
        x = torch.where(swap.unsqueeze(-1), torch.cat([z_p, x[..., 2:]], -1), x)
        P = torch.where(swap[..., None, None], P_new, P)
        hits = torch.where(swap, ch_hits, hits)
        miss = torch.where(swap, torch.zeros_like(miss), miss)
        confirmed = confirmed | swap
        ch_hits = torch.where(swap, torch.zeros_like(ch_hits), ch_hits)
        starts = torch.where(swap, torch.zeros_like(starts), starts)
        bias = torch.where(swap.unsqueeze(-1), torch.zeros_like(bias), bias)
        avg = torch.where(swap.unsqueeze(-1), x[..., :2], avg)
        n = torch.where(swap, torch.ones_like(n), n)
        sd_track = (0.5 * (P[..., 0, 0] + P[..., 1, 1])).clamp_min(0).sqrt()
        sd_avg = (avg_var / n.clamp_min(1.0)).clamp_min(0).sqrt()
        # The average replaces a tentative track only when it contradicts it statistically (a corrupted
        # fix amid white noise); under white noise from step 1 the clean fix agrees with the average.
        gap = ((avg - x[..., :2]) ** 2).sum(-1) / (sd_avg ** 2 + sd_track ** 2).clamp_min(1e-300)
        use_avg = (~confirmed & (miss >= self.confirm) & white & (n >= self.confirm) & (starts >= 2)
                   & (gap > p.gate))
        # --- output and its SD (per axis)
        est = torch.where(use_avg.unsqueeze(-1), avg, x[..., :2])
        sigma = torch.where(use_avg, torch.maximum(sd_avg, sd_track), sd_track)
        if self.mix_first_fix:
            # The received positions after the first fix, dead-reckoned to now (Welford: mean m, spread s² per
            # axis, count k); a re-acquisition starts them again. Two hypotheses for a tentative track amid a
            # white scatter far wider than the sensor's: H1, its first fix was clean (the track); H0, the first
            # fix was one more attacked sample (the average of all received positions). d = fix - m is
            # N(0, s²/k) under H1 and N(0, s²(1 + 1/k)) under H0 (plus the track's and the sensor's variance);
            # equal prior odds. A fix far outside the scatter fits neither: it was followed by a consistent
            # offset (a deterministic attack from step 1), and the fix stays.
            o_mean = state["o_mean"] + dt * x[..., 2:4]
            o_upd = p_ok & (state["avg_n"] >= 1)
            o_n = state["o_n"] + o_upd.to(torch.float64)
            o_e = z_p - o_mean
            o_mean = torch.where(o_upd.unsqueeze(-1), o_mean + o_e / o_n.clamp_min(1.0).unsqueeze(-1), o_mean)
            o_m2 = torch.where(o_upd, state["o_m2"] + 0.5 * (o_e * (z_p - o_mean)).sum(-1), state["o_m2"])
            o_mean = torch.where(swap.unsqueeze(-1), x[..., :2], o_mean)
            o_n = torch.where(swap, torch.zeros_like(o_n), o_n)
            o_m2 = torch.where(swap, torch.zeros_like(o_m2), o_m2)
            k = o_n.clamp_min(2.0)
            s2 = o_m2 / (k - 1)
            base = sd_track ** 2 + p.sigma_pos ** 2
            v1 = s2 / k + base
            v0 = s2 * (1 + 1 / k) + base
            d2 = ((x[..., :2] - o_mean) ** 2).sum(-1)
            log_lr = torch.log(v1 / v0) + 0.5 * d2 * (1.0 / v1 - 1.0 / v0)  # log p(d | H0) / p(d | H1), 2 axes
            w0 = torch.sigmoid(log_lr)
            mixing = (~confirmed & ~use_avg & white & (o_n >= self.confirm)
                      & (s2 > WHITE_SPREAD * p.sigma_pos ** 2) & (d2 <= p.gate * v0))
            d2 = ((x[..., :2] - avg) ** 2).sum(-1)  # the spread between the two hypotheses' estimates
            w = w0.unsqueeze(-1)
            est = torch.where(mixing.unsqueeze(-1), (1 - w) * x[..., :2] + w * avg, est)
            var_mix = ((1 - w0) * sd_track ** 2 + w0 * sd_avg ** 2 + w0 * (1 - w0) * 0.5 * d2)
            sigma = torch.where(mixing, var_mix.clamp_min(0).sqrt(), sigma)
        if self.rollback:
            # The newest anchor is this step's track; after a roll-back or a re-acquisition the younger
            # anchors are stale (they followed what was just rejected), and anchors without a fix take the first.
            cur, cur_var = x[..., None, :2], sd_track.square().unsqueeze(-1)
            an = torch.cat([an[..., 1:, :], cur], -2)
            an_var = torch.cat([an_var[..., 1:], cur_var], -1)
            stale = (roll | swap).unsqueeze(-1) | (an_var >= 0.5 * NO_FIX_VAR)
            an = torch.where(stale.unsqueeze(-1), cur, an)
            an_var = torch.where(stale, cur_var, an_var)
        new = {"x": x, "P": P, "hits": hits, "miss": miss, "confirmed": confirmed, "ch": ch, "ch_hits": ch_hits,
               "starts": starts, "jw": junk_white & ~swap,
               "bias": bias, "avg": avg, "avg_n": n, "avg_var": avg_var, "avg_e": avg_e, "avg_c": avg_c,
               "sigma": sigma}
        if self.white_fuse:
            new["wm"] = white_mode
        if self.reconfirm:
            new.update(lost=lost & ~swap, rej=rej, rehits=rehits)
        if self.rollback:
            new.update(an=an, an_var=an_var)
        if self.mix_first_fix:
            new.update(o_mean=o_mean, o_n=o_n, o_m2=o_m2)
        return est, new, {"nis": nis, "accept": accept, "tested": p_ok, "swap": swap, "use_avg": use_avg,
                          "bias_stat": bias_stat, "fused": fused, "contra": contra, "roll": roll,
                          "anchor_d2": anchor_d2}

    def advance_state(self, inp: DefenseInput, state):
        z_p, p_ok, z_v, v_ok = self._measure(inp)
        sub = {k: state[k] for k in self.state_shapes()}
        est, new, diag = self.step_filter(sub, z_p, p_ok, z_v, v_ok, inp.t)
        # Padding rows keep their state; a non-finite state (cannot arise from finite inputs) restarts.
        keep = inp.mask
        bad = ~(torch.isfinite(new["x"]).all(-1) & torch.isfinite(new["P"]).flatten(-2).all(-1)
                & torch.isfinite(new["sigma"]) & torch.isfinite(est).all(-1))
        if bad.any():
            fallback = self.init_state(inp, inp.pos)
            fallback["x"][..., :2] = (state["prev_est"] + self.dt * state["prev_vel"]).double()
            for k in new:
                m = bad.reshape(*bad.shape, *([1] * (new[k].dim() - bad.dim())))
                new[k] = torch.where(m, fallback[k], new[k])
            est = torch.where(bad.unsqueeze(-1), new["x"][..., :2], est)
        for k in new:
            m = keep.reshape(*keep.shape, *([1] * (new[k].dim() - keep.dim())))
            new[k] = torch.where(m, new[k], state[k])
        active = inp.mask & ~diag["accept"]
        return est.to(inp.pos.dtype), active, new

    # ------------------------------------------------------------------ outputs
    def _defend(self, td: TensorDictBase, state):
        td = super()._defend(td, state)
        mask = td.get(keys.OBS_MASK).to(torch.bool)
        x = td.get(self.state_key("x"))
        sigma = td.get(self.state_key("sigma"))
        vel = td.get(keys.OBS_VEL)
        td.set(keys.OBS_VEL, torch.where(mask.unsqueeze(-1), x[..., 2:4].to(vel.dtype), vel))
        radius = td.get(keys.OBS_RADIUS, None)
        if radius is not None:
            extra = torch.clamp(self.radius_k * sigma, max=self.radius_cap).to(radius.dtype)
            td.set(keys.OBS_RADIUS, torch.where(mask, radius + extra, radius))
        return td

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        observation_spec = super().transform_observation_spec(observation_spec)
        return observation_spec

    def __repr__(self) -> str:
        return (f"RobustTracker({self.params!r}, confirm={self.confirm}, radius_k={self.radius_k}, "
                f"radius_cap={self.radius_cap}" + (", white_fuse=True" if self.white_fuse else "")
                + (f", reconfirm={self.reconfirm}" if self.reconfirm else "")
                + (f", rollback={self.rollback}" if self.rollback else "")
                + (", mix_first_fix=True)" if self.mix_first_fix else ")"))
