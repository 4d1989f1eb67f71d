"""Copy a finished training run's planner into checkpoints/ with its JSON sidecar.

    python scripts/ship_planner.py runs/cadrl_fast cadrl [--note "..."] [--dest checkpoints]

The sidecar (``checkpoints/NAME.json``) records the command that trains the run again, the
recipe, the commit, the episode/update counts, wall times, the validation history and the
final evaluation, all read from ``RUN_DIR/metrics.json``.
"""
from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

from torchrl_daecrit.checkpoint_io import atomic_write_json
from torchrl_daecrit.models.checkpoints import load_planner


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir", type=Path)
    ap.add_argument("name", help="checkpoint name without .pt, e.g. cadrl or dae_sarl")
    ap.add_argument("--dest", type=Path, default=Path("checkpoints"))
    ap.add_argument("--note", default=None, help="free text for the sidecar (e.g. the machine's load)")
    args = ap.parse_args(argv)
    src, metrics_path = args.run_dir / "planner.pt", args.run_dir / "metrics.json"
    for p in (src, metrics_path):
        if not p.is_file():
            sys.exit(f"error: {str(p)!r} does not exist; is {str(args.run_dir)!r} a finished training run?")
    if not args.name.replace("_", "").isalnum():
        sys.exit(f"error: name {args.name!r} must be letters, digits and underscores")
    load_planner(src)  # a readable planner file, or a clear error naming it
    m = json.loads(metrics_path.read_text())
    recipe = f"recipes/{m['recipe']}.yaml"
    dest = args.dest / f"{args.name}.pt"
    args.dest.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(src, dest)
    side = {
        "file": dest.name,
        "command": f"daecrit train {recipe} --out runs/{m['recipe']} --quiet",
        "recipe": recipe,
        "commit": m.get("commit"),
        "init_checkpoint": m.get("init_checkpoint"),
        "episodes": m["episodes"],
        "updates": m["updates"],
        "rl_wall_s": round(m["wall_s_rl"], 1),
        "il_total_s": None if m.get("il_total_s") is None else round(m["il_total_s"], 1),
        "il_counts": m.get("il_counts"),
        "final_eval": m["final_eval"],
        "validation": m["validation"],
    }
    if m.get("lookahead"):  # a PRIVILEGED training lookahead (docs/training.md)
        side["lookahead"] = m["lookahead"]
    if m.get("sensing"):  # the training env's sensing noise (docs/sensing.md)
        side["sensing"] = m["sensing"]
    if m.get("attack"):  # attacks in the training loop (docs/training.md)
        side["attack"] = m["attack"]
    if args.note:
        side["note"] = args.note
    atomic_write_json(args.dest / f"{args.name}.json", side, indent=1)
    print(f"{dest}: final eval {m['final_eval']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
