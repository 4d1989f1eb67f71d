"""Hostile-input harness shared by ``tests/test_fuzz.py`` and ``scripts/stress.py``.

The full deployment stack is built as in evaluation -- ``CrowdNavEnv -> attack ->
defense -> planner`` -- with two test-only transforms added to the ``Compose``:

* :class:`Snapshot` (first): records the env's own ``ROBOT_STATE`` and ``TRUE_*``
  outputs, so the check can prove that no transform changed them;
* :class:`HostileObservation` (before the defense): overwrites the *received*
  obstacle positions/velocities of chosen real rows with NaN, +/-inf, +/-1e30,
  -0.0, the robot's own position, or one common point (the attacker controls
  what the robot receives, Sec. III of the paper).

Everything runs through TorchRL's ``reset`` / ``step_and_maybe_reset`` (so partial
resets of finished rows go through every transform's ``_reset``), and
:func:`check_step` asserts the contract: valid action, finite planner values and
rewards, finite defense outputs on real rows with a known track (NaN, absent, on the
others: docs/defenses.md, "Unknown tracks"), robot state and truth untouched.
"""
from __future__ import annotations

import math
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.envs.transforms import Transform

from torchrl_daecrit import keys as K
from torchrl_daecrit.envs.crowd import MAX_OBSTACLES, CrowdNavEnv
from torchrl_daecrit.envs.orca import OrcaPolicy
from torchrl_daecrit.envs.scenarios import Scenario
from torchrl_daecrit.evaluation.stack import attack_names, make_stack
from torchrl_daecrit.models.registry import VALUE_NETS, make_value_net
from torchrl_daecrit.planning.lookahead import LookaheadPolicy

__all__ = [
    "ALL_ATTACKS", "DEFENSES", "HOSTILE_VALUES", "PLANNERS", "Case", "Counter", "HostileObservation", "Snapshot",
    "build_stack", "check_step", "run_case",
]

#: Hostile values written into the received rows; the two geometric ones are
#: resolved per row ("at_robot": the robot's own position, "one_point": a shared point).
HOSTILE_VALUES: dict[str, float | None] = {
    "nan": math.nan,
    "posinf": math.inf,
    "neginf": -math.inf,
    "huge": 1e30,
    "neghuge": -1e30,
    "negzero": -0.0,
    "at_robot": None,
    "one_point": None,
}
ALL_ATTACKS = attack_names()  # the registry's and the held-out attacks
PLANNERS = tuple(VALUE_NETS) + ("checkpoint", "orca")


def _defense_names() -> tuple[str, ...]:
    from torchrl_daecrit.defenses.registry import DEFENSE_NAMES

    return tuple(DEFENSE_NAMES)


DEFENSES = _defense_names()
DAE_HISTORIES = ("oracle", "recursive", "received")


class Snapshot(Transform):
    """Test-only: remembers the env's own ``ROBOT_STATE`` and ``TRUE_*`` before any other transform."""

    WATCHED = (K.ROBOT_STATE, *K.TRUTH_KEYS)

    def __init__(self):
        super().__init__()
        self.records: list[dict[str, torch.Tensor]] = []

    def _record(self, td: TensorDictBase) -> TensorDictBase:
        self.records.append({k: td.get(k).clone() for k in self.WATCHED})
        return td

    def _call(self, next_tensordict):
        return self._record(next_tensordict)

    def _reset(self, tensordict, tensordict_reset):
        return self._record(tensordict_reset)


class HostileObservation(Transform):
    """Test-only: overwrites received ``OBS_POS`` / ``OBS_VEL`` rows with hostile values.

    Args:
        pos_value: a :data:`HOSTILE_VALUES` name for the positions, or None (leave them).
        vel_value: same for the velocities.
        fraction: probability that a real row is hit at a step (drawn per row and step).
        padding: also overwrite padding rows (``OBS_MASK`` False).
        seed: seed of the transform's generator.
    """

    def __init__(self, pos_value: str | None, vel_value: str | None, fraction: float = 1.0,
                 padding: bool = False, seed: int = 0):
        super().__init__()
        for v in (pos_value, vel_value):
            if v is not None and v not in HOSTILE_VALUES:
                raise ValueError(f"unknown hostile value {v!r}; valid: {sorted(HOSTILE_VALUES)}")
        self.pos_value, self.vel_value = pos_value, vel_value
        self.fraction, self.padding = float(fraction), bool(padding)
        self.generator = torch.Generator().manual_seed(int(seed))
        self.hits = 0  # hostile entries written so far

    def _fill(self, name: str, like: torch.Tensor, robot: torch.Tensor) -> torch.Tensor:
        if name == "at_robot":
            return robot[..., None, :2].to(like.dtype).expand_as(like)
        if name == "one_point":
            return torch.tensor([1.25, -0.5], dtype=like.dtype).expand_as(like)
        return torch.full_like(like, HOSTILE_VALUES[name])

    def _hit(self, td: TensorDictBase) -> TensorDictBase:
        mask = td.get(K.OBS_MASK)
        rows = torch.rand(mask.shape, generator=self.generator) < self.fraction
        rows = rows if self.padding else rows & mask
        robot = td.get(K.ROBOT_STATE)
        for key, value in ((K.OBS_POS, self.pos_value), (K.OBS_VEL, self.vel_value)):
            if value is None:
                continue
            x = td.get(key)
            td.set(key, torch.where(rows[..., None], self._fill(value, x, robot), x))
        self.hits += int(rows.sum())
        return td

    def _call(self, next_tensordict):
        return self._hit(next_tensordict)

    def _reset(self, tensordict, tensordict_reset):
        return self._hit(tensordict_reset)


@dataclass
class Case:
    """One fuzz input: the stack and the hostile values."""

    attack: str = "none"
    defense: str = "none"
    planner: str = "crit_lstm"
    pos_value: str | None = "nan"
    vel_value: str | None = None
    fraction: float = 1.0
    padding: bool = False
    hostile_first: bool = False  # hostile transform before the attack (else attack -> hostile -> defense)
    obstacles: int | str = 3  # an int count, "zero" or "nmax"
    robots: int = 1
    dae_history: str = "oracle"
    targets: str | int = "all"  # attack schedule: "all", "nearest" or k (ignored when there are no rows)
    probability: float = 1.0
    layout: str = "ring"  # true starts: "ring", "one_point" (all obstacles at one point) or "at_robot"
    batch: int = 2
    steps: int = 5
    seed: int = 0

    def label(self) -> str:
        return (f"{self.attack}/{self.defense}/{self.planner} pos={self.pos_value} vel={self.vel_value} "
                f"frac={self.fraction:g} pad={self.padding} first={self.hostile_first} obs={self.obstacles} "
                f"K={self.robots} targets={self.targets} p={self.probability:g} layout={self.layout} seed={self.seed}")


@dataclass
class Counter:
    """Counts of what a fuzz run tried (reported in docs/reliability.md)."""

    cases: int = 0
    steps: int = 0
    hostile_entries: int = 0
    failures: int = 0
    failed: list = field(default_factory=list)

    def as_dict(self) -> dict:
        return {"cases": self.cases, "steps": self.steps, "hostile_entries": self.hostile_entries,
                "failures": self.failures, "failed": self.failed[:20]}


_CKPT_CACHE: dict[str, Path] = {}


def _value_net(name: str, seed: int):
    """A freshly initialised value net (seeded without touching the global RNG)."""
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        return make_value_net(name)


def _checkpoint_net(seed: int):
    """A tiny planner checkpoint written and read back through ``models.checkpoints``."""
    from torchrl_daecrit.models.checkpoints import load_planner, save_planner

    if "crit_lstm" not in _CKPT_CACHE:
        path = Path(tempfile.mkdtemp(prefix="fuzz_ckpt_")) / "planner.pt"
        save_planner(path, _value_net("crit_lstm", seed), net="crit_lstm", meta={"note": "fuzz"})
        _CKPT_CACHE["crit_lstm"] = path
    return load_planner(_CKPT_CACHE["crit_lstm"])[0]


def make_policy(case: Case):
    """``(policy, action_mode)`` of ``case.planner``."""
    if case.planner == "orca":
        return OrcaPolicy(), "velocity"
    net = _checkpoint_net(case.seed) if case.planner == "checkpoint" else _value_net(case.planner, case.seed)
    return LookaheadPolicy(net), "discrete"


def _scenarios(case: Case, n_max: int) -> list[Scenario]:
    """Hand-built cases: ``count`` obstacles on a ring (all ``n_max`` when ``"nmax"``)."""
    rng = np.random.default_rng(case.seed)
    out = []
    for b in range(case.batch):
        count = n_max if case.obstacles == "nmax" else 0 if case.obstacles == "zero" else int(rng.integers(1, n_max + 1))
        ang = np.linspace(0, 2 * np.pi, num=max(count, 1), endpoint=False)[:count] + rng.uniform(0, 0.1)
        ring = 4.0 + 0.9 * (np.arange(count) % 3)  # spread the 64-obstacle case over 3 rings
        pos = np.stack([ring * np.cos(ang), ring * np.sin(ang)], -1).reshape(count, 2)
        robots = [(0.0, -4.0), (-4.0, 0.0), (4.0, 0.0)][: case.robots]
        goals = [(-x, -y) for x, y in robots]
        # keep robot starts clear of the obstacles (robot 0 sits on the first ring)
        far = np.min([np.hypot(pos[:, 0] - x, pos[:, 1] - y) for x, y in robots], axis=0) if count else np.zeros(0)
        pos = np.where((far < 0.8)[:, None], pos * 1.6, pos)
        if case.layout == "one_point":
            pos = np.tile([[1.0, 0.5]], (count, 1))
        elif case.layout == "at_robot":  # the true obstacles start on robot 0 (an immediate collision)
            pos = np.tile([robots[0]], (count, 1))
        out.append(Scenario(np.asarray(robots, float), np.asarray(goals, float), pos, -pos))
    return out


def _n_max(case: Case) -> int:
    if case.obstacles == "nmax":
        return MAX_OBSTACLES
    if case.obstacles == "zero":
        return 0
    return int(case.obstacles)


def _attack_options(case: Case, n: int) -> dict:
    targets = case.targets if (n > 0 or not isinstance(case.targets, int)) else "all"
    targets = min(targets, n) if isinstance(targets, int) else targets
    return dict(targets=targets, probability=case.probability)


def _defense_options(case: Case) -> dict:
    kw = {}
    if case.defense == "dae":
        kw["history"] = case.dae_history
    if case.defense == "delorean":
        kw.update(attack_start=1, attack_end=None)
    return kw


def build_stack(case: Case, action_mode: str):
    """``TransformedEnv(CrowdNavEnv, Compose(Snapshot, [hostile], attack, [hostile], defense))``.

    Built by :func:`torchrl_daecrit.evaluation.stack.make_stack` (the evaluation
    stack), the two test-only transforms passed as its ``first`` / ``before_defense``
    stages; ``"none"`` attacks and defenses are kept as their no-op transforms.
    """
    n_max = _n_max(case)
    base = CrowdNavEnv(batch_size=case.batch, obstacles=(0, n_max), n_max=n_max, num_robots=case.robots,
                       action_mode=action_mode, seed=case.seed)
    snap = Snapshot()
    hostile = HostileObservation(case.pos_value, case.vel_value, case.fraction, case.padding, seed=case.seed + 5)
    env = make_stack(base, attack=case.attack, attack_options=_attack_options(case, base.N), seed=case.seed + 11,
                     defense=case.defense, defense_options=_defense_options(case),
                     first=[snap, hostile] if case.hostile_first else [snap],
                     before_defense=[] if case.hostile_first else [hostile], keep_none=True)
    defense = env.transform[-1]
    return env, base, snap, hostile, defense


def _queue(base: CrowdNavEnv, case: Case, rounds: int) -> None:
    for r in range(rounds):
        sub = Case(**{**case.__dict__, "seed": case.seed * 7919 + r})
        base.queue_cases(_scenarios(sub, base.M))


def check_step(td: TensorDictBase, record: dict[str, torch.Tensor], defense) -> None:
    """Assert the contract on one observation ``td`` that went through the whole stack.

    ``record`` is the :class:`Snapshot` of the env's own output for that observation.
    """
    for k, before in record.items():
        after = td.get(k)
        assert after.shape == before.shape and torch.equal(after, before), f"{k!r} changed by a transform"
    rs = td.get(K.ROBOT_STATE)
    assert torch.isfinite(rs).all(), "ROBOT_STATE not finite"
    mask = td.get(K.OBS_MASK)
    pos = td.get(K.OBS_POS)
    known = td.get(defense.state_key("known")) & mask
    if K.DEFENSE_ACTIVE in td.keys():  # the defense's output on real rows with a known track is finite
        assert torch.isfinite(pos[known]).all(), "defense emitted a non-finite position on a known track"
        # a real row with no known track (never validly measured) is absent: NaN, never a made-up position
        unknown = mask & ~known
        assert torch.isnan(pos[unknown]).all(), "defense emitted a position for a row with no known track"
        assert td.get(K.DEFENSE_ACTIVE)[unknown].all(), "a row with no known track is not marked active"
    tracked = known | ~mask  # the state of known tracks (and of padding rows) is finite
    for key in defense.state_keys:
        v = td.get(key)
        if v.is_floating_point():
            assert torch.isfinite(v[tracked]).all(), f"defense state {key!r} is not finite"


def check_action(td: TensorDictBase, action_mode: str, num_actions: int) -> None:
    a = td.get(K.ACTION)
    if action_mode == "discrete":
        assert a.dtype == torch.int64, a.dtype
        assert ((a >= 0) & (a < num_actions)).all(), f"action out of range: {a}"
        v = td.get(K.ACTION_VALUE)
        assert torch.isfinite(v).all(), f"non-finite action value {v}"
    else:
        assert torch.isfinite(a).all(), f"non-finite velocity action {a}"
        assert (torch.linalg.vector_norm(a, dim=-1) <= 1.0 + 1e-4).all(), f"velocity above v_pref: {a}"


def run_case(case: Case, counter: Counter | None = None) -> Counter:
    """Run one fuzz input end to end; raises AssertionError (or the stack's exception) on a violation."""
    counter = counter if counter is not None else Counter()
    policy, action_mode = make_policy(case)
    env, base, snap, hostile, defense = build_stack(case, action_mode)
    _queue(base, case, rounds=case.steps + 2)
    td = env.reset()
    check_step(td, snap.records[-1], defense)
    for _ in range(case.steps):
        snap.records.clear()
        td = policy(td)
        check_action(td, action_mode, base.num_actions)
        out, td = env.step_and_maybe_reset(td)
        nxt = out.get("next")
        assert torch.isfinite(nxt.get(K.REWARD)).all(), "non-finite reward"
        check_step(nxt, snap.records[0], defense)
        if len(snap.records) > 1:  # finished rows were reset: `td` went through every `_reset`
            check_step(td, snap.records[-1], defense)
        counter.steps += 1
    counter.cases += 1
    counter.hostile_entries += hostile.hits
    return counter
