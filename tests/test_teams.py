"""Teams of learned robots (the paper's Algorithm 2; docs/teams.md)."""
from __future__ import annotations

import json

import numpy as np
import torch

from torchrl_daecrit import keys as K
from torchrl_daecrit.envs.crowd import CrowdNavEnv
from torchrl_daecrit.envs.scenarios import Scenario


def _two_robot_env():
    env = CrowdNavEnv(batch_size=1, num_robots=2, obstacles=0, n_max=1, action_mode="velocity")
    case = Scenario(np.array([[0.0, 3.8], [2.0, -4.0]]), np.array([[0.0, 4.0], [2.0, 4.0]]), np.zeros((0, 2)), np.zeros((0, 2)))
    env.queue_cases([case])
    return env


def test_finished_robot_reports_its_last_move_then_parks_with_v_zero():
    env = _two_robot_env()
    td = env.reset()
    p0 = td[K.ROBOT_STATE][0, 0, :2].clone()
    td = env.step(td.set(K.ACTION, torch.tensor([[[0.0, 1.0], [0.0, 1.0]]])))["next"]
    assert td[K.SUCCESS][0, 0] and not td[K.DONE].any()
    # terminal step: the robot moved with (0, 1) and reports it, so p_t = p_{t-1} + dt v_t
    p1, v1 = td[K.ROBOT_STATE][0, 0, :2].clone(), td[K.ROBOT_STATE][0, 0, 2:4].clone()
    torch.testing.assert_close(v1, torch.tensor([0.0, 1.0]))
    torch.testing.assert_close(p1, p0 + env.dt * v1)
    # robot 1 sees robot 0 (its row 0) with the same, consistent state
    torch.testing.assert_close(td[K.TRUE_VEL][0, 1, 0], v1)
    # next step: parked where it is with v = 0, and its previous state is the terminal one
    td = env.step(td.set(K.ACTION, torch.tensor([[[1.0, 0.0], [0.0, 1.0]]])))["next"]
    torch.testing.assert_close(td[K.ROBOT_STATE][0, 0, :2], p1)
    torch.testing.assert_close(td[K.ROBOT_STATE][0, 0, 2:4], torch.zeros(2))
    torch.testing.assert_close(td[K.TRUE_PREV_POS][0, 1, 0], p1)
    torch.testing.assert_close(td[K.TRUE_PREV_VEL][0, 1, 0], v1)
    torch.testing.assert_close(td[K.TRUE_POS][0, 1, 0], td[K.TRUE_PREV_POS][0, 1, 0] + env.dt * td[K.TRUE_VEL][0, 1, 0])
    # and it stays there
    td = env.step(td.set(K.ACTION, torch.tensor([[[1.0, 0.0], [0.0, 1.0]]])))["next"]
    torch.testing.assert_close(td[K.TRUE_PREV_POS][0, 1, 0], p1)
    torch.testing.assert_close(td[K.TRUE_PREV_VEL][0, 1, 0], torch.zeros(2))
    torch.testing.assert_close(td[K.TRUE_POS][0, 1, 0], p1)


def test_single_robot_terminal_step_reports_the_applied_velocity_and_the_row_stays_frozen():
    env = CrowdNavEnv(batch_size=1, obstacles=0, n_max=1, action_mode="velocity")
    env.queue_cases([Scenario(np.array([[0.0, 3.8]]), np.array([[0.0, 4.0]]), np.zeros((0, 2)), np.zeros((0, 2)))])
    td = env.reset()
    td = env.step(td.set(K.ACTION, torch.tensor([[0.0, 1.0]])))["next"]
    assert td[K.DONE].all() and td[K.SUCCESS].all()
    torch.testing.assert_close(td[K.ROBOT_STATE][0, 2:4], torch.tensor([0.0, 1.0]))
    again = env.step(td.clone().set(K.ACTION, torch.tensor([[1.0, 0.0]])))["next"]
    torch.testing.assert_close(again[K.ROBOT_STATE], td[K.ROBOT_STATE])


# --------------------------------------------------------------- team training
from pathlib import Path  # noqa: E402

import pytest  # noqa: E402

from torchrl_daecrit.errors import ConfigError  # noqa: E402
from torchrl_daecrit.training.config import load_recipe  # noqa: E402
from torchrl_daecrit.training.imitation import REPLAY_KEYS, robot_trajectories  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
TINY = ROOT / "recipes" / "tiny.yaml"
TEAM = ["env.robots=3", "env.obstacles=[0,2]", "validation.obstacles=[0,2]"]


def _first_finish(ep, k):
    nxt = ep.get("next")
    flags = (nxt[K.SUCCESS] | nxt[K.COLLISION] | nxt[K.TIMEOUT]).reshape(ep.shape[0], -1)[:, k]
    return int(torch.nonzero(flags).flatten()[0]) + 1


def test_robot_trajectories_split_an_episode_into_k_trajectories():
    env = _two_robot_env()
    td = env.reset()
    steps = []
    for _ in range(3):
        td.set(K.ACTION, torch.tensor([[[0.0, 1.0], [0.0, 1.0]]]))
        out = env.step(td)
        obs = (K.ROBOT_STATE, K.OBS_POS, K.OBS_VEL, K.OBS_RADIUS, K.OBS_MASK)
        nxt = (*obs, K.REWARD, K.SUCCESS, K.COLLISION, K.TIMEOUT)
        steps.append(out.select(*obs, *(("next", k) for k in nxt)).clone())
        td = out["next"].select(*obs).clone()
    ep = torch.cat(steps, 0)  # [3] steps of one row; robot 0 finishes on step 0, robot 1 runs on
    (tr0, o0), (tr1, o1) = robot_trajectories(ep, 2)
    assert o0 == "success" and tr0.shape == (1,) and tr1.shape == (3,)  # a finished robot stops contributing
    assert set(tr0.keys(True, True)) == set(REPLAY_KEYS)
    torch.testing.assert_close(tr1[K.ROBOT_STATE], ep[K.ROBOT_STATE][:, 1])
    torch.testing.assert_close(tr1[K.OBS_POS], ep[K.OBS_POS][:, 1])
    torch.testing.assert_close(tr0["next", K.REWARD], ep["next", K.REWARD][:1, 0])
    assert tr0["next", K.TERMINATED].tolist() == [[True]]  # its own outcome, not the episode's
    assert not tr1["next", K.TERMINATED].any()  # robot 1 has not finished within these steps


def test_team_recipe_key_is_validated():
    assert load_recipe(TINY, TEAM)["env"]["robots"] == 3
    assert load_recipe(TINY)["env"]["robots"] == 1
    with pytest.raises(ConfigError, match="env.robots"):
        load_recipe(TINY, ["env.robots=0"])
    with pytest.raises(ConfigError, match="'env.robots'=12"):  # 11 other robots + 10 obstacles > 20
        load_recipe(TINY, ["env.robots=12", "env.obstacles=[1,10]"])


def test_tiny_team_recipe_runs_end_to_end_with_k_trajectories_per_episode(tmp_path, monkeypatch):
    from torchrl_daecrit.training import rl_loop
    from torchrl_daecrit.training.value_rl import ValueTrainer

    cfg = load_recipe(TINY, TEAM + ["rl.store_timeouts=true"])
    trainer = ValueTrainer(cfg, tmp_path / "run", quiet=True)
    seen, extended = [], []
    split = rl_loop.split_episodes
    monkeypatch.setattr(rl_loop, "split_episodes", lambda b: seen.extend(e.clone() for e in split(b)) or split(b))
    orig = trainer.learner.extend
    monkeypatch.setattr(trainer.learner, "extend", lambda td: extended.append(td.shape[0]) or orig(td))
    meta = trainer.run()
    assert meta["il_counts"] and sum(meta["il_counts"].values()) == 3 * 8  # every robot's ORCA demonstration
    assert meta["episodes"] >= 16 and meta["updates"] > 0
    # every robot's transitions up to its own terminal step reach the buffer: K per step while all run
    expected = sum(_first_finish(ep, k) for ep in seen for k in range(3))
    assert sum(extended) == expected and expected > sum(ep.shape[0] for ep in seen)
    assert 0.0 <= meta["final_eval"]["team_success"] <= meta["final_eval"]["success"] <= 1.0
    assert "team_success" in meta["validation"][0]


# --------------------------------------------------------------- team evaluation
from torchrl_daecrit.evaluation import reproduce as R  # noqa: E402
from torchrl_daecrit.evaluation.tables import build_teams  # noqa: E402


def test_teams_experiment_rows_cover_k_attack_and_defenses():
    rows = R.experiment_rows("teams", R.ReproduceOptions(out=Path("/nonexistent")))
    assert len(rows) == len(R.TEAM_ROBOTS) * 2 * (len(R.TEAM_DEFENSES) + len(R.TEAM_TRAINED) + len(R.TEAM_INTENT)) == 90
    assert sorted({r["config"]["robots"] for r in rows}) == [1, 2, 3, 4, 6]
    assert all(r["config"]["obstacles"] == (0, 5) and (r["config"]["sets"], r["config"]["cases"]) == (1, 200) for r in rows)
    attacked = [r for r in rows if r["labels"]["attack"] == "Y"]
    assert len(attacked) == 45 and all(r["config"][k] == v for r in attacked for k, v in R.TABLE1_ATTACK.items())
    assert not any("attack" in r["config"] for r in rows if r["labels"]["attack"] == "N")
    k4 = [r for r in rows if r["labels"]["robots"] == 4 and r["labels"]["attack"] == "Y"]
    by = {r["labels"]["defense"]: r["config"] for r in k4 if "(" not in r["labels"]["method"]}  # trained alone
    intent = {r["labels"]["defense"]: r["config"] for r in k4 if "intent" in r["labels"]["method"]}
    assert sorted(intent) == sorted(by) and all(c["shared_intent"] is True for c in intent.values())
    assert intent["dae"]["checkpoint"].endswith("dae_crit_lstm.pt") and intent["dae"]["defense"] == "dae"
    assert intent["none"]["checkpoint"].endswith("crit_lstm_team.pt") and "defense" not in intent["none"]
    assert not any("shared_intent" in r["config"] for r in rows if "intent" not in r["labels"]["method"])
    team = {r["labels"]["defense"]: r["config"] for r in k4 if "(team)" in r["labels"]["method"]}
    # the team-trained planner behind each of the three defenses
    assert sorted(team) == sorted(by) and all(c["checkpoint"].endswith("crit_lstm_team.pt") for c in team.values())
    assert "defense" not in team["none"] and team["dae"]["defense"] == "dae" and team["deployable"]["defense"] == "deployable"
    assert "defense" not in by["none"] and by["none"]["checkpoint"].endswith("crit_lstm.pt")
    assert by["dae"]["defense"] == "dae" and by["dae"]["dae_history"] == "oracle" and by["dae"]["checkpoint"].endswith("dae_crit_lstm.pt")
    assert by["deployable"]["defense"] == "deployable" and by["deployable"]["defense_checkpoint"].endswith("deployable.pt")
    assert R.QUICK_SIZES["teams"] == (1, 3) and "teams" in R.EXPERIMENTS and "teams" not in R.ALL_ORDER
    noisy = R.experiment_rows("teams", R.ReproduceOptions(out=Path("/nonexistent"), sensing="lidar"))
    assert len(noisy) == 90 and all(r["config"]["sensing"] == "lidar" for r in noisy)  # a preset on every row
    assert not any("sensing" in r["config"] for r in rows)


def _summary(team, success, per_robot):
    return {"team_success": {"mean": team, "sd": None}, "success": {"mean": success, "sd": None},
            "collision": {"mean": 1 - success, "sd": None}, "timeout": {"mean": 0.0, "sd": None},
            "per_robot": {"success": {"mean": per_robot}}}


def test_teams_table_lists_team_and_per_robot_success():
    spec = {"labels": {"robots": 2, "attack": "Y", "defense": "dae", "method": "DAE-Crit-LSTM", "dae_history": "oracle"}}
    t = build_teams([(spec, _summary(0.5, 0.75, [1.0, 0.5]))])
    assert t.rows[0][:6] == [2, "Y", "dae", "DAE-Crit-LSTM", "oracle (PRIVILEGED)", 0.5] and t.rows[0][-1] == "1.000 / 0.500"
    assert "| 2 | Y | dae |" in t.to_markdown()


def test_plot_teams_writes_a_png_and_rejects_bad_series(tmp_path):
    from torchrl_daecrit.viz.figures import plot_teams

    png = plot_teams({"clean, Crit-LSTM": {"robots": [1, 2], "team_success": [1.0, 0.5], "success": [1.0, 0.75]}},
                     tmp_path / "t.png", title="x")
    assert png.read_bytes()[:4] == b"\x89PNG"
    with pytest.raises(ValueError, match="series"):
        plot_teams({}, tmp_path / "u.png")
    with pytest.raises(ValueError, match="'a'"):
        plot_teams({"a": {"robots": [1, 2], "team_success": [1.0], "success": [1.0, 1.0]}}, tmp_path / "u.png")


def test_reproduce_teams_runs_end_to_end(tmp_path, monkeypatch):
    monkeypatch.setattr(R, "TEAM_ROBOTS", (1, 2))
    opts = R.ReproduceOptions(out=tmp_path / "out", quick=True, cases=2)
    done = R.reproduce("teams", opts)["teams"]
    assert Path(done["png"]).read_bytes()[:4] == b"\x89PNG" and Path(done["markdown"]).is_file()
    rows = done["table"].rows
    assert [r[0] for r in rows] == [1] * 18 + [2] * 18
    for r in rows:
        assert 0.0 <= r[5] <= r[7] <= 1.0  # team success <= per-robot success
        assert len(r[-1].split(" / ")) == r[0]
    k1 = {(r[1], r[2]): r for r in rows if r[0] == 1}
    assert all(r[5] == r[7] for r in k1.values())  # one robot: the team is the robot


def test_robots_curriculum_runs_equal_shares_of_episodes_with_each_k(tmp_path, monkeypatch):
    from torchrl_daecrit.training import envs as E
    from torchrl_daecrit.training import rl_loop
    from torchrl_daecrit.training.value_rl import ValueTrainer

    cfg = load_recipe(TINY, ["env.robots=[1, 2]", "env.obstacles=[0,2]", "validation.obstacles=[0,2]",
                             "imitation.episodes=4", "rl.episodes=16", "validation.every=0", "final_eval.cases=2"])
    assert cfg["env"]["robots"] == [1, 2] and E.robots_of(cfg, 0) == 1 and E.robots_of(cfg) == 2
    built, seen = [], []
    make = E.make_training_env

    def spy(cfg_, batch, mode, seed, robots=None):
        env = make(cfg_, batch, mode, seed, robots=robots)
        built.append((mode, getattr(env, "base_env", env).K))
        return env

    monkeypatch.setattr(E, "make_training_env", spy)
    monkeypatch.setattr(rl_loop, "make_training_env", spy)
    split = rl_loop.split_episodes
    monkeypatch.setattr(rl_loop, "split_episodes", lambda b: seen.append(b[K.ROBOT_STATE].ndim) or split(b))
    meta = ValueTrainer(cfg, tmp_path / "run", quiet=True).run()
    assert built == [("velocity", 1), ("discrete", 1), ("discrete", 2)]  # imitation: the first K
    assert seen == [2, 2, 3, 3]  # 2 batches of 4 episodes with K = 1 ([T, 9]), then 2 with K = 2 ([T, 2, 9])
    assert meta["episodes"] == 16 and "team_success" in meta["final_eval"]  # evaluated with the last K
    with pytest.raises(ConfigError, match="env.robots"):
        load_recipe(TINY, ["env.robots=[]"])
    with pytest.raises(ConfigError, match="env.robots"):
        load_recipe(TINY, ["env.robots=[2, 0]"])


# --------------------------------------------------------------- defense-fit data with learned robots
def test_fit_data_with_learned_robots_holds_the_other_robots_motion(tmp_path):
    from torchrl_daecrit.errors import ConfigError
    from torchrl_daecrit.training.config import load_config
    from torchrl_daecrit.training.fit_stage import run_fit
    from torchrl_daecrit.training.orca_data import collect_orca_data

    team = str(ROOT / "checkpoints" / "crit_lstm_team.pt")
    # robots only: every sample is another robot's (p_{t-1}, v_{t-1}, p_t), p_t = p_{t-1} + dt v_t
    data = collect_orca_data(60, seed=0, obstacles=(0, 0), robots=2, robot_planner=team, batch_size=2, chunk_steps=10)
    assert len(data) >= 60 and data.trajectories == []
    step = data.p - data.p_prev
    assert float(step.norm(dim=-1).max()) > 0.05  # the robots move
    # a learned robot changes its velocity between steps: the history's v_{t-1} misses some of p_t
    assert float((step - 0.25 * data.v_prev).norm(dim=-1).max()) > 0.01
    with pytest.raises(ConfigError, match="robot_planner"):
        collect_orca_data(10, obstacles=(1, 2), robots=2)
    with pytest.raises(ConfigError, match=r"obstacles=\(0, 0\)"):
        collect_orca_data(10, obstacles=(0, 0))
    base = ROOT / "recipes" / "dae_team.yaml"
    with pytest.raises(ConfigError, match="'robot_planner'"):
        load_config(base, ["model=pid_piper"])
    with pytest.raises(ConfigError, match="'robots'=2 needs 'robot_planner'"):
        load_config(base, ["robots=2", "robot_planner=null"])
    recipe = load_config(base, ["samples=120", "val_samples=60", "seeds=1", "updates=3", f"out={tmp_path / 'd.pt'}",
                                f"robot_planner={team}"])
    assert run_fit(recipe, quiet=True) == 0
    side = json.loads((tmp_path / "d.json").read_text())
    assert side["data"]["obstacles"] == [1, 5] and "4 learned robot(s)" in side["data"]["robot"]
