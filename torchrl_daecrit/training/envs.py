"""The training envs and the validation runs of a value-training recipe.

The env is the batched :class:`~torchrl_daecrit.envs.crowd.CrowdNavEnv` of the
recipe's ``env`` keys, with the frozen defense transform of its ``defense`` keys
in the loop (the DAE-X models are trained with it, Algorithm 1); validation runs
the evaluation protocol (docs/evaluation.md) on a fixed seeded set with the same
defense.
"""
from __future__ import annotations

import torch
from torchrl.envs import Compose, TransformedEnv

from ..envs.crowd import CrowdNavEnv
from ..evaluation.config import EvalConfig

__all__ = ["defense_transforms", "make_training_env", "check_defense", "eval_config", "validate"]


def defense_transforms(cfg: dict) -> list:
    """The recipe's defense as a list of transforms (empty for ``defense.name: none``)."""
    d = cfg["defense"]
    if d["name"] == "none":
        return []
    from ..defenses.registry import make_defense

    kw = {"checkpoint": d["checkpoint"]} if d["checkpoint"] else {}
    if d["name"] == "dae":
        kw["history"] = d["history"]
    return [make_defense(d["name"], **kw)]


def check_defense(cfg: dict) -> None:
    """Build the recipe's defense once (its weight file is read and checked) without moving torch's RNG."""
    with torch.random.fork_rng(devices=[]):
        defense_transforms(cfg)


def make_training_env(cfg: dict, batch: int, action_mode: str, seed: int):
    """``batch`` parallel episodes of the recipe's env (seeded training stream ``seed``), defense in the loop."""
    e = cfg["env"]
    base = CrowdNavEnv(batch_size=batch, obstacles=tuple(e["obstacles"]), scenario=e["scenario"],
                       robot_visible=e["robot_visible"], action_mode=action_mode, seed=seed)
    ts = defense_transforms(cfg)
    return TransformedEnv(base, Compose(*ts)) if ts else base


def eval_config(cfg: dict, cases: int, seed: int, obstacles) -> EvalConfig:
    """The evaluation protocol's config of a validation run of the recipe's planner and defense."""
    d = cfg["defense"]
    return EvalConfig(planner=cfg["net"], defense=d["name"], defense_checkpoint=d["checkpoint"],
                      dae_history=d["history"], obstacles=tuple(obstacles), sets=1, cases=cases, seed=seed,
                      scenario=cfg["env"]["scenario"], robot_visible=cfg["env"]["robot_visible"])


def validate(value_net, cfg: dict, cases: int, seed: int, obstacles) -> dict:
    """Mean success / collision / timeout / nav_time of the greedy planner over ``cases`` seeded cases."""
    from ..evaluation.protocol import evaluate
    from ..planning.lookahead import LookaheadPolicy

    res = evaluate(eval_config(cfg, cases, seed, obstacles), policy=LookaheadPolicy(value_net), action_mode="discrete")
    return {m: res[m]["mean"] for m in ("success", "collision", "timeout", "nav_time")}
