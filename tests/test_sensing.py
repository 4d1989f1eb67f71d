"""The sensing transforms (torchrl_daecrit/sensing, docs/sensing.md): statistics, presets, the stack, the CLI."""
from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import TransformedEnv

from mocks import LinearMockCrowd

from torchrl_daecrit import keys as K
from torchrl_daecrit.envs.crowd import CrowdNavEnv
from torchrl_daecrit.errors import ConfigError
from torchrl_daecrit.evaluation import EvalConfig, make_eval_env, make_stack
from torchrl_daecrit.evaluation.executors import cell_key, make_cell
from torchrl_daecrit.evaluation.stack import attack_seed, eval_stack_kwargs, sensing_seed, stack_transforms
from torchrl_daecrit.sensing import (PRESETS, Dropout, GaussianNoise, Latency, RangeLimit, SensingMixture,
                                     VelocityBias, make_sensing, sensing_params)

torch.set_num_threads(1)
ROOT = Path(__file__).resolve().parents[1]
TINY = ROOT / "recipes" / "tiny.yaml"


def _obs(n_rows: int, n: int = 4, real: int = 3) -> TensorDict:
    """A flat observation of ``n_rows`` robot views at zero (``real`` real rows, the rest padding at 77)."""
    mask = torch.zeros(n_rows, n, dtype=torch.bool)
    mask[:, :real] = True
    pad = torch.where(mask.unsqueeze(-1), torch.zeros(n_rows, n, 2), torch.full((n_rows, n, 2), 77.0))
    return TensorDict({K.OBS_POS: pad.clone(), K.OBS_VEL: pad.clone(), K.OBS_MASK: mask,
                       K.ROBOT_STATE: torch.zeros(n_rows, 9)}, batch_size=[n_rows])


def _nan_equal(a: torch.Tensor, b: torch.Tensor) -> bool:
    return a.shape == b.shape and bool(torch.allclose(a, b, rtol=0, atol=0, equal_nan=True))


# --------------------------------------------------------------------------- statistics
def test_gaussian_noise_sd_per_axis_fresh_each_step_and_padding_untouched():
    t = GaussianNoise(sigma_pos=0.1, sigma_vel=0.3, seed=0)
    td = t(_obs(20_000))
    real = td[K.OBS_MASK]
    dp, dv = td[K.OBS_POS][real], td[K.OBS_VEL][real]
    for got, want in ((dp.std(0), 0.1), (dv.std(0), 0.3)):
        assert torch.allclose(got, torch.full((2,), want), rtol=0.03), got
    assert dp.mean(0).abs().max() < 0.005 and abs(float(torch.corrcoef(dp.T)[0, 1])) < 0.03
    assert (td[K.OBS_POS][~real] == 77.0).all() and (td[K.OBS_VEL][~real] == 77.0).all()
    again = t(_obs(20_000))
    assert not torch.equal(again[K.OBS_POS], td[K.OBS_POS])  # a fresh draw each step


def test_velocity_bias_is_constant_within_an_episode_and_redrawn_at_reset():
    env = TransformedEnv(LinearMockCrowd(batch_size=3, n=4, lengths=[3, 8, 8], seed=0), VelocityBias(0.5, seed=0))
    td = env.rollout(7, break_when_any_done=False)  # row 0 is reset after 3 steps
    bias = td["next", K.OBS_VEL] - td["next", K.TRUE_VEL]  # [3, 7, 4, 2]
    mask = td["next", K.OBS_MASK]
    for row, steps in ((1, range(7)), (2, range(7)), (0, range(3))):
        b = bias[row, list(steps)]
        assert torch.allclose(b[..., mask[row, 0], :], b[:1, mask[row, 0], :].expand_as(b[..., mask[row, 0], :]),
                              atol=1e-6)
    assert not torch.allclose(bias[0, 2], bias[0, 4])  # the reset drew a new bias
    assert torch.equal(td["next", K.OBS_POS], td["next", K.TRUE_POS])  # positions stay exact
    # the bias SD over many obstacles
    t = VelocityBias(0.2, seed=1)
    out = t(_obs(20_000))
    assert torch.allclose(out[K.OBS_VEL][out[K.OBS_MASK]].std(0), torch.full((2,), 0.2), rtol=0.03)


def test_dropout_rate_nan_and_detected_flag():
    t = Dropout(0.2, seed=0)
    td = t(_obs(20_000))
    real, det = td[K.OBS_MASK], td[K.OBS_DETECTED]
    missing = real & ~det
    assert abs(float(missing.sum()) / float(real.sum()) - 0.2) < 0.01
    assert td[K.OBS_POS][missing].isnan().all() and td[K.OBS_VEL][missing].isnan().all()
    assert td[K.OBS_POS][det].isfinite().all() and (td[K.OBS_POS][det] == 0).all()
    assert not det[~real].any() and (td[K.OBS_POS][~real] == 77.0).all()  # padding: not a measurement, untouched


def test_dropout_start_keeps_every_detection_before_it_and_the_same_draws_after():
    def run(spec):
        env = TransformedEnv(CrowdNavEnv(batch_size=8, obstacles=(5, 10), seed=3), make_sensing(spec, seed=1))
        stop = lambda td: td.set(K.ACTION, torch.zeros(*td.batch_size, dtype=torch.long))  # noqa: E731
        td = env.rollout(5, stop, break_when_any_done=False)
        return td[K.OBS_DETECTED], td["next", K.OBS_DETECTED], td[K.OBS_MASK]

    det_a, nxt_a, mask = run({"preset": "lidar", "dropout": 0.3})
    det_b, nxt_b, _ = run({"preset": "lidar", "dropout": 0.3, "dropout_start": 1})
    assert (mask[:, 0] & ~det_a[:, 0]).any()           # without it, entries drop at reset
    assert torch.equal(det_b[:, 0], mask[:, 0])         # with it, every real entry is detected at reset
    assert torch.equal(nxt_a, nxt_b)                    # the later draws are the same
    assert (mask[:, 0] & ~nxt_b[:, 0]).any()            # and entries drop from step 1 on
    with pytest.raises(ConfigError, match="dropout_start"):
        Dropout(0.1, start=-1)


def test_latency_is_exactly_k_steps_of_the_truth():
    k = 3
    env = TransformedEnv(LinearMockCrowd(batch_size=2, n=4, seed=0), Latency(k, seed=0))
    td = env.rollout(8, break_when_any_done=False)
    true_p = torch.cat([td[K.TRUE_POS][:, :1], td["next", K.TRUE_POS]], 1)  # t = 0..8
    true_v = torch.cat([td[K.TRUE_VEL][:, :1], td["next", K.TRUE_VEL]], 1)
    got_p = torch.cat([td[K.OBS_POS][:, :1], td["next", K.OBS_POS]], 1)
    got_v = torch.cat([td[K.OBS_VEL][:, :1], td["next", K.OBS_VEL]], 1)
    for t in range(9):
        assert torch.equal(got_p[:, t], true_p[:, max(t - k, 0)]), t
        assert torch.equal(got_v[:, t], true_v[:, max(t - k, 0)]), t
    assert not torch.equal(got_p[:, 5], true_p[:, 5])


def test_range_limit_cuts_beyond_r():
    env = TransformedEnv(LinearMockCrowd(batch_size=4, n=5, seed=3), RangeLimit(4.0))
    td = env.rollout(4, break_when_any_done=False)["next"]
    d = torch.linalg.vector_norm(td[K.TRUE_POS] - td[K.ROBOT_STATE][..., None, :2], dim=-1)
    want = td[K.OBS_MASK] & (d <= 4.0)
    assert torch.equal(td[K.OBS_DETECTED], want)
    cut = td[K.OBS_MASK] & ~want
    assert cut.any() and want.any()
    assert td[K.OBS_POS][cut].isnan().all() and torch.equal(td[K.OBS_POS][want], td[K.TRUE_POS][want])


def test_constructor_values_are_checked():
    for make, bad in ((lambda v: GaussianNoise(sigma_pos=v), -0.1), (lambda v: Dropout(v), 1.5),
                      (lambda v: Latency(v), 0), (lambda v: RangeLimit(v), 0.0), (lambda v: VelocityBias(v), math.inf)):
        with pytest.raises(ConfigError, match=repr(bad)):
            make(bad)


# --------------------------------------------------------------------------- presets and the builder
def test_presets_and_make_sensing():
    assert make_sensing("ideal") is None and make_sensing(None) is None and make_sensing({"dropout": 0.0}) is None
    assert set(PRESETS) == {"ideal", "lidar", "radar", "broadcast"}
    names = {p: [type(t).__name__ for t in make_sensing(p, seed=0)] for p in PRESETS if p != "ideal"}
    assert names == {"lidar": ["RangeLimit", "Dropout", "GaussianNoise"],
                     "radar": ["RangeLimit", "Dropout", "VelocityBias", "GaussianNoise"],
                     "broadcast": ["Latency", "Dropout", "GaussianNoise"]}
    assert sensing_params({"preset": "lidar", "dropout": 0.2})["dropout"] == 0.2
    assert sensing_params({"preset": "lidar", "dropout": 0.2})["sigma_pos"] == PRESETS["lidar"]["sigma_pos"]


@pytest.mark.parametrize("spec, words", [
    ("foggy", ["'foggy'", "lidar"]),
    ({"bogus": 1}, ["'bogus'", "sigma_pos"]),
    ({"sigma_pos": -1}, ["sigma_pos", "-1"]),
    ({"latency": 1.5}, ["latency", "1.5"]),
    ({"preset": "lidar", "dropout_start": 0.5}, ["dropout_start", "0.5"]),
    ({"preset": "nope"}, ["'nope'"]),
    (3, ["3", "preset name"]),
])
def test_bad_sensing_is_a_config_error_naming_the_value(spec, words):
    for call in (lambda: make_sensing(spec), lambda: EvalConfig(sensing=spec)):
        with pytest.raises(ConfigError) as err:
            call()
        assert all(w in str(err.value) for w in words), str(err.value)


def test_same_seed_same_draws_other_seed_other_draws():
    def run(seed):
        base = LinearMockCrowd(batch_size=3, n=4, lengths=[2, 6, 6], seed=0)
        env = TransformedEnv(base, make_sensing("radar", seed=seed))
        return env.rollout(5, break_when_any_done=False)

    a, b, c = run(4), run(4), run(5)
    for k in (K.OBS_POS, K.OBS_VEL):
        assert _nan_equal(a["next", k], b["next", k])
        assert not _nan_equal(a["next", k], c["next", k])
    assert torch.equal(a["next", K.OBS_DETECTED], b["next", K.OBS_DETECTED])


def test_mixture_gives_row_b_preset_b_mod_p():
    (mix,) = stack_transforms(sensing=["ideal", {"sigma_pos": 0.5}], sensing_seed=0)
    assert isinstance(mix, SensingMixture)
    env = TransformedEnv(LinearMockCrowd(batch_size=4, n=4, seed=0), mix)
    td = env.rollout(3, break_when_any_done=False)["next"]
    err = (td[K.OBS_POS] - td[K.TRUE_POS]).abs().amax((-1, -2, -3))
    assert err[0] == 0 and err[2] == 0 and err[1] > 0 and err[3] > 0
    assert torch.equal(td[K.OBS_VEL], td[K.TRUE_VEL])


# --------------------------------------------------------------------------- the stack and the evaluation
def test_stack_puts_sensing_first_with_its_own_stream():
    ts = stack_transforms(sensing="broadcast", sensing_seed=1, attack="biased", defense="kalman")
    assert [type(t).__name__ for t in ts][:4] == ["Latency", "Dropout", "GaussianNoise", "Biased"] and len(ts) == 5
    cfg = EvalConfig(planner="orca", sensing="lidar", attack="biased", seed=3, cases=2)
    kw = eval_stack_kwargs(cfg, 1)
    assert kw["sensing"] == "lidar" and kw["sensing_seed"] == sensing_seed(3, 1) != kw["seed"] == attack_seed(3, 1)
    assert "sensing" not in eval_stack_kwargs(EvalConfig(planner="orca", cases=2), 0)


def test_attack_draws_do_not_change_with_sensing():
    def run(sensing, attack):
        env = make_stack(CrowdNavEnv(batch_size=3, obstacles=(2, 4), action_mode="velocity", seed=0),
                         sensing=sensing, sensing_seed=5, attack=attack, seed=attack_seed(0, 0))
        return env.rollout(6, break_when_any_done=False)["next", K.OBS_POS]

    noise = {"sigma_pos": 0.1, "sigma_vel": 0.1}
    attack_with = run(noise, "biased") - run(noise, "none")
    attack_without = run(None, "biased") - run(None, "none")
    assert attack_with.abs().max() > 0.1
    assert torch.allclose(attack_with, attack_without, atol=1e-5)


def test_ideal_is_bit_identical_to_no_sensing():
    from torchrl_daecrit.evaluation.protocol import TIMING_FIELDS, evaluate

    plain = EvalConfig(planner="orca", cases=3, obstacles=(1, 3), seed=2)
    ideal = EvalConfig(planner="orca", cases=3, obstacles=(1, 3), seed=2, sensing="ideal")
    assert ideal.to_dict() == plain.to_dict() and "sensing" not in ideal.to_dict()
    assert cell_key(make_cell(ideal, 0)) == cell_key(make_cell(plain, 0))
    base = CrowdNavEnv(batch_size=1)
    assert make_stack(base, sensing="ideal") is base
    assert not isinstance(make_eval_env(ideal, 2, "velocity"), TransformedEnv)

    def strip(res):
        res = json.loads(json.dumps(res))
        for f in TIMING_FIELDS:
            res.pop(f, None)
        return res

    assert strip(evaluate(ideal)) == strip(evaluate(plain))
    lidar = EvalConfig(planner="orca", cases=3, obstacles=(1, 3), seed=2, sensing="lidar")
    assert lidar.to_dict()["sensing"] == "lidar" and cell_key(make_cell(lidar, 0)) != cell_key(make_cell(plain, 0))


# --------------------------------------------------------------------------- NaN entries through the pipeline
def _nan_rollout(defense: str, planner: str, steps: int = 5):
    from torchrl_daecrit.evaluation.planners import make_planner

    cfg = EvalConfig(planner=planner, defense=defense, cases=2, obstacles=(4, 6), seed=0,
                     sensing={"dropout": 0.4, "sigma_pos": 0.05, "sigma_vel": 0.05})
    policy, mode = make_planner(cfg)
    env = make_eval_env(cfg, 2, mode, 0)
    td = env.reset()
    dropped = 0
    for _ in range(steps):
        with torch.no_grad():
            td = policy(td)
        act = td[K.ACTION]
        assert act.isfinite().all() if act.is_floating_point() else True
        if K.STATE_VALUE in td.keys():
            assert td[K.STATE_VALUE].isfinite().all()
        det, mask = td[K.OBS_DETECTED], td[K.OBS_MASK]
        dropped += int((mask & ~det).sum())
        assert td[K.OBS_POS][det].isfinite().all()  # the defense keeps every measured entry finite
        td = env.step(td)["next"]
    assert dropped > 0


@pytest.mark.parametrize("defense", ["none", "dae", "kalman", "ssr", "pid_piper", "delorean", "deployable"])
def test_dropped_entries_stay_finite_through_every_defense(defense):
    _nan_rollout(defense, "crit_lstm")


@pytest.mark.parametrize("planner", ["orca", "lstm_rl", "sarl", "cadrl"])
def test_dropped_entries_stay_finite_through_every_planner(planner):
    _nan_rollout("none", planner)


# --------------------------------------------------------------------------- CLI, sweep, reproduce, training
def test_cli_sensing_choices_match_the_presets():
    from torchrl_daecrit import cli

    assert cli.SENSING == tuple(PRESETS)


def test_cli_evaluate_sensing_flag(tmp_path, capsys):
    from torchrl_daecrit.cli import main

    out = tmp_path / "r.json"
    assert main(["evaluate", "--sensing", "lidar", "--cases", "2", "--obstacles", "1-3", "--quiet",
                 "--json", str(out)]) == 0
    assert json.loads(out.read_text())["config"]["sensing"] == "lidar"
    assert main(["evaluate", "--sensing", "foggy"]) == 2
    err = capsys.readouterr().err
    assert "'foggy'" in err and "lidar" in err


def test_sweep_sensing_key_and_axis():
    from torchrl_daecrit.evaluation.sweep import sweep_rows, validate_spec

    spec = validate_spec({"planners": ["orca"], "sensing": ["ideal", "lidar"]})
    rows = sweep_rows(spec)
    assert [r["labels"]["sensing"] for r in rows] == ["ideal", "lidar"]
    assert "sensing" not in rows[0]["config"] and rows[1]["config"]["sensing"] == "lidar"
    fixed = sweep_rows(validate_spec({"planners": ["orca"], "sensing": "radar"}))
    assert len(fixed) == 1 and fixed[0]["config"]["sensing"] == "radar"
    assert "sensing" not in sweep_rows(validate_spec({"planners": ["orca"]}))[0]["labels"]
    with pytest.raises(ConfigError, match=r"sensing\[1\].*'foggy'"):
        validate_spec({"planners": ["orca"], "sensing": ["lidar", "foggy"]})


def test_reproduce_rows_carry_the_sensing(tmp_path):
    from torchrl_daecrit.evaluation.reproduce import ReproduceOptions, experiment_rows

    rows = experiment_rows("table1", ReproduceOptions(out=tmp_path, sensing="broadcast"))
    assert all(r["config"]["sensing"] == "broadcast" for r in rows)
    assert all("sensing" not in r["config"] for r in experiment_rows("table1", ReproduceOptions(out=tmp_path)))
    with pytest.raises(ConfigError, match="'foggy'"):
        ReproduceOptions(out=tmp_path, sensing="foggy")


def test_training_recipe_sensing_key_and_domain_randomisation():
    from torchrl_daecrit.training.config import load_recipe
    from torchrl_daecrit.training.envs import make_training_env

    assert load_recipe(TINY, [])["sensing"] == "ideal"
    cfg = load_recipe(TINY, ["sensing=[ideal, lidar, broadcast]"])
    assert cfg["sensing"] == ["ideal", "lidar", "broadcast"]
    env = make_training_env(cfg, 3, "discrete", seed=0)
    assert isinstance(env.transform[0], SensingMixture)
    td = env.rollout(2, break_when_any_done=False)["next"]
    assert torch.equal(td[K.OBS_POS][0], td[K.TRUE_POS][0]) and not _nan_equal(td[K.OBS_POS][1], td[K.TRUE_POS][1])
    assert not isinstance(make_training_env(load_recipe(TINY, []), 2, "discrete", seed=0), TransformedEnv)
    with pytest.raises(ConfigError) as err:
        load_recipe(TINY, ["sensing=foggy"])
    assert "'sensing'" in str(err.value) and "'foggy'" in str(err.value)
