"""Correction errors of the defenses (Table III protocol) and the DAE history study.

Part 1 (Table III, §VII-D): test cases ``test_case(seed, set, case)`` with 1..10
obstacles, Biased(1) on ONE obstacle for steps 10..20, an ORCA-driven robot
(the planner is not needed for the correction error), each defense behind the
same attack; correction error = mean ||p̂_t − p_t|| over the attacked entries
(also over all real entries and steps), accumulated by
``torchrl_daecrit.evaluation.metrics.ErrorMeter`` (the metric of ``daecrit evaluate``)
behind the stack of ``evaluation.stack.make_stack``. Paper: KF 0.417, SSR 0.413, PID-Piper
0.141, Delorean 0.533, DAE 0.057.

Part 2 (docs/defenses.md): the DAE in the three history modes, without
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

from torchrl_daecrit import keys
from torchrl_daecrit.envs import CrowdNavEnv, OrcaPolicy, test_case
from torchrl_daecrit.evaluation.metrics import ErrorMeter
from torchrl_daecrit.evaluation.stack import make_stack

PAPER = {"kalman": 0.417, "ssr": 0.413, "pid_piper": 0.141, "delorean": 0.533, "dae": 0.057}


def run_cases(attack: dict, defense: dict, cases, batch: int, meters: dict, steps: int = 100) -> None:
    """Rolls out ``cases`` (ORCA robot) behind ``make_stack(**attack, **defense)``; feeds ``meters``.

    ``attack`` holds ``attack``, ``attack_options`` and ``seed`` (the chunk's start
    case is added to the seed); ``meters`` maps ``select(real, t) -> bool mask`` to
    an :class:`ErrorMeter`, fed with the first-episode frames it selects
    (``real``: real rows of the first episode, ``t``: the frame's step index).
    """
    for start in range(0, len(cases), batch):
        chunk = cases[start:start + batch]
        env = CrowdNavEnv(batch_size=len(chunk), obstacles=(1, 10), action_mode="velocity", seed=10_000 + start)
        env.queue_cases(chunk)
        tenv = make_stack(env, **{**attack, "seed": attack["seed"] + start}, **defense, keep_none=True)
        with torch.no_grad():
            td = tenv.rollout(steps, OrcaPolicy(), break_when_any_done=False)
        nxt = td.get("next")
        done = nxt.get(keys.DONE).squeeze(-1)  # [B, T]
        first = (torch.cumsum(done.long(), 1) - done.long()) == 0  # frames of the first episode
        real = nxt.get(keys.OBS_MASK) & first.unsqueeze(-1)
        t = nxt.get(keys.STEP_COUNT).squeeze(-1).unsqueeze(-1).expand_as(real)
        for select, meter in meters.items():
            meter.update(nxt, sel=select(real, t))


def _fmt(x) -> str:
    return "  -  " if x is None else f"{x:.3f}"


def table3(sets, batch, seed, defenses):
    """``sets``: list of case lists; per-set correction errors, their mean and SD (ddof 1)."""
    rows = {}
    for name, kw in defenses.items():
        t0 = time.perf_counter()
        dname = name.split(":")[0]  # "kalman:Q=0.05" -> "kalman"
        per_set, total = [], ErrorMeter()
        for si, cases in enumerate(sets):
            attack = {"attack": "biased", "attack_options": {"scale": 1.0, "targets": 1, "start": 10, "end": 20},
                      "seed": seed + 1000 * si}
            meter = ErrorMeter()
            run_cases(attack, {"defense": dname, "defense_options": kw}, cases, batch, {lambda r, t: r: meter})
            per_set.append(meter.result()["correction_error"])
            for m, (s, n) in meter.sums.items():
                total.sums[m][0] += s
                total.sums[m][1] += n
        ps = torch.tensor([x for x in per_set if x is not None], dtype=torch.float64)
        res = total.result()
        ce = res["correction_error"] or 0.0
        rows[name] = {"correction_error": ce, "attacked_entries": total.count("correction_error"),
                      "set_mean": float(ps.mean()), "set_sd": float(ps.std()) if len(ps) > 1 else None,
                      "per_set": per_set, "error_all_entries": res["correction_error_all"] or 0.0,
                      "real_entries": total.count("correction_error_all"), "paper": PAPER.get(dname),
                      "seconds": time.perf_counter() - t0}
        print(f"{name:24s} attacked {_fmt(ce)} (n={rows[name]['attacked_entries']}, set SD {_fmt(rows[name]['set_sd'])})"
              f"  all {_fmt(rows[name]['error_all_entries'])}", file=sys.stderr)
    return rows


def dae_history(cases, batch, seed, attacks):
    rows = {}
    for history in ("oracle", "recursive", "received"):
        for att_name, attack in attacks.items():
            win, first5, last5 = ErrorMeter(), ErrorMeter(), ErrorMeter()
            meters = {lambda r, t: r & (t >= 1) & (t <= 45): win, lambda r, t: r & (t >= 1) & (t <= 5): first5,
                      lambda r, t: r & (t >= 41) & (t <= 45): last5}
            run_cases({**attack, "seed": seed}, {"defense": "dae", "defense_options": {"history": history}},
                      cases, batch, meters)
            mean, early, late = (m.result()["correction_error_all"] for m in (win, first5, last5))
            rows[f"{history}/{att_name}"] = {"mean_1_45": mean, "steps_1_5": early, "steps_41_45": late,
                                             "entries": win.count("correction_error_all"),
                                             "entries_41_45": last5.count("correction_error_all")}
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
    attacks = {"none": {"attack": "none"},
               "biased1_all": {"attack": "biased", "attack_options": {"scale": 1.0, "start": 1}},
               "biased2_all": {"attack": "biased", "attack_options": {"scale": 2.0, "start": 1}},
               "zero_all": {"attack": "zero", "attack_options": {"start": 1}}}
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
