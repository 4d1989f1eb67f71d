"""The DAE fit (stage 1 of Algorithm 1) on clean ORCA data [Sec. V, Sec. VII-A].

Loss L_rec + 8 L_pos with per-sample Euclidean norms (Eq. 5-7), Adam lr 0.01,
batch 128, 500 updates ("episodes"), one training attack per update drawn
uniformly from Biased(1) / Percentage(2) / ZeroReplacement, every training
sample attacked; several seeds, the best on the clean validation L_pos is kept.
Run it with ``daecrit train recipes/dae.yaml`` (:mod:`.fit_stage`).
"""
from __future__ import annotations

import time
from dataclasses import asdict, dataclass

import torch

from ..attacks import Biased, Percentage, ZeroReplacement
from ..defenses.dae import DAE, dae_loss
from .fit_common import seeded_init
from .orca_data import OrcaData

__all__ = ["DAEFitConfig", "TRAINING_ATTACKS", "corrupt", "fit_dae"]

#: The three training corruptions of §VII-A, in draw order.
TRAINING_ATTACKS = ("biased1", "percentage2", "zero")
_ATTACKS = {"biased1": Biased(1.0), "percentage2": Percentage(2.0), "zero": ZeroReplacement()}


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


def _dae_val(model: DAE, val: OrcaData, seed: int = 12345) -> dict:
    """Clean and per-attack validation L_pos (mean ||p̂ - p||, m) with the true previous state."""
    z = val.z
    out = {}
    with torch.no_grad():
        out["clean"] = float(dae_loss(z, model(z))[2])
        g = torch.Generator().manual_seed(seed)
        for name in TRAINING_ATTACKS:
            zt = torch.cat([z[:, :4], corrupt(z[:, 4:6], name, g)], -1)
            out[name] = float(dae_loss(z, model(zt))[2])
    return out


def fit_dae(train: OrcaData, val: OrcaData, cfg: DAEFitConfig = DAEFitConfig(), logger=None) -> tuple[DAE, dict]:
    """Fits ``cfg.seeds`` DAEs and returns the best on clean validation L_pos, with a report.

    Args:
        train, val: clean ORCA data (disjoint episode streams).
        cfg: :class:`DAEFitConfig`.
        logger: optional torchrl logger (``log_scalar(name, value, step)``).

    Returns:
        (model, report) where report holds per-seed losses and validation numbers.
    """
    z_train = train.z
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
            idx = torch.randint(len(train), (cfg.batch_size,), generator=g)
            z = z_train[idx]
            attack = TRAINING_ATTACKS[int(torch.randint(len(TRAINING_ATTACKS), (1,), generator=g))]
            z_tilde = torch.cat([z[:, :4], corrupt(z[:, 4:6], attack, g)], -1)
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
        val_err = _dae_val(model, val)
        runs.append({"seed": s, "val_l_pos": val_err, "seconds": time.perf_counter() - t0, "log": log})
        if logger is not None:
            logger.log_scalar("dae/val_clean_l_pos", val_err["clean"], step=s)
        if val_err["clean"] < best_val:
            best, best_val = model, val_err["clean"]
    report = {"config": asdict(cfg), "best_seed": min(runs, key=lambda r: r["val_l_pos"]["clean"])["seed"],
              "best_val_l_pos": best_val, "runs": runs}
    return best, report
