"""Where K-robot teams fail: whom a colliding robot hits, and how abruptly learned robots turn.

Runs the evaluation protocol (``daecrit evaluate --robots K``, docs/teams.md) and records, at
every simulator step, two things the metrics do not hold:

* for every robot that collides on that step, whether the collision partner was another
  robot, an ORCA obstacle or both (the env's own rule: closest approach over the step with
  the commanded velocities, docs/env.md);
* for a robot that hits another robot, both robots' velocity change on that step and whether
  the partner was already parked (finished);
* for every robot still running, its velocity change ``|v_t - v_{t-1}|`` between two
  decisions. An ORCA agent changes its velocity smoothly; a learned robot may jump between
  two of the 81 actions, which makes it hard to predict for the others' constant-velocity
  lookahead and for the DAE (whose input is ``(p_{t-1}, v_{t-1}, p_t)``, Sec. V).

Usage::

    python scripts/team_failures.py --checkpoint checkpoints/crit_lstm_team.pt --robots 4 \\
        --obstacles 1-5 --sets 1 --cases 200 --json out/team_failures.json
"""
from __future__ import annotations

import argparse
import contextlib
import json
import math
import sys
from pathlib import Path

import numpy as np

from torchrl_daecrit.envs import crowd
from torchrl_daecrit.evaluation import protocol
from torchrl_daecrit.evaluation.config import EvalConfig

QUANTILES = (0.5, 0.9, 0.99)


class _Recorder:
    """Collision partners and velocity changes of the robots, step by step."""

    def __init__(self):
        self.partners = {"robot": 0, "obstacle": 0, "both": 0}
        self.dv: list[np.ndarray] = []
        self.robot_hits: list[tuple[float, float, bool]] = []  # (own |dv|, partner |dv|, partner parked)

    def record(self, env: crowd.CrowdNavEnv, vel: np.ndarray) -> None:
        w = env._w
        active = ~w.robot_done
        vel = np.where(active[..., None], vel, 0.0)  # as the env's step: finished robots stand still
        d_obs, drr = crowd.step_gaps(w, vel, env.dt, 2 * env._radius)  # the env's own collision rule
        d_rob = np.full_like(d_obs, math.inf) if drr is None else drr.min(-1)
        dv = np.linalg.norm(vel - w.robot_vel, axis=-1)  # [B, K]; a parked robot's vel is 0
        for b, k in zip(*np.nonzero(active & ((d_obs < 0) | (d_rob < 0)))):
            both = d_obs[b, k] < 0 and d_rob[b, k] < 0
            self.partners["both" if both else "robot" if d_rob[b, k] < 0 else "obstacle"] += 1
            if d_rob[b, k] < 0:
                j = int(drr[b, k].argmin())
                self.robot_hits.append((float(dv[b, k]), float(dv[b, j]), bool(w.robot_done[b, j])))
        moving = active & (w.step_count[:, None] > 0)  # v_{t-1} is a decision of the robot's own
        self.dv.append(dv[moving])


@contextlib.contextmanager
def recording(recorder: _Recorder):
    """Call ``recorder.record`` before every ``CrowdNavEnv._advance`` while the block runs."""
    original = crowd.CrowdNavEnv._advance

    def advance(self, vel):
        recorder.record(self, vel)
        return original(self, vel)

    crowd.CrowdNavEnv._advance = advance
    try:
        yield recorder
    finally:
        crowd.CrowdNavEnv._advance = original


def team_failures(cfg: EvalConfig) -> dict:
    """Evaluate ``cfg`` set by set; its metrics plus the collision partners and velocity changes."""
    recorder = _Recorder()
    sets = []
    with recording(recorder):
        for s in range(cfg.sets):
            sets.append(protocol.evaluate_set(cfg, s))
    dv = np.concatenate(recorder.dv) if recorder.dv else np.zeros(0)
    total = sum(recorder.partners.values())
    hits = np.array(recorder.robot_hits, dtype=float).reshape(-1, 3)
    return {
        "config": cfg.to_dict(),
        "metrics": {m: v["mean"] for m, v in protocol.aggregate_sets(sets).items() if m != "per_robot"},
        "collisions_by_partner": recorder.partners,
        "robot_collision_share": (recorder.partners["robot"] + recorder.partners["both"]) / total if total else None,
        "velocity_change": {
            "robot_steps": int(dv.size),
            "mean": float(dv.mean()) if dv.size else None,
            **{f"q{round(q * 100)}": float(np.quantile(dv, q)) if dv.size else None for q in QUANTILES},
            "share_above_0.5": float((dv > 0.5).mean()) if dv.size else None,
        },
        # at the steps where a robot hits another robot: both robots' velocity change on that step
        "robot_collisions": {
            "count": int(len(hits)),
            "partner_parked": int(hits[:, 2].sum()),
            "mean_own_velocity_change": float(hits[:, 0].mean()) if len(hits) else None,
            "mean_partner_velocity_change": float(hits[:, 1].mean()) if len(hits) else None,
        },
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--planner", default="crit_lstm")
    p.add_argument("--checkpoint", default="checkpoints/crit_lstm_team.pt")
    p.add_argument("--robots", type=int, default=4)
    p.add_argument("--obstacles", default="1-5", help="LO-HI ORCA obstacles per case (default 1-5)")
    p.add_argument("--sets", type=int, default=1)
    p.add_argument("--cases", type=int, default=200)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--defense", default="none")
    p.add_argument("--attack", default="none")
    p.add_argument("--attack-scale", type=float, default=None)
    p.add_argument("--shared-intent", action="store_true", help="the robots decide in priority order (docs/teams.md)")
    p.add_argument("--json", type=Path, default=None, help="write the result here")
    a = p.parse_args(argv)
    cfg = EvalConfig(planner=a.planner, checkpoint=a.checkpoint, robots=a.robots, obstacles=a.obstacles,
                     sets=a.sets, cases=a.cases, seed=a.seed, defense=a.defense, attack=a.attack,
                     attack_scale=a.attack_scale, shared_intent=a.shared_intent)
    out = team_failures(cfg)
    text = json.dumps(out, indent=2)
    if a.json:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
