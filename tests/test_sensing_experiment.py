"""The sensing experiment (``daecrit reproduce sensing``) and training behind the robust tracker."""
from __future__ import annotations

from pathlib import Path

import pytest
import torch

from torchrl_daecrit import keys as K
from torchrl_daecrit.defenses.robust import RobustTracker
from torchrl_daecrit.errors import ConfigError
from torchrl_daecrit.evaluation import reproduce as R
from torchrl_daecrit.evaluation.tables import build_sensing
from torchrl_daecrit.sensing.presets import sensing_params

ROOT = Path(__file__).resolve().parents[1]
TINY = ROOT / "recipes" / "tiny.yaml"


def test_sensing_rows_cover_presets_attacks_and_methods():
    rows = R.experiment_rows("sensing", R.ReproduceOptions(out=Path("/nonexistent")))
    assert len(rows) == len(R.SENSING_PRESETS) * 2 * len(R.SENSING_METHODS) == 56
    assert all(r["config"]["obstacles"] == (1, 10) and (r["config"]["sets"], r["config"]["cases"]) == (10, 200)
               for r in rows)
    # ideal rows carry no sensing key (the paper's exact observations, the same cells as Table I's)
    assert all("sensing" not in r["config"] for r in rows if r["labels"]["sensing"] == "ideal")
    assert all(r["config"]["sensing"] == r["labels"]["sensing"] for r in rows if r["labels"]["sensing"] != "ideal")
    attacked = [r for r in rows if r["labels"]["attack"] == "Y"]
    assert len(attacked) == 28 and all(r["config"][k] == v for r in attacked for k, v in R.TABLE1_ATTACK.items())
    assert not any("attack" in r["config"] for r in rows if r["labels"]["attack"] == "N")
    lidar = {r["labels"]["method"]: r["config"] for r in rows if r["labels"]["sensing"] == "lidar" and r["labels"]["attack"] == "N"}
    noise = [c for m, c in lidar.items() if "(sensing)" in m]
    assert len(noise) == 2 and all(c["checkpoint"].endswith(R.SENSING_PLANNER) for c in noise)
    assert lidar["Crit-LSTM (sensing+attacks) + robust"]["checkpoint"].endswith(R.SENSING_ATTACKS_PLANNER)
    robust = [c for c in lidar.values() if c.get("defense") == "robust"]
    assert len(robust) == 3 and all(c["defense_checkpoint"].endswith("robust.pt") for c in robust)
    dae = [c for m, c in lidar.items() if c.get("defense") == "dae"]
    assert len(dae) == 2 and all(c["dae_history"] == "oracle" and c["defense_checkpoint"].endswith("dae.pt") for c in dae)
    assert sorted(Path(c["checkpoint"]).name for c in dae) == ["dae_crit_lstm.pt", R.DAE_SENSING_PLANNER]
    assert all("PRIVILEGED" in m for m, c in lidar.items() if c.get("defense") == "dae")
    assert "sensing" in R.EXPERIMENTS and "sensing" not in R.ALL_ORDER and R.QUICK_SIZES["sensing"] == (1, 10)


def test_sensing_experiment_refuses_a_global_sensing_preset():
    with pytest.raises(ConfigError, match="'lidar'"):
        R.experiment_rows("sensing", R.ReproduceOptions(out=Path("/nonexistent"), sensing="lidar"))


def test_sensing_table_gives_each_preset_its_position_noise():
    spec = {"labels": {"sensing": "radar", "attack": "N", "defense": "robust", "method": "Crit-LSTM + robust"}}
    s = {m: {"mean": v, "sd": None} for m, v in
         (("success", 0.9), ("collision", 0.1), ("timeout", 0.0), ("correction_error_all", 0.1))}
    t = build_sensing([(spec, s)])
    assert t.rows[0][:7] == ["radar", sensing_params("radar")["sigma_pos"], "N", "Crit-LSTM + robust", "robust", "-", 0.9]
    assert "| radar | 0.15 | N |" in t.to_markdown()


def test_plot_sensing_writes_a_png_and_rejects_bad_series(tmp_path):
    from torchrl_daecrit.viz.figures import plot_sensing

    png = plot_sensing({"clean, A": {"sigma_pos": [0.0, 0.5], "preset": ["ideal", "broadcast"], "success": [1.0, 0.5]},
                        "attack, A": {"sigma_pos": [0.05, 0.0], "preset": ["lidar", "ideal"], "success": [0.5, None]}},
                       tmp_path / "s.png", title="x")
    assert png.read_bytes()[:4] == b"\x89PNG"
    with pytest.raises(ValueError, match="series"):
        plot_sensing({}, tmp_path / "u.png")
    with pytest.raises(ValueError, match="'a'"):
        plot_sensing({"a": {"sigma_pos": [0.0], "preset": [], "success": [1.0]}}, tmp_path / "u.png")


def test_reproduce_sensing_runs_end_to_end(tmp_path, monkeypatch):
    monkeypatch.setattr(R, "SENSING_PRESETS", ("ideal", "lidar"))
    opts = R.ReproduceOptions(out=tmp_path / "out", quick=True, cases=2)
    done = R.reproduce("sensing", opts)["sensing"]
    assert Path(done["png"]).read_bytes()[:4] == b"\x89PNG" and Path(done["markdown"]).is_file()
    rows = done["table"].rows
    assert [r[0] for r in rows] == ["ideal"] * 14 + ["lidar"] * 14 and all(0.0 <= r[6] <= 1.0 for r in rows)
    md = Path(done["markdown"]).read_text()
    assert "PRIVILEGED" in md and R.SENSING_PLANNER in md
    # the shipped noise-trained planner names its training sensing and defense in the notes
    assert "trained with defense 'robust', sensing" in md


def test_training_recipe_runs_the_robust_tracker_with_the_training_sensing_row():
    from torchrl_daecrit.training.config import load_recipe
    from torchrl_daecrit.training.envs import make_training_env

    cfg = load_recipe(TINY, ["sensing=[ideal, radar]", "defense.name=robust"])
    env = make_training_env(cfg, 2, "discrete", seed=0)
    tracker = [t for t in env.transform if isinstance(t, RobustTracker)]
    assert len(tracker) == 1
    # a mixture runs the widest (most conservative) row of the fitted table: radar's
    assert tracker[0].params.sigma_pos == pytest.approx(sensing_params("radar")["sigma_pos"])
    td = env.rollout(3, break_when_any_done=False)["next"]
    radius, mask = td[K.OBS_RADIUS], td[K.OBS_MASK]
    # the tracker is in the loop: it widens every real obstacle's radius by its uncertainty
    assert (radius[mask] > 0.3 + 1e-6).all() and torch.isfinite(radius[mask]).all()
    lidar = make_training_env(load_recipe(TINY, ["sensing=lidar", "defense.name=robust"]), 1, "discrete", seed=0)
    assert [t for t in lidar.transform if isinstance(t, RobustTracker)][0].params.sigma_pos == pytest.approx(0.05)
    with pytest.raises(ConfigError, match="'kalmanx'"):
        load_recipe(TINY, ["defense.name=kalmanx"])


def test_a_run_trained_with_sensing_records_it_in_its_planner_file(tmp_path):
    from torchrl_daecrit.models.checkpoints import load_planner
    from torchrl_daecrit.training.config import load_recipe
    from torchrl_daecrit.training.value_rl import ValueTrainer

    cfg = load_recipe(TINY, ["sensing=[ideal, lidar]", "defense.name=robust", "imitation.episodes=2",
                             "rl.episodes=4", "validation.every=0", "final_eval.cases=2"])
    meta = ValueTrainer(cfg, tmp_path, quiet=True).run()
    assert meta["sensing"] == ["ideal", "lidar"]
    _, payload = load_planner(tmp_path / "planner.pt")
    assert payload["meta"]["sensing"] == ["ideal", "lidar"] and payload["config"]["defense"]["name"] == "robust"
    assert R._trained_with(str(tmp_path / "planner.pt")) == "trained with defense 'robust', sensing ['ideal', 'lidar']"
    plain = tmp_path / "plain"
    ValueTrainer(load_recipe(TINY, ["imitation.episodes=2", "rl.episodes=2", "validation.every=0", "final_eval.cases=0"]),
                 plain, quiet=True).run()
    assert "sensing" not in load_planner(plain / "planner.pt")[1]["meta"]
    assert R._trained_with(str(plain / "planner.pt")) == "trained without a defense"
