"""The defense-fit stage: ``daecrit train R.yaml`` for a ``stage: dae`` recipe.

Collects ORCA data (:func:`~.orca_data.collect_orca_data`, training seed
``data_seed``, validation ``data_seed + 1``; with the recipe's ``sensing`` preset,
exact observations by default), runs the recipe's fit
(:mod:`.fit_dae`, :mod:`.fit_ssr`, :mod:`.fit_pid_piper`, :mod:`.fit_kalman`,
:mod:`.fit_deployable`, :mod:`.fit_robust`)
and writes the checkpoint ``out`` with a ``.json`` sidecar next to it (the
command, the config, the commit, data summaries, timings and the fit report).
The recipe keys are :data:`~.config.FIT_DEFAULTS`, validated by
:func:`~.config.load_config`. ``sensing`` (a preset name, docs/sensing-defenses.md)
applies to the dae, ssr, pid_piper and kalman fits: they learn from the received
values with true targets; ``dae_history`` (``oracle`` | ``sensed``) picks the DAE's
history inputs.
"""
from __future__ import annotations

import json
import shlex
import sys
import time
from pathlib import Path

import torch

from ..checkpoint_io import atomic_write_json
from ..provenance import git_commit
from .config import Recipe
from .fit_common import strip_logs
from .orca_data import collect_orca_data

__all__ = ["run_fit", "fit_command"]


def fit_command(recipe: Recipe) -> str:
    """The command line that runs ``recipe`` again (recorded in the checkpoint and its sidecar)."""
    return shlex.join(["daecrit", "train", str(recipe.path), *recipe.overrides])


def _fit(cfg: dict, train, val, logger) -> tuple[object, dict, dict]:
    """``(model, report, summary)`` of the recipe's model."""
    if cfg["model"] == "dae":
        from .fit_dae import DAEFitConfig, fit_dae

        fit_cfg = DAEFitConfig(activation=cfg["activation"], standardise=cfg["standardise"],
                               history=cfg["dae_history"])
        if cfg["seeds"] is not None:
            fit_cfg.seeds = cfg["seeds"]
        if cfg["updates"] is not None:
            fit_cfg.updates = cfg["updates"]
        model, report = fit_dae(train, val, fit_cfg, logger)
        best_run = report["runs"][report["best_seed"] - fit_cfg.first_seed]
        return model, strip_logs(report), {"best_seed": report["best_seed"], "val_l_pos": best_run["val_l_pos"]}
    if cfg["model"] == "pid_piper":
        from .fit_pid_piper import PIDPiperFitConfig, fit_pid_piper

        fit_cfg = PIDPiperFitConfig()
        if cfg["seeds"] is not None:
            fit_cfg.seeds = cfg["seeds"]
        if cfg["updates"] is not None:
            fit_cfg.updates = cfg["updates"]
        model, report = fit_pid_piper(train, val, fit_cfg, logger)
        summary = {"best_seed": report["best_seed"], "val_mean": report["best_val_mean"], "drift_b": report["drift_b"]}
        return model, strip_logs(report), summary
    if cfg["model"] == "deployable":
        from .fit_deployable import fit_deployable

        model, report = fit_deployable(train, val)
        return model, report, report["summary"]
    if cfg["model"] == "robust":
        from .fit_robust import RobustFitConfig, fit_robust

        model, report = fit_robust(train, val, RobustFitConfig(velocity_bias_state=cfg["velocity_bias_state"]))
        return model, report, report["summary"]
    if cfg["model"] == "kalman":  # the Kalman filter's dynamics and Q, R (a KalmanModel file)
        from .fit_kalman import fit_kalman

        model, report = fit_kalman(train, val)
        return model, report, {"val": report["val"], "Q": report["Q"], "R": report["R"]}
    from .fit_ssr import fit_ssr

    model, report = fit_ssr(train, val)
    return model, report, {"val": report["val"], "A": report["A"], "B": report["B"], "c": report["c"]}


def run_fit(recipe: Recipe, quiet: bool = False) -> int:
    """Fit ``recipe`` (a ``stage: dae`` :class:`~.config.Recipe`); write the checkpoint and sidecar; returns 0."""
    if recipe.stage != "dae":
        raise ValueError(f"run_fit needs a stage: dae recipe, got stage {recipe.stage!r}")
    cfg = recipe.config  # validated by load_config (the data keys' rules: config._check_fit_combination)
    sensing = cfg["sensing"]
    torch.set_num_threads(1)
    say = (lambda *a: None) if quiet else (lambda *a: print(*a, file=sys.stderr))
    logger = None
    if cfg["tensorboard"]:
        from torchrl.record.loggers import TensorboardLogger

        logger = TensorboardLogger(exp_name=cfg["name"] or cfg["model"], log_dir=cfg["tensorboard"])

    t0 = time.perf_counter()
    scene = {"obstacles": tuple(cfg["obstacles"]), "robots": cfg["robots"], "robot_planner": cfg["robot_planner"]}
    train = collect_orca_data(cfg["samples"], seed=cfg["data_seed"], sensing=sensing, **scene)
    val = collect_orca_data(cfg["val_samples"], seed=cfg["data_seed"] + 1, sensing=sensing, **scene)
    say(f"data: train {train.summary()}, val {val.summary()} in {time.perf_counter() - t0:.1f}s")
    t1 = time.perf_counter()
    model, report, summary = _fit(cfg, train, val, logger)
    fit_s = time.perf_counter() - t1
    out = Path(cfg["out"])
    command = fit_command(recipe)
    meta = {"command": command, "git_commit": git_commit(short=False), "summary": summary, "config": cfg}
    model.save(out, meta=meta)
    sidecar = {"checkpoint": out.name, "model": cfg["model"], "command": command, "config": cfg,
               "git_commit": meta["git_commit"], "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
               "torch": torch.__version__,
               "data": {"train": train.summary(), "val": val.summary(), "obstacles": list(cfg["obstacles"]),
                        "scenario": "circle_crossing",
                        "robot": ("ORCA (invisible to obstacles)" if cfg["robot_planner"] is None else
                                  f"{cfg['robots']} learned robot(s) running {cfg['robot_planner']} "
                                  "(invisible to the ORCA obstacles); every robot's view gives samples"),
                        **({"sensing": sensing} if sensing != "ideal" else {})},
               "seconds": {"data": t1 - t0, "fit": fit_s}, "summary": summary, "report": report}
    atomic_write_json(out.with_suffix(".json"), sidecar, indent=2)
    if logger is not None:
        logger.experiment.flush()
    say(f"{cfg['model']}: {json.dumps(summary)}  (fit {fit_s:.1f}s) -> {out}")
    return 0
