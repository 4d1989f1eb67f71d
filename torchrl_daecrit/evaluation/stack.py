"""The one env -> attack -> defense stack (paper Sec. III threat model, Sec. V defenses).

Every place that runs a robot behind attacked observations builds its env here:
the evaluation protocol (:func:`~.protocol.make_eval_env`), the training envs
(a DAE or another defense in the loop, no attack or a training mixture),
``daecrit sweep`` specs and the test-only fuzz stack. The stack is::

    TransformedEnv(base_env, Compose(*sensing, *first, *attacks, *before_defense, defense))

built in that order: the sensing transforms (:func:`torchrl_daecrit.sensing.make_sensing`;
none for ``ideal``, the default), the caller's ``first`` transforms, then each attack
(:func:`torchrl_daecrit.attacks.registry.make_attack`), then the caller's
``before_defense`` transforms, then the defense
(:func:`torchrl_daecrit.defenses.registry.make_defense`). With nothing to add
the bare ``base_env`` is returned (no empty ``Compose``), so results are the
same as for an env built by hand.

Attack seeds: test set ``s`` of seed ``seed`` attacks with generator seed
:func:`attack_seed` ``(seed, s)``, the only copy of that formula; its sensing
transforms draw from their own generators seeded from :func:`sensing_seed`
``(seed, s)`` (a distinct stream: the attack's draws do not change).

>>> from torchrl_daecrit.envs.crowd import CrowdNavEnv
>>> env = make_stack(CrowdNavEnv(batch_size=2), attack="biased", attack_options={"scale": 2.0},
...                  seed=attack_seed(0, 0))
>>> type(env.transform[0]).__name__
'Biased'
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from torchrl.envs import Compose, EnvBase, TransformedEnv
from torchrl.envs.transforms import Transform

from ..errors import ConfigError

__all__ = ["attack_seed", "sensing_seed", "attack_names", "build_attack", "build_defense", "stack_transforms", "make_stack",
           "eval_stack_kwargs", "team_defense_options"]

def attack_seed(seed: int, set_index: int) -> int:
    """Generator seed of the attack on test set ``set_index`` of test seed ``seed``.

    ``(seed * 1_000_003 + set_index * 7_919 + 17) mod 2**31``: distinct per
    (seed, set) and disjoint from the case seeds (Sec. VII-B protocol).
    """
    return (seed * 1_000_003 + set_index * 7_919 + 17) % (2**31)


def sensing_seed(seed: int, set_index: int) -> int:
    """Generator seed of the sensing transforms on test set ``set_index`` of test seed ``seed``.

    ``(seed * 1_000_003 + set_index * 7_919 + 104_729) mod 2**31``; the sensing
    transforms own their generators, so the attack's stream is untouched.
    """
    return (seed * 1_000_003 + set_index * 7_919 + 104_729) % (2**31)


def team_defense_options(defense: str, robots: int, shared_intent: bool) -> dict:
    """The defense options a team of ``robots`` adds: with shared intent the DAE reads the K - 1
    teammates' announced velocity (``DAEDefense(announced_rows=K - 1)``, docs/teams.md); else none.

    :class:`~.config.EvalConfig` (into its ``defense_options``) and the training envs both take it
    from here; an explicit ``announced_rows`` option wins.
    """
    return {"announced_rows": robots - 1} if defense == "dae" and shared_intent and robots > 1 else {}


def attack_names() -> tuple[str, ...]:
    """Every attack name :func:`build_attack` accepts (``attacks.registry.ATTACKS``, held-out ones included)."""
    from ..attacks.registry import ATTACKS

    return tuple(ATTACKS)


def _constructor_error(err: TypeError, what: str) -> TypeError | ConfigError:
    msg = str(err)
    if "unexpected keyword argument" in msg or "got multiple values" in msg:
        return ConfigError(f"{what} does not take that option ({msg})")
    return err


def build_attack(name: str, options: Mapping[str, Any] | None = None, seed: int | None = None) -> Transform:
    """One attack transform from its registry name.

    ``options`` are :func:`~torchrl_daecrit.attacks.registry.make_attack`'s
    keywords: ``scale``, ``targets``, ``start``, ``end``, ``probability`` and any
    constructor option (``copy_velocity``, ``rate``, ...). Raises ConfigError for
    an unknown name or an option the attack does not take.
    """
    from ..attacks.registry import ATTACKS, make_attack

    opts = dict(options or {})
    if "seed" in opts:
        raise ConfigError(f"attack option 'seed'={opts['seed']!r} is not an option; the stack sets the attack seed")
    if name not in ATTACKS:
        raise ConfigError(f"unknown attack {name!r}; valid: {', '.join(attack_names())}")
    try:
        return make_attack(name, seed=seed, **opts)
    except TypeError as err:
        raise _constructor_error(err, f"attack {name!r}") from None


def build_defense(name: str, options: Mapping[str, Any] | None = None) -> Transform:
    """One defense transform from its registry name; ``options`` go to :func:`~torchrl_daecrit.defenses.registry.make_defense`.

    ``checkpoint`` in ``options`` picks the weights (absent: the shipped ones).
    """
    from ..defenses.registry import DEFENSE_NAMES, make_defense

    if name not in DEFENSE_NAMES:
        raise ConfigError(f"unknown defense {name!r}; valid: {', '.join(DEFENSE_NAMES)}")
    try:
        return make_defense(name, **dict(options or {}))
    except TypeError as err:
        raise _constructor_error(err, f"defense {name!r}") from None


def _attack_list(attack) -> list:
    if attack is None:
        return []
    if isinstance(attack, (str, Transform, Mapping)):
        return [attack]
    if isinstance(attack, Sequence):
        return list(attack)
    raise ConfigError(f"attack={attack!r} must be a name, a transform, a mapping {{name, ...options}} or a list of them")


def stack_transforms(
    *,
    attack: str | Transform | Mapping | Sequence | None = None,
    attack_options: Mapping[str, Any] | None = None,
    seed: int | None = None,
    defense: str | Transform | None = None,
    defense_options: Mapping[str, Any] | None = None,
    first: Sequence[Transform] = (),
    before_defense: Sequence[Transform] = (),
    keep_none: bool = False,
    sensing: str | Mapping | Sequence | None = None,
    sensing_seed: int | None = None,
) -> list[Transform]:
    """The transforms of the stack, in order: sensing, ``first``, attacks, ``before_defense``, defense.

    Args:
        attack: ``None`` / ``"none"`` (no attack), a registry name, a ready
            transform, a mapping ``{"name": ..., **options}`` (its options update
            ``attack_options``), or a list of those (a training mixture), applied in order.
        attack_options: :func:`build_attack` options of every named attack.
        seed: the attack generator seed (:func:`attack_seed` in evaluation).
        defense: ``None`` / ``"none"``, a registry name or a ready transform.
        defense_options: :func:`build_defense` options (``checkpoint``, ``history``, ``Q``, ...).
        first: transforms placed before the attacks (e.g. test probes).
        before_defense: transforms placed between the attacks and the defense.
        keep_none: build ``"none"`` as the ``NoAttack`` / ``NoDefense`` transforms
            instead of leaving it out.
        sensing: ``None`` / ``"ideal"`` (nothing), a preset name, a mapping of
            sensing keys or a list of those (one preset per env row,
            :class:`~torchrl_daecrit.sensing.SensingMixture`); docs/sensing.md.
        sensing_seed: seed of the sensing generators (:func:`sensing_seed` in evaluation).

    Attacks are built before the defense, each in list order.
    """
    from ..sensing import sensing_transforms

    out = [*sensing_transforms(sensing, sensing_seed), *first]
    for a in _attack_list(attack):
        if isinstance(a, Transform):
            out.append(a)
            continue
        opts = dict(attack_options or {})
        if isinstance(a, Mapping):
            a = dict(a)
            name = a.pop("name", None)
            if not isinstance(name, str):
                raise ConfigError(f"attack entry {a!r} needs a 'name' string")
            opts.update(a)
            a = name
        if not isinstance(a, str):
            raise ConfigError(f"attack={a!r} must be a name, a transform or a mapping with a 'name'")
        if a == "none" and not keep_none:
            continue
        out.append(build_attack(a, opts, seed))
    out.extend(before_defense)
    if isinstance(defense, Transform):
        out.append(defense)
    elif defense is not None and (defense != "none" or keep_none):
        if not isinstance(defense, str):
            raise ConfigError(f"defense={defense!r} must be a name or a transform")
        out.append(build_defense(defense, defense_options))
    return out


def make_stack(base_env: EnvBase, **kwargs) -> EnvBase:
    """``TransformedEnv(base_env, Compose(*stack_transforms(**kwargs)))``, or ``base_env`` when that is empty.

    Takes :func:`stack_transforms`'s keywords.
    """
    ts = stack_transforms(**kwargs)
    return TransformedEnv(base_env, Compose(*ts)) if ts else base_env


def eval_stack_kwargs(cfg, set_index: int) -> dict:
    """:func:`make_stack` keywords of an :class:`~.config.EvalConfig` on test set ``set_index``.

    Sensing: ``sensing`` (when not ``ideal``), seeded with :func:`sensing_seed`.
    Attack: ``attack_scale``, the schedule fields and ``attack_options``, seeded
    with :func:`attack_seed`. Defense: ``defense_checkpoint`` (when set),
    ``dae_history`` (DAE), Delorean's attack window (``attack_start``/``attack_end``)
    and ``defense_options``.
    """
    kw: dict[str, Any] = {}
    if cfg.sensing != "ideal":
        kw["sensing"] = cfg.sensing
        kw["sensing_seed"] = sensing_seed(cfg.seed, set_index)
    if cfg.attack != "none":
        kw["attack"] = cfg.attack
        kw["attack_options"] = {"scale": cfg.attack_scale, "targets": cfg.attack_targets, "start": cfg.attack_start,
                                "end": cfg.attack_end, "probability": cfg.attack_probability, **cfg.attack_options}
        kw["seed"] = attack_seed(cfg.seed, set_index)
    if cfg.defense != "none":
        d = {"checkpoint": cfg.defense_checkpoint} if cfg.defense_checkpoint else {}
        if cfg.defense == "dae":
            d["history"] = cfg.dae_history
        if cfg.defense == "delorean":
            d.update(attack_start=cfg.attack_start, attack_end=cfg.attack_end)
        if cfg.defense == "robust":  # its fitted noise model is per sensing preset
            d["sensing"] = cfg.sensing
        d.update(cfg.defense_options)
        kw["defense"] = cfg.defense
        kw["defense_options"] = d
    return kw
