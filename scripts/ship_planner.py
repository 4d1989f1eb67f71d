"""Copy a finished training run's planner into checkpoints/ with its JSON sidecar.

    python scripts/ship_planner.py runs/cadrl_fast cadrl [--note "..."] [--dest checkpoints]

The sidecar (``checkpoints/NAME.json``) records the command that trains the run again, the
recipe, the commit, the episode/update counts, wall times, the validation history and the
final evaluation, all read from ``RUN_DIR/metrics.json``. The command carries the run's
overrides: every key where ``RUN_DIR/config.yaml`` (the resolved config the run used) differs
from the recipe as shipped, as ``key=value`` (e.g. ``rl.episodes=5000``).
"""
from __future__ import annotations

import argparse
import json
import shlex
import shutil
import sys
from pathlib import Path

import yaml

from torchrl_daecrit.checkpoint_io import atomic_write_json
from torchrl_daecrit.errors import ConfigError
from torchrl_daecrit.models.checkpoints import load_planner
from torchrl_daecrit.resources import recipe_path
from torchrl_daecrit.training.config import load_recipe


def _leaves(cfg: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in cfg.items():
        if isinstance(v, dict) and v:
            out.update(_leaves(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def _yaml_value(v) -> str:
    text = yaml.safe_dump(v, default_flow_style=True, width=10**9).strip()
    return text[: -len("...")].strip() if text.endswith("...") else text


def run_overrides(run_dir: Path, recipe: str) -> list[str]:
    """``key=value`` for every leaf where the run's ``config.yaml`` differs from ``recipe`` as shipped
    (none without a ``config.yaml`` or a readable recipe); each is shell-quoted where it needs to be."""
    saved_path = run_dir / "config.yaml"
    if not saved_path.is_file():
        return []
    saved = _leaves(yaml.safe_load(saved_path.read_text()) or {})
    try:
        base = _leaves(load_recipe(recipe_path(recipe)))
    except (ConfigError, OSError) as err:  # e.g. a recipe outside recipes/: ship, but say the command is partial
        print(f"warning: recipe {recipe!r} cannot be read ({err}); the sidecar's command lists no overrides",
              file=sys.stderr)
        return []
    return [shlex.quote(f"{k}={_yaml_value(v)}") for k, v in saved.items() if k not in base or base[k] != v]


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
        "command": " ".join(["daecrit train", recipe, *run_overrides(args.run_dir, recipe),
                             f"--out runs/{args.run_dir.name} --quiet"]),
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
