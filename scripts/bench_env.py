"""Env throughput: robot-steps/s with random actions (ORCA obstacles, auto partial resets).

    python scripts/bench_env.py --json out/bench_env.json [--steps 200] [--repeats 3] \
        [--orca-backend pyrvo torch] [--no-gym]

Writes {"cases": [{"B", "obstacles", "orca_backend", "steps_per_s", ...}], "gym": [...],
"pyrvo_reference": [...], "ratios": {...}, "machine": ..., "torch_threads": 1}. Each case runs
``env.rollout(steps, break_when_any_done=False)`` (TorchRL's own loop, so framework overhead is
included) with uniform random actions; the best of ``repeats`` runs is reported. ``gym`` times
the single-env gymnasium adapter (``CrowdNavGymEnv``: ``step`` with random actions, ``reset``
when an episode ends). ``pyrvo_reference`` is the bare call loop of ONE pyrvo simulator (set
every preferred velocity, ``do_step``, read every position and velocity) with ``obstacles + 1``
agents, in simulator-steps/s; ``ratios`` divides every B = 1 rate (rollout and gym) by the
reference with as many agents, measured in the same run (docs/benchmarks.md: target >= 0.12
with 5 obstacles).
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


def bench_gym(obstacles: int, steps: int, repeats: int) -> dict:
    """The gymnasium adapter, one env: ``steps`` random-action steps, resetting at episode ends."""
    from torchrl_daecrit.envs.gym_adapter import CrowdNavGymEnv

    env = CrowdNavGymEnv(obstacles=obstacles)
    actions = np.random.default_rng(0).integers(0, env.action_space.n, steps).tolist()
    env.reset(seed=0)
    best = float("inf")
    for _ in range(repeats):
        env.reset(seed=0)
        t0 = time.perf_counter()
        for a in actions:
            _, _, terminated, truncated, _ = env.step(a)
            if terminated or truncated:
                env.reset()
        best = min(best, time.perf_counter() - t0)
    return {"obstacles": obstacles, "steps": steps, "seconds": best, "steps_per_s": steps / best}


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
    ap.add_argument("--no-gym", action="store_true", help="skip the gymnasium adapter cases")
    args = ap.parse_args()
    torch.set_num_threads(1)
    load_before = os.getloadavg()
    cases = []
    for n in args.obstacles:
        for B in args.batch:
            for backend in args.orca_backend:
                steps = args.steps if B > 1 else args.steps * 10
                r = bench(B, n, steps, args.repeats, backend)
                print(f"B={B:4d} obstacles={n:2d} orca={backend:5s}: {r['steps_per_s']:10.0f} robot-steps/s")
                cases.append(r)
    gym = []
    if not args.no_gym:
        for n in args.obstacles:
            r = bench_gym(n, args.steps * 10, args.repeats)
            print(f"gym adapter   obstacles={n:2d}:             {r['steps_per_s']:10.0f} steps/s")
            gym.append(r)
    reference = []
    for n in args.obstacles:
        r = bench_pyrvo_loop(n + 1, args.steps * 10, args.repeats)
        print(f"bare pyrvo loop, one simulator, {n + 1:2d} agents: {r['steps_per_s']:10.0f} steps/s")
        reference.append(r)
    ref = {r["agents"]: r["steps_per_s"] for r in reference}
    ratios = {}
    for c in cases:
        if c["B"] == 1 and c["obstacles"] + 1 in ref:
            key = f"rollout_B1_{c['obstacles']}_obstacles_{c['orca_backend']}_over_pyrvo_{c['obstacles'] + 1}_agents"
            ratios[key] = c["steps_per_s"] / ref[c["obstacles"] + 1]
    for g in gym:
        if g["obstacles"] + 1 in ref:
            ratios[f"gym_{g['obstacles']}_obstacles_over_pyrvo_{g['obstacles'] + 1}_agents"] = (
                g["steps_per_s"] / ref[g["obstacles"] + 1]
            )
    for k, v in ratios.items():
        print(f"{k}: {v:.3f}")
    out = {
        "cases": cases,
        "gym": gym,
        "pyrvo_reference": reference,
        "ratios": ratios,
        "torch_threads": torch.get_num_threads(),
        "machine": {
            "cpus": os.cpu_count(),
            "platform": platform.platform(),
            "load_avg": os.getloadavg(),
            "load_avg_before": load_before,
        },
        "command": "python scripts/bench_env.py " + " ".join(f"--{k} {v}" for k, v in vars(args).items() if k != "json"),
    }
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
