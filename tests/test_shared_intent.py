"""planning.intent.SharedIntentPolicy: teams decide in priority order with broadcast intents (docs/teams.md)."""
from __future__ import annotations

from pathlib import Path

import pytest
import torch

from torchrl_daecrit import keys as K
from torchrl_daecrit.envs.crowd import CrowdNavEnv
from torchrl_daecrit.errors import ConfigError
from torchrl_daecrit.evaluation.config import EvalConfig
from torchrl_daecrit.evaluation.planners import make_planner
from torchrl_daecrit.evaluation.protocol import evaluate_set
from torchrl_daecrit.models.checkpoints import load_planner
from torchrl_daecrit.planning import LookaheadPolicy
from torchrl_daecrit.planning.intent import SharedIntentPolicy

ROOT = Path(__file__).resolve().parents[1]
TEAM = str(ROOT / "checkpoints" / "crit_lstm_team.pt")


def _policy():
    return LookaheadPolicy(load_planner(TEAM)[0])


def _team_state(robots: int, batch: int = 6, seed: int = 3):
    env = CrowdNavEnv(batch_size=batch, num_robots=robots, obstacles=(1, 3), seed=seed, action_mode="discrete")
    td = env.reset()
    for _ in range(4):  # a few random steps, so that the velocities are not all zero
        shape = (batch, robots) if robots > 1 else (batch,)
        td["action"] = torch.randint(81, shape, generator=torch.Generator().manual_seed(seed))
        td = env.step(td)["next"]
    return env, td


def test_view_rows_of_the_other_robots_are_in_index_order():
    env, td = _team_state(3)
    pos, rs = td[K.OBS_POS], td[K.ROBOT_STATE]
    for i in range(3):
        others = [j for j in range(3) if j != i]
        for row, j in enumerate(others):
            torch.testing.assert_close(pos[:, i, row], rs[:, j, K.RS_PX : K.RS_PY + 1])


def test_one_robot_acts_as_the_wrapped_policy():
    _, td = _team_state(1)
    plain = _policy()(td.clone())[K.ACTION]
    shared = SharedIntentPolicy(_policy())(td.clone())[K.ACTION]
    assert torch.equal(plain, shared)


def test_later_robots_see_the_earlier_robots_chosen_velocities():
    _, td = _team_state(3)
    pol = _policy()
    out = SharedIntentPolicy(pol)(td.clone())
    plain = pol(td.clone())[K.ACTION]
    assert torch.equal(out[K.ACTION][:, 0], plain[:, 0])  # robot 0 decides first, on what it received
    # Robot 2 again, by hand: its rows 0 and 1 (robots 0 and 1) carry their chosen velocities.
    rs, vel = td[K.ROBOT_STATE], td[K.OBS_VEL].clone()
    done = (td[K.SUCCESS] | td[K.COLLISION] | td[K.TIMEOUT]).reshape(rs.shape[:2])
    for k in (0, 1):
        v = pol.action_velocities(rs[:, k])[torch.arange(rs.shape[0]), out[K.ACTION][:, k]]
        vel[:, 2, k] = torch.where(done[:, k, None], torch.zeros_like(v), v)
    q = pol.lookahead(rs[:, 2], td[K.OBS_POS][:, 2], vel[:, 2], td[K.OBS_RADIUS][:, 2], td[K.OBS_MASK][:, 2])[2]
    expected = q.argmax(-1)
    at_goal = (rs[:, 2, K.RS_GX : K.RS_GY + 1] - rs[:, 2, K.RS_PX : K.RS_PY + 1]).norm(dim=-1) < rs[:, 2, K.RS_RADIUS]
    expected = torch.where(at_goal, 0, expected)
    assert torch.equal(out[K.ACTION][:, 2], expected)
    assert out[K.ACTION_VALUE].shape == (rs.shape[0], 3, 1) and out[K.DECISION_TIME].shape == (rs.shape[0], 3, 1)
    # the received velocities of the input are not changed
    torch.testing.assert_close(td[K.OBS_VEL], _team_state(3)[1][K.OBS_VEL])


def test_a_finished_robot_broadcasts_standing_still():
    _, td = _team_state(2)
    td[K.SUCCESS][:, 0] = True  # robot 0 has finished: the env parks it
    pol = _policy()
    out = SharedIntentPolicy(pol)(td.clone())
    vel = td[K.OBS_VEL].clone()
    vel[:, 1, 0] = 0.0
    q = pol.lookahead(td[K.ROBOT_STATE][:, 1], td[K.OBS_POS][:, 1], vel[:, 1], td[K.OBS_RADIUS][:, 1], td[K.OBS_MASK][:, 1])[2]
    rs = td[K.ROBOT_STATE][:, 1]
    at_goal = (rs[:, K.RS_GX : K.RS_GY + 1] - rs[:, K.RS_PX : K.RS_PY + 1]).norm(dim=-1) < rs[:, K.RS_RADIUS]
    assert torch.equal(out[K.ACTION][:, 1], torch.where(at_goal, 0, q.argmax(-1)))


def test_bad_uses_are_clear_errors():
    with pytest.raises(TypeError, match="LookaheadPolicy"):
        SharedIntentPolicy(torch.nn.Linear(2, 2))
    with pytest.raises(ValueError, match="'received'"):
        SharedIntentPolicy(LookaheadPolicy(load_planner(TEAM)[0], lookahead="true_reward"))
    with pytest.raises(ConfigError, match="planner 'orca'"):
        EvalConfig(planner="orca", shared_intent=True)
    with pytest.raises(ConfigError, match="lookahead='received'"):
        EvalConfig(planner="crit_lstm", shared_intent=True, lookahead="true_reward")
    with pytest.raises(ConfigError, match="shared_intent"):
        EvalConfig(planner="crit_lstm", shared_intent="yes")


def test_evaluation_records_it_and_the_cell_key_of_the_default_is_unchanged():
    cfg = EvalConfig(planner="crit_lstm", checkpoint=TEAM, robots=3, obstacles=(0, 2), sets=1, cases=8, seed=5,
                     shared_intent=True)
    assert cfg.to_dict()["shared_intent"] is True
    assert "shared_intent" not in EvalConfig(planner="crit_lstm").to_dict()
    assert isinstance(make_planner(cfg)[0], SharedIntentPolicy)
    a = evaluate_set(cfg, 0)
    b = evaluate_set(cfg, 0)
    assert a["outcomes"] == b["outcomes"]  # deterministic
    assert len(a["outcomes"]) == 8 and all(len(row) == 3 for row in a["outcomes"])


# --------------------------------------------------------------- training with shared intent
from torchrl_daecrit.planning.exploration import EpsilonGreedy  # noqa: E402
from torchrl_daecrit.training.config import load_recipe  # noqa: E402
from torchrl_daecrit.training.envs import make_behaviour_policy  # noqa: E402

TINY = ROOT / "recipes" / "tiny.yaml"
TEAM_KEYS = ["env.robots=3", "env.obstacles=[0,2]", "validation.obstacles=[0,2]"]


def test_recipe_key_is_validated_and_picks_the_policy():
    cfg = load_recipe(TINY, TEAM_KEYS + ["shared_intent=true"])
    assert cfg["shared_intent"] is True and load_recipe(TINY)["shared_intent"] is False
    with pytest.raises(ConfigError, match="'shared_intent'"):
        load_recipe(TINY, ["shared_intent=true", "lookahead=true_reward"])
    with pytest.raises(ConfigError, match="shared_intent"):
        load_recipe(TINY, ["shared_intent=3"])
    net = load_planner(TEAM)[0]
    assert isinstance(make_behaviour_policy(net, cfg), SharedIntentPolicy)
    assert isinstance(make_behaviour_policy(net, load_recipe(TINY)), LookaheadPolicy)


def test_exploration_happens_before_the_broadcast():
    _, td = _team_state(2)
    pol = _policy()
    explorer = EpsilonGreedy(81, 1.0, 1.0, 0, seed=0)  # every action random
    seen = []
    orig = pol.lookahead

    def spy(state, pos, vel, *rest):
        seen.append(vel.clone())
        return orig(state, pos, vel, *rest)

    pol.lookahead = spy
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    with set_exploration_type(ExplorationType.RANDOM):
        out = SharedIntentPolicy(pol, explorer=explorer)(td.clone())
    a0 = out[K.ACTION][:, 0]
    done0 = (td[K.SUCCESS] | td[K.COLLISION] | td[K.TIMEOUT]).reshape(-1, 2)[:, 0]
    v0 = pol.action_velocities(td[K.ROBOT_STATE][:, 0])[torch.arange(a0.shape[0]), a0]
    v0 = torch.where(done0[:, None], torch.zeros_like(v0), v0)
    torch.testing.assert_close(seen[1][:, 0], v0.to(seen[1].dtype))  # robot 1 saw robot 0's explored action
    greedy = SharedIntentPolicy(_policy())(td.clone())[K.ACTION]
    assert not torch.equal(out[K.ACTION], greedy)  # eps = 1: the actions were replaced
    with pytest.raises(TypeError, match="EpsilonGreedy"):
        SharedIntentPolicy(_policy(), explorer=object())


def test_tiny_team_recipe_trains_with_shared_intent(tmp_path):
    from torchrl_daecrit.training.value_rl import ValueTrainer

    cfg = load_recipe(TINY, TEAM_KEYS + ["shared_intent=true", "rl.store_timeouts=true"])
    meta = ValueTrainer(cfg, tmp_path / "run", quiet=True).run()
    from torchrl_daecrit.evaluation.reproduce import _trained_with

    assert "shared intent" in _trained_with(str(tmp_path / "run" / "planner.pt"))
    assert "shared intent" not in _trained_with(TEAM)
    assert meta["shared_intent"] is True and meta["episodes"] >= 16 and meta["updates"] > 0
    assert 0.0 <= meta["final_eval"]["team_success"] <= meta["final_eval"]["success"] <= 1.0


# --------------------------------------------------------------- the DAE with the teammates' announced velocity
from torchrl_daecrit.evaluation.stack import eval_stack_kwargs, make_stack, team_defense_options  # noqa: E402
from torchrl_daecrit.training.envs import stack_kwargs  # noqa: E402


def _dae_inputs(robots: int, announced_rows: int, steps: int = 4):
    """Steps a K-robot env behind the oracle DAE with random actions; returns what the DAE's
    velocity slot held at the last step, with the truth of that step."""
    base = CrowdNavEnv(batch_size=5, num_robots=robots, obstacles=(1, 3), seed=7, action_mode="discrete")
    env = make_stack(base, defense="dae", defense_options={"history": "oracle", "announced_rows": announced_rows})
    dae = env.transform[-1]
    seen = []
    orig = dae.model.correct

    def spy(p_prev, v_prev, p_recv):
        seen.append((p_prev.clone(), v_prev.clone()))
        return orig(p_prev, v_prev, p_recv)

    dae.model.correct = spy
    td = env.reset()
    g = torch.Generator().manual_seed(1)
    for _ in range(steps):
        td["action"] = torch.randint(81, (5, robots), generator=g)
        td = env.step(td)["next"]
    return seen[-1], td


def test_announced_rows_make_the_teammates_prediction_exact():
    (p_prev, v_slot), td = _dae_inputs(3, announced_rows=2)
    mask = td[K.OBS_MASK]
    # teammate rows: the velocity slot is the one each robot moved with into t, so p_{t-1} + dt v = p_t
    pred = p_prev + 0.25 * v_slot.to(p_prev.dtype)
    err = (pred - td[K.TRUE_POS].to(pred.dtype)).norm(dim=-1)
    assert err[..., :2][mask[..., :2]].max() < 1e-5
    # obstacle rows keep the paper's v_{t-1}
    torch.testing.assert_close(v_slot[..., 2:, :][mask[..., 2:]],
                               td[K.TRUE_PREV_VEL][..., 2:, :][mask[..., 2:]].to(v_slot.dtype))
    # without it the teammates' slot is v_{t-1} too, which misses the robots' velocity changes
    (p_prev0, v_slot0), td0 = _dae_inputs(3, announced_rows=0)
    err0 = (p_prev0 + 0.25 * v_slot0.to(p_prev0.dtype) - td0[K.TRUE_POS].to(p_prev0.dtype)).norm(dim=-1)
    assert err0[..., :2][td0[K.OBS_MASK][..., :2]].max() > 0.05


def test_a_teammate_missing_at_t_keeps_its_previous_velocity_in_the_slot():
    """A dropped detection (NaN, as the sensing presets write it) has no announced velocity to read:
    the slot falls back to v_{t-1} instead of the sanitised 0."""
    from torchrl_daecrit.defenses.base import DefenseInput
    from torchrl_daecrit.defenses.dae import DAEDefense

    base = CrowdNavEnv(batch_size=1, num_robots=3, obstacles=(1, 1))
    dae = make_stack(base, defense="dae", defense_options={"history": "oracle", "announced_rows": 2}).transform[-1]
    seen = []
    dae.model.correct = lambda p, v, r: seen.append(v.clone()) or r
    N = 3
    p_prev, v_prev = torch.zeros(1, N, 2), torch.tensor([[[0.5, 0.0], [0.0, 0.5], [0.3, 0.3]]])
    vel = torch.tensor([[[0.9, 0.1], [0.0, 0.0], [1.0, 1.0]]])  # row 1 dropped: sanitised to 0
    valid = torch.tensor([[True, False, True]])
    inp = DefenseInput(received=torch.zeros(1, N, 2), pos=torch.zeros(1, N, 2), valid=valid, vel=vel,
                       mask=torch.ones(1, N, dtype=torch.bool), t=torch.ones(1, N, dtype=torch.int64),
                       inputs={K.TRUE_PREV_POS: p_prev, K.TRUE_PREV_VEL: v_prev},
                       declared=frozenset(dae.in_keys))
    assert isinstance(dae, DAEDefense)
    dae.advance_state(inp, {"prev_recv": p_prev})
    (slot,) = seen
    torch.testing.assert_close(slot[0, 0], vel[0, 0])  # heard teammate: its announced velocity
    torch.testing.assert_close(slot[0, 1], v_prev[0, 1])  # dropped teammate: v_{t-1}, not 0
    torch.testing.assert_close(slot[0, 2], v_prev[0, 2])  # obstacle row: v_{t-1} (the paper's input)


def test_shared_intent_gives_the_dae_the_announced_rows_in_evaluation_and_training():
    assert team_defense_options("dae", 4, True) == {"announced_rows": 3}
    assert team_defense_options("dae", 4, False) == {} == team_defense_options("dae", 1, True)
    assert team_defense_options("deployable", 4, True) == {}
    cfg = EvalConfig(planner="crit_lstm", defense="dae", robots=4, obstacles=(1, 2), shared_intent=True)
    assert eval_stack_kwargs(cfg, 0)["defense_options"]["announced_rows"] == 3
    assert cfg.to_dict()["defense_options"] == {"announced_rows": 3}  # result files and cell keys record it
    assert "defense_options" not in EvalConfig(planner="crit_lstm", defense="dae", robots=4, obstacles=(1, 2)).to_dict()
    old = EvalConfig(planner="crit_lstm", defense="dae", robots=4, obstacles=(1, 2), shared_intent=True,
                     defense_options={"announced_rows": 0})
    assert eval_stack_kwargs(old, 0)["defense_options"]["announced_rows"] == 0  # the paper's input, on request
    recipe = load_recipe(TINY, TEAM_KEYS + ["shared_intent=true", "defense.name=dae"])
    assert stack_kwargs(recipe, 0)["defense_options"]["announced_rows"] == 2
    assert stack_kwargs(recipe, 0, robots=1)["defense_options"].get("announced_rows") is None
    from torchrl_daecrit.training.envs import make_training_env

    assert make_training_env(recipe, 2, "discrete", 0).transform[-1].announced_rows == 2  # the env training runs
    with pytest.raises(ConfigError, match="announced_rows"):
        make_stack(CrowdNavEnv(batch_size=1), defense="dae", defense_options={"announced_rows": -1})
    with pytest.raises(ConfigError, match="announced_rows"):
        make_stack(CrowdNavEnv(batch_size=1), defense="dae", defense_options={"announced_rows": True})


def test_the_executors_policy_cache_keeps_shared_intent_apart():
    """``reproduce teams`` runs its intent rows beside the same weights without intent, through one cache."""
    from torchrl_daecrit.evaluation.executors import make_cell, run_cell

    kw = dict(planner="crit_lstm", checkpoint=TEAM, robots=3, obstacles=(0, 1), sets=1, cases=2, seed=5)
    cache: dict = {}
    plain = run_cell(make_cell(EvalConfig(**kw), 0), cache)
    shared = run_cell(make_cell(EvalConfig(**kw, shared_intent=True), 0), cache)
    assert sorted(type(p).__name__ for p, _ in cache.values()) == ["LookaheadPolicy", "SharedIntentPolicy"]
    alone = evaluate_set(EvalConfig(**kw, shared_intent=True), 0)
    assert shared["outcomes"] == alone["outcomes"] and plain["cell"] != shared["cell"]
