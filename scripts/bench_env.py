"""Env throughput: robot-steps/s with random actions (ORCA obstacles, auto partial resets).

    python scripts/bench_env.py --json out/bench_env.json [--steps 200] [--repeats 3]

Writes {"cases": [{"B", "obstacles", "steps_per_s", ...}], "machine": ..., "torch_threads": 1}.
Each case runs ``env.rollout(steps, break_when_any_done=False)`` (TorchRL's own loop, so
framework overhead is included) with uniform random actions; the best of ``repeats`` runs
is reported.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import torch

from torchrl_daecrit.envs import CrowdNavEnv


def bench(B: int, obstacles: int, steps: int, repeats: int) -> dict:
    env = CrowdNavEnv(batch_size=B, obstacles=obstacles, seed=0)
    gen = torch.Generator().manual_seed(0)

    def policy(td):
        return td.set("action", torch.randint(0, env.num_actions, (B,), generator=gen))

    env.rollout(5, policy, break_when_any_done=False)  # warm-up
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        env.rollout(steps, policy, break_when_any_done=False)
        best = min(best, time.perf_counter() - t0)
    return {"B": B, "obstacles": obstacles, "steps": steps, "seconds": best, "steps_per_s": B * steps / best}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--json", default="out/bench_env.json")
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--batch", type=int, nargs="+", default=[1, 64, 256])
    ap.add_argument("--obstacles", type=int, nargs="+", default=[5, 10])
    args = ap.parse_args()
    torch.set_num_threads(1)
    cases = []
    for n in args.obstacles:
        for B in args.batch:
            steps = args.steps if B > 1 else args.steps * 10
            r = bench(B, n, steps, args.repeats)
            print(f"B={B:4d} obstacles={n:2d}: {r['steps_per_s']:10.0f} robot-steps/s")
            cases.append(r)
    out = {
        "cases": cases,
        "torch_threads": torch.get_num_threads(),
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform(), "load_avg": os.getloadavg()},
        "command": "python scripts/bench_env.py " + " ".join(f"--{k} {v}" for k, v in vars(args).items() if k != "json"),
    }
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
