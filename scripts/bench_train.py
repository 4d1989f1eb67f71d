"""Training cost: seconds per RL episode (sampling and updates separately), and recipe wall times.

    python scripts/bench_train.py --json out/bench_train.json [--episodes 256]
    python scripts/bench_train.py --json out/bench_train.json --from-run runs/crit_lstm_fast

The first form runs short value-RL stages (after a small imitation warm-up) at the paper's
update ratio (100 batches of 100 per episode) and at the fast recipe's (10 per episode), and
extrapolates the paper-scale recipe (IL + 30k episodes) from the measured per-episode costs.
``--from-run`` adds the measured wall time of a finished run (its ``metrics.json``).
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path

import torch

from torchrl_daecrit.resources import recipe_path
from torchrl_daecrit.training.config import load_recipe
from torchrl_daecrit.training.value_rl import ValueTrainer

def measure(batches: int, episodes: int, batch: int) -> dict:
    cfg = load_recipe(recipe_path("crit_lstm_fast"), [
        "imitation.episodes=64", "imitation.epochs=1", f"rl.episodes={episodes}", f"rl.batches_per_episode={batches}",
        f"env.batch={batch}", "validation.every=0", "final_eval.cases=0", f"checkpoint.every={10 * episodes}",
    ])
    with tempfile.TemporaryDirectory() as tmp:
        tr = ValueTrainer(cfg, tmp, quiet=True)
        tr._imitation()
        t0 = time.perf_counter()
        tr._rl()
        wall = time.perf_counter() - t0
        from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

        tr.logger.experiment.flush()
        ea = EventAccumulator(str(Path(tmp) / "tb"))
        ea.Reload()
        mean = lambda tag: sum(e.value for e in ea.Scalars(tag)) / len(ea.Scalars(tag))  # noqa: E731
        return {
            "batches_per_episode": batches,
            "env_batch": batch,
            "episodes": tr.state["episodes"],
            "wall_s": wall,
            "s_per_episode": wall / tr.state["episodes"],
            "sample_s_per_episode": mean("train/sample_s_per_episode"),
            "update_s_per_episode": mean("train/update_s_per_episode"),
            "il_total_s_for_64_episodes": tr.state.get("il_total_s"),
        }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--json", default="out/bench_train.json")
    ap.add_argument("--episodes", type=int, default=256)
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--from-run", default=None, help="a finished run directory to report")
    args = ap.parse_args()
    torch.set_num_threads(1)
    cases = [measure(b, args.episodes, args.batch) for b in (10, 100)]
    for c in cases:
        print(f"{c['batches_per_episode']:3d} batches/episode: {c['s_per_episode']:.3f} s/episode "
              f"(sampling {c['sample_s_per_episode']:.3f}, updates {c['update_s_per_episode']:.3f})")
    paper = next(c for c in cases if c["batches_per_episode"] == 100)
    out = {
        "cases": cases,
        "paper_scale_rl_30k_episodes_s_estimate": 30000 * paper["s_per_episode"],
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform(), "load_avg": os.getloadavg()},
        "torch_threads": torch.get_num_threads(),
    }
    if args.from_run:
        meta = json.loads((Path(args.from_run) / "metrics.json").read_text())
        out["run"] = {"dir": args.from_run, "recipe": meta["recipe"], "il_total_s": meta["il_total_s"],
                      "rl_wall_s": meta["wall_s_rl"], "episodes": meta["episodes"], "final_eval": meta["final_eval"]}
    print(f"paper-scale RL (30k episodes at 100 batches): ~{out['paper_scale_rl_30k_episodes_s_estimate'] / 3600:.2f} h")
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
