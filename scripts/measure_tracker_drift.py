"""How far the robust tracker's estimate drifts when every position after the first is rejected.

Under an attack on every obstacle from step 1 (e.g. ``zero``), the robust tracker
(docs/robust-estimator.md) rejects every later received position and dead-reckons on the
received velocities. Its error then grows with the sensing preset's velocity noise. This
script measures that error against time: ``batch`` episodes of 1..10 ORCA obstacles (the
robot stands still; the obstacles do not see it, so their motion does not depend on it),
sensing preset -> attack -> ``robust``, and per step the mean, median and share over 1 m
of |estimate - true position| over the tracked real entries of episodes still running.

Usage::

    python scripts/measure_tracker_drift.py --presets ideal lidar radar --attack zero --json out/drift.json
    python scripts/measure_tracker_drift.py --presets lidar --attack slow_drift --defense-option rollback=12
    python scripts/measure_tracker_drift.py --presets radar --defense-option checkpoint=checkpoints/robust_vbias.pt
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import torch
from torchrl.envs.utils import step_mdp

from torchrl_daecrit import keys
from torchrl_daecrit.defenses import make_defense
from torchrl_daecrit.envs import CrowdNavEnv
from torchrl_daecrit.errors import ConfigError
from torchrl_daecrit.evaluation.config import parse_options
from torchrl_daecrit.evaluation.stack import make_stack

REPORT_STEPS = (1, 5, 10, 20, 40, 60)


def drift(preset: str, attack: str, batch: int, steps: int, seed: int, options: dict | None = None,
          start: int = 1) -> dict:
    """Per-step error statistics of the tracker (``options``: its keyword options) under ``attack`` from step
    ``start`` with sensing ``preset``."""
    base = CrowdNavEnv(batch_size=batch, obstacles=(1, 10), seed=seed, action_mode="discrete")
    kw = {} if preset == "ideal" else {"sensing": preset, "sensing_seed": seed + 1}
    if attack != "none":
        kw.update(attack=attack, attack_options={"start": start}, seed=seed + 2)
    env = make_stack(base, defense="robust", defense_options={"sensing": preset, **(options or {})}, **kw)
    td = env.reset()
    stop = torch.zeros(batch, dtype=torch.long)  # action 0: stand still
    running = torch.ones(batch, dtype=torch.bool)
    rows = []
    for t in range(1, steps + 1):
        td["action"] = stop
        td = env.step(td)
        nxt = td["next"]
        err = (nxt[keys.OBS_POS] - nxt[keys.TRUE_POS]).norm(dim=-1)
        sel = nxt[keys.OBS_MASK] & torch.isfinite(err) & running[:, None]
        e = err[sel]
        rows.append({"step": t, "entries": int(e.numel()),
                     "mean_m": float(e.mean()) if e.numel() else None,
                     "median_m": float(e.median()) if e.numel() else None,
                     "over_1m": float((e > 1.0).float().mean()) if e.numel() else None})
        running &= ~nxt["done"].reshape(batch)
        td = step_mdp(td)
        if not running.any():
            break
    return {"preset": preset, "attack": attack, "attack_start": start, "defense_options": dict(options or {}),
            "per_step": rows}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--presets", nargs="+", default=["ideal", "lidar", "radar"])
    ap.add_argument("--attack", default="zero")
    ap.add_argument("--attack-start", type=int, default=1, help="first attacked step (0: the first fix too)")
    ap.add_argument("--batch", type=int, default=200)
    ap.add_argument("--steps", type=int, default=60)
    ap.add_argument("--seed", type=int, default=123)
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--defense-option", action="append", default=None, metavar="KEY=VALUE",
                    help="a RobustTracker option, e.g. rollback=12, white_fuse=true or "
                         "checkpoint=checkpoints/robust_vbias.pt (repeatable)")
    args = ap.parse_args(argv)
    if args.batch < 1 or args.steps < 1:
        sys.exit(f"error: --batch {args.batch} and --steps {args.steps} must be >= 1")
    if args.attack_start < 0:
        sys.exit(f"error: --attack-start {args.attack_start} must be >= 0")
    try:
        options = parse_options(args.defense_option, "--defense-option")
        for preset in args.presets:  # a bad option fails here, named, not mid-run
            make_defense("robust", sensing=preset, **options)
    except (ConfigError, TypeError, FileNotFoundError) as err:
        sys.exit(f"error: {err}")
    out = {"batch": args.batch, "steps": args.steps, "seed": args.seed, "defense_options": options,
           "results": [drift(p, args.attack, args.batch, args.steps, args.seed, options, args.attack_start)
                       for p in args.presets]}
    for r in out["results"]:
        pick = {row["step"]: row for row in r["per_step"]}
        cells = [f"t={t}: {pick[t]['mean_m']:.3f} (median {pick[t]['median_m']:.3f}, >1 m {pick[t]['over_1m']:.3f})"
                 for t in REPORT_STEPS if t in pick and pick[t]["mean_m"] is not None]
        print(f"{r['preset']:9s} {r['attack']}: " + "; ".join(cells))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
