"""The PRIVILEGED lookahead modes (docs/planner.md "Lookahead modes") and what they need:
the env's true next state, the config/CLI/reproduce/sweep plumbing, Biased per episode."""
from __future__ import annotations

import math

import pytest
import torch
from torch import nn

from torchrl_daecrit import keys as K
from torchrl_daecrit.attacks.biased import Biased
from torchrl_daecrit.envs.crowd import CrowdNavEnv
from torchrl_daecrit.errors import ConfigError
from torchrl_daecrit.evaluation.config import EvalConfig
from torchrl_daecrit.models import make_value_net
from torchrl_daecrit.planning import LOOKAHEAD_MODES, PRIVILEGED_MODES, LookaheadPolicy
from torchrl_daecrit.planning.lookahead import check_lookahead, lookahead_truth_keys


class RowsValue(nn.Module):
    """A value that depends on the obstacle rows it is given (mean robot-frame x of the rows)."""

    def __init__(self):
        super().__init__()
        self.seen = []

    def forward(self, self_state, rows, mask):
        self.seen.append(rows.clone())
        return (rows[..., 6] * mask).sum(-1, keepdim=True) * 0.01


def _scene(seed=0, b=6, n=4):
    g = torch.Generator().manual_seed(seed)
    rs = torch.zeros(b, 9)
    rs[:, :2] = torch.rand(b, 2, generator=g) * 2 - 1
    rs[:, 4] = 0.3
    rs[:, 5:7] = torch.tensor([0.0, 4.0])
    rs[:, 7] = 1.0
    pos = torch.rand(b, n, 2, generator=g) * 4 - 2
    vel = torch.rand(b, n, 2, generator=g) - 0.5
    from tensordict import TensorDict

    return TensorDict({
        K.ROBOT_STATE: rs, K.OBS_POS: pos.clone(), K.OBS_VEL: vel.clone(), K.OBS_RADIUS: torch.full((b, n), 0.3),
        K.OBS_MASK: torch.ones(b, n, dtype=torch.bool), K.TRUE_POS: pos.clone(), K.TRUE_VEL: vel.clone(),
        K.TRUE_NEXT_POS: pos + 0.25 * vel + 0.05, K.TRUE_NEXT_VEL: vel * 0.9,
    }, batch_size=[b])


def _q(policy, td):
    return policy.lookahead(*(td.get(k) for k in policy.in_keys))


def _policy(mode, net=None):
    torch.manual_seed(0)
    return LookaheadPolicy(net if net is not None else make_value_net("crit_lstm"), lookahead=mode)


# --------------------------------------------------------------------------- env
def test_env_next_state_is_the_next_step_and_changes_no_trajectory():
    rolls = []
    for flag in (False, True):
        env = CrowdNavEnv(batch_size=5, obstacles=(1, 6), seed=2, expose_next_state=flag)
        torch.manual_seed(0)
        rolls.append(env.rollout(30, break_when_any_done=False))
    off, on = rolls
    assert K.TRUE_NEXT_POS not in off.keys() and K.TRUE_NEXT_POS in on.keys()
    for k in (K.ROBOT_STATE, K.OBS_POS, K.OBS_VEL, K.TRUE_POS):
        assert torch.equal(off[k], on[k]) and torch.equal(off["next", k], on["next", k])
    # The obstacles' next ORCA step is exactly the next observation's truth (not a linear guess).
    assert torch.equal(on[K.TRUE_NEXT_POS], on["next", K.TRUE_POS])
    assert torch.equal(on[K.TRUE_NEXT_VEL], on["next", K.TRUE_VEL])
    linear = on[K.TRUE_POS] + 0.25 * on[K.TRUE_VEL]
    assert not torch.allclose(on[K.TRUE_NEXT_POS], linear)


def test_env_next_state_after_partial_reset():
    env = CrowdNavEnv(batch_size=3, obstacles=(2, 4), seed=5, expose_next_state=True)
    td = env.reset()
    td[K.ACTION] = torch.zeros(3, dtype=torch.int64)
    td = env.step(td)["next"]
    reset = torch.tensor([[False], [True], [False]])
    td.set("_reset", reset)
    td = env.reset(td)
    td[K.ACTION] = torch.zeros(3, dtype=torch.int64)
    nxt = env.step(td)["next"]
    assert torch.equal(td[K.TRUE_NEXT_POS], nxt[K.TRUE_POS])


@pytest.mark.parametrize("kw", [{"robot_visible": True}, {"num_robots": 2}])
def test_env_next_state_refuses_action_dependent_obstacles(kw):
    with pytest.raises(ConfigError, match="expose_next_state"):
        CrowdNavEnv(batch_size=1, expose_next_state=True, **kw)


# --------------------------------------------------------------------------- planner
def test_modes_and_their_truth_keys():
    assert LOOKAHEAD_MODES[0] == "received" and set(PRIVILEGED_MODES) == set(LOOKAHEAD_MODES) - {"received"}
    assert lookahead_truth_keys("received") == ()
    assert lookahead_truth_keys("true_reward") == (K.TRUE_POS, K.TRUE_VEL)
    for mode in ("simulator", "simulator_clean"):
        assert set(lookahead_truth_keys(mode)) == {K.TRUE_POS, K.TRUE_VEL, K.TRUE_NEXT_POS, K.TRUE_NEXT_VEL}
        assert set(lookahead_truth_keys(mode)) <= set(_policy(mode).in_keys)
    with pytest.raises(ConfigError, match="'oracle'"):
        check_lookahead("oracle")
    with pytest.raises(ConfigError, match="PRIVILEGED"):
        LookaheadPolicy(make_value_net("cadrl"), lookahead="bogus")


def test_missing_next_state_is_a_config_error():
    td = _scene().exclude(K.TRUE_NEXT_POS, K.TRUE_NEXT_VEL)
    with pytest.raises(ConfigError, match="expose_next_state"):
        _policy("simulator")(td)


def test_without_attack_true_reward_is_the_received_planner():
    td = _scene(1)
    r0, v0, q0 = _q(_policy("received"), td)
    r1, v1, q1 = _q(_policy("true_reward"), td)
    assert torch.equal(r0, r1) and torch.equal(q0, q1)


def test_true_reward_scores_the_true_states_and_values_the_received_ones():
    td = _scene(2)
    attacked = td.clone()
    attacked[K.OBS_POS] = td[K.OBS_POS] + 1.5
    r_true, v_recv, _ = _q(_policy("true_reward"), attacked)
    r_clean, _, _ = _q(_policy("received"), td)
    r_attacked, v_attacked, _ = _q(_policy("received"), attacked)
    assert torch.equal(r_true, r_clean) and not torch.equal(r_true, r_attacked)
    assert torch.equal(v_recv, v_attacked)


def test_simulator_values_the_true_next_state_with_the_received_error():
    td = _scene(3)
    offset = torch.randn(td[K.OBS_POS].shape, generator=torch.Generator().manual_seed(0))
    attacked = td.clone()
    attacked[K.OBS_POS] = td[K.OBS_POS] + offset
    # The same as the clean simulator whose next state carries the offset.
    shifted = td.clone()
    shifted[K.TRUE_NEXT_POS] = td[K.TRUE_NEXT_POS] + offset
    r_s, v_s, q_s = _q(_policy("simulator"), attacked)
    r_c, v_c, q_c = _q(_policy("simulator_clean"), shifted)
    torch.testing.assert_close(q_s, q_c, rtol=0, atol=1e-5)
    # Without the received error both are the clean simulator; the attack changes only the value.
    _, v_clean, _ = _q(_policy("simulator"), td)
    r_ca, v_ca, _ = _q(_policy("simulator_clean"), attacked)
    assert torch.equal(v_clean, v_ca) and torch.equal(r_s, r_ca)
    assert not torch.equal(v_s, v_clean)


def test_simulator_value_input_is_the_next_state_not_a_linear_guess():
    td = _scene(4)
    net = RowsValue()
    _q(_policy("simulator", net), td)
    _q(_policy("received", net), td)
    sim_rows, recv_rows = net.seen
    assert not torch.allclose(sim_rows, recv_rows)  # TRUE_NEXT_POS is +0.05 off the linear step
    # Corrupting the next state moves the privileged planner (it reads it by design).
    moved = td.clone()
    moved[K.TRUE_NEXT_POS] = moved[K.TRUE_NEXT_POS] + 3.0
    assert not torch.equal(_q(_policy("simulator"), moved)[1], _q(_policy("simulator"), td)[1])


def test_max_batch_groups_keep_privileged_actions():
    td = _scene(5, b=7)
    torch.manual_seed(0)
    net = make_value_net("sarl")
    whole = LookaheadPolicy(net, lookahead="simulator")(td.clone())
    parts = LookaheadPolicy(net, lookahead="simulator", max_batch=3)(td.clone())
    assert torch.equal(whole[K.ACTION], parts[K.ACTION])


# --------------------------------------------------------------------------- config, cells, CLI
def test_eval_config_records_only_a_privileged_mode():
    assert "lookahead" not in EvalConfig(planner="crit_lstm").to_dict()
    assert EvalConfig(planner="crit_lstm", lookahead="simulator").to_dict()["lookahead"] == "simulator"
    with pytest.raises(ConfigError, match="'orca'"):
        EvalConfig(planner="orca", lookahead="true_reward")
    with pytest.raises(ConfigError, match="robot_visible"):
        EvalConfig(planner="crit_lstm", lookahead="simulator", robot_visible=True)
    with pytest.raises(ConfigError, match="robots=2"):
        EvalConfig(planner="crit_lstm", lookahead="simulator_clean", robots=2)
    with pytest.raises(ConfigError, match="'query_env'"):
        EvalConfig(planner="crit_lstm", lookahead="query_env")


def test_cells_and_policy_cache_keep_the_modes_apart():
    from torchrl_daecrit.evaluation.executors import cell_key, make_cell, run_cell

    kw = dict(planner="crit_lstm", attack="biased", attack_scale=2.0, cases=3, obstacles=(3, 3))
    recv, sim = make_cell(EvalConfig(**kw), 0), make_cell(EvalConfig(**kw, lookahead="simulator"), 0)
    assert "lookahead" not in recv and sim["lookahead"] == "simulator" and cell_key(recv) != cell_key(sim)
    cache: dict = {}
    run_cell(recv, cache)
    run_cell(sim, cache)
    modes = sorted(p.lookahead_mode for p, _ in cache.values())
    assert modes == ["received", "simulator"]


def test_cli_lookahead_flags():
    from torchrl_daecrit import cli

    assert cli.LOOKAHEADS == LOOKAHEAD_MODES
    parser = cli.build_parser()
    for cmd in ("evaluate", "reproduce"):
        sub = next(a for a in parser._subparsers._group_actions[0].choices[cmd]._actions if a.dest == "lookahead")
        assert sub.default == "received" and tuple(sub.choices) == LOOKAHEAD_MODES
        assert "PRIVILEGED: reads ground truth" in sub.help
    assert cli.main(["evaluate", "--planner", "crit_lstm", "--lookahead", "bogus"]) == 2
    assert cli.main(["evaluate", "--planner", "orca", "--lookahead", "simulator", "--cases", "1"]) == 2


def test_reproduce_rows_and_notes_name_the_mode(tmp_path):
    from torchrl_daecrit.evaluation.reproduce import ReproduceOptions, _lookahead_notes, experiment_rows

    plain = ReproduceOptions(out=tmp_path)
    assert all("lookahead" not in r["config"] for r in experiment_rows("table1", plain)) and not _lookahead_notes(plain)
    opts = ReproduceOptions(out=tmp_path, lookahead="simulator")
    assert {r["config"]["lookahead"] for r in experiment_rows("table4", opts)} == {"simulator"}
    assert "PRIVILEGED" in _lookahead_notes(opts)[0]
    with pytest.raises(ConfigError, match="lookahead"):
        ReproduceOptions(out=tmp_path, lookahead="nope")


def test_sweep_lookahead_axis():
    from torchrl_daecrit.evaluation.sweep import sweep_rows, validate_spec

    spec = validate_spec({"planners": ["crit_lstm"], "attacks": ["none", {"name": "biased", "scale": 2.0}],
                          "lookahead": ["received", "simulator"]})
    rows = sweep_rows(spec)
    assert [r["labels"]["lookahead"] for r in rows] == ["received", "simulator"] * 2
    assert [r["config"].get("lookahead") for r in rows] == [None, "simulator"] * 2
    assert "lookahead" not in sweep_rows(validate_spec({"planners": ["crit_lstm"]}))[0]["labels"]
    with pytest.raises(ConfigError, match=r"lookahead\[1\]"):
        validate_spec({"planners": ["crit_lstm"], "lookahead": ["received", "bogus"]})


def test_shipped_protocol_grid_specs_load():
    from torchrl_daecrit.evaluation.sweep import load_spec, sweep_rows
    from torchrl_daecrit.resources import shipped_dir

    for name in ("protocol_grid", "protocol_grid_table2"):
        rows = sweep_rows(load_spec(shipped_dir("recipes") / "sweeps" / f"{name}.yaml"))
        assert {r["labels"]["lookahead"] for r in rows} == {"true_reward", "simulator"}


# --------------------------------------------------------------------------- Biased per episode
def test_biased_per_episode_offset_is_fixed_within_an_episode():
    env = CrowdNavEnv(batch_size=3, obstacles=(3, 3), seed=0)
    from torchrl.envs import TransformedEnv

    ep = TransformedEnv(env, Biased(2.0, per_episode=True, seed=1))
    roll = ep.rollout(6, break_when_any_done=False)
    err = roll[K.OBS_POS] - roll[K.TRUE_POS]
    # One draw per episode (float32 rounding of p + delta - p aside); step 0 is before the attack window.
    torch.testing.assert_close(err[:, 1:], err[:, 1:2].expand_as(err[:, 1:]), rtol=0, atol=1e-5)
    assert float(err[:, 1:].abs().max()) > 0
    step = TransformedEnv(CrowdNavEnv(batch_size=3, obstacles=(3, 3), seed=0), Biased(2.0, seed=1))
    err2 = step.rollout(6, break_when_any_done=False)
    err2 = err2[K.OBS_POS] - err2[K.TRUE_POS]
    assert not torch.allclose(err2[:, 2], err2[:, 3], atol=1e-2)
    with pytest.raises(ConfigError, match="per_episode"):
        Biased(1.0, per_episode="yes")
    assert "per_episode=True" in repr(Biased(1.0, per_episode=True))
    assert math.isfinite(float(err.abs().sum()))
