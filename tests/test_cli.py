"""The ``daecrit`` command itself: light parsing and --help, --version, documented flags, exit codes,
--debug, and the run-state checks (an output that is an input weight file; huge integer flags)."""
from __future__ import annotations

import argparse
import importlib.metadata
import os
import subprocess
import sys
from pathlib import Path

import pytest

import torchrl_daecrit
from torchrl_daecrit import cli
from torchrl_daecrit.cli import main
from torchrl_daecrit.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    (action,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return dict(action.choices)


# --------------------------------------------------------------------------- light parsing
def test_parser_and_every_help_import_no_torch():
    """Building the parser and printing every --help (via main) leave torch unimported."""
    code = (
        "import contextlib, io, sys\n"
        "import torchrl_daecrit.cli as cli\n"
        "parser = cli.build_parser()\n"
        "names = [a for a in parser._actions if a.__class__.__name__ == '_SubParsersAction'][0].choices\n"
        "out = io.StringIO()\n"
        "with contextlib.redirect_stdout(out):\n"
        "    codes = [cli.main(['--help']), cli.main(['--version'])] + [cli.main([n, '--help']) for n in names]\n"
        "heavy = sorted(m for m in ('torch', 'torchrl', 'tensordict', 'scipy', 'matplotlib', 'ray') if m in sys.modules)\n"
        "print(codes, heavy, len(names), out.getvalue().count('usage: daecrit'))\n"
    )
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=ROOT, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "[0, 0, 0, 0, 0, 0, 0, 0] [] 6 7", res.stdout


def test_listed_names_match_the_registries():
    """cli.py lists the flags' names (importing the registries imports torch); they must be the registries'."""
    from torchrl_daecrit.attacks.registry import ATTACKS
    from torchrl_daecrit.defenses.registry import DEFENSE_NAMES
    from torchrl_daecrit.envs.scenarios import CASE_MODES, SCENARIOS
    from torchrl_daecrit.evaluation.config import DAE_HISTORIES, PLANNERS
    from torchrl_daecrit.evaluation.executors import EXECUTORS
    from torchrl_daecrit.evaluation.reproduce import EXPERIMENTS

    assert cli.PLANNERS == tuple(PLANNERS)
    assert cli.DEFENSES == tuple(DEFENSE_NAMES)
    assert set(cli.ATTACKS) == set(ATTACKS) and len(cli.ATTACKS) == len(ATTACKS)
    assert {"slow_drift", "freeze", "ghost_offset", "repel"} <= set(cli.ATTACKS)  # the held-out attacks
    assert cli.DAE_HISTORIES == tuple(DAE_HISTORIES)
    assert cli.SCENARIOS == tuple(SCENARIOS) and cli.CASE_MODES == tuple(CASE_MODES)
    assert cli.EXPERIMENTS == (*EXPERIMENTS, "all")
    assert cli.EXECUTORS == tuple(EXECUTORS)


def test_version_prints_the_package_version(capsys):
    assert main(["--version"]) == 0
    out = capsys.readouterr().out
    assert out == f"daecrit {torchrl_daecrit.__version__}\n"
    assert torchrl_daecrit.__version__ == importlib.metadata.version("torchrl-daecrit")


# --------------------------------------------------------------------------- documented flags
FIXED_NAMES = {"--planner": cli.PLANNERS, "--defense": cli.DEFENSES, "--attack": cli.ATTACKS,
               "--dae-history": cli.DAE_HISTORIES, "--scenario": cli.SCENARIOS, "--case-mode": cli.CASE_MODES}


@pytest.mark.parametrize("command", ["evaluate", "render", "train", "reproduce", "sweep", "demo"])
def test_every_flag_has_help_with_its_default_and_fixed_names_have_choices(command):
    sub = _subparsers(cli.build_parser())[command]
    text = " ".join(sub.format_help().split())  # unwrapped
    for action in sub._actions:
        if isinstance(action, (argparse._HelpAction, argparse._VersionAction)):
            continue
        flag = action.option_strings[-1] if action.option_strings else action.dest
        assert action.help, f"{command} {flag} has no help"
        if not any(action.default is d for d in (None, False, argparse.SUPPRESS)):
            assert f"(default: {action.default})" in text, f"{command} {flag}: default {action.default!r} not shown"
        elif (action.option_strings and action.nargs != 0 and not action.required
              and not isinstance(action, argparse._AppendAction)):  # a repeatable flag's default: none given
            assert "default:" in action.help, f"{command} {flag}: the help does not say what the default is"
        if flag in FIXED_NAMES:
            assert tuple(action.choices) == FIXED_NAMES[flag], flag
        if flag == "--executor":
            assert set(action.choices) <= set(cli.EXECUTORS) and "local" in action.choices
    if command in ("reproduce", "train"):
        names = {a.dest: a.choices for a in sub._actions}
        assert names.get("experiment", cli.EXPERIMENTS) == cli.EXPERIMENTS


def test_top_level_help_names_version_debug_and_exit_codes(capsys):
    assert main(["--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "--version" in text and "--debug" in text
    assert "exit codes: 0 done; 2 a user error" in text and "1 failed cells or seeds, or an internal error" in text


def test_an_invalid_choice_is_a_one_line_user_error(capsys):
    assert main(["evaluate", "--attack", "laser", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("daecrit: error: argument --attack: invalid choice: 'laser'") and err.count("\n") == 1
    assert "slow_drift" in err  # the held-out attacks are offered


# --------------------------------------------------------------------------- exit codes and --debug
@pytest.mark.parametrize("exc", [ValueError, RuntimeError, KeyError])
def test_an_internal_bug_keeps_its_traceback_and_exits_1(monkeypatch, capsys, exc):
    """A ValueError that is not a ConfigError is a bug: full traceback, exit 1 (not the user-error 2)."""

    def broken(args):
        raise exc("an internal bug in the evaluation")

    monkeypatch.setattr(cli, "_eval_config", broken)
    assert main(["evaluate", "--quiet"]) == 1
    err = capsys.readouterr().err
    assert "Traceback (most recent call last)" in err and "in broken" in err
    assert "an internal bug in the evaluation" in err and "daecrit: error:" not in err


def test_debug_shows_the_traceback_of_a_config_error(monkeypatch, capsys):
    def bad_value(args):
        raise ConfigError("planner='x' is not allowed")

    monkeypatch.setattr(cli, "_eval_config", bad_value)
    assert main(["evaluate", "--quiet"]) == 2
    plain = capsys.readouterr().err
    assert plain == "daecrit: error: planner='x' is not allowed\n"
    for argv in (["--debug", "evaluate", "--quiet"], ["evaluate", "--quiet", "--debug"]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert "Traceback (most recent call last)" in err and "in bad_value" in err
        assert err.endswith("daecrit: error: planner='x' is not allowed\n")


def test_debug_after_the_subcommand_keeps_a_debug_given_before_it():
    args = cli.build_parser().parse_args(["--debug", "evaluate"])
    assert args.debug is True
    assert cli.build_parser().parse_args(["evaluate", "--debug"]).debug is True
    assert cli.build_parser().parse_args(["evaluate"]).debug is False


def test_debug_shows_the_traceback_of_an_argparse_error(capsys):
    assert main(["--debug", "evaluate", "--planner", "nope"]) == 2
    err = capsys.readouterr().err
    assert "Traceback" in err and err.endswith("'nope' (choose from 'orca', 'crit_lstm', 'lstm_rl', 'sarl', 'cadrl')\n")


# --------------------------------------------------------------------------- run state: outputs vs inputs
@pytest.fixture()
def precious(tmp_path):
    path = tmp_path / "weights.pt"
    path.write_bytes(b"precious weights")
    return path


def _refused(argv, capsys, needle):
    assert main([*argv, "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "this run loads" in err and needle in err and err.count("\n") == 1, err


def test_evaluate_json_refuses_the_planner_checkpoint(precious, tmp_path, capsys, monkeypatch):
    _refused(["evaluate", "--planner", "crit_lstm", "--checkpoint", str(precious), "--json", str(precious)],
             capsys, str(precious))
    monkeypatch.chdir(tmp_path)  # the same file by a relative path and through a symlink
    _refused(["evaluate", "--planner", "sarl", "--checkpoint", str(precious), "--json", "./weights.pt"],
             capsys, "./weights.pt")
    (tmp_path / "link.pt").symlink_to(precious)
    _refused(["evaluate", "--planner", "sarl", "--checkpoint", str(precious), "--json", "link.pt"], capsys, "link.pt")
    assert precious.read_bytes() == b"precious weights"


def test_evaluate_json_and_render_out_refuse_the_defense_and_shipped_weights(precious, tmp_path, capsys, monkeypatch):
    from torchrl_daecrit.evaluation import planners

    _refused(["evaluate", "--defense", "dae", "--defense-checkpoint", str(precious), "--json", str(precious)],
             capsys, str(precious))
    shipped = tmp_path / "shipped_crit_lstm.pt"  # stands in for checkpoints/crit_lstm.pt (never touched here)
    shipped.write_bytes(b"shipped")
    monkeypatch.setattr(planners, "shipped_planner", lambda planner, defense="none": shipped)
    _refused(["evaluate", "--planner", "crit_lstm", "--json", str(shipped)], capsys, str(shipped))
    _refused(["render", "--planner", "crit_lstm", "--out", str(shipped)], capsys, str(shipped))
    assert precious.read_bytes() == b"precious weights" and shipped.read_bytes() == b"shipped"


def test_evaluate_json_beside_the_checkpoint_is_allowed(tmp_path):
    cfg = cli._eval_config(cli.build_parser().parse_args(["evaluate", "--planner", "sarl", "--checkpoint",
                                                          str(tmp_path / "w.pt")]))
    cli._check_not_an_input("--json", str(tmp_path / "w.json"), cfg)  # no error: another file


# --------------------------------------------------------------------------- run state: integer bounds
HUGE = "99999999999999999999"
BOUNDED = [
    ["evaluate", "--attack-end", HUGE],
    ["evaluate", "--attack-start", HUGE],
    ["evaluate", "--attack-end", str(cli.MAX_STEP + 1)],
    ["evaluate", "--sets", HUGE],
    ["evaluate", "--cases", HUGE],
    ["evaluate", "--seed", HUGE],
    ["evaluate", "--seed", str(2**31)],
    ["evaluate", "--robots", HUGE],
    ["render", "--out", "x.png", "--case", HUGE],
    ["demo", "--cases", HUGE],
    ["reproduce", "table1", "--out", "x", "--sets", HUGE],
    ["reproduce", "table1", "--out", "x", "--workers", "0"],
    ["reproduce", "table1", "--out", "x", "--max-retries", "-1"],
    ["sweep", "spec.yaml", "--workers", HUGE],
    ["train", "recipes/tiny.yaml", "--seeds", "0", "--max-retries", HUGE],
]


@pytest.mark.parametrize("argv", BOUNDED, ids=[" ".join(a)[:50] for a in BOUNDED])
def test_out_of_range_integer_flags_are_one_line_errors(argv, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    flag = argv[-2]  # the bounded flag comes last
    assert err.startswith(f"daecrit: error: argument {flag}: ") and "is out of range: must be" in err, err
    assert err.count("\n") == 1 and "Traceback" not in err and "Overflow" not in err


def test_delay_scale_is_a_bounded_step_count():
    """``--attack delay --attack-scale 2`` means 2 steps (Delay takes an int; the float 2.0 was refused)."""
    parse = lambda *a: cli._eval_config(cli.build_parser().parse_args(["evaluate", *a]))  # noqa: E731
    cfg = parse("--attack", "delay", "--attack-scale", "2")
    assert cfg.attack_scale == 2 and isinstance(cfg.attack_scale, int)
    assert isinstance(parse("--attack", "biased", "--attack-scale", "2").attack_scale, float)
    for bad in ("0", "1e12", str(cli.MAX_DELAY + 1)):
        with pytest.raises(ConfigError, match=r"--attack-scale .* delay in steps: must be an integer within \[1, 1000\]"):
            parse("--attack", "delay", "--attack-scale", bad)


def test_integer_flags_keep_argparse_wording_for_non_integers(capsys):
    assert main(["evaluate", "--attack-end", "soon"]) == 2
    assert "argument --attack-end: invalid int value: 'soon'" in capsys.readouterr().err
    args = cli.build_parser().parse_args(["evaluate", "--attack-end", str(cli.MAX_STEP), "--seed", str(2**31 - 1)])
    assert (args.attack_end, args.seed) == (cli.MAX_STEP, 2**31 - 1)  # the bounds themselves are accepted
