"""Noise-model identification of the robust tracker (``--defense robust``) per sensing preset.

From clean ORCA obstacle trajectories (``training/orca_data.py``; training seed
``data_seed``, validation ``data_seed + 1``, never the test cases) and each
preset's measurement statistics (docs/sensing.md):

* ``sigma_acc``: RMS per axis of the velocity change over one step, v_t − v_{t−1},
  on the training trajectories (the filter's process noise);
* ``dv_max``: 1.5 × the largest such change (a larger jump of a measured velocity
  is physically implausible and is ignored);
* ``sigma_pos`` = the preset's position SD; ``sigma_vel`` = sqrt(velocity SD² +
  per-episode velocity-bias SD²) (the bias is slow; treating it as white noise of
  that size keeps the filter's velocity trust honest); with ``velocity_bias_state``
  instead ``sigma_vel`` = the velocity SD and ``sigma_bias`` = the bias SD, and the
  tracker carries the bias in its state (a consistent filter: design item 13);
* ``gate``: the validation trajectories are sensed with the preset's noise,
  dropout and velocity bias (a seeded numpy stream), the tracker runs on them
  unattacked, and the gate is ``max(chi2_2(99.9 %), q_{99.9 %}(NIS))`` of its
  position innovations (NIS = normalised innovation squared), and ``bias_gate`` the same
  rule on the innovation-bias statistic (a persistent honest velocity bias, radar, moves it). The report gives
  the mean NIS (2 for a consistent filter) and the honest rejection rate.

Latency and range are left out of the simulation: a delayed measurement is
delayed in position and velocity alike (self-consistent), and the range cut is
a missing detection like dropout.

Run it with ``daecrit train recipes/robust.yaml`` (``stage: dae``, ``model: robust``).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np
import torch
from tensordict import TensorDict

from .. import keys as K
from ..defenses.robust import CHI2_2_999, RobustParams, RobustTracker
from ..sensing.presets import PRESETS, sensing_params
from .orca_data import OrcaData

__all__ = ["RobustFitConfig", "RobustTable", "fit_robust", "velocity_changes"]


@dataclass
class RobustFitConfig:
    """Fit choices: the presets to fit, the gate quantile, the simulation seed."""

    presets: list = field(default_factory=lambda: list(PRESETS))
    gate_quantile: float = 0.999
    dv_safety: float = 1.5
    noise_seed: int = 0
    velocity_bias_state: bool = False


class RobustTable(dict):
    """``{preset: RobustParams}`` with the checkpoint ``save`` the fit stage calls."""

    def save(self, path, meta: dict | None = None) -> None:
        from ..defenses.robust import save_param_table

        save_param_table(path, self, meta=meta)


def velocity_changes(data: OrcaData) -> np.ndarray:
    """``[M, 2]`` float64: v_t − v_{t−1} over every trajectory step."""
    out = [np.diff(tr[:, 2:4].double().numpy(), axis=0) for tr in data.trajectories if tr.shape[0] >= 2]
    if not out:
        raise ValueError("the ORCA data holds no trajectory with >= 2 states; collect more samples")
    return np.concatenate(out)


def _padded(data: OrcaData) -> tuple[torch.Tensor, torch.Tensor]:
    trs = [tr for tr in data.trajectories if tr.shape[0] >= 2]
    T = max(tr.shape[0] for tr in trs)
    z = torch.full((len(trs), T, 4), float("nan"), dtype=torch.float32)
    ok = torch.zeros(len(trs), T, dtype=torch.bool)
    for i, tr in enumerate(trs):
        z[i, : tr.shape[0]] = tr
        ok[i, : tr.shape[0]] = True
    return z, ok


def _sense(z: torch.Tensor, ok: torch.Tensor, preset: str, rng: np.random.Generator):
    """The preset's noise, per-trajectory velocity bias and dropout on padded clean trajectories."""
    p = sensing_params(preset)
    M, T, _ = z.shape
    pos = z[..., :2].double() + p["sigma_pos"] * torch.from_numpy(rng.standard_normal((M, T, 2)))
    bias = p["velocity_bias"] * torch.from_numpy(rng.standard_normal((M, 1, 2)))
    vel = z[..., 2:].double() + bias + p["sigma_vel"] * torch.from_numpy(rng.standard_normal((M, T, 2)))
    det = ok & torch.from_numpy(rng.random((M, T)) >= p["dropout"])
    det[:, 0] = ok[:, 0]  # the reset observation is measured (the track starts from it)
    nan = torch.full_like(pos, float("nan"))
    return (torch.where(det.unsqueeze(-1), pos, nan).float(), torch.where(det.unsqueeze(-1), vel, nan).float(),
            det)


def run_unattacked(tracker: RobustTracker, pos, vel, det, ok) -> dict:
    """Runs ``tracker`` over sensed trajectories ``[M, T, 2]``; NIS of the tested steps t >= 1 and the errors."""
    M, T, _ = pos.shape

    def td(t):
        return TensorDict({K.OBS_POS: pos[:, t : t + 1], K.OBS_VEL: vel[:, t : t + 1],
                           K.OBS_MASK: ok[:, t : t + 1], K.OBS_DETECTED: det[:, t : t + 1],
                           K.OBS_RADIUS: torch.full((M, 1), 0.3), K.STEP_COUNT: torch.full((M, 1), t)}, [M])

    inp = tracker._input(td(0))
    state = tracker.init_state(inp, inp.pos)
    nis, accepted, tested, bias = [], [], [], []
    for t in range(1, T):
        inp = tracker._input(td(t))
        _, state, diag = tracker.step_filter(state, *tracker._measure(inp))
        nis.append(diag["nis"][:, 0])
        bias.append(diag["bias_stat"][:, 0])
        tested.append(diag["tested"][:, 0])
        accepted.append(diag["accept"][:, 0])
    nis, tested, accepted = torch.stack(nis, 1), torch.stack(tested, 1), torch.stack(accepted, 1)
    return {"nis": nis[tested].numpy(), "bias": torch.stack(bias, 1)[tested].numpy(),
            "rejected": float((tested & ~accepted).sum() / tested.sum())}


def fit_robust(train: OrcaData, val: OrcaData, cfg: RobustFitConfig = RobustFitConfig()) -> tuple[RobustTable, dict]:
    """Fits the table ``{preset: RobustParams}``; returns it and the report."""
    dv = velocity_changes(train)
    sigma_acc = float(np.sqrt((dv ** 2).mean()))
    dv_max = cfg.dv_safety * float(np.linalg.norm(dv, axis=1).max())
    z, ok = _padded(val)
    rng = np.random.default_rng(cfg.noise_seed)
    table, per_preset = RobustTable(), {}
    for preset in cfg.presets:
        p = sensing_params(preset)
        if cfg.velocity_bias_state:
            sigma_vel, sigma_bias = float(p["sigma_vel"]), float(p["velocity_bias"])
        else:
            sigma_vel, sigma_bias = float(np.hypot(p["sigma_vel"], p["velocity_bias"])), 0.0
        probe = RobustParams(p["sigma_pos"], sigma_vel, sigma_acc, gate=CHI2_2_999, dv_max=dv_max,
                             sigma_bias=sigma_bias)
        pos, vel, det = _sense(z, ok, preset, rng)
        stats = run_unattacked(RobustTracker(probe), pos, vel, det, ok)
        gate = max(CHI2_2_999, float(np.quantile(stats["nis"], cfg.gate_quantile)))
        bias_gate = max(CHI2_2_999, float(np.quantile(stats["bias"], cfg.gate_quantile)))
        table[preset] = RobustParams(p["sigma_pos"], sigma_vel, sigma_acc, gate=gate, dv_max=dv_max,
                                     bias_gate=bias_gate, sigma_bias=sigma_bias)
        after = run_unattacked(RobustTracker(table[preset]), pos, vel, det, ok)
        per_preset[preset] = {**table[preset].as_dict(),
                              "val_nis_mean": float(stats["nis"].mean()),
                              "val_nis_p999": float(np.quantile(stats["nis"], 0.999)),
                              "val_rejected_at_chi2": stats["rejected"], "val_rejected_at_gate": after["rejected"],
                              "val_innovations": int(len(stats["nis"]))}
    summary = {"sigma_acc": sigma_acc, "dv_max": dv_max,
               "gate": {k: v["gate"] for k, v in per_preset.items()},
               "bias_gate": {k: v["bias_gate"] for k, v in per_preset.items()},
               "val_rejected": {k: round(v["val_rejected_at_gate"], 5) for k, v in per_preset.items()},
               "val_nis_mean": {k: round(v["val_nis_mean"], 4) for k, v in per_preset.items()}}
    report = {"config": asdict(cfg), "summary": summary, "presets": per_preset,
              "train_velocity_changes": int(len(dv))}
    return table, report
