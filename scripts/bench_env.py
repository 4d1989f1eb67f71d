"""Env throughput: robot-steps/s with random actions (ORCA obstacles, auto partial resets).

    python scripts/bench_env.py --json out/bench_env.json [--steps 200] [--repeats 3] \
        [--orca-backend pyrvo torch]

Writes {"cases": [{"B", "obstacles", "orca_backend", "steps_per_s", ...}], "pyrvo_reference":
[...], "machine": ..., "torch_threads": 1}. Each case runs ``env.rollout(steps,
break_when_any_done=False)`` (TorchRL's own loop, so framework overhead is included) with
uniform random actions; the best of ``repeats`` runs is reported. ``pyrvo_reference`` is the
bare call loop of ONE pyrvo simulator (set every preferred velocity, ``do_step``, read every
position and velocity) with ``obstacles + 1`` agents, in simulator-steps/s.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numpy as np
import pyrvo
import torch

from torchrl_daecrit.envs import CrowdNavEnv
from torchrl_daecrit.envs.orca import ORCA_BACKENDS, ORCA_PARAMS


def bench(B: int, obstacles: int, steps: int, repeats: int, orca_backend: str = "pyrvo") -> dict:
    env = CrowdNavEnv(batch_size=B, obstacles=obstacles, seed=0, orca_backend=orca_backend)
    gen = torch.Generator().manual_seed(0)

    def policy(td):
        return td.set("action", torch.randint(0, env.num_actions, (B,), generator=gen))

    env.rollout(5, policy, break_when_any_done=False)  # warm-up
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        env.rollout(steps, policy, break_when_any_done=False)
        best = min(best, time.perf_counter() - t0)
    return {
        "B": B,
        "obstacles": obstacles,
        "orca_backend": orca_backend,
        "steps": steps,
        "seconds": best,
        "steps_per_s": B * steps / best,
    }


def bench_pyrvo_loop(agents: int, steps: int, repeats: int) -> dict:
    """The bare per-step pyrvo calls of one simulator with ``agents`` agents (as the env drives it)."""
    rng = np.random.default_rng(0)
    sim = pyrvo.RVOSimulator(0.25, *ORCA_PARAMS, 0.31, 1.0)
    for x, y in rng.uniform(-4, 4, (agents, 2)).tolist():
        sim.add_agent((x, y))
    goals = rng.uniform(-4, 4, (agents, 2)).tolist()
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(steps):
            for j in range(agents):
                p = sim.get_agent_position(j)
                sim.set_agent_pref_velocity(j, (goals[j][0] - p.x, goals[j][1] - p.y))
            sim.do_step()
            vals = []
            for j in range(agents):
                p, v = sim.get_agent_position(j), sim.get_agent_velocity(j)
                vals += (p.x, p.y, v.x, v.y)
        best = min(best, time.perf_counter() - t0)
    return {"agents": agents, "steps": steps, "seconds": best, "steps_per_s": steps / best}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--json", default="out/bench_env.json")
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--batch", type=int, nargs="+", default=[1, 64, 256])
    ap.add_argument("--obstacles", type=int, nargs="+", default=[5, 10])
    ap.add_argument("--orca-backend", nargs="+", default=["pyrvo"], choices=ORCA_BACKENDS)
    args = ap.parse_args()
    torch.set_num_threads(1)
    cases = []
    for n in args.obstacles:
        for B in args.batch:
            for backend in args.orca_backend:
                steps = args.steps if B > 1 else args.steps * 10
                r = bench(B, n, steps, args.repeats, backend)
                print(f"B={B:4d} obstacles={n:2d} orca={backend:5s}: {r['steps_per_s']:10.0f} robot-steps/s")
                cases.append(r)
    reference = []
    for n in args.obstacles:
        r = bench_pyrvo_loop(n + 1, args.steps * 10, args.repeats)
        print(f"bare pyrvo loop, one simulator, {n + 1:2d} agents: {r['steps_per_s']:10.0f} steps/s")
        reference.append(r)
    out = {
        "cases": cases,
        "pyrvo_reference": reference,
        "torch_threads": torch.get_num_threads(),
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform(), "load_avg": os.getloadavg()},
        "command": "python scripts/bench_env.py " + " ".join(f"--{k} {v}" for k, v in vars(args).items() if k != "json"),
    }
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
