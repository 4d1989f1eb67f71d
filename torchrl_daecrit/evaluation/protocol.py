"""The evaluation protocol (paper Sec. VII-B; docs/evaluation.md): seeded test sets, batched episodes, metrics.

A test set is ``cases`` i.i.d. cases ``test_case(seed, set, case)``; all cases of a
set run at once as one batched env (rows freeze when done; the planner is only
called on the rows that still have an active robot). Per set we record
success / collision / timeout rates, NavTime (mean over successes, s), DecTime
(mean wall time per robot decision, s), the correction error (mean ``|p_hat -
p_true|`` over attacked entries and over all entries) and the attack strength
(mean ``|p_received - p_true|`` over attacked entries), accumulated by
:class:`~.metrics.ErrorMeter`; the result holds the mean,
SD (ddof 1) and per-set values of each.

Multi-robot runs (``robots = K > 1``, the paper's Algorithm 2): every robot has its
own attacked view and its own defense state (the transforms act per ``[B, K]``
row); ``success``/``collision``/``timeout`` are rates over all robot episodes,
``team_success`` the rate of cases where all K robots reach their goals, and
``per_robot`` gives each robot's own rates.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.envs import TransformedEnv

from .. import __version__
from .. import keys as K
from ..envs.crowd import CrowdNavEnv
from ..envs.scenarios import Scenario, crowdnav_case, test_case
from ..errors import ConfigError
from ..planning.lookahead import NEXT_STATE_MODES
from .config import EvalConfig, privileged_reads
from .metrics import ErrorMeter, ratio
from .planners import make_planner, weights_record
from .stack import eval_stack_kwargs, make_stack

__all__ = [
    "SetResult",
    "run_cases",
    "make_cases",
    "make_eval_env",
    "evaluate",
    "evaluate_set",
    "aggregate_sets",
    "preflight",
    "METRICS",
    "PER_ROBOT_METRICS",
    "TIMING_FIELDS",
]

METRICS = (
    "success",
    "collision",
    "timeout",
    "nav_time",
    "dec_time",
    "correction_error",
    "correction_error_all",
    "attack_strength",
    "team_success",
)
#: Outcome rates also reported per robot (``per_robot`` in the JSON).
PER_ROBOT_METRICS = ("success", "collision", "timeout")
#: Fields that depend on wall-clock time (excluded from determinism checks).
TIMING_FIELDS = ("dec_time", "wall_time_s")


def _as_list(case) -> list:
    return case if isinstance(case, list) else [case]


@dataclass
class SetResult:
    """Outcomes and accumulated metrics of one batch of cases."""

    outcomes: list  # per case: str (K = 1) or list[str] (one per robot)
    nav_times: list  # per successful robot, s
    dec_time: float  # mean s per robot decision
    corr_err_attacked: tuple[float, int]
    corr_err_all: tuple[float, int]
    strength: tuple[float, int]
    steps: int

    def metrics(self) -> dict[str, float | None]:
        flat = [o for case in self.outcomes for o in _as_list(case)]
        n = len(flat)
        team = [all(o == "success" for o in _as_list(case)) for case in self.outcomes]
        return {
            "success": flat.count("success") / n,
            "collision": flat.count("collision") / n,
            "timeout": flat.count("timeout") / n,
            "nav_time": float(np.mean(self.nav_times)) if self.nav_times else None,
            "dec_time": self.dec_time,
            "correction_error": ratio(*self.corr_err_attacked),
            "correction_error_all": ratio(*self.corr_err_all),
            "attack_strength": ratio(*self.strength),
            "team_success": sum(team) / len(team),
        }

    def per_robot(self) -> dict[str, list[float]]:
        """``{"success": [K rates], "collision": [...], "timeout": [...]}`` over this set's cases."""
        rows = [_as_list(case) for case in self.outcomes]
        k = len(rows[0]) if rows else 0
        return {
            m: [sum(r[i] == m for r in rows) / len(rows) for i in range(k)] for m in PER_ROBOT_METRICS
        }


def make_cases(cfg: EvalConfig, set_index: int) -> list[Scenario]:
    """The cases of test set ``set_index`` (a pure function of the config's seed)."""
    if cfg.case_mode == "crowdnav":
        lo, hi = cfg.obstacles
        cases = []
        for c in range(cfg.cases):
            i = set_index * cfg.cases + c
            n = hi if lo == hi else int(np.random.default_rng([cfg.seed, set_index, c]).integers(lo, hi + 1))
            cases.append(crowdnav_case(i, n, cfg.robots, cfg.scenario))
        return cases
    return [test_case(cfg.seed, set_index, c, cfg.obstacles, cfg.robots, cfg.scenario) for c in range(cfg.cases)]


def make_eval_env(cfg: EvalConfig, batch: int, action_mode: str, set_index: int = 0):
    """Base env + (attack, defense) transforms for ``batch`` parallel cases (:mod:`.stack`)."""
    base = CrowdNavEnv(
        batch_size=batch,
        obstacles=cfg.obstacles,
        scenario=cfg.scenario,
        num_robots=cfg.robots,
        robot_visible=cfg.robot_visible,
        action_mode=action_mode,
        orca_backend=cfg.orca_backend,
        **({"expose_next_state": True} if cfg.lookahead in NEXT_STATE_MODES else {}),
    )
    return make_stack(base, **eval_stack_kwargs(cfg, set_index))


def preflight(cfg: EvalConfig):
    """Build the planner and one small env of ``cfg`` (no episode is run).

    Surfaces every configuration error (unknown names, missing or mismatched
    checkpoints, attack parameters the attack does not take) before any work
    starts. Returns ``(policy, action_mode)``.
    """
    policy, action_mode = make_planner(cfg)
    make_eval_env(cfg, 1, action_mode, 0)
    return policy, action_mode


def _act(policy, td: TensorDictBase, rows_active: torch.Tensor) -> tuple[TensorDictBase, float | None]:
    """Call ``policy`` on the rows with an active robot only; finished rows get a zero action.

    The env ignores the actions of finished robots and every planner here acts
    row by row, so skipping finished rows changes no action. Returns the
    tensordict with ``ACTION`` set and the policy's own ``DECISION_TIME`` (s per
    robot row) if it reports one.
    """
    every = bool(rows_active.all())
    idx = None if every else rows_active.nonzero().flatten()
    sub = policy(td if every else td[idx])
    dec = float(sub.get(K.DECISION_TIME).reshape(-1)[0]) if K.DECISION_TIME in sub.keys() else None
    if every:
        return sub, dec
    act = sub.get(K.ACTION)
    full = torch.zeros((td.batch_size[0], *act.shape[1:]), dtype=act.dtype, device=act.device)
    full[idx] = act
    td.set(K.ACTION, full)
    return td, dec


def run_cases(env, policy: Callable[[TensorDictBase], TensorDictBase], cases: list[Scenario], max_steps: int = 200) -> SetResult:
    """Run ``cases`` (one per env row) to their ends with ``policy``; collect metrics."""
    base = env.base_env if isinstance(env, TransformedEnv) else env
    if len(cases) != base.B:
        raise ValueError(f"{len(cases)} cases for an env with batch_size {base.B}")
    base.clear_queue()
    base.queue_cases(cases)
    td = env.reset()
    Kr = base.K
    shape = (base.B, Kr)
    finish_time = torch.full(shape, math.nan, dtype=torch.float64)
    meter = ErrorMeter()
    dec_sum, dec_n, steps = 0.0, 0, 0

    def robot_flags(td):
        f = lambda k: td[k].reshape(shape)  # noqa: E731
        return f(K.SUCCESS), f(K.COLLISION), f(K.TIMEOUT)

    for _ in range(max_steps + 1):
        s, c, t = robot_flags(td)
        finished = s | c | t
        newly = finished & torch.isnan(finish_time)
        finish_time = torch.where(newly, td[K.EPISODE_TIME].reshape(shape).double(), finish_time)
        active = ~finished
        if not active.any():
            break
        # Correction error and attack strength on the observation the planner acts on.
        meter.update(td, active)
        rows_active = active.any(-1)
        n_rows = int(rows_active.sum())
        t0 = time.perf_counter()
        with torch.no_grad():
            td, dec = _act(policy, td, rows_active)
        elapsed = time.perf_counter() - t0
        dec_sum += dec if dec is not None else elapsed / (n_rows * Kr)
        dec_n += 1
        td = env.step(td)["next"]
        steps += 1
    s, c, t = robot_flags(td)
    outcomes, nav = [], []
    for b in range(base.B):
        row = []
        for k in range(Kr):
            o = "success" if s[b, k] else "collision" if c[b, k] else "timeout"
            row.append(o)
            if o == "success":
                nav.append(float(finish_time[b, k]))
        outcomes.append(row[0] if Kr == 1 else row)
    sums = meter.sums
    return SetResult(outcomes, nav, dec_sum / max(dec_n, 1), tuple(sums["correction_error"]),
                     tuple(sums["correction_error_all"]), tuple(sums["attack_strength"]), steps)


def evaluate_set(cfg: EvalConfig, set_index: int, policy=None, action_mode: str | None = None) -> dict:
    """Run test set ``set_index`` of ``cfg``; a JSON-ready dict of that set alone.

    Returns ``{"metrics": {METRICS -> value}, "per_robot": {...: [K]}, "outcomes":
    [...], "nav_times": [s per successful robot episode], "steps": int,
    "episodes": int, "wall_time_s": float}``.
    """
    if not (isinstance(set_index, int) and set_index >= 0):
        raise ConfigError(f"set_index={set_index!r} must be an integer >= 0")
    t0 = time.perf_counter()
    if policy is None:
        policy, action_mode = make_planner(cfg)
    env = make_eval_env(cfg, cfg.cases, action_mode, set_index)
    res = run_cases(env, policy, make_cases(cfg, set_index), cfg.max_steps)
    return {
        "metrics": res.metrics(),
        "per_robot": res.per_robot(),
        "outcomes": res.outcomes,
        "nav_times": res.nav_times,
        "steps": res.steps,
        "episodes": cfg.cases * cfg.robots,
        "wall_time_s": time.perf_counter() - t0,
    }


def mean_sd(vals: list) -> tuple[float | None, float | None]:
    """Mean and SD (ddof 1) of the non-None values; None where undefined (no value; one value for the SD)."""
    finite = [v for v in vals if v is not None]
    mean = float(np.mean(finite)) if finite else None
    sd = float(np.std(finite, ddof=1)) if len(finite) > 1 else None
    return mean, sd


def aggregate_sets(sets: list[dict]) -> dict:
    """Mean, SD (ddof 1) and per-set values of every metric; a pure function of its input.

    ``sets`` holds one ``{"metrics": ..., "per_robot": ...}`` dict per test set
    (:func:`evaluate_set` output or a cell result), in set order.
    """
    out = {}
    for m in METRICS:
        vals = [s["metrics"][m] for s in sets]
        mean, sd = mean_sd(vals)
        out[m] = {"mean": mean, "sd": sd, "per_set": vals}
    per_robot = {}
    if sets and all("per_robot" in s for s in sets):
        k = len(sets[0]["per_robot"][PER_ROBOT_METRICS[0]])
        for m in PER_ROBOT_METRICS:
            per_set = [s["per_robot"][m] for s in sets]
            stats = [mean_sd([p[i] for p in per_set]) for i in range(k)]
            per_robot[m] = {"mean": [a for a, _ in stats], "sd": [b for _, b in stats], "per_set": per_set}
    out["per_robot"] = per_robot
    return out


def evaluate(cfg: EvalConfig, progress: bool = False, policy=None, action_mode: str | None = None) -> dict:
    """Run the protocol; return the JSON-ready result (metrics, per_robot, config, version)."""
    t0 = time.perf_counter()
    if policy is None:
        policy, action_mode = make_planner(cfg)
    sets, outcomes = [], []
    it = range(cfg.sets)
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc=f"evaluate {cfg.planner}/{cfg.defense}/{cfg.attack}", unit="set")
    for s in it:
        r = evaluate_set(cfg, s, policy, action_mode)
        sets.append(r)
        outcomes.extend(r["outcomes"])
    result = aggregate_sets(sets)
    result["config"] = cfg.to_dict()
    if privileged := privileged_reads(result["config"]):
        result["privileged"] = privileged  # what it reads that a deployed robot has not (evaluation.config)
    result["weights"] = weights_record(cfg)  # resolved path + sha256 of the planner's and defense's weights
    result["version"] = __version__
    result["wall_time_s"] = time.perf_counter() - t0
    if cfg.per_case:
        result["outcomes"] = outcomes
    return result
