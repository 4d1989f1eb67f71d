"""One-step lookahead planner and epsilon-greedy exploration (Sec. VI, Eq. 10-11; docs/design.md §4)."""
from __future__ import annotations

import math
import warnings

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from tensordict import TensorDict
from torch import nn
from torchrl.data import Binary, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase, ExplorationType, set_exploration_type
from torchrl.envs.utils import exploration_type

from torchrl_daecrit import keys as K
from torchrl_daecrit.geometry import rotate_joint_state
from torchrl_daecrit.models import make_value_net
from torchrl_daecrit.planning import (
    EpsilonGreedy,
    LookaheadPolicy,
    holonomic_action_set,
    linear_epsilon,
    with_exploration,
)

A = 81
GAMMA_STEP = 0.9**0.25  # gamma^(dt v_pref) with v_pref = 1


class ConstantValue(nn.Module):
    def __init__(self, c: float = 0.3):
        super().__init__()
        self.c = c
        self.calls = []

    def forward(self, self_state, rows, mask):
        self.calls.append((self_state.clone(), rows.clone(), mask.clone()))
        return torch.full((*self_state.shape[:-1], 1), self.c)


def _scene(lead=(4,), n=5, seed=0, real=None) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    rs = torch.zeros(*lead, 9)
    rs[..., :2] = torch.rand(*lead, 2, generator=g) * 4 - 2
    rs[..., 2:4] = torch.rand(*lead, 2, generator=g) - 0.5
    rs[..., 4] = 0.3
    rs[..., 5:7] = torch.rand(*lead, 2, generator=g) * 8 - 4
    rs[..., 7] = 1.0
    pos = torch.rand(*lead, n, 2, generator=g) * 6 - 3
    vel = torch.rand(*lead, n, 2, generator=g) * 2 - 1
    mask = torch.ones(*lead, n, dtype=torch.bool) if real is None else torch.arange(n) < real
    td = TensorDict(
        {
            K.ROBOT_STATE: rs,
            K.OBS_POS: pos,
            K.OBS_VEL: vel,
            K.OBS_RADIUS: torch.full((*lead, n), 0.3),
            K.OBS_MASK: mask.expand(*lead, n).clone(),
            K.TRUE_POS: pos.clone(),
            K.TRUE_VEL: vel.clone(),
            K.TRUE_PREV_POS: pos.clone(),
            K.TRUE_PREV_VEL: vel.clone(),
        },
        batch_size=list(lead),
    )
    return td


def _robot(p, g, v=(0.0, 0.0)):
    return torch.tensor([p[0], p[1], v[0], v[1], 0.3, g[0], g[1], 1.0, 0.0])


def _one(robot, pos, vel, radius=0.3):
    pos = torch.tensor(pos, dtype=torch.float32).reshape(1, -1, 2)
    n = pos.shape[1]
    return TensorDict(
        {
            K.ROBOT_STATE: robot.unsqueeze(0),
            K.OBS_POS: pos,
            K.OBS_VEL: torch.tensor(vel, dtype=torch.float32).reshape(1, n, 2),
            K.OBS_RADIUS: torch.full((1, n), radius),
            K.OBS_MASK: torch.ones(1, n, dtype=torch.bool),
        },
        batch_size=[1],
    )


def _planner(name="crit_lstm", seed=0):
    torch.manual_seed(seed)  # weights only
    return LookaheadPolicy(make_value_net(name))


def _lookahead(policy, td):
    return policy.lookahead(*(td.get(k) for k in policy.in_keys))


ACTIONS = holonomic_action_set()
UP_FAST = int(torch.argmin(torch.linalg.vector_norm(ACTIONS - torch.tensor([0.0, 1.0]), dim=-1)))
RIGHT_FAST = int(torch.argmin(torch.linalg.vector_norm(ACTIONS - torch.tensor([1.0, 0.0]), dim=-1)))


# --------------------------------------------------------------------------- reward


def test_colliding_action_reward_and_discomfort():
    # Static obstacle 0.7 m ahead (boundary gap 0.1): moving at it at 1 m/s collides.
    td = _one(_robot((0, 0), (0, 10)), [[0.0, 0.7]], [[0.0, 0.0]])
    r, _, _ = _lookahead(LookaheadPolicy(ConstantValue()), td)
    assert r[0, UP_FAST].item() == pytest.approx(-0.25)
    assert r[0, 0].item() == pytest.approx(-0.1 + 0.5 * 0.1, abs=1e-6)  # stop: discomfort
    down = int(torch.argmin(torch.linalg.vector_norm(ACTIONS - torch.tensor([0.0, -1.0]), dim=-1)))
    assert r[0, down].item() == pytest.approx(r[0, 0].item())  # closest point: the start of the step
    far = _one(_robot((0, 0), (0, 10)), [[0.0, 0.9]], [[0.0, 0.0]])  # gap 0.3: comfortable when stopped
    r, _, _ = _lookahead(LookaheadPolicy(ConstantValue()), far)
    assert r[0, 0].item() == 0.0
    assert r[0, UP_FAST].item() == pytest.approx(-0.1 + 0.5 * 0.05, abs=1e-6)


def test_collision_over_the_step_not_only_at_the_end():
    # Obstacle crosses the robot's path during the step and ends clear of it.
    td = _one(_robot((0, 0), (0, 10)), [[-0.8, 0.0]], [[6.4, 0.0]])
    r, _, _ = _lookahead(LookaheadPolicy(ConstantValue()), td)
    assert r[0, 0].item() == pytest.approx(-0.25)


def test_constant_value_picks_best_immediate_reward():
    # Only moving right at full speed reaches the goal 0.5 m away this step.
    td = _one(_robot((0, 0), (0.5, 0.0)), [[0.0, 2.0]], [[0.0, 0.0]])
    policy = LookaheadPolicy(ConstantValue(0.3))
    out = policy(td)
    assert out[K.ACTION].item() == RIGHT_FAST
    assert out[K.ACTION_VALUE].item() == pytest.approx(1.0 + GAMMA_STEP * 0.3)
    # Random scenes: with a constant V the action is argmax R (first maximum).
    td = _scene((32,), 6, seed=1)
    out = policy(td.clone())
    r, _, _ = _lookahead(policy, td)
    assert torch.equal(out[K.ACTION], r.argmax(-1))


def test_value_net_sees_propagated_rotated_state():
    spy = ConstantValue()
    td = _scene((2,), 3, seed=2)
    LookaheadPolicy(spy)(td.clone())
    (self_state, rows, mask), = spy.calls
    assert rows.shape == (2, A, 3, 13) and mask.shape == (2, A, 3)
    a = ACTIONS[37]
    rs = td[K.ROBOT_STATE][1].clone()
    rs[0:2] += a * 0.25
    rs[2:4] = a
    exp_self, exp_rows = rotate_joint_state(
        rs, td[K.OBS_POS][1] + 0.25 * td[K.OBS_VEL][1], td[K.OBS_VEL][1], td[K.OBS_RADIUS][1]
    )
    torch.testing.assert_close(self_state[1, 37], exp_self, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(rows[1, 37], exp_rows, atol=1e-5, rtol=1e-5)


def test_at_goal_returns_stop():
    td = _one(_robot((1.0, 1.0), (1.1, 1.0)), [[3.0, 3.0]], [[0.0, 0.0]])
    assert _planner()(td)[K.ACTION].item() == 0


# --------------------------------------------------------------------------- truth and robustness


def test_planner_never_reads_truth_keys():
    """The default (deployable) lookahead reads no ground truth, the next-state keys included."""
    policy = _planner("crit_lstm")
    assert policy.lookahead_mode == "received"
    truth = (*K.TRUTH_KEYS, *K.NEXT_TRUTH_KEYS)
    td = _scene((8,), 5, seed=3)
    td[K.TRUE_NEXT_POS] = td[K.OBS_POS] + 0.25 * td[K.OBS_VEL]
    td[K.TRUE_NEXT_VEL] = td[K.OBS_VEL].clone()
    base = policy(td.clone())
    corrupt = td.clone()
    for key in truth:
        corrupt[key] = torch.full_like(corrupt[key], math.nan)
    out = policy(corrupt)
    assert torch.equal(out[K.ACTION], base[K.ACTION])
    assert torch.equal(out[K.ACTION_VALUE], base[K.ACTION_VALUE])
    absent = policy(td.exclude(*truth))
    assert torch.equal(absent[K.ACTION], base[K.ACTION])
    assert not set(truth) & set(policy.in_keys)


@pytest.mark.parametrize("name", ["crit_lstm", "lstm_rl", "sarl", "cadrl"])
def test_zero_obstacles_valid_action(name):
    policy = _planner(name)
    for td in (_scene((3,), 0, seed=4), _scene((3,), 4, seed=4, real=0)):
        out = policy(td)
        assert out[K.ACTION].shape == (3,) and out[K.ACTION].dtype == torch.int64
        assert ((out[K.ACTION] >= 0) & (out[K.ACTION] < A)).all()
        assert torch.isfinite(out[K.ACTION_VALUE]).all()


@pytest.mark.parametrize("name", ["crit_lstm", "sarl", "cadrl"])
def test_non_finite_rows_are_absent_and_huge_rows_clamped(name):
    policy = _planner(name)
    td = _scene((4,), 5, seed=5)
    bad = td.clone()
    bad[K.OBS_POS][0, 1] = math.nan
    bad[K.OBS_POS][1, 2, 0] = math.inf
    bad[K.OBS_VEL][2, 0, 1] = -math.inf
    bad[K.OBS_RADIUS][3, 4] = math.nan
    out = policy(bad.clone())
    dropped = td.clone()
    for b, i in ((0, 1), (1, 2), (2, 0), (3, 4)):
        dropped[K.OBS_MASK][b, i] = False
    ref = policy(dropped)
    assert torch.equal(out[K.ACTION], ref[K.ACTION])
    torch.testing.assert_close(out[K.ACTION_VALUE], ref[K.ACTION_VALUE])
    huge = td.clone()
    huge[K.OBS_POS][:, 0] = 1e30
    huge[K.OBS_VEL][:, 1] = -1e30
    out = policy(huge)
    assert torch.isfinite(out[K.ACTION_VALUE]).all() and ((out[K.ACTION] >= 0) & (out[K.ACTION] < A)).all()


_PLANNER = _planner("crit_lstm")
_junk = st.sampled_from([math.nan, math.inf, -math.inf, 1e30, -1e30, 1e6, 0.0])


@settings(max_examples=25, deadline=None)
@given(st.lists(_junk, min_size=3, max_size=3), st.integers(0, 4), st.integers(0, 3))
def test_fuzz_junk_observations_stay_finite(junk, row, seed):
    policy = _PLANNER
    td = _scene((2,), 4, seed=seed)
    td[K.OBS_POS][0, row % 4, 0] = junk[0]
    td[K.OBS_VEL][1, row % 4, 1] = junk[1]
    td[K.OBS_POS][1, (row + 1) % 4, 1] = junk[2]
    out = policy(td)
    assert torch.isfinite(out[K.ACTION_VALUE]).all()
    assert ((out[K.ACTION] >= 0) & (out[K.ACTION] < A)).all()


def test_multi_robot_leading_dims_and_decision_time():
    policy = _planner("sarl")
    td = _scene((3, 2), 4, seed=6)
    out = policy(td.clone())
    assert out[K.ACTION].shape == (3, 2)
    assert out[K.ACTION_VALUE].shape == (3, 2, 1) and out[K.DECISION_TIME].shape == (3, 2, 1)
    assert (out[K.DECISION_TIME] > 0).all() and out[K.DECISION_TIME].dtype == torch.float32
    flat = policy(td.reshape(6))
    assert torch.equal(flat[K.ACTION], out[K.ACTION].reshape(6))


def test_max_batch_groups_give_the_same_actions():
    torch.manual_seed(0)
    net = make_value_net("sarl")
    td = _scene((5, 2), 4, seed=8)
    one = LookaheadPolicy(net)(td.clone())
    grouped = LookaheadPolicy(net, max_batch=3)(td.clone())
    assert torch.equal(grouped[K.ACTION], one[K.ACTION])
    torch.testing.assert_close(grouped[K.ACTION_VALUE], one[K.ACTION_VALUE])


def test_bad_inputs_raise():
    with pytest.raises(ValueError, match="gamma"):
        LookaheadPolicy(ConstantValue(), gamma=1.5)
    with pytest.raises(ValueError, match="dt"):
        LookaheadPolicy(ConstantValue(), dt=0.0)
    with pytest.raises(ValueError, match="max_batch"):
        LookaheadPolicy(ConstantValue(), max_batch=0)
    td = _scene((2,), 3)
    td[K.OBS_VEL] = td[K.OBS_VEL][:, :2]
    with pytest.raises(ValueError, match="OBS_VEL"):
        LookaheadPolicy(ConstantValue())(td)
    td = _scene((2,), 3)
    td[K.ROBOT_STATE][0, 0] = math.nan
    with pytest.raises(ValueError, match="ROBOT_STATE"):
        LookaheadPolicy(ConstantValue())(td)


def test_80_action_variant():
    policy = LookaheadPolicy(ConstantValue(), include_stop=False)
    assert policy.num_actions == 80
    td = _one(_robot((1.0, 1.0), (1.1, 1.0)), [[3.0, 3.0]], [[0.0, 0.0]])
    assert 0 <= policy(td)[K.ACTION].item() < 80


# --------------------------------------------------------------------------- exploration


def test_epsilon_schedule_linear_and_settable():
    ex = EpsilonGreedy(A, 0.5, 0.1, 4000, seed=0)
    assert ex.epsilon == 0.5
    ex.step(2000)
    assert ex.epsilon == pytest.approx(0.3)
    ex.step(5000)
    assert ex.epsilon == pytest.approx(0.1)
    ex.set_epsilon(0.25)
    assert ex.epsilon == 0.25
    assert linear_epsilon(1000) == pytest.approx(0.4)
    with pytest.raises(ValueError, match="eps"):
        ex.set_epsilon(1.5)


def test_epsilon_greedy_random_only_in_random_mode():
    policy = _planner("cadrl")
    td = _scene((64,), 4, seed=7)
    greedy = policy(td.clone())[K.ACTION]
    explorer = with_exploration(policy, EpsilonGreedy(A, 1.0, 1.0, 1, seed=3))
    for mode in (ExplorationType.DETERMINISTIC, ExplorationType.MODE, ExplorationType.MEAN):
        with set_exploration_type(mode):
            assert torch.equal(explorer(td.clone())[K.ACTION], greedy)
    with set_exploration_type(ExplorationType.RANDOM):
        a1 = explorer(td.clone())[K.ACTION]
    assert (a1 != greedy).sum() > 32 and ((a1 >= 0) & (a1 < A)).all()
    # No type set: explores, like torchrl's EGreedyModule (the collectors set RANDOM anyway).
    assert exploration_type() is None
    assert (explorer(td.clone())[K.ACTION] != greedy).sum() > 32
    # Seeded: the same seed repeats the same draws; the global RNG is untouched.
    state = torch.get_rng_state()
    again = with_exploration(policy, EpsilonGreedy(A, 1.0, 1.0, 1, seed=3))
    with set_exploration_type(ExplorationType.RANDOM):
        assert torch.equal(again(td.clone())[K.ACTION], a1)
    assert torch.equal(torch.get_rng_state(), state)
    zero = with_exploration(policy, EpsilonGreedy(A, 0.0, 0.0, 1, seed=3))
    with set_exploration_type(ExplorationType.RANDOM):
        assert torch.equal(zero(td.clone())[K.ACTION], greedy)


# --------------------------------------------------------------------------- torchrl integration


class MockCrowdEnv(EnvBase):
    """Tiny batched env with the key contract: robot moves with the action, obstacles drift."""

    def __init__(self, batch_size=4, n=3, horizon=5):
        super().__init__(batch_size=torch.Size([batch_size]))
        b = (batch_size,)
        self.n, self.horizon = n, horizon
        self.actions = holonomic_action_set()
        self.observation_spec = Composite(
            {
                K.ROBOT_STATE: Unbounded((*b, 9)),
                K.OBS_POS: Unbounded((*b, n, 2)),
                K.OBS_VEL: Unbounded((*b, n, 2)),
                K.OBS_RADIUS: Unbounded((*b, n)),
                K.OBS_MASK: Binary(n=n, shape=(*b, n), dtype=torch.bool),
                K.TRUE_POS: Unbounded((*b, n, 2)),
                K.STEP_COUNT: Unbounded((*b, 1), dtype=torch.int64),
            },
            shape=b,
        )
        self.action_spec = Categorical(A, shape=b)
        self.reward_spec = Unbounded((*b, 1))
        self.done_spec = Composite(
            {k: Categorical(2, (*b, 1), dtype=torch.bool) for k in ("done", "terminated", "truncated")}, shape=b
        )

    def _obs(self):
        return TensorDict(
            {
                K.ROBOT_STATE: self.robot.clone(),
                K.OBS_POS: self.pos.clone(),
                K.OBS_VEL: self.vel.clone(),
                K.OBS_RADIUS: torch.full((*self.batch_size, self.n), 0.3),
                K.OBS_MASK: torch.ones(*self.batch_size, self.n, dtype=torch.bool),
                K.TRUE_POS: self.pos.clone(),
                K.STEP_COUNT: self.t.clone(),
            },
            batch_size=self.batch_size,
        )

    def _reset(self, tensordict=None, **kwargs):
        b = self.batch_size[0]
        g = torch.Generator().manual_seed(0)
        self.robot = torch.tensor([0.0, -4.0, 0.0, 0.0, 0.3, 0.0, 4.0, 1.0, 0.0]).repeat(b, 1)
        self.pos = torch.rand(b, self.n, 2, generator=g) * 6 - 3
        self.vel = torch.rand(b, self.n, 2, generator=g) - 0.5
        self.t = torch.zeros(b, 1, dtype=torch.int64)
        out = self._obs()
        for k in ("done", "terminated", "truncated"):
            out[k] = torch.zeros(b, 1, dtype=torch.bool)
        return out

    def _step(self, tensordict):
        v = self.actions[tensordict[K.ACTION]]
        self.robot = torch.cat([self.robot[:, :2] + 0.25 * v, v, self.robot[:, 4:]], -1)
        self.pos = self.pos + 0.25 * self.vel
        self.t = self.t + 1
        out = self._obs()
        done = self.t >= self.horizon
        out.update({"reward": torch.zeros(*self.batch_size, 1), "done": done, "terminated": done,
                    "truncated": torch.zeros_like(done)})
        return out

    def _set_seed(self, seed):
        return seed


def _collect(env, policy, frames):
    from torchrl.collectors import Collector

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        collector = Collector(env, policy, frames_per_batch=frames, total_frames=frames,
                              auto_register_policy_transforms=False)
        batch = next(iter(collector))
        collector.shutdown()
    return batch


def test_collector_and_rollout_with_mock_env():
    env = MockCrowdEnv(batch_size=4, n=3)
    policy = with_exploration(_planner("crit_lstm"), EpsilonGreedy(A, 0.5, 0.1, 10, seed=0))
    batch = _collect(env, policy, 16)
    assert batch[K.ACTION].shape == (4, 4) and batch[K.DECISION_TIME].shape == (4, 4, 1)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        r1 = env.rollout(5, policy)
        r2 = env.rollout(5, policy)
    assert r1[K.ACTION].shape == (4, 5)
    assert torch.equal(r1[K.ACTION], r2[K.ACTION])


def test_collector_and_rollout_with_crowdnav_env():
    crowd = pytest.importorskip("torchrl_daecrit.envs.crowd")
    env = crowd.CrowdNavEnv(batch_size=4, obstacles=(1, 5), seed=0)
    policy = with_exploration(_planner("crit_lstm"), EpsilonGreedy(A, 0.5, 0.1, 10, seed=0))
    batch = _collect(env, policy, 24)
    assert batch[K.ACTION].shape == (4, 6)
    assert ((batch[K.ACTION] >= 0) & (batch[K.ACTION] < A)).all()
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        roll = env.rollout(8, policy, break_when_any_done=False)
    assert roll[K.ACTION].shape == (4, 8) and torch.isfinite(roll[K.ACTION_VALUE]).all()


def test_lookahead_reward_equals_env_reward():
    crowd = pytest.importorskip("torchrl_daecrit.envs.crowd")
    env = crowd.CrowdNavEnv(batch_size=4, obstacles=(8, 10), seed=1)
    planner = LookaheadPolicy(ConstantValue())  # only R is needed
    g = torch.Generator().manual_seed(0)
    td = env.reset()
    checked = nonzero = 0
    for _ in range(20):
        # Half straight at the goal through the crowd, half random: contacts and near misses.
        rnd = torch.randint(A, (4,), generator=g)
        td[K.ACTION] = torch.where(torch.rand(4, generator=g) < 0.5, torch.full_like(rnd, UP_FAST), rnd)
        r, _, _ = _lookahead(planner, td)
        expected = r.gather(-1, td[K.ACTION].unsqueeze(-1))
        live = ~td[K.DONE]
        td = env.step(td)
        got = td["next", K.REWARD]
        live &= ~td["next", K.TIMEOUT]
        torch.testing.assert_close(got[live], expected[live], atol=1e-4, rtol=0)
        checked += int(live.sum())
        nonzero += int((got[live] != 0).sum())
        td = td["next"]
    assert checked > 0 and nonzero >= 5
