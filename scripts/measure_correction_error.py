"""Correction errors of the defenses (Table III protocol) and the DAE history study.

Part 1 (Table III, §VII-D): test cases ``test_case(seed, set, case)`` with 1..10
obstacles, Biased(1) on ONE obstacle for steps 10..20, an ORCA-driven robot
(the planner is not needed for the correction error), each defense behind the
same attack; correction error = mean ||p̂_t − p_t|| over the attacked entries
(also over all real entries and steps). Paper: KF 0.417, SSR 0.413, PID-Piper
0.141, Delorean 0.533, DAE 0.057.

Part 2 (notes/literature.md §5.4): the DAE in the three history modes, without
attack and under persistent attacks on all obstacles from step 1, error over all
real entries of steps 1..45 (mean, steps 1-5, steps 41-45).

Usage::

    python scripts/measure_correction_error.py --json out/correction_error.json --sets 10 --cases 200
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import torch
from torchrl.envs import Compose, TransformedEnv

from torchrl_daecrit import keys
from torchrl_daecrit.attacks import Biased, NoAttack, make_attack
from torchrl_daecrit.defenses import make_defense
from torchrl_daecrit.envs import CrowdNavEnv, OrcaPolicy, test_case

PAPER = {"kalman": 0.417, "ssr": 0.413, "pid_piper": 0.141, "delorean": 0.533, "dae": 0.057}


def run_cases(attack, defense, cases, batch: int, steps: int = 100):
    """Rolls out ``cases`` (ORCA robot) and returns the stacked first-episode frames' error data."""
    errs, attacked, real, tsteps = [], [], [], []
    for start in range(0, len(cases), batch):
        chunk = cases[start:start + batch]
        env = CrowdNavEnv(batch_size=len(chunk), obstacles=(1, 10), action_mode="velocity", seed=10_000 + start)
        env.queue_cases(chunk)
        tenv = TransformedEnv(env, Compose(attack(start), defense()))
        with torch.no_grad():
            td = tenv.rollout(steps, OrcaPolicy(), break_when_any_done=False)
        nxt = td.get("next")
        done = nxt.get(keys.DONE).squeeze(-1)  # [B, T]
        first = (torch.cumsum(done.long(), 1) - done.long()) == 0  # frames of the first episode
        err = torch.linalg.vector_norm(nxt.get(keys.OBS_POS) - nxt.get(keys.TRUE_POS), dim=-1)  # [B, T, N]
        m = nxt.get(keys.OBS_MASK) & first.unsqueeze(-1)
        errs.append(err)
        attacked.append(nxt.get(keys.ATTACK_MASK) & m)
        real.append(m)
        tsteps.append(nxt.get(keys.STEP_COUNT).squeeze(-1).unsqueeze(-1).expand_as(m))
    cat = lambda xs: torch.cat([x.reshape(-1) for x in xs])  # noqa: E731
    return cat(errs).double(), cat(attacked), cat(real), cat(tsteps)


def mean_over(err, sel):
    """Mean of ``err`` over ``sel`` (None when empty) and the count."""
    sel = sel & torch.isfinite(err)
    return (float(err[sel].mean()) if sel.any() else None), int(sel.sum())


def _fmt(x) -> str:
    return "  -  " if x is None else f"{x:.3f}"


def table3(sets, batch, seed, defenses):
    """``sets``: list of case lists; per-set correction errors, their mean and SD (ddof 1)."""
    rows = {}
    for name, kw in defenses.items():
        t0 = time.perf_counter()
        dname = name.split(":")[0]  # "kalman:Q=0.05" -> "kalman"
        per_set, sums = [], {"att": [0.0, 0], "all": [0.0, 0]}
        for si, cases in enumerate(sets):
            base = seed + 1000 * si
            attack = lambda s: Biased(1.0, targets=1, start_step=10, end_step=20, seed=base + s)  # noqa: E731
            err, att, real, _ = run_cases(attack, lambda: make_defense(dname, **kw), cases, batch)
            ce, n_att = mean_over(err, att)
            ce_all, n_all = mean_over(err, real)
            per_set.append(ce)
            sums["att"][0] += (ce or 0.0) * n_att
            sums["att"][1] += n_att
            sums["all"][0] += (ce_all or 0.0) * n_all
            sums["all"][1] += n_all
        ps = torch.tensor([x for x in per_set if x is not None], dtype=torch.float64)
        ce = sums["att"][0] / max(sums["att"][1], 1)
        rows[name] = {"correction_error": ce, "attacked_entries": sums["att"][1],
                      "set_mean": float(ps.mean()), "set_sd": float(ps.std()) if len(ps) > 1 else None,
                      "per_set": per_set, "error_all_entries": sums["all"][0] / max(sums["all"][1], 1),
                      "real_entries": sums["all"][1], "paper": PAPER.get(dname), "seconds": time.perf_counter() - t0}
        print(f"{name:24s} attacked {_fmt(ce)} (n={sums['att'][1]}, set SD {_fmt(rows[name]['set_sd'])})"
              f"  all {_fmt(rows[name]['error_all_entries'])}", file=sys.stderr)
    return rows


def dae_history(cases, batch, seed, attacks):
    rows = {}
    for history in ("oracle", "recursive", "received"):
        for att_name, make in attacks.items():
            defense = lambda: make_defense("dae", history=history)  # noqa: E731
            err, _, real, t = run_cases(lambda s: make(seed + s), defense, cases, batch)
            win = real & (t >= 1) & (t <= 45)
            mean, n = mean_over(err, win)
            early, _ = mean_over(err, win & (t <= 5))
            late, n_late = mean_over(err, win & (t >= 41))
            rows[f"{history}/{att_name}"] = {"mean_1_45": mean, "steps_1_5": early, "steps_41_45": late,
                                             "entries": n, "entries_41_45": n_late}
            print(f"dae {history:9s} {att_name:14s} {_fmt(mean)} / {_fmt(early)} / {_fmt(late)}", file=sys.stderr)
    return rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--json", required=True, help="output JSON file")
    p.add_argument("--cases", type=int, default=200, help="test cases per set (Table III: 200)")
    p.add_argument("--sets", type=int, default=1, help="test sets (Table III: 10)")
    p.add_argument("--history-cases", type=int, default=100, help="cases for the DAE history study")
    p.add_argument("--batch", type=int, default=50)
    p.add_argument("--seed", type=int, default=0, help="test-set seed (set index 0) and attack seed")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    t0 = time.perf_counter()
    sets = [[test_case(args.seed, si, c, (1, 10)) for c in range(args.cases)] for si in range(args.sets)]
    defenses = {"none": {}, "kalman": {}, "kalman:Q=0.05": {"Q": 0.05},
                "kalman:Q=0.1": {"Q": 0.1}, "kalman:Q=2.2e-4": {"Q": 2.2e-4}, "ssr": {}, "pid_piper": {},
                "delorean": {"attack_start": 10, "attack_end": 20}, "dae": {"history": "oracle"}}
    t3 = table3(sets, args.batch, args.seed, defenses)
    hcases = sets[0][: args.history_cases]
    attacks = {"none": lambda s: NoAttack(seed=s),
               "biased1_all": lambda s: make_attack("biased", 1.0, start=1, seed=s),
               "biased2_all": lambda s: make_attack("biased", 2.0, start=1, seed=s),
               "zero_all": lambda s: make_attack("zero", start=1, seed=s)}
    hist = dae_history(hcases, args.batch, args.seed, attacks)
    out = {"command": "python scripts/measure_correction_error.py " + " ".join(argv or sys.argv[1:]),
           "protocol": {"sets": args.sets, "cases_per_set": args.cases, "history_cases": args.history_cases,
                        "obstacles": [1, 10], "attack": "biased(1), one obstacle, steps 10..20",
                        "robot": "ORCA (velocity actions)", "test_seed": args.seed,
                        "checkpoints": "checkpoints/dae.pt, ssr.pt, pid_piper.pt"},
           "table3": t3, "dae_history": hist, "seconds": time.perf_counter() - t0}
    path = Path(args.json)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
