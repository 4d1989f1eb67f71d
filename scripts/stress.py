"""Seeded stress run of the hostile-input harness; writes the counts as JSON.

Runs (1) the full grid every attack x every defense x every hostile position value
(velocities, planner, obstacle count, layout and schedule drawn from a seeded
``random.Random``), then (2) ``--random`` further random stacks, all through
``tests/fuzz_stack.py`` (env -> attacks -> hostile transform -> defenses ->
planner, TorchRL ``reset`` / ``step_and_maybe_reset``). A failure is recorded with
its input and the run goes on; the exit code is 1 if any input failed.

    python scripts/stress.py --seed 0 --random 400 --json out/stress.json
"""
from __future__ import annotations

import argparse
import itertools
import json
import os
import random
import sys
import time
import traceback
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

import torch  # noqa: E402

from fuzz_stack import (  # noqa: E402
    ALL_ATTACKS, DAE_HISTORIES, DEFENSES, HOSTILE_VALUES, PLANNERS, Case, Counter, run_case,
)

VALUES = tuple(HOSTILE_VALUES)


def _random_case(r: random.Random, seed: int, **fixed) -> Case:
    kw = dict(
        attack=r.choice(ALL_ATTACKS),
        defense=r.choice(DEFENSES),
        planner=r.choice(PLANNERS),
        pos_value=r.choice(VALUES + (None,)),
        vel_value=r.choice(VALUES + (None,)),
        fraction=r.choice((1.0, 0.5, 0.1)),
        padding=r.random() < 0.3,
        hostile_first=r.random() < 0.5,
        obstacles=r.choice(("zero", "nmax", 1, 2, 5, 10)),
        robots=r.choice((1, 1, 2, 3)),
        dae_history=r.choice(DAE_HISTORIES),
        targets=r.choice(("all", "nearest", 1, 2)),
        probability=r.choice((1.0, 0.5)),
        layout=r.choice(("ring", "ring", "one_point", "at_robot")),
        batch=r.randint(1, 3),
        steps=r.randint(2, 16),
        seed=seed,
    )
    kw.update(fixed)
    return Case(**kw)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seed", type=int, default=0, help="seed of the case stream")
    p.add_argument("--random", type=int, default=400, help="random stacks after the grid")
    p.add_argument("--no-grid", action="store_true", help="skip the attack x defense x value grid")
    p.add_argument("--json", default="out/stress.json", help="where to write the counts")
    args = p.parse_args(argv)
    if args.random < 0:
        p.error(f"--random must be >= 0, got {args.random}")
    torch.set_num_threads(1)
    r = random.Random(args.seed)
    jobs = []
    if not args.no_grid:
        for i, (a, d, v) in enumerate(itertools.product(ALL_ATTACKS, DEFENSES, VALUES)):
            jobs.append(("grid", _random_case(r, args.seed * 100_003 + i, attack=a, defense=d, pos_value=v)))
    for i in range(args.random):
        jobs.append(("random", _random_case(r, args.seed * 100_003 + 50_000 + i)))
    counts = {"grid": Counter(), "random": Counter()}
    t0 = time.perf_counter()
    for kind, case in jobs:
        c = counts[kind]
        try:
            run_case(case, c)
        except Exception as err:  # record and go on
            c.failures += 1
            c.failed.append({"case": case.label(), "error": f"{type(err).__name__}: {err}",
                             "where": traceback.format_exc().strip().splitlines()[-3:]})
    total = Counter()
    for c in counts.values():
        for f in ("cases", "steps", "hostile_entries", "failures"):
            setattr(total, f, getattr(total, f) + getattr(c, f))
        total.failed += c.failed
    out = {
        "command": "python scripts/stress.py " + " ".join(argv if argv is not None else sys.argv[1:]),
        "seed": args.seed,
        "inputs_tried": total.cases + total.failures,
        "failures": total.failures,
        "env_steps": total.steps,
        "hostile_entries": total.hostile_entries,
        "grid": counts["grid"].as_dict(),
        "random": counts["random"].as_dict(),
        "attacks": list(ALL_ATTACKS),
        "defenses": list(DEFENSES),
        "planners": list(PLANNERS),
        "hostile_values": list(VALUES),
        "torch_threads": torch.get_num_threads(),
        "wall_s": round(time.perf_counter() - t0, 1),
    }
    path = Path(args.json)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(out, indent=1) + "\n")
    os.replace(tmp, path)
    print(f"stress: {out['inputs_tried']} inputs tried ({out['env_steps']} env steps, "
          f"{out['hostile_entries']} hostile entries), {out['failures']} failures, {out['wall_s']} s -> {path}")
    return 1 if total.failures else 0


if __name__ == "__main__":
    sys.exit(main())
