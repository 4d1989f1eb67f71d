"""The ``daecrit`` command: evaluate, render, demo, train, reproduce, sweep.

User errors (bad flags or values, missing files, ``--executor ray`` without the
``distributed`` extra) print one line naming the bad value and exit with code 2,
never a traceback. Cells or seeds that still fail after their retries are listed
(and written to ``OUT/failed_cells.json`` / ``OUT/seeds.json``); exit code 1.
"""
from __future__ import annotations

import argparse
import os
import sys
import warnings
from pathlib import Path

from .ray_runtime import MissingExtra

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
    from .checkpoint_io import atomic_write_json

    atomic_write_json(path, data, indent=1)


def _check_out(flag: str, value: str, kind: str) -> None:
    """Up-front check of an output path (``kind`` "file" or "dir"): UserError naming the flag and value."""
    p = Path(value)
    if kind == "dir" and p.exists() and not p.is_dir():
        raise UserError(f"{flag} {value!r} is an existing file, not a folder")
    if kind == "file" and p.is_dir():
        raise UserError(f"{flag} {value!r} is a folder; give a file path")
    anc = p if kind == "dir" else p.parent
    while not anc.exists() and anc != anc.parent:
        anc = anc.parent
    if not anc.is_dir():
        raise UserError(f"{flag} {value!r}: {str(anc)!r} is a file, not a folder")
    if not os.access(anc, os.W_OK | os.X_OK):
        raise UserError(f"{flag} {value!r}: cannot write in {str(anc)!r}")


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
    if args.json:
        _check_out("--json", args.json, "file")
    result = evaluate(cfg, progress=not args.quiet)
    print(_summary(result))
    if args.json:
        _write_json(args.json, result)
    return 0


def cmd_render(args) -> int:
    from .evaluation.planners import make_planner
    from .evaluation.protocol import make_cases, make_eval_env
    from .viz.trajectory import plot_trajectory, record_episode

    if args.case < 0:
        raise UserError(f"--case {args.case} must be an integer >= 0 (a case index of set 0)")
    _check_out("--out", args.out, "file")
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
    """The README's main job, on the shipped weights (checkpoints/).

    Evaluates Crit-LSTM and DAE-Crit-LSTM with and without the Table I attack
    (Biased(2) on every obstacle from step 1) on a small seeded set, prints the
    comparison table, and writes Fig. 6 and one Fig. 7 trajectory PNG.
    """
    from .evaluation.reproduce import ReproduceOptions, reproduce

    _check_out("--out", args.out, "dir")
    out = Path(args.out)
    opts = ReproduceOptions(out=out, quick=True, seed=args.seed, sets=args.sets, cases=args.cases,
                            progress=False, command=f"daecrit demo --out {args.out}")
    done = {}
    for name in ("table1", "fig6", "fig7"):
        done.update(reproduce(name, opts))
    t1 = done["table1"]
    print(f"Table I on the shipped weights ({args.sets} sets x {args.cases} cases, 1-10 obstacles, seed {args.seed}; "
          "the paper uses 10 x 200: `daecrit reproduce table1`):")
    print(t1["table"].to_markdown())
    print(f"wrote {t1['markdown']}, {t1['csv']}")
    for name in ("fig6", "fig7"):
        print(f"wrote {done[name]['png']}")
    return 0


def _check_ray_flags(args, executors: tuple[str, ...]) -> None:
    if args.executor not in executors:
        raise UserError(f"--executor {args.executor!r} is not allowed; valid: {', '.join(executors)}")
    if args.ray_address is not None and args.executor != "ray":
        raise UserError(f"--ray-address needs --executor ray (got --executor {args.executor})")
    if args.ray_address is not None and args.workers is not None:
        raise UserError(f"--workers {args.workers} sizes a local Ray runtime; the cluster at --ray-address "
                        f"{args.ray_address!r} has its own CPUs")
    if args.executor == "ray":
        from .ray_runtime import check_reachable, require_ray

        require_ray()  # a clear error naming the extra before any work
        if args.ray_address is not None:
            check_reachable(args.ray_address)


def _train_seeds(args) -> int:
    from .training.multi_seed import SeedsFailed, parse_seeds, train_seeds

    if args.resume:
        raise UserError("--resume continues one run; with --seeds re-run the same command (finished seeds are "
                        "skipped, interrupted ones resume from their checkpoints)")
    if args.recipe is None:
        raise UserError("--seeds needs a RECIPE")
    _check_ray_flags(args, ("local", "ray"))
    if args.out is not None:
        _check_out("--out", args.out, "dir")
    seeds = parse_seeds(args.seeds)
    command = " ".join(["daecrit train", args.recipe, *args.overrides, f"--seeds {args.seeds}",
                        *([f"--out {args.out}"] if args.out else [])])
    try:
        summary = train_seeds(args.recipe, args.overrides, seeds, args.out, executor=args.executor,
                              workers=args.workers, ray_address=args.ray_address, max_retries=args.max_retries,
                              quiet=args.quiet, command=command)
    except SeedsFailed as err:
        for f in err.failures:
            print(f"daecrit: seed {f['seed']} failed after its retries: {f['error']}", file=sys.stderr)
        print(f"daecrit: wrote {err.summary_path} (the other seeds)", file=sys.stderr)
        return 1
    fe = summary["final_eval"]
    fmt = lambda st: "n/a" if st["mean"] is None else f"{st['mean']:.3f} (SD {'n/a' if st['sd'] is None else format(st['sd'], '.3f')})"  # noqa: E731
    print(f"{summary['recipe']}: seeds {seeds} ({len(summary['seeds_trained'])} trained, "
          f"{len(summary['seeds_reused'])} already done); final eval across seeds: "
          + "  ".join(f"{m} {fmt(fe[m])}" for m in ("success", "collision", "timeout", "nav_time")))
    print(f"wrote {summary['path']}")
    return 0


def cmd_train(args) -> int:
    """Run a recipe: ``daecrit train recipes/crit_lstm_fast.yaml rl.episodes=500 --out runs/x``."""
    import yaml

    from .training.config import load_recipe

    if args.seeds is not None:
        if args.recipe and Path(args.recipe).is_file() and (yaml.safe_load(Path(args.recipe).read_text()) or {}).get("stage") == "dae":
            raise UserError("--seeds supports value-training recipes only (this is a DAE-fit recipe)")
        return _train_seeds(args)
    if args.executor != "local" or args.ray_address is not None:
        raise UserError("--executor/--ray-address apply to multi-seed training: add --seeds 0,1,2")
    if args.resume and args.recipe is not None:
        if "=" not in args.recipe:  # `train RECIPE --resume DIR`: which config would win is unclear
            raise UserError(f"give either a RECIPE ({args.recipe!r}) or --resume {args.resume!r}, not both "
                            "(a resumed run reads DIR/config.yaml; add key=value overrides after --resume DIR)")
        args.overrides = [args.recipe, *args.overrides]  # argparse put the first override in RECIPE
        args.recipe = None
    if not args.resume and args.recipe is None:
        raise UserError("train needs a RECIPE (e.g. recipes/tiny.yaml) or --resume RUN_DIR")
    if args.resume and args.out is not None:
        raise UserError(f"--out {args.out!r} does not apply to --resume: the run continues in {args.resume!r}")
    if args.out is not None:
        _check_out("--out", args.out, "dir")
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

            if args.out is not None:  # it would be ignored and the recipe's `out` file (a shipped one) replaced
                raise UserError(f"--out {args.out!r} does not apply to a defense-fit recipe ({str(recipe)!r}): "
                                "give the checkpoint file as the override out=PATH.pt")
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
    from .evaluation.executors import CellsFailed
    from .evaluation.reproduce import MissingCheckpoints, ReproduceOptions, reproduce
    from .evaluation.sweep import write_failure_report

    _check_ray_flags(args, ("local", "processes", "ray"))
    _check_out("--out", args.out, "dir")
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
        workers=args.workers, ray_address=args.ray_address, max_retries=args.max_retries,
        progress=not args.quiet, command=command,
    )
    missing = None
    report = Path(args.out) / "failed_cells.json"
    try:
        done = reproduce(args.experiment, opts)
    except MissingCheckpoints as err:
        done, missing = getattr(err, "done", {}), err
    except CellsFailed as err:
        write_failure_report(report, err)
        for line in opts.log:
            print(line)
        print(f"daecrit: {err.report()}\nwrote {report}; finished cells are kept in {Path(args.out) / 'cells'}: "
              "re-run the same command to retry only the failed ones", file=sys.stderr)
        return 1
    write_failure_report(report, None)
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


def cmd_sweep(args) -> int:
    """``daecrit sweep SPEC.yaml [--out DIR] [--executor local|processes|ray]``: a user grid, per-row statistics."""
    from .evaluation.executors import CellsFailed
    from .evaluation.sweep import load_spec, run_sweep

    _check_ray_flags(args, ("local", "processes", "ray"))
    spec = load_spec(args.spec)  # every spec error before any work
    out = Path(args.out) if args.out else Path("out") / f"sweep_{Path(args.spec).stem}"
    _check_out("--out", str(out), "dir")
    command = f"daecrit sweep {args.spec} --out {out}"
    opts = {"ray_address": args.ray_address, "max_retries": args.max_retries} if args.executor == "ray" else {}
    try:
        res = run_sweep(spec, out, executor=args.executor, workers=args.workers, progress=not args.quiet,
                        command=command, **opts)
    except CellsFailed as err:
        print(f"daecrit: {err.report()}\nwrote {out / 'failed_cells.json'}; finished cells are kept in "
              f"{out / 'cells'}: re-run the same command to retry only the failed ones", file=sys.stderr)
        return 1
    st = res["stats"]
    print(res["table"].to_markdown())
    print(f"{st['cells']} cells ({st['cells_reused']} already done); wrote {res['markdown']}, {res['csv']}, {res['json']}")
    return 0


def _add_executor_flags(p: argparse.ArgumentParser, executors: str, workers_help: str, retries: int = 2) -> None:
    p.add_argument("--executor", default="local", help=executors)
    p.add_argument("--workers", type=int, default=None, help=workers_help)
    p.add_argument("--ray-address", default=None,
                   help="--executor ray: a running Ray cluster (HOST:6379 of `ray start --head`, or auto); "
                        "default: start a local Ray runtime with --workers CPUs")
    p.add_argument("--max-retries", type=int, default=retries,
                   help=f"--executor ray: retries of a task whose worker died or that raised (default {retries})")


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
    p.add_argument("--seeds", default=None,
                   help="comma-separated seeds, e.g. 0,1,2: one run per seed in OUT/seed_<s>, mean/SD in OUT/seeds.json")
    _add_executor_flags(p, "with --seeds: local (one run after the other) or ray (one Ray task per seed)",
                        "with --seeds --executor ray: CPUs of the local Ray runtime (default: all)", retries=1)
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
    _add_executor_flags(p, "how cells run: local (this process), processes (a pool) or ray (Ray tasks; needs the "
                           "distributed extra)", "processes of --executor processes, CPUs of the local Ray runtime "
                           "of --executor ray (default: all)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=cmd_reproduce)

    p = sub.add_parser("sweep", help="a grid from a YAML spec (planners x defenses x attacks x obstacles x seeds)")
    p.add_argument("spec", help="SPEC.yaml (see docs/distributed.md)")
    p.add_argument("--out", default=None, help="output folder (default out/sweep_<spec name>; cells reused)")
    _add_executor_flags(p, "how cells run: local, processes or ray",
                        "processes of --executor processes, CPUs of the local Ray runtime (default: all)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser("demo", help="the quick-start job: evaluate, plot, summarise")
    p.add_argument("--out", default="out/demo")
    p.add_argument("--sets", type=int, default=2)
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
    except (UserError, ValueError, FileNotFoundError, MissingExtra) as err:
        print(f"daecrit: error: {err}", file=sys.stderr)
        return 2
    finally:
        from .ray_runtime import shutdown_ray

        shutdown_ray()  # only a runtime this command started


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
