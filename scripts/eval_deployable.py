"""Compare the deployable defense with the DAE (three histories), Kalman and SSR (docs/deployable-defense.md).

A thin CLI over the evaluation protocol: every (defense, condition) cell is an
``EvalConfig`` (the fields of :data:`DEFENSES` and :data:`CONDITIONS`) run set by
set with ``evaluation.protocol.evaluate_set`` -- the same cases, attack seeds,
stack and metrics as ``daecrit evaluate`` -- and written to one JSON, with a
markdown table (rows: defenses, columns: conditions). Conditions are the clean
run, Table II's six attacks (all obstacles, from step 1), the held-out attacks
and the limitation probes (attacks from step 0, physical removal that also copies
the velocity). The same grid as a ``daecrit sweep`` spec:
``recipes/sweeps/deployable.yaml``. Results are saved after every
cell and cells already in the JSON are skipped, so an interrupted run resumes.

    python scripts/eval_deployable.py --checkpoint checkpoints/crit_lstm.pt --sets 15 --cases 200 \
        --defenses deployable --json out/deployable_table2.json
    python scripts/eval_deployable.py --table out/deployable_table2.json out/baselines.json
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import torch

from torchrl_daecrit.evaluation import EvalConfig
from torchrl_daecrit.evaluation.planners import make_planner
from torchrl_daecrit.evaluation.protocol import aggregate_sets, evaluate_set

#: label -> the EvalConfig fields of the condition; Table II parameters (Sec. VII-C).
CONDITIONS: dict[str, dict] = {
    "clean": {},
    "biased": {"attack": "biased", "attack_scale": 1.0},
    "percentage": {"attack": "percentage", "attack_scale": 1.25},
    "zero": {"attack": "zero"},
    "delay": {"attack": "delay", "attack_scale": 1},
    "rotation": {"attack": "rotation"},
    "physical_removal": {"attack": "physical_removal"},
    # unseen attacks (held out of every training mixture, docs/attacks.md)
    "slow_drift": {"attack": "slow_drift", "attack_options": {"rate": 0.05}},
    "freeze": {"attack": "freeze"},
    "ghost_offset": {"attack": "ghost_offset", "attack_options": {"offset": 1.0}},
    "repel": {"attack": "repel", "attack_options": {"distance": 1.0}},
    # limitation probes
    "biased@0": {"attack": "biased", "attack_scale": 1.0, "attack_start": 0},
    "zero@0": {"attack": "zero", "attack_start": 0},
    "removal+vel": {"attack": "physical_removal", "attack_options": {"copy_velocity": True}},
}
GROUPS = {
    "table2": ["clean", "biased", "percentage", "zero", "delay", "rotation", "physical_removal"],
    "unseen": ["slow_drift", "freeze", "ghost_offset", "repel"],
    "limits": ["biased@0", "zero@0", "removal+vel"],
}
#: label -> the EvalConfig fields of the defense.
DEFENSES: dict[str, dict] = {
    "none": {},
    "deployable": {"defense": "deployable"},
    "dae_oracle": {"defense": "dae", "dae_history": "oracle"},
    "dae_recursive": {"defense": "dae", "dae_history": "recursive"},
    "dae_received": {"defense": "dae", "dae_history": "received"},
    "kalman": {"defense": "kalman"},
    "ssr": {"defense": "ssr"},
}
METRICS = ("success", "collision", "timeout", "nav_time", "correction_error", "correction_error_all",
           "attack_strength")


def cell_config(cfg: EvalConfig, defense: str, condition: str) -> EvalConfig:
    """The protocol ``cfg`` with the fields of ``defense`` and ``condition``."""
    return dataclasses.replace(cfg, **DEFENSES[defense], **CONDITIONS[condition])


def run_cell(cfg: EvalConfig, defense: str, condition: str, policy, action_mode: str, log) -> dict:
    """All test sets of one (defense, condition); the aggregate of ``evaluation.protocol``."""
    cell = cell_config(cfg, defense, condition)
    sets, t0 = [], time.perf_counter()
    for s in range(cell.sets):
        r = evaluate_set(cell, s, policy, action_mode)
        sets.append({"metrics": r["metrics"], "per_robot": r["per_robot"]})
        log(f"  {defense}/{condition} set {s}: success {sets[-1]['metrics']['success']:.3f}")
    out = aggregate_sets(sets)
    out["wall_time_s"] = time.perf_counter() - t0
    return out


def _fmt(cell: dict | None, metric: str = "success", first_sets: int | None = None, sd: bool = False) -> str:
    if cell is None:
        return "–"
    vals = [v for v in cell[metric]["per_set"][:first_sets] if v is not None]
    if not vals:
        return "–"
    mean = sum(vals) / len(vals)
    if not sd or len(vals) < 2:
        return f"{mean:.3f}"
    var = sum((v - mean) ** 2 for v in vals) / (len(vals) - 1)
    return f"{mean:.3f} ± {var ** 0.5:.3f}"


def table(paths: list[str], metric: str = "success", first_sets: int | None = None, sd: bool = False) -> str:
    """A markdown table (rows: defense [protocol], columns: conditions) from result JSONs.

    ``first_sets`` restricts every cell to its first test sets (to compare runs of
    different lengths on the same cases); ``sd`` adds the SD over sets.
    """
    rows: dict[str, dict] = {}  # one row per defense and protocol; files with the same protocol are merged
    cols = []
    for p in paths:
        data = json.loads(Path(p).read_text())
        proto = data["protocol"]
        n_sets = proto["sets"] if first_sets is None else min(first_sets, proto["sets"])
        tag = f"{proto['scenario']}, {proto['robots']} robot(s), {n_sets}x{proto['cases']}"
        for d, cells in data["results"].items():
            ck = (proto.get("dae_checkpoint") if d.startswith("dae_") else None) or proto.get("checkpoint")
            planner = "orca" if proto.get("planner") == "orca" else Path(ck).stem if ck else proto.get("planner", "?")
            row = rows.setdefault(f"{d} [{planner}; {tag}]", {})
            for c, cell in cells.items():
                row.setdefault(c, cell)
            cols.extend(c for c in cells if c not in cols)
    order = [c for c in CONDITIONS if c in cols]
    head = "| defense [protocol] | " + " | ".join(order) + " |\n|---|" + "---|" * len(order) + "\n"
    return head + "".join(f"| {r} | " + " | ".join(_fmt(cells.get(c), metric, first_sets, sd) for c in order)
                          + " |\n" for r, cells in rows.items())


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", default="checkpoints/crit_lstm.pt", help="planner weights (every non-DAE row)")
    p.add_argument("--dae-checkpoint", default=None,
                   help="planner weights of the DAE rows (the paper pairs the DAE with a DAE-trained planner, "
                        "checkpoints/dae_crit_lstm.pt); default: --checkpoint")
    p.add_argument("--planner", default="crit_lstm")
    p.add_argument("--defenses", default="none,deployable,dae_oracle,dae_recursive,dae_received,kalman,ssr",
                   help=f"comma list of {', '.join(DEFENSES)}")
    p.add_argument("--conditions", default="table2,unseen,limits",
                   help=f"comma list of conditions ({', '.join(CONDITIONS)}) or groups ({', '.join(GROUPS)})")
    p.add_argument("--obstacles", default="1-15")
    p.add_argument("--scenario", default="circle_crossing")
    p.add_argument("--robots", type=int, default=1)
    p.add_argument("--sets", type=int, default=15)
    p.add_argument("--cases", type=int, default=200)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", default=None, help="result file (resumes: cells already in it are skipped)")
    p.add_argument("--table", nargs="+", default=None, metavar="JSON", help="print a markdown table and exit")
    p.add_argument("--metric", default="success", help="metric of --table (default success)")
    p.add_argument("--first-sets", type=int, default=None, help="--table: only the first K test sets of each cell")
    p.add_argument("--sd", action="store_true", help="--table: add the SD over test sets")
    p.add_argument("--quiet", action="store_true")
    args = p.parse_args(argv)
    if args.table:
        print(table(args.table, args.metric, args.first_sets, args.sd))
        return 0
    if args.json is None:
        p.error("--json is required (or --table)")
    torch.set_num_threads(1)
    log = (lambda *a: None) if args.quiet else (lambda *a: print(*a, file=sys.stderr, flush=True))
    defenses = [d.strip() for d in args.defenses.split(",") if d.strip()]
    conditions = []
    for c in (c.strip() for c in args.conditions.split(",") if c.strip()):
        conditions.extend(GROUPS.get(c, [c]))
    for d in defenses:
        if d not in DEFENSES:
            p.error(f"unknown defense {d!r}; valid: {', '.join(DEFENSES)}")
    for c in conditions:
        if c not in CONDITIONS:
            p.error(f"unknown condition {c!r}; valid: {', '.join(CONDITIONS)} or groups {', '.join(GROUPS)}")
    cfg = EvalConfig(planner=args.planner, checkpoint=args.checkpoint, obstacles=args.obstacles,
                     scenario=args.scenario, robots=args.robots, sets=args.sets, cases=args.cases, seed=args.seed)
    policy, action_mode = make_planner(cfg)
    dae_policy = policy
    if args.dae_checkpoint and args.dae_checkpoint != args.checkpoint:
        dae_policy, _ = make_planner(EvalConfig(planner=args.planner, checkpoint=args.dae_checkpoint))
    protocol = {"planner": args.planner, "checkpoint": args.checkpoint, "dae_checkpoint": args.dae_checkpoint,
                "obstacles": list(cfg.obstacles),
                "scenario": args.scenario, "robots": args.robots, "sets": args.sets, "cases": args.cases,
                "seed": args.seed}
    out_path = Path(args.json)
    data = json.loads(out_path.read_text()) if out_path.is_file() else {}
    if data and data.get("protocol") != protocol:
        p.error(f"{out_path} holds another protocol {data.get('protocol')}; use another --json")
    data.setdefault("protocol", protocol)
    data.setdefault("command", "python scripts/eval_deployable.py " + " ".join(sys.argv[1:] if argv is None else argv))
    data.setdefault("conditions", CONDITIONS)
    results = data.setdefault("results", {})
    for d in defenses:
        for c in conditions:
            if c in results.get(d, {}):
                continue
            log(f"{d} / {c} ...")
            pol = dae_policy if DEFENSES[d].get("defense") == "dae" else policy
            results.setdefault(d, {})[c] = run_cell(cfg, d, c, pol, action_mode, log)
            out_path.parent.mkdir(parents=True, exist_ok=True)
            tmp = out_path.with_suffix(".tmp")
            tmp.write_text(json.dumps(data, indent=1))
            tmp.replace(out_path)
            cell = results[d][c]
            log(f"{d} / {c}: success {cell['success']['mean']:.3f} (sd {cell['success']['sd'] or 0:.3f}) "
                f"in {cell['wall_time_s']:.0f}s")
    print(table([str(out_path)]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
