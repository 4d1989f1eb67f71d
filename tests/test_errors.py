"""User-facing error paths (docs/reliability.md Sec. 2): every bad flag, recipe key, config field and
checkpoint gives ONE message naming the bad value (and the key / file), never a traceback; CLI exit code 2.
Checkpoint loads are ``weights_only`` and all-or-nothing; writes are atomic.
"""
from __future__ import annotations

import copy
import re
from pathlib import Path

import pytest
import torch

from torchrl_daecrit import checkpoint_io
from torchrl_daecrit.cli import main
from torchrl_daecrit.evaluation.config import EvalConfig
from torchrl_daecrit.models.registry import make_value_net
from torchrl_daecrit.training import config as tcfg
from torchrl_daecrit.models.checkpoints import load_planner, load_planner_into, save_planner
from torchrl_daecrit.training.checkpoints import load_train_state

ROOT = Path(__file__).resolve().parents[1]
TINY = ROOT / "recipes" / "tiny.yaml"


# --------------------------------------------------------------------------- CLI flags
CLI_ERRORS = [
    # evaluate (and the eval flags shared with render)
    (["evaluate", "--planner", "nope"], "'nope'"),
    (["evaluate", "--defense", "bogus"], "'bogus'"),
    (["evaluate", "--attack", "laser"], "'laser'"),
    (["evaluate", "--dae-history", "future"], "'future'"),
    (["evaluate", "--scenario", "maze"], "'maze'"),
    (["evaluate", "--case-mode", "weird"], "'weird'"),
    (["evaluate", "--obstacles", "5-2"], "5-2"),
    (["evaluate", "--obstacles", "1-99"], "1-99"),
    (["evaluate", "--obstacles", "a-b"], "'a-b'"),
    (["evaluate", "--obstacles", "1-25"], "25"),  # circle crossing cannot place 25 agents
    (["evaluate", "--robots", "0"], "robots=0"),
    (["evaluate", "--robots", "30"], "robots=30"),
    (["evaluate", "--sets", "0"], "sets=0"),
    (["evaluate", "--cases", "0"], "cases=0"),
    (["evaluate", "--cases", "many"], "'many'"),
    (["evaluate", "--seed", "-1"], "seed=-1"),
    (["evaluate", "--attack-start", "-2"], "attack_start=-2"),
    (["evaluate", "--attack-start", "5", "--attack-end", "2"], "attack_end=2"),
    (["evaluate", "--attack-probability", "1.5"], "1.5"),
    (["evaluate", "--attack-probability", "nan"], "nan"),
    (["evaluate", "--attack", "biased", "--attack-scale", "-1"], "-1.0"),
    (["evaluate", "--attack", "biased", "--attack-scale", "inf"], "inf"),
    (["evaluate", "--attack", "zero", "--attack-scale", "2"], "attack='zero'"),
    (["evaluate", "--attack", "delay", "--attack-scale", "1.5"], "1.5"),
    (["evaluate", "--attack-targets", "0"], "attack_targets=0"),
    (["evaluate", "--attack-targets", "some"], "'some'"),
    (["evaluate", "--attack", "biased", "--attack-targets", "20"], "targets=20"),
    (["evaluate", "--checkpoint", "x.pt"], "'x.pt'"),  # orca loads no checkpoint
    (["evaluate", "--defense", "delorean", "--defense-checkpoint", "y.pt"], "'y.pt'"),
    (["evaluate", "--planner", "sarl", "--checkpoint", "/nonexistent/sarl.pt"], "/nonexistent/sarl.pt"),
    (["evaluate", "--defense", "dae", "--defense-checkpoint", "/nonexistent/dae.pt"], "/nonexistent/dae.pt"),
    (["evaluate", "--json", "{tmp}"], "{tmp}"),  # a folder
    (["evaluate", "--planner", "sarl", "--checkpoint", "{file}", "--json", "{file}"], "{file}"),  # its input weights
    (["evaluate", "--planner", "crit_lstm", "--checkpoint", str(ROOT / "checkpoints" / "sarl.pt")], "'sarl' net"),
    (["evaluate", "--attack-end", "99999999999999999999"], "99999999999999999999"),  # was an OverflowError
    (["evaluate", "--attack", "slow_drift", "--defense", "maybe"], "'maybe'"),
    (["evaluate", "--unknown-flag"], "--unknown-flag"),
    # render
    (["render", "--case", "-1", "--out", "{tmp}/r.png"], "--case -1"),
    (["render", "--out", "{tmp}"], "{tmp}"),
    (["render", "--planner", "nope", "--out", "{tmp}/r.png"], "'nope'"),
    # demo
    (["demo", "--cases", "0", "--out", "{tmp}/demo"], "cases=0"),
    (["demo", "--out", "{file}"], "{file}"),
    # train
    (["train"], "RECIPE"),
    (["train", "/nonexistent/recipe.yaml"], "/nonexistent/recipe.yaml"),
    (["train", "--resume", "/nonexistent/run"], "/nonexistent/run"),
    (["train", str(TINY), "--resume", "{tmp}"], str(TINY)),
    (["train", "--resume", "{tmp}", "--out", "{tmp}/x"], "{tmp}/x"),
    (["train", str(TINY), "--out", "{file}"], "{file}"),
    (["train", str(TINY), "rl.episodez=5"], "'rl.episodez'"),
    (["train", str(TINY), "rl.lr=fast"], "'fast'"),
    (["train", str(TINY), "rl.lr=0"], "'rl.lr'=0.0"),
    (["train", str(TINY), "rl.lr=.nan"], "nan"),
    (["train", str(TINY), "env.batch=0"], "'env.batch'=0"),
    (["train", str(TINY), "net=transformer"], "'transformer'"),
    (["train", str(TINY), "name=../escape"], "'../escape'"),
    (["train", str(TINY), "env.obstacles=[1, 30]"], "[1, 30]"),
    (["train", str(TINY), "rl.capacity=8"], "'rl.capacity'=8"),
    (["train", str(TINY), "defense.checkpoint=d.pt"], "'d.pt'"),
    (["train", str(TINY), "seed=-4"], "'seed'=-4"),
    (["train", str(TINY), "rl.episodes"], "rl.episodes"),
    (["train", str(ROOT / "recipes" / "dae.yaml"), "--out", "{tmp}/dae"], "{tmp}/dae"),
    (["train", str(ROOT / "recipes" / "dae.yaml"), "bogus=1"], "'bogus'"),
    # reproduce
    (["reproduce", "table9", "--out", "{tmp}"], "'table9'"),
    (["reproduce", "table1", "--out", "{tmp}", "--sets", "0"], "sets=0"),
    (["reproduce", "table1", "--out", "{tmp}", "--dae-history", "x"], "'x'"),
    (["reproduce", "table1", "--out", "{file}"], "{file}"),
    (["reproduce", "table1", "--out", "{tmp}", "--checkpoint-dir", "/nonexistent/ckpts"], "/nonexistent/ckpts"),
]


@pytest.mark.parametrize("argv, needle", CLI_ERRORS, ids=[" ".join(a)[:60] for a, _ in CLI_ERRORS])
def test_cli_user_error_names_the_value_and_exits_2(argv, needle, tmp_path, capsys):
    file = tmp_path / "a_file.txt"
    file.write_text("not a folder")
    sub = lambda s: s.replace("{tmp}", str(tmp_path)).replace("{file}", str(file))  # noqa: E731
    argv = [sub(a) for a in argv]
    rc = main(argv + (["--quiet"] if argv and argv[0] in ("evaluate", "render", "train", "reproduce") else []))
    err = capsys.readouterr().err
    assert rc == 2, err
    assert sub(needle) in err, err
    assert "Traceback" not in err and err.count("\n") <= 3, err
    assert file.read_text() == "not a folder"  # nothing was written over a user's file


def test_resume_takes_a_bare_override_as_an_override(tmp_path, capsys):
    """`train --resume DIR key=value` (argparse would read the override as RECIPE): the override applies."""
    (tmp_path / "config.yaml").write_text(TINY.read_text())
    assert main(["train", "--resume", str(tmp_path), "rl.lr=-1", "--quiet"]) == 2
    assert "'rl.lr'=-1" in capsys.readouterr().err


# --------------------------------------------------------------------------- every recipe key
def _leaves(d, prefix=""):
    for k, v in d.items():
        if isinstance(v, dict):
            yield from _leaves(v, f"{prefix}{k}.")
        else:
            yield f"{prefix}{k}", v


LEAVES = dict(_leaves(tcfg.DEFAULTS))


def _wrong_type(default):
    if isinstance(default, bool):
        return "maybe"
    if isinstance(default, (int, float)):
        return "lots"
    if isinstance(default, list):
        return [3]
    return 12345  # strings and nullable paths


@pytest.mark.parametrize("key", sorted(LEAVES))
def test_every_recipe_key_rejects_a_wrong_type_naming_key_and_value(key):
    bad = _wrong_type(LEAVES[key])
    with pytest.raises(ValueError) as err:
        tcfg.load_recipe(TINY, [f"{key}={bad}"])
    msg = str(err.value)
    assert repr(key) in msg and str(bad) in msg, msg


@pytest.mark.parametrize("key", sorted(tcfg._RANGES))
def test_every_ranged_recipe_key_rejects_out_of_range(key):
    lo, hi = tcfg._RANGES[key]
    bad = hi + 1 if hi is not None else lo - 1
    if isinstance(LEAVES[key], float):
        bad = float(bad)
    with pytest.raises(ValueError) as err:
        tcfg.load_recipe(TINY, [f"{key}={bad}"])
    msg = str(err.value)
    assert repr(key) in msg and str(bad) in msg and "range" in msg, msg


@pytest.mark.parametrize("key", sorted(tcfg._CHOICES))
def test_every_choice_recipe_key_lists_the_allowed_values(key):
    with pytest.raises(ValueError) as err:
        tcfg.load_recipe(TINY, [f"{key}=no_such_choice"])
    msg = str(err.value)
    assert repr(key) in msg and "'no_such_choice'" in msg
    assert all(c in msg for c in tcfg._CHOICES[key])


@pytest.mark.parametrize("key", sorted(k for k, v in LEAVES.items() if isinstance(v, float)))
@pytest.mark.parametrize("value", [".nan", ".inf", "-.inf"])
def test_float_recipe_keys_must_be_finite(key, value):
    with pytest.raises(ValueError, match=re.escape(repr(key)) + ".*finite"):
        tcfg.load_recipe(TINY, [f"{key}={value}"])


@pytest.mark.parametrize(
    "text, needle",
    [
        ("rl: {episodes: 3, gamma: 0.5}\n", "'rl.gamma'"),
        ("- a\n- b\n", "list"),
        ("rl: 5\n", "'rl'"),
        ("name: [unclosed\n", "not valid YAML"),
        ("env: {obstacles: [1, 2, 3]}\n", "[1, 2, 3]"),
    ],
)
def test_recipe_file_errors_name_the_key_or_file(tmp_path, text, needle):
    bad = tmp_path / "bad_recipe.yaml"
    bad.write_text(text)
    with pytest.raises(ValueError) as err:
        tcfg.load_recipe(bad)
    assert needle in str(err.value)


# --------------------------------------------------------------------------- library user errors
def _library_errors(tmp_path):
    from torchrl_daecrit.envs.crowd import CrowdNavEnv
    from torchrl_daecrit.envs.gym_adapter import CrowdNavGymEnv
    from torchrl_daecrit.envs.scenarios import test_case
    from torchrl_daecrit.evaluation.reproduce import ReproduceOptions, experiment_rows, reproduce
    from torchrl_daecrit.evaluation.stats import ttest_from_stats
    from torchrl_daecrit.reward import RewardConfig

    opts = ReproduceOptions(out=tmp_path)
    return {
        "gym observation": (lambda: CrowdNavGymEnv(observation="pixels"), "'pixels'"),
        "gym action_mode": (lambda: CrowdNavGymEnv(action_mode="velocity"), "'velocity'"),
        "scenario": (lambda: test_case(0, 0, 0, scenario="maze"), "'maze'"),
        "queue_cases": (lambda: CrowdNavEnv(obstacles=(1, 2)).queue_cases([test_case(0, 0, 0, (1, 2), num_robots=2)]),
                        "2 robots"),
        "reward form": (lambda: RewardConfig(form="sparse"), "'sparse'"),
        "ttest n": (lambda: ttest_from_stats(0.5, 0.1, 1, 0.6, 0.1, 15), "n1=1"),
        "reproduce sets": (lambda: ReproduceOptions(out=tmp_path, sets=0), "sets=0"),
        "reproduce executor": (lambda: ReproduceOptions(out=tmp_path, executor="mpi"), "'mpi'"),
        "reproduce ray_address": (lambda: ReproduceOptions(out=tmp_path, ray_address="auto"), "'auto'"),
        "reproduce dae_history": (lambda: ReproduceOptions(out=tmp_path, dae_history="future"), "'future'"),
        "experiment rows": (lambda: experiment_rows("table9", opts), "'table9'"),
        "experiment": (lambda: reproduce("table9", opts), "'table9'"),
    }


LIBRARY_ERRORS = ["gym observation", "gym action_mode", "scenario", "queue_cases", "reward form", "ttest n",
                  "reproduce sets", "reproduce executor", "reproduce ray_address", "reproduce dae_history",
                  "experiment rows", "experiment"]


@pytest.mark.parametrize("case", LIBRARY_ERRORS)
def test_library_user_errors_are_config_errors(case, tmp_path):
    """Bad user input to the library raises ConfigError (the CLI's one-line exit 2), not a plain ValueError."""
    from torchrl_daecrit.errors import ConfigError

    call, needle = _library_errors(tmp_path)[case]
    with pytest.raises(ConfigError) as err:
        call()
    assert needle in str(err.value), str(err.value)


# --------------------------------------------------------------------------- EvalConfig fields
EVAL_ERRORS = [
    (dict(planner="nope"), "'nope'"),
    (dict(defense="nope"), "'nope'"),
    (dict(attack="nope"), "'nope'"),
    (dict(dae_history="nope"), "'nope'"),
    (dict(scenario="nope"), "'nope'"),
    (dict(case_mode="nope"), "'nope'"),
    (dict(obstacles=(3, 1)), "3-1"),
    (dict(obstacles=(1, 2, 3)), "(1, 2, 3)"),
    (dict(obstacles=(1, 21)), "21"),
    (dict(robots=1.5), "robots=1.5"),
    (dict(sets=True), "sets=True"),
    (dict(cases="10"), "cases='10'"),
    (dict(seed=-3), "seed=-3"),
    (dict(max_steps=0), "max_steps=0"),
    (dict(attack_start="1"), "attack_start='1'"),
    (dict(attack_end=-1), "attack_end=-1"),
    (dict(attack_probability="half"), "'half'"),
    (dict(attack_probability=-0.1), "-0.1"),
    (dict(attack="biased", attack_scale="big"), "'big'"),
    (dict(attack="biased", attack_scale=float("nan")), "nan"),
    (dict(attack_scale=1.0), "attack_scale=1.0"),
    (dict(attack_targets="some"), "'some'"),
    (dict(attack_targets=-2), "-2"),
    (dict(robot_visible="yes"), "'yes'"),
    (dict(per_case=1), "per_case=1"),
    (dict(extra=[1]), "[1]"),
    (dict(checkpoint="w.pt"), "'w.pt'"),
    (dict(planner="sarl", checkpoint=3), "checkpoint=3"),
    (dict(defense="none", defense_checkpoint="d.pt"), "'d.pt'"),
]


@pytest.mark.parametrize("kw, needle", EVAL_ERRORS, ids=[str(k)[:50] for k, _ in EVAL_ERRORS])
def test_eval_config_errors_name_the_field_and_value(kw, needle):
    with pytest.raises(ValueError) as err:
        EvalConfig(**kw)
    assert needle in str(err.value), str(err.value)


# --------------------------------------------------------------------------- checkpoints
def _net(seed=0, name="crit_lstm"):
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        return make_value_net(name)


def _weights(module):
    return {k: v.clone() for k, v in module.state_dict().items()}


def _same(a, b):
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


@pytest.fixture()
def planner_file(tmp_path):
    path = tmp_path / "planner.pt"
    save_planner(path, _net(1), net="crit_lstm", meta={"note": "test"})
    return path


def test_planner_checkpoint_stores_schema_version_and_config(planner_file):
    payload = torch.load(planner_file, weights_only=True)
    assert payload["schema"] == "torchrl_daecrit.planner" and payload["version"] == 1
    assert payload["config"] == {"net": "crit_lstm", "net_kwargs": {}, "defense": None}
    net, _ = load_planner(planner_file)
    assert _same(net.state_dict(), _net(1).state_dict())


def test_truncated_planner_checkpoint_names_the_file_and_leaves_the_module_untouched(planner_file, tmp_path):
    bad = tmp_path / "truncated_planner.pt"
    data = planner_file.read_bytes()
    bad.write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match="truncated_planner.pt.*truncated"):
        load_planner(bad)
    target = _net(7)
    before = _weights(target)
    with pytest.raises(ValueError, match="truncated_planner.pt"):
        load_planner_into(target, bad)
    assert _same(target.state_dict(), before)


@pytest.mark.parametrize("edit", ["shape", "missing", "extra", "nan", "other_net"])
def test_mismatched_planner_checkpoint_never_half_loads(planner_file, tmp_path, edit):
    payload = torch.load(planner_file, weights_only=True)
    sd = payload["state_dict"]
    keys = list(sd)
    if edit == "shape":  # the LAST tensor is wrong: a naive load_state_dict would copy all the others first
        sd[keys[-1]] = torch.zeros(*(s + 1 for s in sd[keys[-1]].shape))
    elif edit == "missing":
        del sd[keys[-1]]
    elif edit == "extra":
        sd["module.bogus"] = torch.zeros(3)
    elif edit == "nan":
        sd[keys[-1]] = torch.full_like(sd[keys[-1]], float("nan"))
    else:  # a SARL checkpoint claiming to be a Crit-LSTM
        payload["state_dict"] = _net(0, "sarl").state_dict()
    bad = tmp_path / f"planner_{edit}.pt"
    torch.save(payload, bad)
    with pytest.raises(ValueError, match=f"planner_{edit}.pt.*does not match"):
        load_planner(bad)
    target = _net(7)
    before = _weights(target)
    with pytest.raises(ValueError, match=f"planner_{edit}.pt"):
        load_planner_into(target, bad)
    assert _same(target.state_dict(), before)


@pytest.mark.parametrize(
    "payload, needle",
    [
        ({"weights": torch.zeros(2)}, "not a torchrl_daecrit checkpoint"),
        ([1, 2, 3], "not a torchrl_daecrit checkpoint"),
        ({"schema": "torchrl_daecrit.dae", "version": 1, "config": {}, "state_dict": {}}, "schema 'torchrl_daecrit.dae'"),
        ({"schema": "torchrl_daecrit.planner", "version": 7, "config": {}, "state_dict": {}}, "version 7"),
        ({"schema": "torchrl_daecrit.planner", "version": 1, "config": {"net": "gpt"}, "state_dict": {}}, "'gpt'"),
        ({"schema": "torchrl_daecrit.planner", "version": 1, "config": "crit_lstm", "state_dict": {}}, "malformed"),
    ],
    ids=["no-schema", "not-a-dict", "wrong-schema", "wrong-version", "unknown-net", "bad-config"],
)
def test_foreign_planner_checkpoints_name_the_file(tmp_path, payload, needle):
    bad = tmp_path / "foreign.pt"
    torch.save(payload, bad)
    with pytest.raises(ValueError, match="foreign.pt") as err:
        load_planner(bad)
    assert needle in str(err.value)


class _Evil:
    def __reduce__(self):
        return (print, ("pwned",))


def test_loads_are_weights_only_and_refuse_arbitrary_pickles(tmp_path):
    bad = tmp_path / "evil.pt"
    torch.save({"schema": "torchrl_daecrit.planner", "version": 1, "obj": _Evil()}, bad)
    with pytest.raises(ValueError, match="evil.pt.*weights_only load refuses") as err:
        load_planner(bad)
    assert "\n" not in str(err.value) and "print" in str(err.value)
    with pytest.raises(FileNotFoundError, match="missing.pt"):
        load_planner(tmp_path / "missing.pt")


def test_every_torch_load_in_the_package_is_weights_only():
    calls = []
    for path in (ROOT / "torchrl_daecrit").rglob("*.py"):
        for m in re.finditer(r"(?<!`)torch\.load\(([^)]*)\)", path.read_text()):  # calls, not ``docs``
            calls.append((path.name, m.group(1)))
    assert calls, "no torch.load found: the scan is broken"
    assert all("weights_only=True" in args for _, args in calls), calls
    assert {name for name, _ in calls} == {"checkpoint_io.py"}  # one loader for every checkpoint kind


def test_train_state_of_another_net_is_refused_before_anything_is_restored(tmp_path):
    from torchrl_daecrit.training.value_rl import ValueTrainer

    cfg = tcfg.load_recipe(TINY)
    first = ValueTrainer(cfg, tmp_path, quiet=True)
    first._save()
    other = ValueTrainer(tcfg.load_recipe(TINY, ["net=sarl"]), tmp_path, quiet=True)
    before, state = _weights(other.value_net), copy.deepcopy(other.state)
    with pytest.raises(ValueError, match="train_state.pt.*does not match"):
        other._load()
    assert _same(other.value_net.state_dict(), before) and other.state == state
    assert load_train_state(tmp_path / "train_state.pt", first.value_net)["config"]["net"] == "crit_lstm"


def test_atomic_save_keeps_the_old_file_when_a_write_fails(tmp_path):
    path = tmp_path / "ckpt.pt"
    checkpoint_io.atomic_save({"schema": "s", "version": 1, "x": torch.ones(2)}, path)
    good = path.read_bytes()
    with pytest.raises(Exception):
        checkpoint_io.atomic_save({"schema": "s", "version": 1, "fn": lambda: 0}, path)  # unpicklable
    assert path.read_bytes() == good
    assert [p.name for p in tmp_path.iterdir()] == ["ckpt.pt"]  # no temp file left behind
    checkpoint_io.atomic_write_json(tmp_path / "m.json", {"a": 1})
    assert (tmp_path / "m.json").read_text() == '{\n  "a": 1\n}\n'


@pytest.mark.parametrize("target, needle", [("not_a_checkpoint.pt", "refusing to overwrite"), ("weights.txt", ".pt checkpoint")])
def test_defense_fit_refuses_to_overwrite_non_checkpoints(tmp_path, capsys, target, needle):
    from torchrl_daecrit.cli import main

    victim = tmp_path / target
    victim.write_text("precious")
    recipe = Path(__file__).resolve().parents[1] / "recipes" / "dae.yaml"
    assert main(["train", str(recipe), f"out={victim}"]) == 2
    err = capsys.readouterr().err
    assert needle in err and str(victim) in err
    assert victim.read_text() == "precious"
