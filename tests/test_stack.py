"""The one env -> attack -> defense stack (evaluation/stack.py) and EvalConfig's attack/defense options."""
from __future__ import annotations

import pytest
import torch
from torchrl.envs import Compose, TransformedEnv
from torchrl.envs.transforms import Transform

from torchrl_daecrit import keys as K
from torchrl_daecrit.attacks.registry import make_attack
from torchrl_daecrit.defenses.registry import make_defense
from torchrl_daecrit.envs.crowd import CrowdNavEnv
from torchrl_daecrit.envs.scenarios import test_case
from torchrl_daecrit.errors import ConfigError
from torchrl_daecrit.evaluation import EvalConfig, make_eval_env
from torchrl_daecrit.evaluation.stack import attack_seed, make_stack, stack_transforms

torch.set_num_threads(1)


class Tag(Transform):
    """A no-op transform that only marks a place in the Compose."""


def _base(batch: int = 2) -> CrowdNavEnv:
    return CrowdNavEnv(batch_size=batch, obstacles=(1, 5), action_mode="velocity")


def test_attack_seed_is_the_protocol_formula():
    assert attack_seed(0, 0) == 17
    assert attack_seed(3, 1) == (3 * 1_000_003 + 7_919 + 17) % 2**31
    assert attack_seed(5000, 300_000) == (5000 * 1_000_003 + 300_000 * 7_919 + 17) % 2**31
    assert attack_seed(0, 1) != attack_seed(1, 0)


def test_empty_stack_is_the_bare_env():
    base = _base()
    assert make_stack(base) is base
    assert make_stack(base, attack="none", defense="none") is base


def test_order_first_attacks_before_defense_defense():
    first, probe = Tag(), Tag()
    ts = stack_transforms(attack=["biased", {"name": "zero", "targets": 1}], attack_options={"scale": None},
                          seed=4, defense="kalman", first=[first], before_defense=[probe])
    names = [type(t).__name__ for t in ts]
    assert ts[0] is first and ts[3] is probe
    assert names[1:3] == ["Biased", "ZeroReplacement"] and names[4] == "KalmanDefense"
    env = make_stack(_base(), attack="biased", defense="kalman", first=[Tag()])
    assert isinstance(env, TransformedEnv) and len(env.transform) == 3


def test_options_reach_the_constructors_and_seed_the_attack():
    (a,) = stack_transforms(attack="physical_removal", attack_options={"copy_velocity": True, "start": 0}, seed=9)
    assert a.copy_velocity is True and a.schedule.start_step == 0
    ref = torch.Generator().manual_seed(9)
    assert torch.equal(a.generator.get_state(), ref.get_state())
    (d,) = stack_transforms(defense="dae", defense_options={"history": "recursive"})
    assert d.history == "recursive"
    (drift,) = stack_transforms(attack="slow_drift", attack_options={"rate": 0.02})  # a held-out attack
    assert drift.rate == 0.02


def test_keep_none_builds_the_no_op_transforms():
    assert stack_transforms(attack="none", defense="none") == []
    names = [type(t).__name__ for t in stack_transforms(attack="none", defense="none", keep_none=True)]
    assert names == ["NoAttack", "NoDefense"]


@pytest.mark.parametrize("kw, match", [
    ({"attack": "bogus"}, "unknown attack 'bogus'"),
    ({"defense": "bogus"}, "unknown defense 'bogus'"),
    ({"attack": "biased", "attack_options": {"colour": 1}}, "colour"),
    ({"defense": "kalman", "defense_options": {"colour": 1}}, "colour"),
    ({"attack": "biased", "attack_options": {"seed": 1}}, "seed"),
    ({"attack": 3}, "attack=3"),
])
def test_bad_names_and_options_are_config_errors(kw, match):
    with pytest.raises(ConfigError, match=match):
        stack_transforms(**kw)


def _rollout(env, cases, steps=6):
    env.base_env.queue_cases(cases)
    td = env.reset()
    out = [td.select(K.OBS_POS, K.OBS_VEL).clone()]
    for _ in range(steps):
        td.set(K.ACTION, torch.zeros(*td[K.ROBOT_STATE].shape[:-1], 2))
        td = env.step(td)["next"]
        out.append(td.select(K.OBS_POS, K.OBS_VEL).clone())
    return out


def test_make_eval_env_matches_the_stack_built_by_hand():
    cfg = EvalConfig(attack="biased", attack_scale=2.0, attack_targets=2, defense="kalman", cases=3, seed=3,
                     obstacles=(2, 5))
    cases = [test_case(3, 1, c, (2, 5)) for c in range(3)]
    env = make_eval_env(cfg, 3, "velocity", set_index=1)
    base = CrowdNavEnv(batch_size=3, obstacles=(2, 5), action_mode="velocity")
    hand = TransformedEnv(base, Compose(
        make_attack("biased", scale=2.0, targets=2, start=1, end=None, probability=1.0,
                    seed=(3 * 1_000_003 + 1 * 7_919 + 17) % 2**31),
        make_defense("kalman")))
    for a, b in zip(_rollout(env, cases), _rollout(hand, cases)):
        assert torch.equal(a[K.OBS_POS], b[K.OBS_POS]) and torch.equal(a[K.OBS_VEL], b[K.OBS_VEL])


def test_eval_config_options_reach_the_stack_and_the_json():
    cfg = EvalConfig(attack="physical_removal", attack_options={"copy_velocity": True})
    assert make_eval_env(cfg, 1, "velocity").transform[0].copy_velocity is True
    assert cfg.to_dict()["attack_options"] == {"copy_velocity": True}
    cfg = EvalConfig(defense="kalman", defense_options={"Q": 0.05})
    assert cfg.to_dict()["defense_options"] == {"Q": 0.05}
    assert "attack_options" not in cfg.to_dict() and "defense_options" not in EvalConfig().to_dict()
    q = make_eval_env(cfg, 1, "velocity").transform[0].Q
    assert torch.allclose(q, make_defense("kalman", Q=0.05).Q) and not torch.allclose(q, make_defense("kalman").Q)


@pytest.mark.parametrize("kw, match", [
    ({"attack_options": [("copy_velocity", True)]}, "attack_options=.*must be a mapping"),
    ({"attack_options": {1: True}}, "attack_options key 1"),
    ({"attack_options": {"scale": 2.0}}, "'scale' is set by attack_scale"),
    ({"defense": "dae", "defense_options": {"history": "recursive"}}, "'history' is set by dae_history"),
    ({"defense": "delorean", "defense_options": {"attack_end": 3}}, "'attack_end' is set by attack_end"),
    ({"defense_options": "Q=1"}, "defense_options='Q=1'"),
])
def test_eval_config_rejects_bad_options(kw, match):
    with pytest.raises(ConfigError, match=match):
        EvalConfig(**kw)


# --------------------------------------------------------------------------- sweep specs with options
def test_sweep_entries_carry_attack_and_defense_options():
    from torchrl_daecrit.evaluation.sweep import sweep_rows, validate_spec

    spec = validate_spec({"planners": ["orca"], "cases": 2,
                          "defenses": ["none", {"name": "kalman", "options": {"Q": 0.05}}],
                          "attacks": [{"name": "physical_removal", "options": {"copy_velocity": True}}]})
    rows = sweep_rows(spec)
    assert [r["labels"]["defense"] for r in rows] == ["none", "kalman(Q=0.05)"]
    assert rows[0]["labels"]["attack"] == "physical_removal(copy_velocity=True)"
    cfg = EvalConfig(**rows[1]["config"])
    assert cfg.attack_options == {"copy_velocity": True} and cfg.defense_options == {"Q": 0.05}


@pytest.mark.parametrize("entry, match", [
    ({"name": "biased", "options": {"scale": 2.0}}, r"attacks\[0\].*'scale' is set by attack_scale"),
    ({"name": "biased", "options": [1]}, r"attacks\[0\].*must be a mapping"),
])
def test_sweep_rejects_bad_options_naming_the_entry(entry, match):
    from torchrl_daecrit.evaluation.sweep import validate_spec

    with pytest.raises(ConfigError, match=match):
        validate_spec({"planners": ["orca"], "attacks": [entry]})


def test_deployable_sweep_spec_is_the_eval_deployable_grid():
    """recipes/sweeps/deployable.yaml runs the same EvalConfigs as scripts/eval_deployable.py."""
    import dataclasses
    import importlib.util
    from pathlib import Path

    from torchrl_daecrit.evaluation.sweep import load_spec, sweep_rows

    root = Path(__file__).resolve().parents[1]
    spec = importlib.util.spec_from_file_location("eval_deployable", root / "scripts" / "eval_deployable.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    rows = sweep_rows(load_spec(root / "recipes" / "sweeps" / "deployable.yaml"))
    labels = [r["labels"]["attack"] for r in rows]
    assert labels == [c for g in ("table2", "unseen", "limits") for c in mod.GROUPS[g]]
    base = EvalConfig(planner="crit_lstm", checkpoint="checkpoints/crit_lstm_ft15.pt", obstacles="1-15",
                      sets=15, cases=200, seed=0)
    for r in rows:
        want = mod.cell_config(base, "deployable", r["labels"]["attack"])
        assert dataclasses.asdict(EvalConfig(**r["config"])) == dataclasses.asdict(want), r["id"]


# --------------------------------------------------------------------------- --attack-option / --defense-option
def test_parse_options_yaml_values_and_errors():
    from torchrl_daecrit.evaluation.config import parse_options

    assert parse_options(["copy_velocity=true", "rate=0.02", "name=a=b"]) == {
        "copy_velocity": True, "rate": 0.02, "name": "a=b"}
    assert parse_options(None) == {}
    for bad, match in (["rate"], "KEY=VALUE"), (["=1"], "KEY=VALUE"), (["a=1", "a=2"], "second time"), \
            (["a=[1"], "not valid YAML"):
        with pytest.raises(ConfigError, match=match):
            parse_options(bad, "--defense-option")


def test_evaluate_cli_passes_the_options(tmp_path):
    import json

    from torchrl_daecrit.cli import main

    out = tmp_path / "r.json"
    rc = main(["evaluate", "--planner", "orca", "--attack", "physical_removal", "--attack-option", "copy_velocity=true",
               "--defense", "kalman", "--defense-option", "Q=0.05", "--cases", "2", "--obstacles", "2",
               "--quiet", "--json", str(out)])
    cfg = json.loads(out.read_text())["config"]
    assert rc == 0 and cfg["attack_options"] == {"copy_velocity": True} and cfg["defense_options"] == {"Q": 0.05}
    assert main(["evaluate", "--attack", "biased", "--attack-option", "colour=red", "--cases", "1", "--quiet"]) == 2


# --------------------------------------------------------------------------- evaluation/metrics.py
def test_error_meter_sums_counts_and_leaves_out_non_finite():
    from tensordict import TensorDict

    from torchrl_daecrit.evaluation.metrics import ErrorMeter

    truth = torch.zeros(2, 3, 2)
    obs = torch.tensor([[[3.0, 4.0], [1.0, 0.0], [9.0, 9.0]], [[0.0, 2.0], [float("nan"), 0.0], [0.0, 0.0]]])
    received = obs + torch.tensor([1.0, 0.0])
    td = TensorDict({K.TRUE_POS: truth, K.OBS_POS: obs, K.RECEIVED_POS: received,
                     K.OBS_MASK: torch.tensor([[True, True, False], [True, True, True]]),
                     K.ATTACK_MASK: torch.tensor([[True, False, False], [True, True, False]])}, batch_size=[2])
    meter = ErrorMeter()
    meter.update(td)
    meter.update(td, active=torch.tensor([True, False]))  # row 1 finished: left out
    r = meter.result()
    # attacked: row0 slot0 (5) twice, row1 slot0 (2), row1 slot1 NaN left out
    assert meter.count("correction_error") == 3 and r["correction_error"] == pytest.approx(12 / 3)
    # all real: row0 {5, 1} twice, row1 {2, 0}
    assert meter.count("correction_error_all") == 6 and r["correction_error_all"] == pytest.approx(14 / 6)
    s0, s1 = (4**2 + 4**2) ** 0.5, (1 + 4) ** 0.5  # |p~ - p| of row0 slot0 and row1 slot0
    assert r["attack_strength"] == pytest.approx((2 * s0 + s1) / 3)
    assert ErrorMeter().result()["attack_strength"] is None
