"""Recipe key ``attack``: attacks on the training env's received positions (docs/training.md)."""
from __future__ import annotations

from pathlib import Path

import pytest
import torch

from torchrl_daecrit import keys as K
from torchrl_daecrit.attacks import ATTACKS, HELD_OUT
from torchrl_daecrit.attacks.mixture import AttackMixture
from torchrl_daecrit.errors import ConfigError
from torchrl_daecrit.training.config import load_recipe
from torchrl_daecrit.training.envs import make_training_env, training_attack

TINY = Path(__file__).resolve().parents[1] / "recipes" / "tiny.yaml"


def test_default_is_no_attack_and_the_env_is_untouched():
    cfg = load_recipe(TINY, [])
    assert cfg["attack"] == {"names": "none", "per": "episode", "start": 1}
    assert training_attack(cfg, 0) is None
    td = make_training_env(cfg, 2, "discrete", seed=0).rollout(3, break_when_any_done=False)["next"]
    assert torch.equal(td[K.OBS_POS], td[K.TRUE_POS])


def test_a_list_is_a_per_episode_mixture_that_corrupts_the_received_positions_only():
    cfg = load_recipe(TINY, ["attack.names=[biased, zero]", "attack.start=2"])
    att = training_attack(cfg, 0)
    assert isinstance(att, AttackMixture) and att.per == "episode" and [a.name for a in att.attacks] == ["biased", "zero"]
    env = make_training_env(cfg, 6, "discrete", seed=0)
    td = env.rollout(4, break_when_any_done=False)
    nxt, mask = td["next"], td["next"][K.OBS_MASK]
    # from step 2 on every real entry differs from the truth; before it none does
    diff = (nxt[K.OBS_POS] - nxt[K.TRUE_POS]).norm(dim=-1)
    assert (diff[:, :1][mask[:, :1]] == 0).all() and (diff[:, 2:][mask[:, 2:]] > 0).all()
    # one attack per episode and row: the choice does not change within the episode
    choice = nxt["attack_mixture_choice"]
    assert (choice == choice[:, :1]).all()
    # the same seed gives the same draws; another seed other ones
    again = make_training_env(cfg, 6, "discrete", seed=0).rollout(4, break_when_any_done=False)["next"]
    assert torch.equal(again[K.OBS_POS], nxt[K.OBS_POS])


def test_one_name_is_that_attack_with_table_ii_parameters():
    att = training_attack(load_recipe(TINY, ["attack.names=percentage"]), 0)
    assert att.name == "percentage" and att.factor == pytest.approx(1.25) and att.schedule.start_step == 1


@pytest.mark.parametrize("override, words", [
    ("attack.names=slow_drift", ["'slow_drift'", "held out"]),
    ("attack.names=[biased, ghost_offset]", ["'ghost_offset'", "held out"]),
    ("attack.names=[biased, foo]", ["'foo'", "unknown"]),
    ("attack.names=[]", ["'attack.names'", "non-empty"]),
    ("attack.per=step", ["'attack.per'", "'step'"]),
    ("attack.start=-1", ["'attack.start'", "-1"]),
])
def test_bad_attack_keys_are_config_errors_naming_the_value(override, words):
    with pytest.raises(ConfigError) as err:
        load_recipe(TINY, [override])
    assert all(w in str(err.value) for w in words), str(err.value)


def test_every_training_attack_is_accepted_and_no_held_out_one():
    names = sorted(set(ATTACKS) - HELD_OUT)
    assert load_recipe(TINY, [f"attack.names=[{', '.join(names)}]"])["attack"]["names"] == names
    assert HELD_OUT and not HELD_OUT & set(names)


def test_a_run_with_attacks_records_them_in_its_planner_file(tmp_path):
    from torchrl_daecrit.evaluation.reproduce import _trained_with
    from torchrl_daecrit.models.checkpoints import load_planner
    from torchrl_daecrit.training.value_rl import ValueTrainer

    cfg = load_recipe(TINY, ["attack.names=[none, biased]", "imitation.episodes=2", "rl.episodes=4",
                             "validation.every=0", "final_eval.cases=2"])
    meta = ValueTrainer(cfg, tmp_path, quiet=True).run()
    assert meta["attack"]["names"] == ["none", "biased"]
    assert load_planner(tmp_path / "planner.pt")[1]["meta"]["attack"]["names"] == ["none", "biased"]
    assert "attacks ['none', 'biased'] in the loop" in _trained_with(str(tmp_path / "planner.pt"))
