"""The DAE fit (stage 1 of Algorithm 1) on ORCA data [Sec. V, Sec. VII-A].

Loss L_rec + 8 L_pos with per-sample Euclidean norms (Eq. 5-7), Adam lr 0.01,
batch 128, 500 updates ("episodes"), one training attack per update drawn
uniformly from Biased(1) / Percentage(2) / ZeroReplacement, every training
sample attacked; several seeds, the best on the clean validation L_pos is kept.
Run it with ``daecrit train recipes/dae.yaml`` (:mod:`.fit_stage`).

Input z~ = (p_{t-1}, v_{t-1}, p~_t) and target z = the true (p_{t-1}, v_{t-1}, p_t).
p~_t is the *received* p_t with the training attack applied on top: the truth
for exact data (``sensing: ideal``, the paper), the sensed position under a
sensing preset (docs/sensing-defenses.md). The history is ``DAEFitConfig.history``:

* ``"oracle"`` (default, the paper's setting): the true p_{t-1}, v_{t-1}; the
  defense then runs with ``history="oracle"``;
* ``"sensed"``: the received p_{t-1}, v_{t-1}; matches the defense's
  ``history="received"`` (the previous received position and velocity).

Samples whose needed received values are missing (dropped, out of range) are
left out of the fit and of the validation numbers.
"""
from __future__ import annotations

import time
from dataclasses import asdict, dataclass

import torch

from ..attacks import Biased, Percentage, ZeroReplacement
from ..defenses.dae import DAE, dae_loss
from ..errors import ConfigError
from .fit_common import seeded_init
from .orca_data import OrcaData

__all__ = ["DAEFitConfig", "DAE_FIT_HISTORIES", "TRAINING_ATTACKS", "corrupt", "dae_fit_inputs", "fit_dae"]

#: The three training corruptions of §VII-A, in draw order.
TRAINING_ATTACKS = ("biased1", "percentage2", "zero")
_ATTACKS = {"biased1": Biased(1.0), "percentage2": Percentage(2.0), "zero": ZeroReplacement()}
#: The fit's history modes (module docstring) and the DAEDefense history each one matches.
DAE_FIT_HISTORIES = {"oracle": "oracle", "sensed": "received"}


def corrupt(p: torch.Tensor, attack: str, generator: torch.Generator) -> torch.Tensor:
    """Applies training attack ``attack`` to positions ``[M, 2]`` (world frame)."""
    if attack not in _ATTACKS:
        raise ValueError(f"unknown training attack {attack!r}; valid: {TRAINING_ATTACKS}")
    return _ATTACKS[attack].apply_tensors(p, generator=generator)[0]


@dataclass
class DAEFitConfig:
    """Hyper-parameters of the DAE fit (paper values as defaults)."""

    updates: int = 500
    batch_size: int = 128
    lr: float = 0.01
    lam: float = 8.0
    seeds: int = 5
    first_seed: int = 0
    activation: str = "leaky_relu"
    standardise: bool = True
    log_every: int = 10
    history: str = "oracle"  # "oracle" (true p_{t-1}, v_{t-1}) | "sensed" (received ones)

    def __post_init__(self):
        _check_history(self.history)


def _check_history(history: str) -> None:
    if history not in DAE_FIT_HISTORIES:
        raise ConfigError(f"DAE fit history={history!r} is not allowed; valid: {', '.join(DAE_FIT_HISTORIES)}")


def dae_fit_inputs(data: OrcaData, history: str = "oracle") -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``(z [M', 6] true targets, history [M', 4] inputs, received p_t [M', 2])`` of the usable samples.

    ``history="oracle"`` takes the true (p_{t-1}, v_{t-1}), ``"sensed"`` the received ones.
    Samples with a missing received value that the inputs need are dropped
    (:meth:`OrcaData.sensed_ok`); for exact data nothing is dropped and the
    inputs are the truth.
    """
    _check_history(history)
    need = ("p",) if history == "oracle" else ("p_prev", "v_prev", "p")
    ok = data.sensed_ok(*need)
    z = data.z[ok]
    r_prev, r_vel, r_p = data.received
    hist = z[:, :4] if history == "oracle" else torch.cat([r_prev, r_vel], -1)[ok]
    return z, hist, r_p[ok]


def _dae_val(model: DAE, val: OrcaData, seed: int = 12345, history: str = "oracle") -> dict:
    """Clean and per-attack validation L_pos (mean ||p̂ - p||, m, against the true p_t).

    "clean": the received p_t without an attack (the truth for exact data); the
    history as in the fit (:func:`dae_fit_inputs`).
    """
    z, hist, p_recv = dae_fit_inputs(val, history)
    out = {}
    with torch.no_grad():
        out["clean"] = float(dae_loss(z, model(torch.cat([hist, p_recv], -1)))[2])
        g = torch.Generator().manual_seed(seed)
        for name in TRAINING_ATTACKS:
            zt = torch.cat([hist, corrupt(p_recv, name, g)], -1)
            out[name] = float(dae_loss(z, model(zt))[2])
    return out


def fit_dae(train: OrcaData, val: OrcaData, cfg: DAEFitConfig = DAEFitConfig(), logger=None) -> tuple[DAE, dict]:
    """Fits ``cfg.seeds`` DAEs and returns the best on clean validation L_pos, with a report.

    Args:
        train, val: ORCA data (disjoint episode streams); with a sensing preset
            the inputs are the received values (module docstring).
        cfg: :class:`DAEFitConfig`.
        logger: optional torchrl logger (``log_scalar(name, value, step)``).

    Returns:
        (model, report) where report holds per-seed losses and validation numbers.
    """
    z_train, hist_train, p_recv_train = dae_fit_inputs(train, cfg.history)
    runs, best, best_val = [], None, float("inf")
    for s in range(cfg.first_seed, cfg.first_seed + cfg.seeds):
        t0 = time.perf_counter()
        model = seeded_init(lambda: DAE(cfg.activation, cfg.standardise), s)
        if cfg.standardise:
            model.set_standardisation(z_train)
        g = torch.Generator().manual_seed(10_000 + s)
        opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
        log = []
        for u in range(cfg.updates):
            idx = torch.randint(len(z_train), (cfg.batch_size,), generator=g)
            z = z_train[idx]
            attack = TRAINING_ATTACKS[int(torch.randint(len(TRAINING_ATTACKS), (1,), generator=g))]
            z_tilde = torch.cat([hist_train[idx], corrupt(p_recv_train[idx], attack, g)], -1)
            loss, l_rec, l_pos = dae_loss(z, model(z_tilde), cfg.lam)
            opt.zero_grad()
            loss.backward()
            opt.step()
            if u % cfg.log_every == 0 or u == cfg.updates - 1:
                log.append({"update": u, "attack": attack, "loss": loss.item(), "l_rec": l_rec.item(),
                            "l_pos": l_pos.item()})
                if logger is not None:
                    for k in ("loss", "l_rec", "l_pos"):
                        logger.log_scalar(f"dae/seed{s}/{k}", log[-1][k], step=u)
        model.eval()
        val_err = _dae_val(model, val, history=cfg.history)
        runs.append({"seed": s, "val_l_pos": val_err, "seconds": time.perf_counter() - t0, "log": log})
        if logger is not None:
            logger.log_scalar("dae/val_clean_l_pos", val_err["clean"], step=s)
        if val_err["clean"] < best_val:
            best, best_val = model, val_err["clean"]
    report = {"config": asdict(cfg), "samples": {"train": len(z_train), "train_dropped": len(train) - len(z_train)},
              "defense_history": DAE_FIT_HISTORIES[cfg.history], "best_seed": min(runs, key=lambda r: r["val_l_pos"]["clean"])["seed"],
              "best_val_l_pos": best_val, "runs": runs}
    return best, report
