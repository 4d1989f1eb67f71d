"""The ``daecrit`` command: evaluate, render, demo.

User errors (bad flags or values, missing files) print one line naming the bad
value and exit with code 2, never a traceback.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import warnings
from pathlib import Path

__all__ = ["main", "build_parser"]


class UserError(ValueError):
    """A bad user input; reported without a traceback (exit code 2)."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse's own errors: exit 2 with the message
        raise UserError(message)


def _add_eval_flags(p: argparse.ArgumentParser) -> None:
    from .evaluation.config import DAE_HISTORIES, PLANNERS
    from .envs.scenarios import CASE_MODES, SCENARIOS

    p.add_argument("--planner", default="orca", help=f"one of {', '.join(PLANNERS)}")
    p.add_argument("--checkpoint", default=None, help="planner checkpoint (default: shipped weights)")
    p.add_argument("--defense", default="none", help="none, dae, kalman, ssr, pid_piper, delorean, ...")
    p.add_argument("--defense-checkpoint", default=None)
    p.add_argument("--dae-history", default="oracle", help=f"one of {', '.join(DAE_HISTORIES)}")
    p.add_argument("--attack", default="none", help="none, biased, percentage, zero, delay, rotation, physical_removal")
    p.add_argument("--attack-scale", type=float, default=None)
    p.add_argument("--attack-targets", default="all", help="'all' or K obstacles per episode")
    p.add_argument("--attack-start", type=int, default=1)
    p.add_argument("--attack-end", type=int, default=None)
    p.add_argument("--attack-probability", type=float, default=1.0)
    p.add_argument("--obstacles", default="1-10", help="LO-HI obstacle count per case")
    p.add_argument("--scenario", default="circle_crossing", help=f"one of {', '.join(SCENARIOS)}")
    p.add_argument("--robots", type=int, default=1, help="learned robots per scene (Algorithm 2)")
    p.add_argument("--sets", type=int, default=1)
    p.add_argument("--cases", type=int, default=200)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--robot-visible", action="store_true", help="ORCA obstacles see the robot")
    p.add_argument("--case-mode", default="ours", help=f"one of {', '.join(CASE_MODES)}")
    p.add_argument("--quiet", action="store_true", help="no progress bars")


def _eval_config(args):
    from .evaluation.config import EvalConfig

    return EvalConfig(
        planner=args.planner,
        checkpoint=args.checkpoint,
        defense=args.defense,
        defense_checkpoint=args.defense_checkpoint,
        dae_history=args.dae_history,
        attack=args.attack,
        attack_scale=args.attack_scale,
        attack_targets=args.attack_targets,
        attack_start=args.attack_start,
        attack_end=args.attack_end,
        attack_probability=args.attack_probability,
        obstacles=args.obstacles,
        scenario=args.scenario,
        robots=args.robots,
        sets=args.sets,
        cases=args.cases,
        seed=args.seed,
        robot_visible=args.robot_visible,
        case_mode=args.case_mode,
        per_case=getattr(args, "per_case", False),
    )


def _write_json(path: str, data: dict) -> None:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(p.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=1))
    os.replace(tmp, p)


def _summary(result: dict) -> str:
    f = lambda m: result[m]["mean"]  # noqa: E731
    fmt = lambda v, spec=".3f": "n/a" if v is None else format(v, spec)  # noqa: E731
    return (
        f"success {fmt(f('success'))}  collision {fmt(f('collision'))}  timeout {fmt(f('timeout'))}  "
        f"nav_time {fmt(f('nav_time'), '.2f')} s  dec_time {fmt(f('dec_time') * 1e3 if f('dec_time') else None, '.3f')} ms  "
        f"correction_error {fmt(f('correction_error'))}  attack_strength {fmt(f('attack_strength'))}"
    )


def cmd_evaluate(args) -> int:
    from .evaluation.protocol import evaluate

    cfg = _eval_config(args)
    result = evaluate(cfg, progress=not args.quiet)
    print(_summary(result))
    if args.json:
        _write_json(args.json, result)
    return 0


def cmd_render(args) -> int:
    from .evaluation.planners import make_planner
    from .evaluation.protocol import make_cases, make_eval_env
    from .viz.trajectory import plot_trajectory, record_episode

    args.sets, args.cases = 1, args.case + 1
    cfg = _eval_config(args)
    policy, mode = make_planner(cfg)
    env = make_eval_env(cfg, 1, mode)
    base = getattr(env, "base_env", env)
    base.queue_cases([make_cases(cfg, 0)[args.case]])
    traj = record_episode(env, policy)
    title = f"{cfg.planner} | defense {cfg.defense} | attack {cfg.attack} | case {args.case}: {', '.join(traj.outcome)}"
    path = plot_trajectory(traj, args.out, title=title)
    print(f"wrote {path} ({', '.join(traj.outcome)}, {traj.robots.shape[0] - 1} steps)")
    return 0


def cmd_demo(args) -> int:
    """The README's main job: seeded ORCA-robot episodes, a trajectory PNG and a summary."""
    from .evaluation.config import EvalConfig
    from .evaluation.planners import make_planner
    from .evaluation.protocol import evaluate, make_cases, make_eval_env
    from .viz.trajectory import plot_trajectory, record_episode

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cfg = EvalConfig(planner="orca", obstacles=(1, 10), sets=1, cases=args.cases, seed=args.seed, per_case=True)
    result = evaluate(cfg, progress=False)
    _write_json(str(out / "orca_summary.json"), result)
    policy, mode = make_planner(cfg)
    env = make_eval_env(cfg, 1, mode)
    getattr(env, "base_env", env).queue_cases(make_cases(cfg, 0)[:1])
    traj = record_episode(env, policy)
    png = plot_trajectory(traj, out / "orca_trajectory.png", title=f"ORCA robot, seeded case 0: {traj.outcome[0]}")
    print(f"ORCA robot, {cfg.cases} seeded cases, 1-10 obstacles: {_summary(result)}")
    print(f"wrote {png} and {out / 'orca_summary.json'}")
    return 0


def cmd_train(args) -> int:
    """Run a recipe: ``daecrit train recipes/crit_lstm_fast.yaml rl.episodes=500 --out runs/x``."""
    import yaml

    from .training.config import load_recipe

    if args.resume:
        run_dir = Path(args.resume)
        saved = run_dir / "config.yaml"
        if not saved.is_file():
            raise FileNotFoundError(f"cannot resume: {str(saved)!r} does not exist")
        cfg = load_recipe(saved, args.overrides)
    else:
        recipe = Path(args.recipe)
        if recipe.is_file() and (yaml.safe_load(recipe.read_text()) or {}).get("stage") == "dae":
            from .training.dae_fit import main as dae_main

            return dae_main(["--recipe", str(recipe), *args.overrides])
        cfg = load_recipe(recipe, args.overrides)
        run_dir = Path(args.out or f"runs/{cfg['name']}")
    from .training.value_rl import ValueTrainer

    meta = ValueTrainer(cfg, run_dir, quiet=args.quiet, resume=bool(args.resume)).run()
    fe = meta["final_eval"]
    print(f"{cfg['name']}: {meta['episodes']} RL episodes; final eval ({fe['cases']} cases): "
          f"success {fe.get('success')} collision {fe.get('collision')} timeout {fe.get('timeout')}; "
          f"outputs in {run_dir}")
    return 0


def cmd_reproduce(args) -> int:
    """``daecrit reproduce table1|...|all [--quick] --out DIR``: tables as Markdown + CSV, figures as PNG."""
    from .evaluation.reproduce import MissingCheckpoints, ReproduceOptions, reproduce

    flags = [f"--{k.replace('_', '-')} {v}" for k, v in (
        ("checkpoint_dir", args.checkpoint_dir), ("defense_dir", args.defense_dir), ("seed", args.seed or None),
        ("sets", args.sets), ("cases", args.cases)) if v is not None]
    if args.dae_history != "oracle":
        flags.append(f"--dae-history {args.dae_history}")
    command = " ".join(["daecrit reproduce", args.experiment, *(["--quick"] if args.quick else []), *flags,
                        f"--out {args.out}"])
    opts = ReproduceOptions(
        out=Path(args.out), quick=args.quick, checkpoint_dir=args.checkpoint_dir, defense_dir=args.defense_dir,
        dae_history=args.dae_history, seed=args.seed, sets=args.sets, cases=args.cases, executor=args.executor,
        workers=args.workers, progress=not args.quiet, command=command,
    )
    missing = None
    try:
        done = reproduce(args.experiment, opts)
    except MissingCheckpoints as err:
        done, missing = getattr(err, "done", {}), err
    for line in opts.log:
        print(line)
    for name, res in done.items():
        if "table" in res:
            print(res["table"].to_markdown())
            print(f"wrote {res['markdown']}, {res['csv']}, {res['json']}")
        else:
            print(f"wrote {res['png']} and {res['json']}" + (f" (outcomes {res['outcomes']})" if "outcomes" in res else ""))
    if missing is not None:
        raise missing
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="daecrit", description="DAE-Crit-LSTM: robust crowd navigation under position deception attacks")
    sub = parser.add_subparsers(dest="command", parser_class=_Parser)

    p = sub.add_parser("evaluate", help="run seeded test sets and write metrics JSON")
    _add_eval_flags(p)
    p.add_argument("--per-case", action="store_true", help="add each case's outcome to the JSON")
    p.add_argument("--json", default=None, help="write the result JSON here")
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser("render", help="PNG of one seeded episode")
    _add_eval_flags(p)
    p.add_argument("--case", type=int, default=0, help="case index in set 0")
    p.add_argument("--out", required=True, help="PNG path")
    p.set_defaults(func=cmd_render)

    p = sub.add_parser("train", help="run a training recipe (YAML) with key=value overrides")
    p.add_argument("recipe", nargs="?", default=None, help="recipes/NAME.yaml (omit with --resume)")
    p.add_argument("overrides", nargs="*", help="dotted.key=value overrides, e.g. rl.episodes=500")
    p.add_argument("--out", default=None, help="run directory (default runs/NAME)")
    p.add_argument("--resume", default=None, help="continue the run in this directory from its last checkpoint")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("reproduce", help="the paper's Tables I-IV and Figs. 6-7 (Markdown, CSV, PNG)")
    p.add_argument("experiment", choices=("table1", "table2", "table3", "table4", "fig6", "fig7", "all"))
    p.add_argument("--quick", action="store_true", help="few sets and cases (minutes); the outputs state the sizes")
    p.add_argument("--out", required=True, help="output folder (per-cell results under OUT/cells/ are reused)")
    p.add_argument("--checkpoint-dir", default=None, help="folder of the planner weights (default: checkpoints/)")
    p.add_argument("--defense-dir", default=None, help="folder of dae.pt, ssr.pt, pid_piper.pt (default: checkpoints/)")
    p.add_argument("--dae-history", default="oracle", help="DAE history mode: oracle (paper), recursive, received")
    p.add_argument("--seed", type=int, default=0, help="test-set seed")
    p.add_argument("--sets", type=int, default=None, help="override the number of test sets of every table")
    p.add_argument("--cases", type=int, default=None, help="override the cases per set of every table")
    p.add_argument("--executor", default="local", help="how cells run: local (this process) or processes (a pool)")
    p.add_argument("--workers", type=int, default=None, help="processes for --executor processes (default: CPUs)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=cmd_reproduce)

    p = sub.add_parser("demo", help="the quick-start job: evaluate, plot, summarise")
    p.add_argument("--out", default="out/demo")
    p.add_argument("--cases", type=int, default=50)
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=cmd_demo)
    return parser


def main(argv: list[str] | None = None) -> int:
    warnings.filterwarnings("ignore", category=DeprecationWarning)
    warnings.filterwarnings("ignore", category=FutureWarning)
    import torch

    torch.set_num_threads(1)
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        if not getattr(args, "command", None):
            parser.print_help()
            return 2
        if getattr(args, "quiet", False) is False and not sys.stderr.isatty():
            args.quiet = True
        return args.func(args)
    except (UserError, ValueError, FileNotFoundError) as err:
        print(f"daecrit: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
