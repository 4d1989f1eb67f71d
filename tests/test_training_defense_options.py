"""Recipe key ``defense.options``: constructor options of the defense in the training loop (docs/training.md)."""
from __future__ import annotations

from pathlib import Path

import pytest

from torchrl_daecrit.defenses.robust import RobustTracker
from torchrl_daecrit.errors import ConfigError
from torchrl_daecrit.training.config import load_recipe
from torchrl_daecrit.training.envs import check_defense, eval_config, make_training_env

TINY = Path(__file__).resolve().parents[1] / "recipes" / "tiny.yaml"
ROBUST = ["defense.name=robust", "sensing=lidar"]


def _tracker(env) -> RobustTracker:
    found = [t for t in env.transform if isinstance(t, RobustTracker)]
    assert len(found) == 1
    return found[0]


def test_options_reach_the_training_tracker_and_the_validation_config():
    cfg = load_recipe(TINY, [*ROBUST, "defense.options.rollback=12", "defense.options.white_fuse=true"])
    assert cfg["defense"]["options"] == {"rollback": 12, "white_fuse": True}
    t = _tracker(make_training_env(cfg, 2, "discrete", seed=0))
    assert (t.rollback, t.white_fuse, t.reconfirm) == (12, True, 0)
    assert eval_config(cfg, 10, 0, (1, 10)).defense_options == {"rollback": 12, "white_fuse": True}


def test_no_options_is_the_default_tracker():
    cfg = load_recipe(TINY, ROBUST)
    assert cfg["defense"]["options"] == {}
    t = _tracker(make_training_env(cfg, 2, "discrete", seed=0))
    assert (t.rollback, t.white_fuse, t.reconfirm, t.mix_first_fix) == (0, False, 0, False)


@pytest.mark.parametrize("override, match", [
    ("defense.options=5", "'defense.options' must be a mapping"),
    ("defense.options.checkpoint=x.pt", "option 'checkpoint' is set by config key 'defense.checkpoint'"),
    ("defense.options.sensing=radar", "option 'sensing' is set by config key 'sensing'"),
    ("defense.options.rollback=[1, 2]", r"'defense.options.rollback'=\[1, 2\] must be a plain value"),
])
def test_malformed_options_are_one_line_config_errors(override, match):
    with pytest.raises(ConfigError, match=match):
        load_recipe(TINY, [*ROBUST, override])


@pytest.mark.parametrize("override, match", [
    ("defense.options.bogus=1", "bogus"),
    ("defense.options.rollback=-3", "rollback must be 0 .* got -3"),
])
def test_options_the_defense_refuses_are_clear_errors_before_training(override, match):
    cfg = load_recipe(TINY, [*ROBUST, override])
    with pytest.raises(ConfigError, match=match):
        check_defense(cfg)


def test_a_run_records_its_defense_options_in_its_planner_file(tmp_path):
    from torchrl_daecrit.evaluation.reproduce import _trained_with
    from torchrl_daecrit.models.checkpoints import load_planner
    from torchrl_daecrit.training.value_rl import ValueTrainer

    cfg = load_recipe(TINY, [*ROBUST, "defense.options.reconfirm=3", "imitation.episodes=2", "rl.episodes=4",
                             "validation.every=0", "final_eval.cases=2"])
    ValueTrainer(cfg, tmp_path, quiet=True).run()
    assert load_planner(tmp_path / "planner.pt")[1]["config"]["defense"]["options"] == {"reconfirm": 3}
    assert "defense 'robust' (options {'reconfirm': 3})" in _trained_with(str(tmp_path / "planner.pt"))
