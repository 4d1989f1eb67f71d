"""Gymnasium adapter, trajectory rendering and the first `daecrit evaluate` / `render` / `demo`."""
from __future__ import annotations

import json

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import torchrl_daecrit  # noqa: F401  (registers torchrl_daecrit/CrowdNav-v0)
from torchrl_daecrit.cli import main
from torchrl_daecrit.evaluation import EvalConfig, evaluate


@pytest.mark.parametrize("observation", ["dict", "flat"])
def test_gymnasium_env_passes_checker(observation):
    env = gymnasium.make("torchrl_daecrit/CrowdNav-v0", observation=observation, obstacles=(1, 5))
    check_env(env.unwrapped, skip_render_check=True)
    obs, info = env.reset(seed=3)
    assert env.action_space.n == 81
    obs2, _ = env.reset(seed=3)
    if observation == "dict":
        np.testing.assert_array_equal(obs["obstacle_pos"], obs2["obstacle_pos"])
        assert "true_obstacle_pos" not in obs
    else:
        np.testing.assert_array_equal(obs, obs2)
    _, r, term, trunc, info = env.step(0)
    assert set(info) >= {"success", "collision", "timeout", "d_min", "episode_time"}


def test_gymnasium_rejects_bad_action():
    env = gymnasium.make("torchrl_daecrit/CrowdNav-v0").unwrapped
    env.reset(seed=0)
    with pytest.raises(ValueError, match="81"):
        env.step(81)


def test_evaluate_json_schema_and_per_case(tmp_path):
    out = tmp_path / "e.json"
    rc = main(["evaluate", "--planner", "orca", "--obstacles", "5-5", "--sets", "2", "--cases", "20",
               "--seed", "1", "--per-case", "--json", str(out), "--quiet"])
    assert rc == 0
    res = json.loads(out.read_text())
    for key in ("success", "collision", "timeout", "nav_time", "dec_time", "correction_error", "attack_strength"):
        assert set(res[key]) == {"mean", "sd", "per_set"} and len(res[key]["per_set"]) == 2
    assert res["success"]["mean"] + res["collision"]["mean"] + res["timeout"]["mean"] == pytest.approx(1.0)
    assert len(res["outcomes"]) == 40 and set(res["outcomes"]) <= {"success", "collision", "timeout"}
    assert res["config"]["obstacles"] == [5, 5] and res["version"]


def test_evaluate_is_deterministic():
    cfg = EvalConfig(planner="orca", obstacles=(1, 8), sets=2, cases=15, seed=4, per_case=True)
    a, b = evaluate(cfg), evaluate(cfg)
    for res in (a, b):
        res.pop("dec_time")
        res.pop("wall_time_s")
    assert a == b


def test_orca_with_10_obstacles_matches_crowdnav_rate():
    """CrowdNav: 0.210 success for the ORCA robot with 10 invisible-robot obstacles."""
    res = evaluate(EvalConfig(planner="orca", obstacles=(10, 10), sets=1, cases=300, seed=0))
    assert abs(res["success"]["mean"] - 0.21) <= 0.05


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["evaluate", "--planner", "nope"], "'nope'"),
        (["evaluate", "--obstacles", "5-2"], "5-2"),
        (["evaluate", "--obstacles", "1-99"], "1-99"),
        (["evaluate", "--scenario", "maze"], "'maze'"),
        (["evaluate", "--robots", "0"], "robots=0"),
        (["evaluate", "--attack-start", "5", "--attack-end", "2"], "attack_end=2"),
    ],
)
def test_cli_user_errors_exit_2_with_message(argv, needle, capsys):
    assert main(argv + ["--quiet"]) == 2
    err = capsys.readouterr().err
    assert needle in err and "Traceback" not in err


def test_render_writes_png(tmp_path):
    out = tmp_path / "traj.png"
    assert main(["render", "--planner", "orca", "--obstacles", "4-4", "--case", "2", "--out", str(out), "--quiet"]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_render_frames_writes_a_strip_of_a_team_episode(tmp_path, capsys):
    import matplotlib.image as mpimg

    argv = ["render", "--planner", "orca", "--robots", "3", "--obstacles", "2-2", "--quiet"]
    widths = {}
    for frames in (2, 4):
        out = tmp_path / f"strip{frames}.png"
        assert main([*argv, "--frames", str(frames), "--out", str(out)]) == 0
        assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        widths[frames] = mpimg.imread(out).shape[1]
    assert widths[4] > 1.8 * widths[2]  # the snapshots side by side
    assert main([*argv, "--frames", "13", "--out", str(tmp_path / "x.png")]) == 2
    assert "--frames 13" in capsys.readouterr().err


def test_trajectory_upto_cuts_the_episode_and_keeps_the_outcome_at_its_end():
    import numpy as np

    from torchrl_daecrit.viz.trajectory import Trajectory

    tr = Trajectory(np.zeros((11, 2, 2)), np.zeros((11, 3, 2)), np.zeros((2, 2)), np.zeros((3, 2)),
                    ["success", "collision"], sent=np.zeros((11, 3, 2)))
    assert tr.steps == 10 and tr.upto(4).robots.shape[0] == 5 and tr.upto(4).sent.shape[0] == 5
    assert tr.upto(4).outcome == [] and tr.upto(10).outcome == ["success", "collision"]
    with pytest.raises(ValueError, match="t=11"):
        tr.upto(11)


def test_demo_uses_shipped_weights_and_writes_table_and_figures(tmp_path, capsys):
    from torchrl_daecrit.evaluation.planners import shipped_planner

    for planner, defense in (("crit_lstm", "none"), ("crit_lstm", "dae")):
        if not shipped_planner(planner, defense).is_file():
            pytest.skip(f"shipped weights {shipped_planner(planner, defense)} not present")
    assert main(["demo", "--out", str(tmp_path), "--sets", "1", "--cases", "6"]) == 0
    out = capsys.readouterr().out
    assert "DAE-Crit-LSTM" in out and "Crit-LSTM" in out
    pngs = list(tmp_path.rglob("*.png"))
    assert any("fig6" in p.name for p in pngs) and any("fig7" in p.name for p in pngs)
    assert (tmp_path / "team_episode.png").is_file() and "team episode" in out  # 4 robots, the team planner
    assert all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in pngs)
    assert list(tmp_path.rglob("table1*.md")) and list(tmp_path.rglob("table1*.csv"))
