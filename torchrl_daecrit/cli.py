"""The ``daecrit`` command: evaluate, render, demo, train, reproduce, sweep.

Exit codes: 0 success; 2 a user error (bad flags or values, missing files,
``--executor ray`` without the ``distributed`` extra: a
:class:`~torchrl_daecrit.errors.ConfigError`, ``FileNotFoundError`` or
:class:`~torchrl_daecrit.ray_runtime.MissingExtra`), printed as one line naming
the bad value (``--debug`` adds the traceback); 1 cells or seeds that still fail
after their retries (listed, and written to ``OUT/failed_cells.json`` /
``OUT/seeds.json``), or any other exception: a bug, printed with its traceback.

Building the parser and ``--help`` / ``--version`` import no torch: the names the
flags offer are listed here (``tests/test_cli.py`` checks them against the
registries) and every subcommand imports its machinery when it runs.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import traceback
import warnings
from pathlib import Path

from .errors import ConfigError

__all__ = ["main", "build_parser"]

# The names the flags offer (``choices=``), as in the registries they are checked against
# (tests/test_cli.py): listed here because importing those registries imports torch.
#: evaluation.config.PLANNERS
PLANNERS = ("orca", "crit_lstm", "lstm_rl", "sarl", "cadrl")
#: defenses.registry.DEFENSE_NAMES
DEFENSES = ("none", "dae", "kalman", "ssr", "pid_piper", "delorean", "deployable", "robust")
#: attacks.registry.ATTACKS (the Sec. VII attacks and the held-out ones, attacks.registry.HELD_OUT)
ATTACKS = ("none", "biased", "percentage", "zero", "delay", "rotation", "physical_removal",
           "slow_drift", "freeze", "ghost_offset", "repel")
#: evaluation.config.DAE_HISTORIES
DAE_HISTORIES = ("oracle", "recursive", "received")
#: envs.scenarios.SCENARIOS
SCENARIOS = ("circle_crossing", "square_crossing")
#: envs.scenarios.CASE_MODES
CASE_MODES = ("ours", "crowdnav")
#: evaluation.reproduce.EXPERIMENTS, plus "all"
EXPERIMENTS = ("table1", "table2", "table3", "table4", "fig6", "fig7", "teams", "sensing", "all")
#: evaluation.executors.EXECUTORS
EXECUTORS = ("local", "processes", "ray")
#: planning.lookahead.LOOKAHEAD_MODES (docs/planner.md "Lookahead modes")
LOOKAHEADS = ("received", "true_reward", "simulator", "simulator_clean")
_LOOKAHEAD_HELP = ("the planner's one-step lookahead (docs/planner.md): received = the deployable planner; "
                   "true_reward, simulator, simulator_clean are PRIVILEGED: reads ground truth (CrowdNav's "
                   "query_env protocols, to reproduce the paper's undefended rows)")
#: sensing.PRESETS (docs/sensing.md)
SENSING = ("ideal", "lidar", "radar", "broadcast")
#: envs.orca.ORCA_BACKENDS (docs/env.md)
ORCA_BACKENDS = ("pyrvo", "torch")
_ORCA_BACKEND_HELP = ("the ORCA implementation of the obstacles and of the ORCA planner: pyrvo = RVO2 itself "
                      "(the reference), torch = the same algorithm in float64 for all cases at once (docs/env.md)")
_SENSING_HELP = ("sensing preset applied before the attack (docs/sensing.md): ideal = exact observations, "
                 "lidar, radar or broadcast")

# Upper bounds of the integer flags (lower bounds are checked where the value is used, with
# messages naming the field): beyond them a value is a typo, and huge ones overflowed in torch.
MAX_STEP = 10**6  # --attack-start/--attack-end (an episode has at most a few hundred steps)
MAX_SETS = 10**4
MAX_CASES = 10**6
MAX_SEED = 2**31 - 1  # as the recipes' seeds
MAX_ROBOTS = 1000
MAX_DELAY = 1000  # --attack delay --attack-scale: steps (its buffer holds that many positions)
MAX_WORKERS = 1024
MAX_RETRIES = 100


def _int_flag(hi: int, lo: int | None = None):
    """An argparse ``type``: an int ``<= hi`` (and ``>= lo`` when given), else a one-line error."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"invalid int value: {text!r}") from None
        if value > hi or (lo is not None and value < lo):
            bounds = f"at most {hi}" if lo is None else f"within [{lo}, {hi}]"
            raise argparse.ArgumentTypeError(f"{text} is out of range: must be {bounds}")
        return value

    parse.__name__ = "int"
    return parse


class _Formatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows ``(default: X)``, except where the help text states it (``None`` defaults, switches)."""

    def _get_help_string(self, action):
        if action.default is None or action.default is False:
            return action.help
        return super()._get_help_string(action)


class _Parser(argparse.ArgumentParser):
    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", _Formatter)
        super().__init__(*args, **kwargs)

    def error(self, message):  # argparse's own errors: one line, exit 2
        raise ConfigError(message)


def _add_eval_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument("--planner", default="orca", choices=PLANNERS, help="the robot's planner (Sec. VII)")
    p.add_argument("--checkpoint", default=None,
                   help="planner checkpoint of a learned planner (default: the shipped checkpoints/<planner>.pt, "
                        "dae_<planner>.pt with --defense dae)")
    p.add_argument("--defense", default="none", choices=DEFENSES, help="the defense between attack and planner")
    p.add_argument("--defense-checkpoint", default=None,
                   help="weights of dae, kalman, ssr, pid_piper, deployable (default: the shipped one in checkpoints/)")
    p.add_argument("--dae-history", default="oracle", choices=DAE_HISTORIES,
                   help="the DAE's history: oracle (the paper; PRIVILEGED: the true previous state), recursive "
                        "or received (deployable)")
    p.add_argument("--attack", default="none", choices=ATTACKS, help="the position deception attack (Sec. VII-B)")
    p.add_argument("--attack-scale", type=float, default=None,
                   help="biased: noise scale, percentage: factor, delay: steps (default: the attack's own)")
    p.add_argument("--attack-targets", default="all", help="attacked obstacles: all, nearest or K per episode")
    p.add_argument("--attack-start", type=_int_flag(MAX_STEP), default=1, help="first attacked step (>= 0)")
    p.add_argument("--attack-end", type=_int_flag(MAX_STEP), default=None,
                   help="last attacked step, inclusive (default: until the episode ends)")
    p.add_argument("--attack-probability", type=float, default=1.0, help="per-episode probability of the attack")
    p.add_argument("--attack-option", action="append", default=None, metavar="KEY=VALUE",
                   help="further attack constructor option, value parsed as YAML (repeatable; e.g. copy_velocity=true)")
    p.add_argument("--defense-option", action="append", default=None, metavar="KEY=VALUE",
                   help="further defense constructor option, value parsed as YAML (repeatable; e.g. Q=0.05)")
    p.add_argument("--sensing", default="ideal", choices=SENSING, help=_SENSING_HELP)
    p.add_argument("--lookahead", default="received", choices=LOOKAHEADS, help=_LOOKAHEAD_HELP)
    p.add_argument("--orca-backend", default="pyrvo", choices=ORCA_BACKENDS, help=_ORCA_BACKEND_HELP)
    p.add_argument("--obstacles", default="1-10", help="LO-HI obstacle count per case (or N)")
    p.add_argument("--scenario", default="circle_crossing", choices=SCENARIOS, help="the scene layout")
    p.add_argument("--robots", type=_int_flag(MAX_ROBOTS), default=1, help="learned robots per scene (Algorithm 2)")
    p.add_argument("--shared-intent", action="store_true",
                   help="teams: the robots decide in index order, each seeing the earlier robots' chosen velocities "
                        "(communication, not ground truth; docs/teams.md) (default: all decide at once)")
    p.add_argument("--sets", type=_int_flag(MAX_SETS), default=1, help="seeded test sets")
    p.add_argument("--cases", type=_int_flag(MAX_CASES), default=200, help="cases per set")
    p.add_argument("--seed", type=_int_flag(MAX_SEED), default=0, help="test-set seed")
    p.add_argument("--robot-visible", action="store_true", help="ORCA obstacles see the robot (default: they do not)")
    p.add_argument("--case-mode", default="ours", choices=CASE_MODES,
                   help="case generator: ours or crowdnav (CrowdNav's seeding: its exact test cases)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")


def _attack_scale(args):
    """``--attack-scale`` as the attack takes it: delay counts steps (``2`` -> the int 2, at most MAX_DELAY)."""
    scale = args.attack_scale
    if args.attack != "delay" or scale is None or not math.isfinite(scale) or scale != int(scale):
        return scale  # the other attacks take a float; EvalConfig / Delay name what is wrong with the rest
    if not 1 <= scale <= MAX_DELAY:
        raise ConfigError(f"--attack-scale {args.attack_scale!r} is the delay in steps: must be an integer "
                          f"within [1, {MAX_DELAY}]")
    return int(scale)


def _eval_config(args):
    from .evaluation.config import EvalConfig, parse_options

    return EvalConfig(
        planner=args.planner,
        checkpoint=args.checkpoint,
        defense=args.defense,
        defense_checkpoint=args.defense_checkpoint,
        dae_history=args.dae_history,
        attack=args.attack,
        attack_scale=_attack_scale(args),
        attack_targets=args.attack_targets,
        attack_start=args.attack_start,
        attack_end=args.attack_end,
        attack_probability=args.attack_probability,
        attack_options=parse_options(getattr(args, "attack_option", None), "--attack-option"),
        defense_options=parse_options(getattr(args, "defense_option", None), "--defense-option"),
        obstacles=args.obstacles,
        scenario=args.scenario,
        robots=args.robots,
        sets=args.sets,
        cases=args.cases,
        seed=args.seed,
        robot_visible=args.robot_visible,
        case_mode=args.case_mode,
        per_case=getattr(args, "per_case", False),
        sensing=args.sensing,
        lookahead=getattr(args, "lookahead", "received"),
        shared_intent=getattr(args, "shared_intent", False),
        orca_backend=getattr(args, "orca_backend", "pyrvo"),
    )


def _write_json(path: str, data: dict) -> None:
    from .checkpoint_io import atomic_write_json

    atomic_write_json(path, data, indent=1)


def _check_out(flag: str, value: str, kind: str) -> None:
    """Up-front check of an output path (``kind`` "file" or "dir"): ConfigError naming the flag and value."""
    p = Path(value)
    if kind == "dir" and p.exists() and not p.is_dir():
        raise ConfigError(f"{flag} {value!r} is an existing file, not a folder")
    if kind == "file" and p.is_dir():
        raise ConfigError(f"{flag} {value!r} is a folder; give a file path")
    anc = p if kind == "dir" else p.parent
    while not anc.exists() and anc != anc.parent:
        anc = anc.parent
    if not anc.is_dir():
        raise ConfigError(f"{flag} {value!r}: {str(anc)!r} is a file, not a folder")
    if not os.access(anc, os.W_OK | os.X_OK):
        raise ConfigError(f"{flag} {value!r}: cannot write in {str(anc)!r}")


def _input_weights(cfg) -> list[Path]:
    """The weight files an evaluation of ``cfg`` reads: the planner's and the defense's (given or shipped)."""
    from .evaluation.planners import defense_checkpoint, planner_checkpoint

    return [f for f in (planner_checkpoint(cfg), defense_checkpoint(cfg)) if f is not None]


def _check_not_an_input(flag: str, value: str, cfg) -> None:
    """ConfigError when the output ``value`` of ``flag`` is one of the weight files the run reads."""
    out = Path(value)
    for weights in _input_weights(cfg):
        if out.resolve() == weights.resolve() or (
                out.exists() and weights.exists() and os.path.samefile(out, weights)):
            raise ConfigError(f"{flag} {value!r} is the weight file {str(weights)!r} this run loads; "
                              "writing there would destroy it: give another path")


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
        _check_not_an_input("--json", args.json, cfg)
    result = evaluate(cfg, progress=not args.quiet)
    print(_summary(result))
    if result.get("privileged"):
        print("PRIVILEGED (not deployable): reads " + "; ".join(result["privileged"]))
    if args.json:
        _write_json(args.json, result)
    return 0


def _record_case(cfg, case: int):
    """Run case ``case`` of set 0 of ``cfg`` with its planner and stack; return its trajectory."""
    from .evaluation.planners import make_planner
    from .evaluation.protocol import make_cases, make_eval_env
    from .viz.trajectory import record_episode

    policy, mode = make_planner(cfg)
    env = make_eval_env(cfg, 1, mode)
    getattr(env, "base_env", env).queue_cases([make_cases(cfg, 0)[case]])
    return record_episode(env, policy)


def cmd_render(args) -> int:
    from .viz.trajectory import plot_strip, plot_trajectory

    if args.case < 0:
        raise ConfigError(f"--case {args.case} must be an integer >= 0 (a case index of set 0)")
    if not 1 <= args.frames <= 12:
        raise ConfigError(f"--frames {args.frames} must be 1 (one plot) or 2..12 (a strip of snapshots)")
    _check_out("--out", args.out, "file")
    args.sets, args.cases = 1, args.case + 1
    cfg = _eval_config(args)
    _check_not_an_input("--out", args.out, cfg)
    traj = _record_case(cfg, args.case)
    title = f"{cfg.planner} | defense {cfg.defense} | attack {cfg.attack} | case {args.case}: {', '.join(traj.outcome)}"
    path = (plot_trajectory(traj, args.out, title=title) if args.frames == 1
            else plot_strip(traj, args.out, frames=args.frames, title=title))
    print(f"wrote {path} ({', '.join(traj.outcome)}, {traj.steps} steps)")
    return 0


def cmd_demo(args) -> int:
    """The README's main job, on the shipped weights (checkpoints/).

    Evaluates Crit-LSTM and DAE-Crit-LSTM with and without the Table I attack
    (Biased(2) on every obstacle from step 1) on a small seeded set, prints the
    comparison table, and writes Fig. 6, the Fig. 7 trajectory PNGs and a team episode strip
    (4 robots with the shipped team planner).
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
    print(f"wrote {_demo_team_episode(out, args.seed)}")
    return 0


def _demo_team_episode(out: Path, seed: int) -> str:
    """A team episode (Algorithm 2, docs/teams.md): 4 robots running the shipped team planner
    among 0..5 ORCA obstacles, case 0 of the seed's set, drawn as a strip of 4 snapshots."""
    from .evaluation.config import EvalConfig
    from .resources import shipped_dir
    from .viz.trajectory import plot_strip

    ckpt = shipped_dir("checkpoints") / "crit_lstm_team.pt"
    cfg = EvalConfig(planner="crit_lstm", checkpoint=str(ckpt), robots=4, obstacles=(0, 5), sets=1, cases=1, seed=seed)
    traj = _record_case(cfg, 0)
    path = plot_strip(traj, out / "team_episode.png", frames=4,
                      title=f"4 learned robots ({ckpt.name}) among {traj.obstacles.shape[1]} ORCA obstacles, "
                            f"seed {seed}: {', '.join(traj.outcome)}")
    return f"{path} (team episode: {', '.join(traj.outcome)})"


def _check_ray_flags(args, executors: tuple[str, ...]) -> None:
    if args.executor not in executors:
        raise ConfigError(f"--executor {args.executor!r} is not allowed; valid: {', '.join(executors)}")
    if args.ray_address is not None and args.executor != "ray":
        raise ConfigError(f"--ray-address needs --executor ray (got --executor {args.executor})")
    if args.ray_address is not None and args.workers is not None:
        raise ConfigError(f"--workers {args.workers} sizes a local Ray runtime; the cluster at --ray-address "
                        f"{args.ray_address!r} has its own CPUs")
    if args.executor == "ray":
        from .ray_runtime import check_reachable, require_ray

        require_ray()  # a clear error naming the extra before any work
        if args.ray_address is not None:
            check_reachable(args.ray_address)


def _train_seeds(args) -> int:
    from .training.multi_seed import SeedsFailed, parse_seeds, train_seeds

    if args.resume:
        raise ConfigError("--resume continues one run; with --seeds re-run the same command (finished seeds are "
                        "skipped, interrupted ones resume from their checkpoints)")
    if args.recipe is None:
        raise ConfigError("--seeds needs a RECIPE")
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
    from .resources import recipe_path
    from .training.config import load_config, load_recipe

    if args.recipe is not None and not args.resume:  # a file, else a shipped recipe's name (from any folder)
        args.recipe = str(recipe_path(args.recipe))
    if args.seeds is not None:
        if args.recipe and load_config(args.recipe, args.overrides).stage == "dae":
            raise ConfigError("--seeds supports value-training recipes only (this is a DAE-fit recipe)")
        return _train_seeds(args)
    if args.executor != "local" or args.ray_address is not None:
        raise ConfigError("--executor/--ray-address apply to multi-seed training: add --seeds 0,1,2")
    if args.resume and args.recipe is not None:
        if "=" not in args.recipe:  # `train RECIPE --resume DIR`: which config would win is unclear
            raise ConfigError(f"give either a RECIPE ({args.recipe!r}) or --resume {args.resume!r}, not both "
                            "(a resumed run reads DIR/config.yaml; add key=value overrides after --resume DIR)")
        args.overrides = [args.recipe, *args.overrides]  # argparse put the first override in RECIPE
        args.recipe = None
    if not args.resume and args.recipe is None:
        raise ConfigError("train needs a RECIPE (e.g. recipes/tiny.yaml) or --resume RUN_DIR")
    if args.resume and args.out is not None:
        raise ConfigError(f"--out {args.out!r} does not apply to --resume: the run continues in {args.resume!r}")
    if args.out is not None:
        _check_out("--out", args.out, "dir")
    if args.resume:
        run_dir = Path(args.resume)
        saved = run_dir / "config.yaml"
        if not saved.is_file():
            raise FileNotFoundError(f"cannot resume: {str(saved)!r} does not exist")
        cfg = load_recipe(saved, args.overrides)
    else:
        recipe = load_config(args.recipe, args.overrides)  # the one guarded load: stage and validated config
        if recipe.stage == "dae":
            from .training.fit_stage import run_fit

            if args.out is not None:  # it would be ignored and the recipe's `out` file (a shipped one) replaced
                raise ConfigError(f"--out {args.out!r} does not apply to a defense-fit recipe ({args.recipe!r}): "
                                "give the checkpoint file as the override out=PATH.pt")
            return run_fit(recipe, quiet=args.quiet)
        cfg = recipe.config
        run_dir = Path(args.out or f"runs/{cfg['name']}")
    from .training.value_rl import ValueTrainer

    meta = ValueTrainer(cfg, run_dir, quiet=args.quiet, resume=bool(args.resume), force=args.force).run()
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
    if args.sensing != "ideal":
        flags.append(f"--sensing {args.sensing}")
    if args.lookahead != "received":
        flags.append(f"--lookahead {args.lookahead}")
    if args.orca_backend != "pyrvo":
        flags.append(f"--orca-backend {args.orca_backend}")
    command = " ".join(["daecrit reproduce", args.experiment, *(["--quick"] if args.quick else []), *flags,
                        f"--out {args.out}"])
    opts = ReproduceOptions(
        out=Path(args.out), quick=args.quick, checkpoint_dir=args.checkpoint_dir, defense_dir=args.defense_dir,
        dae_history=args.dae_history, sensing=args.sensing, lookahead=args.lookahead,
        orca_backend=args.orca_backend, seed=args.seed, sets=args.sets, cases=args.cases,
        executor=args.executor,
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
    from .evaluation.sweep import load_spec, run_sweep, validate_spec

    _check_ray_flags(args, ("local", "processes", "ray"))
    spec = load_spec(args.spec)  # every spec error before any work
    if args.sensing is not None:
        if "sensing" in spec:
            raise ConfigError(f"--sensing {args.sensing} and the spec's sensing: {spec['sensing']!r} both set the "
                              "sensing; give one")
        spec = validate_spec({**spec, "sensing": args.sensing})
    out = Path(args.out) if args.out else Path("out") / f"sweep_{Path(args.spec).stem}"
    _check_out("--out", str(out), "dir")
    command = f"daecrit sweep {args.spec}" + (f" --sensing {args.sensing}" if args.sensing else "") + f" --out {out}"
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


def _add_executor_flags(p: argparse.ArgumentParser, executors: tuple[str, ...], executor_help: str,
                        workers_help: str, retries: int = 2) -> None:
    p.add_argument("--executor", default="local", choices=executors, help=executor_help)
    p.add_argument("--workers", type=_int_flag(MAX_WORKERS, lo=1), default=None, help=workers_help)
    p.add_argument("--ray-address", default=None,
                   help="--executor ray: a running Ray cluster (HOST:6379 of `ray start --head`, or auto) "
                        "(default: start a local Ray runtime with --workers CPUs)")
    p.add_argument("--max-retries", type=_int_flag(MAX_RETRIES, lo=0), default=retries,
                   help="--executor ray: retries of a task whose worker died or that raised")


def _add_common_flags(p: argparse.ArgumentParser) -> None:
    """``--debug`` after the subcommand too (``SUPPRESS``: it does not reset a ``--debug`` given before it)."""
    p.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                   help="show the full traceback of a user error too")


def build_parser() -> argparse.ArgumentParser:
    """The ``daecrit`` parser; building it (and ``--help``) imports no torch."""
    from . import __version__

    parser = _Parser(prog="daecrit", description="DAE-Crit-LSTM: robust crowd navigation under position deception attacks",
                     epilog="exit codes: 0 done; 2 a user error (one line naming the bad value); 1 failed cells or "
                            "seeds, or an internal error (printed with its traceback)")
    parser.add_argument("--version", action="version", version=f"daecrit {__version__}",
                        help="print the package version and exit")
    parser.add_argument("--debug", action="store_true",
                        help="show the full traceback of a user error too (any other error always has one)")
    sub = parser.add_subparsers(dest="command", parser_class=_Parser)

    p = sub.add_parser("evaluate", help="run seeded test sets and write metrics JSON")
    _add_eval_flags(p)
    p.add_argument("--per-case", action="store_true", help="add each case's outcome to the JSON")
    p.add_argument("--json", default=None,
                   help="write the result JSON here (not one of the weight files it loads) (default: print only)")
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser("render", help="PNG of one seeded episode")
    _add_eval_flags(p)
    p.add_argument("--case", type=_int_flag(MAX_CASES), default=0, help="case index in set 0")
    p.add_argument("--out", required=True, help="PNG path (not one of the weight files it loads)")
    p.add_argument("--frames", type=int, default=1,
                   help="1: the whole episode in one plot; 2-12: a strip of that many snapshots in time")
    p.set_defaults(func=cmd_render)

    p = sub.add_parser("train", help="run a training recipe (YAML) with key=value overrides")
    p.add_argument("recipe", nargs="?", default=None, help="recipes/NAME.yaml (omit with --resume)")
    p.add_argument("overrides", nargs="*", help="dotted.key=value overrides, e.g. rl.episodes=500")
    p.add_argument("--out", default=None, help="run directory (default: runs/NAME)")
    p.add_argument("--resume", default=None, help="continue the run in this directory from its last checkpoint (default: a new run)")
    p.add_argument("--force", action="store_true",
                   help="start over in a run directory that holds a run (its outputs are removed; default: refuse)")
    p.add_argument("--seeds", default=None,
                   help="comma-separated seeds, e.g. 0,1,2: one run per seed in OUT/seed_<s>, mean/SD in OUT/seeds.json (default: one run, the recipe's seed)")
    _add_executor_flags(p, ("local", "ray"),
                        "with --seeds: local (one run after the other) or ray (one Ray task per seed)",
                        "with --seeds --executor ray: CPUs of the local Ray runtime (default: all)", retries=1)
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("reproduce", help="the paper's Tables I-IV and Figs. 6-7, plus teams and sensing (Markdown, CSV, PNG)")
    p.add_argument("experiment", choices=EXPERIMENTS, help="a table or figure of the paper; teams (Algorithm 2, docs/teams.md) or sensing (the sensing presets, docs/sensing.md), beyond the paper; all = every experiment of the paper")
    p.add_argument("--quick", action="store_true", help="few sets and cases (minutes); the outputs state the sizes")
    p.add_argument("--out", required=True, help="output folder (per-cell results under OUT/cells/ are reused)")
    p.add_argument("--checkpoint-dir", default=None, help="folder of the planner weights (default: checkpoints/)")
    p.add_argument("--defense-dir", default=None, help="folder of the defense weights dae.pt, ssr.pt, pid_piper.pt, deployable.pt, robust.pt and an optional kalman.pt (a fitted Kalman model, docs/sensing-defenses.md; default: checkpoints/)")
    p.add_argument("--dae-history", default="oracle", choices=DAE_HISTORIES,
                   help="DAE history mode: oracle (the paper; PRIVILEGED: the true previous state), recursive, "
                        "received (deployable)")
    p.add_argument("--sensing", default="ideal", choices=SENSING, help=_SENSING_HELP + " (every row)")
    p.add_argument("--lookahead", default="received", choices=LOOKAHEADS,
                   help=_LOOKAHEAD_HELP + " (every learned-planner row; the tables say which)")
    p.add_argument("--orca-backend", default="pyrvo", choices=ORCA_BACKENDS, help=_ORCA_BACKEND_HELP + " (every row)")
    p.add_argument("--seed", type=_int_flag(MAX_SEED), default=0, help="test-set seed")
    p.add_argument("--sets", type=_int_flag(MAX_SETS), default=None,
                   help="override the number of test sets of every table (default: the paper's, fewer with --quick)")
    p.add_argument("--cases", type=_int_flag(MAX_CASES), default=None,
                   help="override the cases per set of every table (default: the paper's, fewer with --quick)")
    _add_executor_flags(p, EXECUTORS, "how cells run: local (this process), processes (a pool) or ray (Ray tasks; "
                        "needs the distributed extra)", "processes of --executor processes, CPUs of the local Ray "
                        "runtime of --executor ray (default: all)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=cmd_reproduce)

    p = sub.add_parser("sweep", help="a grid from a YAML spec (planners x defenses x attacks x obstacles x seeds)")
    p.add_argument("spec", help="SPEC.yaml (see docs/distributed.md)")
    p.add_argument("--out", default=None, help="output folder, cells reused (default: out/sweep_<spec name>)")
    p.add_argument("--sensing", default=None, choices=SENSING,
                   help=_SENSING_HELP + " (every row; default: the spec's sensing:, else ideal)")
    _add_executor_flags(p, EXECUTORS, "how cells run: local, processes or ray",
                        "processes of --executor processes, CPUs of the local Ray runtime (default: all)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser("demo", help="the quick-start job: evaluate, plot, summarise")
    p.add_argument("--out", default="out/demo", help="output folder")
    p.add_argument("--sets", type=_int_flag(MAX_SETS), default=2, help="seeded test sets")
    p.add_argument("--cases", type=_int_flag(MAX_CASES), default=50, help="cases per set")
    p.add_argument("--seed", type=_int_flag(MAX_SEED), default=0, help="test-set seed")
    p.set_defaults(func=cmd_demo)

    for p in sub.choices.values():
        _add_common_flags(p)
    return parser


def _debug_requested(argv: list[str]) -> bool:
    """``--debug`` anywhere before a ``--`` (known before parsing, so argparse errors honour it too)."""
    return "--debug" in (argv[: argv.index("--")] if "--" in argv else argv)


def main(argv: list[str] | None = None) -> int:
    """Run ``daecrit ARGV``; returns the exit code (0 done, 2 user error, 1 failure or bug)."""
    argv = sys.argv[1:] if argv is None else list(argv)
    debug = _debug_requested(argv)
    warnings.filterwarnings("ignore", category=DeprecationWarning)
    warnings.filterwarnings("ignore", category=FutureWarning)
    from .ray_runtime import MissingExtra, shutdown_ray  # light: ray itself is imported on demand

    user_errors = (ConfigError, FileNotFoundError, MissingExtra)
    parser = build_parser()
    try:
        try:
            args = parser.parse_args(argv)
        except SystemExit as done:  # --help, --version (argparse's errors raise ConfigError)
            return done.code if isinstance(done.code, int) else 0
        if not getattr(args, "command", None):
            parser.print_help()
            return 2
        if getattr(args, "quiet", False) is False and not sys.stderr.isatty():
            args.quiet = True
        import torch

        torch.set_num_threads(1)
        return args.func(args)
    except user_errors as err:
        if debug:
            traceback.print_exc()
        print(f"daecrit: error: {err}", file=sys.stderr)
        return 2
    except Exception:  # a bug: keep its traceback
        traceback.print_exc()
        print("daecrit: internal error (the traceback above is a bug, not a bad input)", file=sys.stderr)
        return 1
    finally:
        shutdown_ray()  # only a runtime this command started


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
