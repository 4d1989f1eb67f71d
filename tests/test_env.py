"""CrowdNavEnv: specs, CrowdNav equivalence, episode rules, seeding, multi-robot, bad input."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

from torchrl_daecrit import keys as K
from torchrl_daecrit.errors import ConfigError
from torchrl_daecrit.envs import CrowdNavEnv, OrcaPolicy, Scenario, crowdnav_case, test_case, training_case

#: CrowdNav's own outcomes of its 500 test cases (tests/data/README.md says how they were recorded).
CROWDNAV_REFERENCE = Path(__file__).resolve().parent / "data" / "crowdnav_orca_5_obstacles.json"


def run_orca(env: CrowdNavEnv, policy: OrcaPolicy | None = None) -> TensorDict:
    """Run every row to its end (rows freeze once done); return the last ``next`` td."""
    policy = policy or OrcaPolicy()
    td = env.reset()
    while not td[K.DONE].all():
        td = env.step(policy(td))["next"]
    return td


def outcomes(td: TensorDict) -> list[str]:
    return [
        "success" if s else "collision" if c else "timeout"
        for s, c in zip(td[K.SUCCESS].flatten().tolist(), td[K.COLLISION].flatten().tolist())
    ]


def one_case(robot_pos, robot_goal, obs_pos=(), obs_goal=()) -> Scenario:
    arr = lambda x: np.asarray(x, dtype=np.float64).reshape(-1, 2)  # noqa: E731
    return Scenario(arr(robot_pos), arr(robot_goal), arr(obs_pos), arr(obs_goal))


@pytest.mark.parametrize("B", [1, 16])
@pytest.mark.parametrize("num_robots", [1, 3])
@pytest.mark.parametrize("mode", ["discrete", "velocity"])
def test_check_env_specs(B, num_robots, mode):
    env = CrowdNavEnv(batch_size=B, num_robots=num_robots, action_mode=mode, seed=0)
    check_env_specs(env)


def test_crowdnav_equivalence_all_500_cases():
    """ORCA robot, invisible robot, 5 obstacles: outcome by outcome against CrowdNav's own run.

    The rules this depends on are listed in docs/crowdnav-equivalence.md. The reference file is
    part of the repository: a missing file is a failure, not a skip.
    """
    assert CROWDNAV_REFERENCE.is_file(), f"reference outcomes {CROWDNAV_REFERENCE} are missing"
    ref = json.loads(CROWDNAV_REFERENCE.read_text())
    assert len(ref["outcomes"]) == ref["cases"] == 500
    n = ref["cases"]
    env = CrowdNavEnv(batch_size=n, obstacles=5, action_mode="velocity", case_mode="crowdnav")
    env.queue_cases([crowdnav_case(i, 5) for i in range(n)])
    got = outcomes(run_orca(env))
    matches = sum(a == b for a, b in zip(got, ref["outcomes"]))
    assert matches == n, f"only {matches}/{n} outcomes match CrowdNav"


def test_crowdnav_case_mode_draws_cases_in_order():
    env = CrowdNavEnv(batch_size=3, obstacles=5, case_mode="crowdnav")
    env.reset()
    for i in range(3):
        np.testing.assert_allclose(env.true_state()["obstacle_pos"][i].numpy(), crowdnav_case(i, 5).obstacle_pos)


def test_visible_robot_orca_succeeds():
    env = CrowdNavEnv(batch_size=100, obstacles=5, action_mode="velocity", robot_visible=True)
    env.queue_cases([test_case(0, 0, i, obstacles=(5, 5)) for i in range(100)])
    td = run_orca(env)
    assert td[K.SUCCESS].float().mean() >= 0.98


def test_obstacles_settle_at_goal_with_preferred_velocity_rule():
    """Preferred velocity = goal - position, normalised only beyond 1 m: obstacles stop at their goals."""
    env = CrowdNavEnv(batch_size=1, obstacles=1, action_mode="velocity")
    env.queue_cases([one_case([0, -4], [0, 4], [[3.0, 0.0]], [[-3.0, 0.0]])])
    td = env.reset()
    zero = torch.zeros(1, 2)
    for _ in range(60):
        td = env.step(td.set(K.ACTION, zero))["next"]
        if td[K.DONE].all():
            break
    # The robot stands still at (0, -4) and times out only much later; obstacle near its goal, slow.
    assert torch.linalg.vector_norm(td[K.TRUE_POS][0, 0] - torch.tensor([-3.0, 0.0])) < 0.05
    assert torch.linalg.vector_norm(td[K.TRUE_VEL][0, 0]) < 0.05


def test_timeout_after_97_steps_with_reward_zero():
    env = CrowdNavEnv(batch_size=2, obstacles=0, n_max=1)
    env.queue_cases([one_case([0, -4], [0, 4])] * 2)
    td = env.reset()
    steps = 0
    while not td[K.DONE].all():
        td = env.step(td.set(K.ACTION, torch.zeros(2, dtype=torch.long)))
        reward = td["next", K.REWARD]
        td = td["next"]
        steps += 1
    assert steps == 97
    assert td[K.TIMEOUT].all() and td[K.TRUNCATED].all() and not td[K.TERMINATED].any()
    assert (reward == 0).all()
    assert torch.allclose(td[K.EPISODE_TIME], torch.full((2, 1), 97 * 0.25))


def test_goal_reached_reward_one_and_terminated():
    env = CrowdNavEnv(batch_size=1, obstacles=0, n_max=1, action_mode="velocity")
    env.queue_cases([one_case([0, 3.8], [0, 4])])
    td = env.reset()
    out = env.step(td.set(K.ACTION, torch.tensor([[0.0, 1.0]])))
    assert out["next", K.SUCCESS].all() and out["next", K.TERMINATED].all()
    assert out["next", K.REWARD].item() == pytest.approx(1.0)


def test_swept_collision_detected_inside_the_step():
    """Head-on pass through an obstacle within one step: end positions are apart, the sweep collides."""
    env = CrowdNavEnv(batch_size=1, obstacles=1, action_mode="velocity")
    # Obstacle 0.9 m ahead and static (goal = its position); the robot moves 0.25 m toward it.
    env.queue_cases([one_case([0, 0], [0, 4], [[0.0, 0.8]], [[0.0, 0.8]])])
    td = env.reset()
    out = env.step(td.set(K.ACTION, torch.tensor([[0.0, 1.0]])))["next"]
    assert out[K.COLLISION].all() and out[K.TERMINATED].all()
    assert out[K.REWARD].item() == pytest.approx(-0.25)
    # d_min over the sweep: 0.8 - 0.25 - 0.6 < 0.
    assert out[K.D_MIN].item() == pytest.approx(0.8 - 0.25 - 0.6, abs=1e-5)


def test_discomfort_reward_paper_form():
    env = CrowdNavEnv(batch_size=1, obstacles=1, action_mode="velocity")
    env.queue_cases([one_case([0, 0], [0, 4], [[0.0, 0.7]], [[0.0, 0.7]])])
    td = env.reset()
    out = env.step(td.set(K.ACTION, torch.tensor([[0.0, 0.0]])))["next"]
    d_min = 0.7 - 0.6
    assert out[K.D_MIN].item() == pytest.approx(d_min, abs=1e-5)
    assert out[K.REWARD].item() == pytest.approx(-0.1 + 0.5 * d_min, abs=1e-5)


def test_same_seed_same_trajectories_and_different_seed_differs():
    def traj(seed):
        env = CrowdNavEnv(batch_size=4, obstacles=(1, 6), seed=seed)
        torch.manual_seed(123)
        td = env.rollout(30, break_when_any_done=False)
        return td["next", K.TRUE_POS]

    a, b, c = traj(3), traj(3), traj(4)
    assert torch.equal(a, b)
    assert not torch.equal(a, c)


def test_test_cases_are_pure_and_disjoint_from_training():
    a = test_case(7, 2, 5, obstacles=(1, 10))
    b = test_case(7, 2, 5, obstacles=(1, 10))
    np.testing.assert_array_equal(a.obstacle_pos, b.obstacle_pos)
    assert not np.array_equal(test_case(7, 2, 6).obstacle_pos[:1], a.obstacle_pos[:1])
    tests = {test_case(0, s, c).obstacle_pos.tobytes() for s in range(3) for c in range(50)}
    trains = {training_case(0, e).obstacle_pos.tobytes() for e in range(150)}
    assert not tests & trains


def test_obstacle_count_drawn_from_range_and_padded():
    env = CrowdNavEnv(batch_size=64, obstacles=(2, 4), n_max=6, seed=1)
    td = env.reset()
    counts = td[K.OBS_MASK].sum(-1)
    assert counts.min() >= 2 and counts.max() <= 4 and len(set(counts.tolist())) == 3
    assert td[K.OBS_POS].shape == (64, 6, 2)
    pad = ~td[K.OBS_MASK]
    assert (td[K.OBS_POS][pad] == 0).all()


def test_square_crossing_starts_and_goals_on_opposite_sides():
    for c in range(20):
        case = test_case(0, 0, c, obstacles=(5, 5), scenario="square_crossing")
        assert (np.sign(case.obstacle_pos[:, 0]) == -np.sign(case.obstacle_goal[:, 0])).all()
        assert (np.abs(case.obstacle_pos) <= 5).all()


def test_partial_reset_keeps_other_rows():
    env = CrowdNavEnv(batch_size=4, obstacles=(2, 4), seed=0)
    td = env.reset()
    for _ in range(5):
        td = env.step(td.set(K.ACTION, torch.full((4,), 5)))["next"]
    before = env.true_state()
    reset_mask = torch.tensor([[False], [True], [False], [True]])
    out = env.reset(TensorDict({"_reset": reset_mask}, batch_size=[4]))
    after = env.true_state()
    for key in ("robot_pos", "obstacle_pos", "step_count"):
        assert torch.equal(before[key][[0, 2]], after[key][[0, 2]])
    assert (out[K.STEP_COUNT][[1, 3]] == 0).all()
    assert torch.allclose(out[K.ROBOT_STATE][[1, 3], :2], torch.tensor([[0.0, -4.0], [0.0, -4.0]]))


def test_done_rows_are_frozen():
    env = CrowdNavEnv(batch_size=1, obstacles=0, n_max=1, action_mode="velocity")
    env.queue_cases([one_case([0, 3.8], [0, 4])])
    td = env.reset()
    td = env.step(td.set(K.ACTION, torch.tensor([[0.0, 1.0]])))["next"]
    assert td[K.DONE].all()
    again = env.step(td.set(K.ACTION, torch.tensor([[1.0, 0.0]])))["next"]
    assert torch.equal(again[K.ROBOT_STATE], td[K.ROBOT_STATE])
    assert again[K.REWARD].item() == 0 and again[K.DONE].all()


def test_multi_robot_views_and_robot_robot_collision():
    env = CrowdNavEnv(batch_size=1, num_robots=2, obstacles=1, action_mode="velocity")
    case = Scenario(
        np.array([[0.0, -0.4], [0.0, 0.4]]), np.array([[0.0, 4.0], [0.0, -4.0]]),
        np.array([[3.0, 3.0]]), np.array([[3.0, 3.0]]),
    )
    env.queue_cases([case])
    td = env.reset()
    assert td[K.OBS_POS].shape == (1, 2, 2, 2)
    # Robot 0 sees robot 1 first, then the obstacle; robot 1 sees robot 0 first.
    assert torch.allclose(td[K.OBS_POS][0, 0, 0], torch.tensor([0.0, 0.4]))
    assert torch.allclose(td[K.OBS_POS][0, 1, 0], torch.tensor([0.0, -0.4]))
    assert torch.allclose(td[K.OBS_POS][0, 0, 1], torch.tensor([3.0, 3.0]))
    out = env.step(td.set(K.ACTION, torch.tensor([[[0.0, 1.0], [0.0, -1.0]]])))["next"]
    assert out[K.COLLISION].all()
    assert out[K.REWARD].shape == (1, 2, 1)
    assert out[K.DONE].all()


def test_multi_robot_episode_ends_when_all_robots_finish():
    env = CrowdNavEnv(batch_size=1, num_robots=2, obstacles=0, n_max=1, action_mode="velocity")
    case = Scenario(np.array([[0.0, 3.8], [2.0, -4.0]]), np.array([[0.0, 4.0], [2.0, 4.0]]), np.zeros((0, 2)), np.zeros((0, 2)))
    env.queue_cases([case])
    td = env.reset()
    td = env.step(td.set(K.ACTION, torch.tensor([[[0.0, 1.0], [0.0, 1.0]]])))["next"]
    assert td[K.SUCCESS][0, 0] and not td[K.SUCCESS][0, 1] and not td[K.DONE].any()
    # Robot 0 is parked: its later actions are ignored.
    td = env.step(td.set(K.ACTION, torch.tensor([[[1.0, 0.0], [0.0, 1.0]]])))["next"]
    assert torch.allclose(td[K.ROBOT_STATE][0, 0, :2], torch.tensor([0.0, 4.05]))
    assert torch.allclose(td[K.ROBOT_STATE][0, 0, 2:4], torch.zeros(2))


def test_robot_visible_changes_obstacle_motion():
    def first_obstacle_path(visible):
        env = CrowdNavEnv(batch_size=1, obstacles=1, action_mode="velocity", robot_visible=visible)
        env.queue_cases([one_case([0, -4], [0, 4], [[0.0, 4.0]], [[0.0, -4.0]])])
        td = env.reset()
        for _ in range(20):
            td = env.step(td.set(K.ACTION, torch.tensor([[0.0, 1.0]])))["next"]
        return td[K.TRUE_POS][0, 0]

    assert not torch.allclose(first_obstacle_path(True), first_obstacle_path(False))


@pytest.mark.parametrize(
    "kwargs, needle",
    [
        (dict(obstacles=(5, 2)), "(5, 2)"),
        (dict(num_robots=0), "num_robots"),
        (dict(scenario="hexagon"), "'hexagon'"),
        (dict(obstacles=(1, 10), n_max=3), "n_max=3"),
        (dict(action_mode="teleport"), "'teleport'"),
        (dict(batch_size=0), "batch_size"),
    ],
)
def test_bad_constructor_args_name_the_value(kwargs, needle):
    with pytest.raises(ValueError) as err:
        CrowdNavEnv(**kwargs)
    assert needle in str(err.value)


@pytest.mark.parametrize("batch_size", [3, [3], (3,), torch.Size([3]), np.int64(3)])
@pytest.mark.parametrize("num_robots", [1, 2])
def test_batch_size_accepts_torchrl_forms(batch_size, num_robots):
    env = CrowdNavEnv(batch_size=batch_size, num_robots=num_robots, obstacles=2, seed=0)
    assert env.batch_size == torch.Size([3])
    td = env.reset()
    # the robot dim of the multi-robot env sits after the batch dim, it is not part of batch_size
    n = num_robots - 1 + 2
    assert td[K.OBS_POS].shape == ((3, n, 2) if num_robots == 1 else (3, num_robots, n, 2))


@pytest.mark.parametrize("bad", [0, [0], [], [4, 2], torch.Size([4, 2]), 2.0, [2.0], True, "4"])
def test_bad_batch_size_is_a_config_error_naming_it(bad):
    with pytest.raises(ConfigError, match="batch_size") as err:
        CrowdNavEnv(batch_size=bad)
    assert repr(bad) in str(err.value)
    if isinstance(bad, (list, torch.Size)) and len(bad) == 2:
        assert "num_robots" in str(err.value)


def test_gym_adapter_accepts_batch_size_one_list():
    from torchrl_daecrit.envs.gym_adapter import CrowdNavGymEnv

    assert CrowdNavGymEnv(batch_size=[1], obstacles=1)._env.batch_size == torch.Size([1])
    with pytest.raises(ConfigError, match="single-env"):
        CrowdNavGymEnv(batch_size=[2], obstacles=1)


@pytest.mark.parametrize("bad", [81, -1])
def test_action_out_of_range_raises_without_state_change(bad):
    env = CrowdNavEnv(batch_size=2, obstacles=(1, 3), seed=0)
    td = env.reset()
    before = env.true_state()
    with pytest.raises(ValueError, match=str(bad)):
        env.step(td.set(K.ACTION, torch.tensor([0, bad])))
    after = env.true_state()
    assert all(torch.equal(before[k], after[k]) for k in before)


def test_non_finite_velocity_action_raises():
    env = CrowdNavEnv(batch_size=1, obstacles=1, action_mode="velocity", seed=0)
    td = env.reset()
    with pytest.raises(ValueError, match="nan"):
        env.step(td.set(K.ACTION, torch.tensor([[math.nan, 0.0]])))


def test_queue_rejects_case_with_too_many_obstacles():
    env = CrowdNavEnv(batch_size=1, obstacles=(1, 3))
    with pytest.raises(ValueError, match="n_max=3"):
        env.queue_cases([test_case(0, 0, 0, obstacles=(5, 5))])


# ---------------------------------------------------------------- the lean single-env path
def test_rollout_step_outputs_do_not_alias():
    """Every step returns new tensors: a rollout's stacked observations differ step by step, and
    writing into one step's output changes neither the env nor any other step."""
    env = CrowdNavEnv(batch_size=1, obstacles=5, seed=0)
    roll = env.rollout(6, break_when_any_done=False)
    for key in (K.ROBOT_STATE, K.OBS_POS, K.TRUE_POS, K.TRUE_PREV_POS, K.STEP_COUNT, K.EPISODE_TIME):
        stacked = roll["next", key]
        assert all(not torch.equal(stacked[:, t], stacked[:, t + 1]) for t in range(5)), key
    td = env.reset()
    out = env.step(td.set(K.ACTION, torch.tensor([3])))["next"]
    state, copy = env.true_state(), out.clone()
    for value in out.values():
        value.zero_() if value.dtype != torch.bool else value.fill_(True)
    after = env.true_state()
    assert all(torch.equal(state[k], after[k]) for k in state)
    nxt = env.step(copy.clone().set(K.ACTION, torch.tensor([3])))["next"]
    assert not torch.equal(nxt[K.ROBOT_STATE], out[K.ROBOT_STATE])
    assert torch.equal(nxt[K.STEP_COUNT], torch.tensor([[2]]))
    nxt[K.OBS_POS].add_(1.0)  # TRUE_POS and OBS_POS are separate buffers
    assert not torch.equal(nxt[K.TRUE_POS], nxt[K.OBS_POS])


@pytest.mark.parametrize("observation", ["dict", "flat"])
def test_gym_adapter_matches_env_step(observation):
    """The adapter drives the simulator step directly: observations, rewards and outcomes are
    those of ``CrowdNavEnv.step`` step by step, across episode ends and resets."""
    from torchrl_daecrit.envs.gym_adapter import CrowdNavGymEnv

    gym_env = CrowdNavGymEnv(observation=observation, obstacles=(1, 5))
    env = CrowdNavEnv(batch_size=1, obstacles=(1, 5))
    rng = np.random.default_rng(0)
    obs, info = gym_env.reset(seed=7)
    env.set_seed(7)
    td = env.reset()
    episodes = 0
    for _ in range(400):
        expected = gym_env._obs({k: v.numpy() for k, v in td.items()})
        if observation == "dict":
            assert all(np.array_equal(obs[k], expected[k]) and obs[k].dtype == expected[k].dtype for k in expected)
            assert np.array_equal(obs[K.OBS_POS], td[K.OBS_POS][0].numpy())
        else:
            assert np.array_equal(obs, expected) and obs.dtype == np.float32
        assert info == gym_env._info({k: v.numpy() for k, v in td.items()})
        action = int(rng.integers(81))
        obs, reward, terminated, truncated, info = gym_env.step(action)
        out = env.step(td.set(K.ACTION, torch.tensor([action])))["next"]
        assert reward == out[K.REWARD].item()
        assert (terminated, truncated) == (out[K.TERMINATED].item(), out[K.TRUNCATED].item())
        td = out
        if terminated or truncated:
            episodes += 1
            obs, info = gym_env.reset()
            td = env.reset()
    assert episodes >= 3


def test_numpy_step_helpers_match_the_torch_functions():
    """The env's numpy step uses the arithmetic of the torch functions it stands for, bit for bit."""
    from torchrl_daecrit.envs import crowd
    from torchrl_daecrit.envs.orca import preferred_velocity
    from torchrl_daecrit.geometry import min_distance_over_step
    from torchrl_daecrit.reward import RewardConfig, step_reward

    rng = np.random.default_rng(0)
    rel_pos = rng.normal(size=(64, 3, 7, 2)) * 3
    rel_vel = rng.normal(size=(64, 3, 7, 2))
    rel_vel[0, 0, :3] = 0.0  # a zero-length sweep
    rel_pos[1, 0, 0] = 0.0
    want = min_distance_over_step(torch.from_numpy(rel_pos), torch.from_numpy(rel_vel), 0.25).numpy()
    assert np.array_equal(crowd._min_distance_over_step(rel_pos, rel_vel, 0.25), want)
    goal = rel_pos + rng.normal(size=rel_pos.shape) * rng.choice([0.01, 0.5, 3.0], size=rel_pos.shape)
    want = preferred_velocity(torch.from_numpy(rel_pos), torch.from_numpy(goal)).numpy()
    assert np.array_equal(crowd._preferred_velocity(rel_pos, goal), want)
    d_min = np.concatenate([rng.uniform(-0.3, 0.5, 4000), [math.inf, 0.0, 0.2, -0.0, 0.1999999]]).reshape(-1, 1)
    reached, collided = rng.random(d_min.shape) < 0.2, d_min < 0
    for cfg in (RewardConfig(), RewardConfig(form="crowdnav"), RewardConfig(discomfort_dist=0.3, success=2.0)):
        for dt in (0.25, 0.1):
            got = crowd._step_reward(reached, collided, d_min, dt, cfg)
            want = step_reward(torch.from_numpy(reached), torch.from_numpy(collided), torch.from_numpy(d_min), dt, cfg)
            assert got.dtype == np.float32 and np.array_equal(got, want.numpy())


def test_episode_time_is_torch_float32_arithmetic():
    """``episode_time`` = step_count * dt computed as torch computes int64 * float (in float32)."""
    env = CrowdNavEnv(batch_size=1, obstacles=0, n_max=1, dt=0.1, time_limit=60.0)
    env.queue_cases([one_case([0, -4], [0, 40])])
    td = env.reset()
    for _ in range(300):
        td = env.step(td.set(K.ACTION, torch.zeros(1, dtype=torch.long)))["next"]
        assert torch.equal(td[K.EPISODE_TIME], td[K.STEP_COUNT] * 0.1)
    assert td[K.STEP_COUNT].item() == 300
