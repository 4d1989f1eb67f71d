"""The training envs and the validation runs of a value-training recipe.

The env is the batched :class:`~torchrl_daecrit.envs.crowd.CrowdNavEnv` of the
recipe's ``env`` keys, with the frozen defense transform of its ``defense`` keys
in the loop (the DAE-X models are trained with it, Algorithm 1), composed by
the package's one env -> attack -> defense stack
(:func:`~torchrl_daecrit.evaluation.stack.make_stack`); validation runs
the evaluation protocol (docs/evaluation.md) on a fixed seeded set with the same
defense.
"""
from __future__ import annotations

import torch

from ..envs.crowd import CrowdNavEnv
from ..evaluation.config import EvalConfig
from ..evaluation.stack import make_stack, stack_transforms, team_defense_options
from ..planning.lookahead import NEXT_STATE_MODES

__all__ = ["stack_kwargs", "training_attack", "make_training_env", "check_defense", "eval_config", "validate", "robots_of",
           "lookahead_of", "make_behaviour_policy"]


def lookahead_of(cfg: dict) -> str:
    """The recipe's lookahead mode (``received``, or a PRIVILEGED mode; docs/planner.md)."""
    return cfg.get("lookahead", "received")


def make_behaviour_policy(value_net, cfg: dict, explorer=None):
    """The recipe's acting policy for ``value_net``: the lookahead in the recipe's mode, with
    ``explorer`` (an ``EpsilonGreedy``) after it; with ``shared_intent`` a
    :class:`~..planning.intent.SharedIntentPolicy` that explores inside its priority loop, so
    that the broadcast intent is the action a robot takes."""
    from ..planning.intent import acting_policy

    return acting_policy(value_net, lookahead=lookahead_of(cfg), shared_intent=cfg.get("shared_intent", False),
                         explorer=explorer)


def robots_of(cfg: dict, which: int = -1) -> int:
    """The recipe's learned robots per episode: ``env.robots``, or entry ``which`` of a curriculum list.

    Imitation uses the first entry, validation and the final evaluation the last (docs/teams.md).
    """
    r = cfg["env"].get("robots", 1)
    return r[which] if isinstance(r, list) else r


def stack_kwargs(cfg: dict, seed: int | None = None, robots: int | None = None) -> dict:
    """:func:`~torchrl_daecrit.evaluation.stack.make_stack` keywords of the recipe: its sensing, attack and defense.

    The recipe's ``sensing`` (docs/sensing.md; a list: one preset per env row) is
    seeded with ``seed`` (the training env's seed). ``robots``: the env's learned robots
    (default :func:`robots_of` the recipe), for the team's defense options.
    """
    kw: dict = {}
    sensing = cfg.get("sensing", "ideal")
    if sensing != "ideal":
        kw.update(sensing=sensing, sensing_seed=seed)
    attack = training_attack(cfg, seed)
    if attack is not None:
        kw["attack"] = attack
    d = cfg["defense"]
    if d["name"] == "none":
        return kw
    opts = {"checkpoint": d["checkpoint"]} if d["checkpoint"] else {}
    opts.update(d.get("options", {}))
    if d["name"] == "dae":
        opts["history"] = d["history"]
    k = robots_of(cfg) if robots is None else robots
    opts.update(team_defense_options(d["name"], k, cfg.get("shared_intent", False)))
    if d["name"] == "robust":  # its noise model is the row of the training sensing (a list: the widest row)
        opts["sensing"] = sensing
    return {**kw, "defense": d["name"], "defense_options": opts}


def training_attack(cfg: dict, seed: int | None = None):
    """The recipe's attack transform on the training env, or ``None`` (``attack.names: none``).

    One name: that attack; a list: an :class:`~torchrl_daecrit.attacks.mixture.AttackMixture` drawing
    one of them per episode and robot view (``attack.per: episode``) or per entry (``sample``). Each
    with Table II's parameter, on every obstacle from step ``attack.start``. The generator seed is
    derived from the env's ``seed`` (its own stream, apart from the env's and the sensing's).
    """
    from ..attacks import TABLE2_SCALES, make_attack
    from ..attacks.mixture import AttackMixture

    a = cfg.get("attack", {"names": "none"})
    names = a["names"] if isinstance(a["names"], list) else [a["names"]]
    if names == ["none"]:
        return None
    aseed = None if seed is None else (seed * 1_000_003 + 7_919) % (2**31 - 1)
    if len(names) == 1:
        return make_attack(names[0], TABLE2_SCALES.get(names[0]), start=a["start"], seed=aseed)
    return AttackMixture([make_attack(n, TABLE2_SCALES.get(n)) for n in names], per=a["per"], start_step=a["start"],
                         seed=aseed)


def check_defense(cfg: dict) -> None:
    """Build the recipe's defense once (its weight file is read and checked) without moving torch's RNG."""
    with torch.random.fork_rng(devices=[]):
        stack_transforms(**stack_kwargs(cfg))


def make_training_env(cfg: dict, batch: int, action_mode: str, seed: int, robots: int | None = None):
    """``batch`` parallel episodes of the recipe's env (seeded training stream ``seed``), defense in the loop.

    Built through the one env -> attack -> defense stack (``evaluation.stack.make_stack``).
    ``robots``: learned robots per episode (default: :func:`robots_of` the recipe, last entry). With a
    curriculum the obstacle slots are padded so that every K gives the same view rows.
    """
    e = cfg["env"]
    k = robots_of(cfg) if robots is None else robots
    kw = {"num_robots": k} if k > 1 else {}  # K robots per episode (docs/teams.md)
    if isinstance(e.get("robots"), list):  # a curriculum: the same N = K - 1 + n_max rows for every K (one replay memory)
        kw["n_max"] = e["obstacles"][1] + max(e["robots"]) - k
    if lookahead_of(cfg) in NEXT_STATE_MODES:  # a PRIVILEGED lookahead reads the simulator's next state
        kw["expose_next_state"] = True
    base = CrowdNavEnv(batch_size=batch, obstacles=tuple(e["obstacles"]), scenario=e["scenario"],
                       robot_visible=e["robot_visible"], action_mode=action_mode, seed=seed, **kw)
    return make_stack(base, **stack_kwargs(cfg, seed, k))


def eval_config(cfg: dict, cases: int, seed: int, obstacles) -> EvalConfig:
    """The evaluation protocol's config of a validation run of the recipe's planner and defense."""
    d = cfg["defense"]
    return EvalConfig(planner=cfg["net"], defense=d["name"], defense_checkpoint=d["checkpoint"],
                      dae_history=d["history"], defense_options=dict(d.get("options", {})),
                      obstacles=tuple(obstacles), sets=1, cases=cases, seed=seed,
                      scenario=cfg["env"]["scenario"], robot_visible=cfg["env"]["robot_visible"],
                      robots=robots_of(cfg), lookahead=lookahead_of(cfg), shared_intent=cfg.get("shared_intent", False))


def validate(value_net, cfg: dict, cases: int, seed: int, obstacles) -> dict:
    """Mean success / collision / timeout / nav_time of the greedy planner over ``cases`` seeded cases.

    With ``env.robots = K > 1`` the cases are K-robot teams (the rates are per robot) and
    ``team_success`` is added (cases in which every robot reached its goal).
    """
    from ..evaluation.protocol import evaluate

    res = evaluate(eval_config(cfg, cases, seed, obstacles), policy=make_behaviour_policy(value_net, cfg),
                   action_mode="discrete")
    team = ("team_success",) if robots_of(cfg) > 1 else ()
    return {m: res[m]["mean"] for m in ("success", "collision", "timeout", "nav_time", *team)}
