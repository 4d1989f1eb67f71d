"""Measure the attack strength of Table II's six attacks on seeded circle-crossing cases.

Attack strength = mean ||p_received - p_true|| over the attacked entries (paper
Sec. VII-C), accumulated by ``torchrl_daecrit.evaluation.metrics.ErrorMeter`` (the
metric of ``daecrit evaluate``); the env is ``evaluation.stack.make_stack``'s. Each attack (Table II parameters) runs on the same cases: ``--cases``
test cases with 1..15 ORCA obstacles, the robot driven by ``OrcaPolicy``
(straight-to-goal velocities if it is missing). By default the policy sees the
true positions (``--robot-view true``), so every attack is measured on the same
episodes, as for a robot that the attack does not derail (the paper's DAE rows);
``--robot-view received`` feeds it the attacked observations instead. Every
observation the robot decides on (t = 0 .. terminal - 1) counts; also reported:
the mean over all real entries and the mean true distance from the origin of the
attacked entries (the zero attack's strength, which the percentage and rotation
strengths scale with; docs/attacks.md).

Usage::

    python scripts/measure_attack_strength.py --cases 200 --json out/attack_strength.json
"""
from __future__ import annotations

import argparse
import json
import sys
import time

import torch
from torchrl.envs.utils import step_mdp

from torchrl_daecrit import keys as K
from torchrl_daecrit.envs import CrowdNavEnv, test_case
from torchrl_daecrit.evaluation.metrics import ErrorMeter
from torchrl_daecrit.evaluation.stack import make_stack

try:
    from torchrl_daecrit.envs import OrcaPolicy
except ImportError:  # pragma: no cover - fallback before the ORCA policy exists
    OrcaPolicy = None

#: name, registry name, scale, extra options (Table II, Sec. VII-C).
ATTACKS = [
    ("biased", "biased", 1.0, {}),
    ("percentage", "percentage", 1.25, {}),
    ("zero", "zero", None, {}),
    ("delay", "delay", 1, {}),
    ("rotation", "rotation", None, {}),
    ("physical_removal", "physical_removal", None, {}),
    ("physical_removal_nearest", "physical_removal", None, {"targets": "nearest"}),
]
PAPER = {"biased": 1.457, "percentage": 2.832, "zero": 2.263, "delay": 0.162, "rotation": 3.629,
         "physical_removal": 0.520, "physical_removal_nearest": 0.520}


def straight_to_goal(td):
    """Fallback robot policy: unit velocity towards the goal."""
    rs = td[K.ROBOT_STATE]
    d = rs[..., K.RS_GX : K.RS_GY + 1] - rs[..., K.RS_PX : K.RS_PY + 1]
    n = torch.linalg.vector_norm(d, dim=-1, keepdim=True)
    td.set(K.ACTION, torch.where(n > 1, d / n.clamp_min(1e-9), d))
    return td


def run_attack(name, scale, options, cases, batch, seed, robot_view) -> dict:
    policy = OrcaPolicy() if OrcaPolicy is not None else straight_to_goal
    meter = ErrorMeter()
    tot = dict(norm=0.0, steps=0, episodes=0)
    opts = {"scale": scale, "targets": "all", **options}
    for lo in range(0, len(cases), batch):
        chunk = cases[lo : lo + batch]
        base = CrowdNavEnv(batch_size=len(chunk), obstacles=(1, 15), action_mode="velocity", seed=seed)
        base.queue_cases(chunk)
        env = make_stack(base, attack=name, attack_options=opts, seed=seed + lo)
        td = env.reset()
        alive = torch.ones(len(chunk), dtype=torch.bool)
        while alive.any():
            meter.update(td, alive)
            am = td[K.ATTACK_MASK] & alive.view(-1, 1)
            tot["norm"] += float(torch.linalg.vector_norm(td[K.TRUE_POS].double(), dim=-1)[am].sum())
            tot["steps"] += int(alive.sum())
            view = td
            if robot_view == "true":
                view = td.clone().set(K.OBS_POS, td[K.TRUE_POS])
            td.set(K.ACTION, policy(view)[K.ACTION])
            td = step_mdp(env.step(td))
            alive = alive & ~td[K.DONE].view(-1)
        tot["episodes"] += len(chunk)
    res, n_att, n_all = meter.result(), meter.count("attack_strength"), meter.count("attack_strength_all")
    return {
        "strength": res["attack_strength"] or 0.0,
        "strength_over_all_real_entries": res["attack_strength_all"] or 0.0,
        "attacked_entries": n_att,
        "real_entries": n_all,
        "attacked_fraction": n_att / max(n_all, 1),
        "mean_true_norm_of_attacked": tot["norm"] / max(n_att, 1),
        "decision_steps": tot["steps"],
        "episodes": tot["episodes"],
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=200)
    ap.add_argument("--set-index", type=int, default=0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--batch", type=int, default=50)
    ap.add_argument("--robot-view", choices=("true", "received"), default="true")
    ap.add_argument("--only", nargs="*", default=None, help="subset of attack names")
    ap.add_argument("--json", default=None, help="write the results here")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    cases = [test_case(args.seed, args.set_index, i, obstacles=(1, 15)) for i in range(args.cases)]
    results = {}
    for label, name, scale, opts in ATTACKS:
        if args.only and label not in args.only:
            continue
        t0 = time.perf_counter()
        r = run_attack(name, scale, opts, cases, args.batch, args.seed, args.robot_view)
        r.update(paper=PAPER[label], scale=scale, options=opts, seconds=round(time.perf_counter() - t0, 2))
        results[label] = r
        print(f"{label:26s} strength {r['strength']:.3f} (paper {r['paper']:.3f})  "
              f"over all real {r['strength_over_all_real_entries']:.3f}  attacked {r['attacked_fraction']:.3f}  "
              f"|p| {r['mean_true_norm_of_attacked']:.3f}  {r['seconds']} s", flush=True)
    out = {
        "command": " ".join(["python", "scripts/measure_attack_strength.py", *(argv if argv is not None else sys.argv[1:])]),
        "cases": args.cases, "obstacles": [1, 15], "seed": args.seed, "set_index": args.set_index,
        "robot_policy": "OrcaPolicy" if OrcaPolicy is not None else "straight_to_goal",
        "robot_view": args.robot_view, "results": results,
    }
    if args.json:
        import os

        os.makedirs(os.path.dirname(args.json) or ".", exist_ok=True)
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
