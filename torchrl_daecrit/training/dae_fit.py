"""Fitting the learned defenses on clean ORCA data: the DAE stage of Algorithm 1, SSR and PID-Piper.

DAE [§V, §VII-A]: loss L_rec + 8 L_pos with per-sample Euclidean norms (Eq. 5-7),
Adam lr 0.01, batch 128, 500 updates ("episodes"), one training attack per
update drawn uniformly from Biased(1) / Percentage(2) / ZeroReplacement, every
training sample attacked; several seeds, the best on the clean validation L_pos
is kept. SSR: least squares (numpy). PID-Piper: the LSTM predictor by MSE,
several seeds, best on validation; its CUSUM drift b = the 99th percentile of
the clean validation residual at t >= 2 (t = 1 is a start-up transient: the
obstacles start from rest, v_0 = 0).

Command line (writes the checkpoint and a ``.json`` sidecar next to it); a YAML
recipe with ``stage: dae`` and the keys of :data:`FIT_DEFAULTS` runs the same
way (``--recipe R.yaml key=value ...``, or ``daecrit train R.yaml``)::

    python -m torchrl_daecrit.training.dae_fit --model dae --out checkpoints/dae.pt --seeds 5
    python -m torchrl_daecrit.training.dae_fit --model ssr --out checkpoints/ssr.pt
    python -m torchrl_daecrit.training.dae_fit --model pid_piper --out checkpoints/pid_piper.pt --seeds 3
"""
from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import torch
import yaml
from torchrl.record.loggers import TensorboardLogger

from torchrl_daecrit.attacks import Biased, Percentage, ZeroReplacement
from torchrl_daecrit.defenses.checkpoint import write_json_atomic
from torchrl_daecrit.provenance import git_commit
from torchrl_daecrit.defenses.dae import DAE, dae_loss
from torchrl_daecrit.defenses.pid_piper import PIDPiperLSTM
from torchrl_daecrit.defenses.ssr import SSRModel
from torchrl_daecrit.training.orca_data import OrcaData, collect_orca_data

__all__ = ["DAEFitConfig", "FIT_DEFAULTS", "PIDPiperFitConfig", "TRAINING_ATTACKS", "corrupt", "fit_dae",
           "fit_pid_piper", "fit_ssr", "main", "pid_piper_windows", "resolve_fit_config"]

#: The three training corruptions of §VII-A, in draw order.
TRAINING_ATTACKS = ("biased1", "percentage2", "zero")
_ATTACKS = {"biased1": Biased(1.0), "percentage2": Percentage(2.0), "zero": ZeroReplacement()}


def corrupt(p: torch.Tensor, attack: str, generator: torch.Generator) -> torch.Tensor:
    """Applies training attack ``attack`` to positions ``[M, 2]`` (world frame)."""
    if attack not in _ATTACKS:
        raise ValueError(f"unknown training attack {attack!r}; valid: {TRAINING_ATTACKS}")
    return _ATTACKS[attack].apply_tensors(p, generator=generator)[0]


def _seeded_init(module_factory, seed: int):
    """Builds a module with weights drawn from ``seed`` without touching the global RNG state."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return module_factory()


# ----------------------------------------------------------------------------- DAE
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
        model = _seeded_init(lambda: DAE(cfg.activation, cfg.standardise), s)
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


# ----------------------------------------------------------------------------- SSR
def fit_ssr(train: OrcaData, val: OrcaData) -> tuple[SSRModel, dict]:
    """Least-squares identification of p_t = A p_{t-1} + B v_{t-1} + c; residual stats on train and val."""
    model, train_stats = SSRModel.fit(train.p_prev, train.v_prev, train.p)
    with torch.no_grad():
        res = torch.linalg.vector_norm(model.predict(val.p_prev.double(), val.v_prev.double()) - val.p.double(), dim=-1)
    val_stats = {"residual_mean": float(res.mean()), "residual_p99": float(torch.quantile(res, 0.99)),
                 "residual_max": float(res.max()), "samples": len(val)}
    return model, {"train": train_stats, "val": val_stats, "A": model.A.tolist(), "B": model.B.tolist(),
                   "c": model.c.tolist()}


# ----------------------------------------------------------------------------- PID-Piper
@dataclass
class PIDPiperFitConfig:
    """Hyper-parameters of the PID-Piper predictor fit (our choices; the paper gives hidden 5 only)."""

    hidden: int = 5
    history: int = 10
    updates: int = 2000
    batch_size: int = 256
    lr: float = 0.01
    seeds: int = 3
    first_seed: int = 0
    log_every: int = 50


def pid_piper_windows(data: OrcaData, history: int = 10) -> tuple[torch.Tensor, ...]:
    """(hist_pos ``[M, H, 2]``, hist_vel ``[M, H, 2]``, target p_t ``[M, 2]``, t ``[M]``) for t >= 1.

    Steps before t = 0 repeat the first state, as the defense's reset does.
    """
    hp, hv, tgt, ts = [], [], [], []
    offs = torch.arange(-history, 0)
    for tr in data.trajectories:
        T = tr.shape[0]
        if T < 2:
            continue
        t = torch.arange(1, T)
        idx = (t.unsqueeze(1) + offs).clamp_min(0)  # [T-1, H]
        hp.append(tr[idx, 0:2])
        hv.append(tr[idx, 2:4])
        tgt.append(tr[1:, 0:2])
        ts.append(t)
    return torch.cat(hp), torch.cat(hv), torch.cat(tgt), torch.cat(ts)


def fit_pid_piper(train: OrcaData, val: OrcaData, cfg: PIDPiperFitConfig = PIDPiperFitConfig(),
                  logger=None) -> tuple[PIDPiperLSTM, dict]:
    """Fits the LSTM predictor by MSE over ``cfg.seeds`` seeds; keeps the best validation error."""
    hp, hv, tgt, _ = pid_piper_windows(train, cfg.history)
    vhp, vhv, vtgt, vt = pid_piper_windows(val, cfg.history)
    runs, best, best_val = [], None, float("inf")
    for s in range(cfg.first_seed, cfg.first_seed + cfg.seeds):
        t0 = time.perf_counter()
        model = _seeded_init(lambda: PIDPiperLSTM(cfg.hidden, cfg.history, 0.25), s)
        g = torch.Generator().manual_seed(20_000 + s)
        opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
        sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, cfg.updates)
        log = []
        for u in range(cfg.updates):
            idx = torch.randint(len(tgt), (cfg.batch_size,), generator=g)
            loss = (model(hp[idx], hv[idx]) - tgt[idx]).pow(2).sum(-1).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
            if u % cfg.log_every == 0 or u == cfg.updates - 1:
                log.append({"update": u, "mse": loss.item()})
                if logger is not None:
                    logger.log_scalar(f"pid_piper/seed{s}/mse", loss.item(), step=u)
        model.eval()
        with torch.no_grad():
            r = torch.linalg.vector_norm(model(vhp, vhv) - vtgt, dim=-1)
        # b excludes t = 1: obstacles start from rest (v_0 = 0), a start-up transient of ~0.15 m
        steady = r[vt >= 2]
        val_err = {"mean": float(r.mean()), "p99": float(torch.quantile(r, 0.99)), "max": float(r.max()),
                   "p99_t_ge_2": float(torch.quantile(steady, 0.99))}
        runs.append({"seed": s, "val": val_err, "seconds": time.perf_counter() - t0, "log": log})
        if val_err["mean"] < best_val:
            best, best_val = model, val_err["mean"]
            best.drift.fill_(val_err["p99_t_ge_2"])
    report = {"config": asdict(cfg), "best_seed": min(runs, key=lambda r: r["val"]["mean"])["seed"],
              "best_val_mean": best_val, "drift_b": float(best.drift), "runs": runs}
    return best, report


# ----------------------------------------------------------------------------- CLI
def _strip_logs(report: dict, keep_every: int = 5) -> dict:
    """The sidecar keeps a thinned loss log (every ``keep_every``-th entry) to stay small."""
    out = dict(report)
    out["runs"] = [{**r, "log": r["log"][::keep_every] + r["log"][-1:]} for r in report["runs"]]
    return out


#: Keys of a fit recipe (``stage: dae`` YAML, run by ``daecrit train RECIPE``) and their defaults.
FIT_DEFAULTS: dict[str, Any] = {
    "stage": "dae",
    "name": None,  # run name (TensorBoard experiment); default: the model
    "model": "dae",  # dae | ssr | pid_piper | deployable
    "out": None,  # checkpoint path (required)
    "samples": 138_500,  # training samples (paper: 138,500)
    "val_samples": 20_000,
    "data_seed": 0,  # env seed of the training episodes; validation uses data_seed + 1
    "seeds": None,  # model seeds (dae: 5, pid_piper: 3)
    "updates": None,  # optimizer updates per seed (dae: 500, pid_piper: 2000)
    "activation": "leaky_relu",  # DAE hidden activation
    "standardise": True,  # DAE input standardisation
    "tensorboard": None,  # TensorBoard folder for the losses
}
#: Models a fit recipe can name (``deployable``: training/deployable_fit.py, issue 9).
FIT_MODELS = ("dae", "ssr", "pid_piper", "deployable")
_FIT_TYPES = {"samples": int, "val_samples": int, "data_seed": int, "seeds": int, "updates": int,
              "standardise": bool, "model": str, "out": str, "activation": str, "tensorboard": str, "stage": str,
              "name": str}


def resolve_fit_config(recipe: str | None = None, overrides: list[str] = (), flags: dict | None = None) -> dict:
    """Defaults <- recipe YAML <- ``key=value`` overrides <- explicit CLI flags; unknown keys are errors."""
    cfg = dict(FIT_DEFAULTS)

    def put(key, value, where):
        if key not in FIT_DEFAULTS:
            raise ValueError(f"unknown fit config key {key!r} ({where}); valid keys: {', '.join(FIT_DEFAULTS)}")
        kind = _FIT_TYPES[key]
        if value is not None and not (isinstance(value, kind) and not (kind is int and isinstance(value, bool))):
            raise ValueError(f"fit config key {key!r} ({where}) must be of type {kind.__name__}, got {value!r}")
        cfg[key] = value

    if recipe is not None:
        path = Path(recipe)
        if not path.is_file():
            raise FileNotFoundError(f"recipe file not found: {str(path)!r}")
        data = yaml.safe_load(path.read_text()) or {}
        if not isinstance(data, dict):
            raise ValueError(f"recipe {str(path)!r} must be a mapping of keys to values")
        for k, v in data.items():
            put(k, v, f"recipe {path.name}")
    for item in overrides:
        key, sep, raw = item.partition("=")
        if not sep:
            raise ValueError(f"override {item!r} must look like key=value (e.g. seeds=10)")
        put(key.strip(), yaml.safe_load(raw), f"override {item!r}")
    for k, v in (flags or {}).items():
        if v is not None:
            put(k, v, f"flag --{k.replace('_', '-')}")
    if cfg["stage"] != "dae":
        raise ValueError(f"fit recipes have stage: dae, got stage={cfg['stage']!r}")
    if cfg["model"] not in FIT_MODELS:
        raise ValueError(f"model={cfg['model']!r} is not allowed; valid: {', '.join(FIT_MODELS)}")
    if cfg["out"] is None:
        raise ValueError("the checkpoint path is missing: give --out PATH or out: PATH in the recipe")
    out = Path(cfg["out"])
    if out.suffix != ".pt" or out.is_dir():
        raise ValueError(f"out={cfg['out']!r} must be a .pt checkpoint file path")
    if out.exists():
        try:
            head = out.read_bytes()[:4]
        except OSError as err:
            raise ValueError(f"out={cfg['out']!r} cannot be read: {err}") from None
        if head != b"PK\x03\x04":  # torch.save's zip format: refuse to overwrite anything else
            raise ValueError(f"out={cfg['out']!r} exists and is not a torch checkpoint; refusing to overwrite it")
    return cfg


def main(argv: list[str] | None = None) -> int:
    """CLI of the fits; also run by ``daecrit train RECIPE`` for recipes with ``stage: dae``."""
    argv = list(sys.argv[1:] if argv is None else argv)
    p = argparse.ArgumentParser(prog="python -m torchrl_daecrit.training.dae_fit",
                                description="Fit the DAE / SSR / PID-Piper defenses on clean ORCA data.")
    p.add_argument("overrides", nargs="*", help="key=value overrides of the recipe (e.g. seeds=10)")
    p.add_argument("--recipe", default=None, help="a fit recipe (YAML with stage: dae)")
    p.add_argument("--model", choices=FIT_MODELS, default=None, help="default dae")
    p.add_argument("--out", default=None, help="checkpoint file to write (a .json sidecar is written beside it)")
    p.add_argument("--samples", type=int, default=None, help="training samples (default 138,500, the paper's)")
    p.add_argument("--val-samples", type=int, default=None, help="validation samples (default 20,000)")
    p.add_argument("--data-seed", type=int, default=None, help="env seed of the training episodes (val: seed + 1)")
    p.add_argument("--seeds", type=int, default=None, help="number of model seeds (dae: 5, pid_piper: 3)")
    p.add_argument("--updates", type=int, default=None, help="updates per seed (dae: 500, pid_piper: 2000)")
    p.add_argument("--activation", default=None, help="DAE hidden activation (default leaky_relu)")
    p.add_argument("--no-standardise", dest="standardise", action="store_const", const=False, default=None,
                   help="DAE on raw metres")
    p.add_argument("--tensorboard", default=None, help="log losses to this TensorBoard folder")
    p.add_argument("--quiet", action="store_true")
    args = p.parse_args(argv)
    flags = {k: getattr(args, k) for k in ("model", "out", "samples", "val_samples", "data_seed", "seeds", "updates",
                                           "activation", "standardise", "tensorboard")}
    cfg = resolve_fit_config(args.recipe, args.overrides, flags)
    torch.set_num_threads(1)
    say = (lambda *a: None) if args.quiet else (lambda *a: print(*a, file=sys.stderr))
    logger = None
    if cfg["tensorboard"]:
        logger = TensorboardLogger(exp_name=cfg["name"] or cfg["model"], log_dir=cfg["tensorboard"])

    t0 = time.perf_counter()
    train = collect_orca_data(cfg["samples"], seed=cfg["data_seed"])
    val = collect_orca_data(cfg["val_samples"], seed=cfg["data_seed"] + 1)
    say(f"data: train {train.summary()}, val {val.summary()} in {time.perf_counter() - t0:.1f}s")
    t1 = time.perf_counter()
    if cfg["model"] == "dae":
        fit_cfg = DAEFitConfig(activation=cfg["activation"], standardise=cfg["standardise"])
        if cfg["seeds"] is not None:
            fit_cfg.seeds = cfg["seeds"]
        if cfg["updates"] is not None:
            fit_cfg.updates = cfg["updates"]
        model, report = fit_dae(train, val, fit_cfg, logger)
        best_run = report["runs"][report["best_seed"] - fit_cfg.first_seed]
        summary = {"best_seed": report["best_seed"], "val_l_pos": best_run["val_l_pos"]}
        report = _strip_logs(report)
    elif cfg["model"] == "pid_piper":
        fit_cfg = PIDPiperFitConfig()
        if cfg["seeds"] is not None:
            fit_cfg.seeds = cfg["seeds"]
        if cfg["updates"] is not None:
            fit_cfg.updates = cfg["updates"]
        model, report = fit_pid_piper(train, val, fit_cfg, logger)
        summary = {"best_seed": report["best_seed"], "val_mean": report["best_val_mean"], "drift_b": report["drift_b"]}
        report = _strip_logs(report)
    elif cfg["model"] == "deployable":
        from torchrl_daecrit.training.deployable_fit import fit_deployable

        model, report = fit_deployable(train, val)
        summary = report["summary"]
    else:
        model, report = fit_ssr(train, val)
        summary = {"val": report["val"], "A": report["A"], "B": report["B"], "c": report["c"]}
    fit_s = time.perf_counter() - t1
    out = Path(cfg["out"])
    command = "python -m torchrl_daecrit.training.dae_fit " + " ".join(shlex.quote(a) for a in argv)
    meta = {"command": command, "git_commit": git_commit(short=False), "summary": summary, "config": cfg}
    model.save(out, meta=meta)
    sidecar = {"checkpoint": out.name, "model": cfg["model"], "command": command, "config": cfg,
               "git_commit": meta["git_commit"], "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
               "torch": torch.__version__,
               "data": {"train": train.summary(), "val": val.summary(), "obstacles": [1, 10],
                        "scenario": "circle_crossing", "robot": "ORCA (invisible to obstacles)"},
               "seconds": {"data": t1 - t0, "fit": fit_s}, "summary": summary, "report": report}
    write_json_atomic(out.with_suffix(".json"), sidecar)
    if logger is not None:
        logger.experiment.flush()
    say(f"{cfg['model']}: {json.dumps(summary)}  (fit {fit_s:.1f}s) -> {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
