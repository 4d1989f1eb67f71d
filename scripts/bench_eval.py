"""Evaluation speed for the Table II protocol: episodes per second and the full protocol's wall time.

Runs the Table II rows (six attacks x {Crit-LSTM, DAE-Crit-LSTM}, 1..15
obstacles) on ``--sets`` test sets of ``--cases`` cases each (default 1 x 200,
the paper uses 15 x 200) through the local cell executor, nothing cached, and
extrapolates the measured episodes/s to the full protocol (15 x 200 x 6 x 2 =
36,000 episodes). The extrapolation assumes the measured sets are typical; the
JSON says so. Episode lengths, hence the speed, depend on the planner's
behaviour: pass the weights you want timed (``--checkpoint-dir``).

    python scripts/bench_eval.py --json out/bench_eval.json [--sets 1] [--cases 200] [--checkpoint-dir DIR]
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import torch


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", required=True, help="write the result here")
    ap.add_argument("--sets", type=int, default=1, help="test sets per row to time (paper: 15)")
    ap.add_argument("--cases", type=int, default=200, help="cases per set (paper: 200)")
    ap.add_argument("--checkpoint-dir", default=None, help="planner weights (default: the shipped checkpoints/)")
    ap.add_argument("--attacks", default=None, help="comma-separated subset of the six attacks (default: all)")
    ap.add_argument("--threads", type=int, default=1, help="torch threads (1: the fastest for these small nets)")
    ap.add_argument("--executor", default="local", help="local (one process) or processes (a pool)")
    ap.add_argument("--workers", type=int, default=None, help="processes for --executor processes (default: CPUs)")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)

    from torchrl_daecrit.evaluation.executors import run_cells
    from torchrl_daecrit.evaluation.reproduce import FULL_SIZES, ReproduceOptions, experiment_cells, experiment_rows

    opts = ReproduceOptions(out=Path("/nonexistent"), sets=args.sets, cases=args.cases,
                            checkpoint_dir=args.checkpoint_dir)
    rows = experiment_rows("table2", opts)
    if args.attacks:
        keep = set(args.attacks.split(","))
        unknown = keep - {r["labels"]["attack"] for r in rows}
        if unknown:
            ap.error(f"unknown attacks {sorted(unknown)}; valid: {sorted({r['labels']['attack'] for r in rows})}")
        rows = [r for r in rows if r["labels"]["attack"] in keep]
    missing = [r["config"]["checkpoint"] for r in rows if not Path(r["config"]["checkpoint"]).is_file()]
    if missing:
        print(f"bench_eval: missing planner checkpoint(s): {', '.join(sorted(set(missing)))}; "
              "pass --checkpoint-dir", file=sys.stderr)
        return 2
    cells, owner = experiment_cells(rows)
    t0 = time.perf_counter()
    results = run_cells(cells, executor=args.executor, cells_dir=None, progress=sys.stderr.isatty(), desc="bench",
                        workers=args.workers)
    wall = time.perf_counter() - t0
    episodes = sum(r["episodes"] for r in results)
    steps = sum(r["steps"] for r in results)
    per_row = {}
    for r, o in zip(results, owner):
        row = per_row.setdefault(rows[o]["id"], {"episodes": 0, "wall_time_s": 0.0, "success": []})
        row["episodes"] += r["episodes"]
        row["wall_time_s"] += r["wall_time_s"]
        row["success"].append(r["metrics"]["success"])
    full_sets, full_cases = FULL_SIZES["table2"]
    full_rows = 12
    full_episodes = full_sets * full_cases * full_rows
    eps = episodes / wall
    out = {
        "protocol": "Table II: 6 attacks x {Crit-LSTM, DAE-Crit-LSTM}, 1..15 obstacles",
        "measured": {"rows": len(rows), "sets_per_row": args.sets, "cases_per_set": args.cases, "episodes": episodes,
                     "batched_env_steps": steps, "wall_time_s": wall, "episodes_per_s": eps,
                     "executor": args.executor, "workers": args.workers},
        "full_protocol": {"sets_per_row": full_sets, "cases_per_set": full_cases, "rows": full_rows,
                          "episodes": full_episodes, "extrapolated_wall_time_s": full_episodes / eps,
                          "note": "extrapolated from the measured episodes/s, not measured"},
        "per_row": per_row,
        "checkpoints": sorted({r["config"]["checkpoint"] for r in rows}),
        "machine": {"python": platform.python_version(), "torch": torch.__version__, "threads": args.threads,
                    "cpus": os.cpu_count(), "load_avg_1min_at_end": os.getloadavg()[0]},
        "command": " ".join(["python scripts/bench_eval.py", *(argv if argv is not None else sys.argv[1:])]),
    }
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(out, indent=1))
    print(f"{episodes} episodes in {wall:.1f} s = {eps:.1f} episodes/s; full Table II ({full_episodes} episodes) "
          f"extrapolated: {full_episodes / eps / 60:.1f} min -> {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
