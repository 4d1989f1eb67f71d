"""Fuzz suite: hostile received observations through env -> attacks -> defenses -> planner.

Every input runs the whole stack through TorchRL's ``reset`` / ``step_and_maybe_reset``
(``tests/fuzz_stack.py``) and asserts: no exception, every action valid, every
planner value, reward and defense output of a known track finite, ``ROBOT_STATE`` and the
``TRUE_*`` keys unchanged by the transforms. The number of inputs tried is
printed at the end of the module (and written to ``$DAECRIT_FUZZ_REPORT`` when
set); ``docs/reliability.md`` reports it.
"""
from __future__ import annotations

import json
import os
import time

import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from torchrl.envs.transforms import Transform

from fuzz_stack import (
    ALL_ATTACKS, DAE_HISTORIES, DEFENSES, HOSTILE_VALUES, PLANNERS, Case, Counter, build_stack, check_action,
    check_step, make_policy, run_case,
)
from torchrl_daecrit import keys as K

torch.set_num_threads(1)
COUNTS = Counter()
VALUES = tuple(HOSTILE_VALUES)


@pytest.fixture(scope="module", autouse=True)
def report_counts(request):
    t0 = time.perf_counter()
    yield
    data = {**COUNTS.as_dict(), "inputs_tried": COUNTS.cases + COUNTS.failures,
            "wall_s": round(time.perf_counter() - t0, 1)}
    line = (f"fuzz suite: {data['inputs_tried']} inputs tried ({data['steps']} env steps, "
            f"{data['hostile_entries']} hostile entries), {data['failures']} failures, {data['wall_s']} s")
    capture = request.config.pluginmanager.get_plugin("capturemanager")
    if capture is not None:
        with capture.global_and_fixture_disabled():
            print(f"\n{line}")
    else:  # pragma: no cover - run with -p no:capture
        print(f"\n{line}")
    path = os.environ.get("DAECRIT_FUZZ_REPORT")
    if path:
        with open(path, "w") as fh:
            json.dump(data, fh, indent=1)


def _run(case: Case) -> None:
    try:
        run_case(case, COUNTS)
    except BaseException:
        COUNTS.failures += 1
        COUNTS.failed.append(case.label())
        raise


# --------------------------------------------------------------------------- every attack x every defense
@pytest.mark.parametrize("defense", DEFENSES)
def test_every_attack_with_defense_survives_hostile_values(defense):
    """The full attack x defense grid; hostile values, planners and layouts rotate over the grid."""
    for i, attack in enumerate(ALL_ATTACKS):
        j = i + 3 * DEFENSES.index(defense)
        _run(Case(attack=attack, defense=defense, pos_value=VALUES[j % len(VALUES)],
                  vel_value=VALUES[(j + 3) % len(VALUES)] if j % 2 else None,
                  planner=PLANNERS[j % len(PLANNERS)], obstacles=("zero", "nmax", 1, 4)[j % 4],
                  hostile_first=bool(j % 3 == 0), padding=bool(j % 5 == 0), fraction=(1.0, 0.5)[j % 2],
                  dae_history=DAE_HISTORIES[j % 3], robots=1 + (j % 7 == 0), seed=j, steps=4))


@pytest.mark.parametrize("value", VALUES)
def test_every_hostile_value_reaches_every_planner(value):
    """Each hostile value in positions and velocities of every row, with every planner (DAE in the stack)."""
    for k, planner in enumerate(PLANNERS):
        _run(Case(attack="biased", defense="dae", planner=planner, pos_value=value, vel_value=value,
                  obstacles=5, seed=k, steps=4))


@pytest.mark.parametrize("obstacles", ["zero", "nmax"])
def test_obstacle_count_zero_and_n_max(obstacles):
    for attack, defense in (("physical_removal", "ssr"), ("rotation", "pid_piper"), ("delay", "kalman")):
        _run(Case(attack=attack, defense=defense, obstacles=obstacles, pos_value="at_robot", targets="nearest",
                  steps=3, seed=1))


# --------------------------------------------------------------------------- random stacks (hypothesis)
cases = st.builds(
    Case,
    attack=st.sampled_from(ALL_ATTACKS),
    defense=st.sampled_from(DEFENSES),
    planner=st.sampled_from(PLANNERS),
    pos_value=st.sampled_from(VALUES + (None,)),
    vel_value=st.sampled_from(VALUES + (None,)),
    fraction=st.sampled_from((1.0, 0.5, 0.1)),
    padding=st.booleans(),
    hostile_first=st.booleans(),
    obstacles=st.sampled_from(("zero", "nmax", 1, 2, 6, 10)),
    robots=st.sampled_from((1, 1, 2, 3)),
    dae_history=st.sampled_from(DAE_HISTORIES),
    targets=st.sampled_from(("all", "nearest", 1, 2)),
    probability=st.sampled_from((1.0, 0.5)),
    layout=st.sampled_from(("ring", "ring", "one_point", "at_robot")),
    batch=st.integers(1, 3),
    steps=st.integers(1, 6),
    seed=st.integers(0, 2**16),
)


@settings(max_examples=50, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(case=cases)
def test_random_stacks_survive_hostile_inputs(case):
    _run(case)


# --------------------------------------------------------------------------- regressions found by the fuzzer
@pytest.mark.parametrize(
    "case",
    [
        Case(planner="orca", obstacles="zero"),  # OrcaPolicy reshaped [B, 0, 2] with -1
        Case(attack="physical_removal", obstacles="zero"),  # argmin over an empty obstacle dim
        Case(attack="biased", targets="nearest", obstacles="zero"),  # nearest target of no rows
        Case(attack="biased", defense="ssr", pos_value="neghuge", vel_value="huge", fraction=0.5),  # inf residuals
        Case(attack="rotation", defense="kalman", planner="orca", pos_value="huge", vel_value="negzero", fraction=0.1,
             padding=True, hostile_first=True, obstacles=5, robots=3, targets="nearest", layout="at_robot",
             steps=16, seed=100302),  # RVO2 answered 1.13 m/s > v_pref with received agents on the robot
    ],
    ids=["orca-no-obstacles", "removal-no-obstacles", "nearest-no-obstacles", "ssr-huge-velocity", "orca-overspeed"],
)
def test_fuzzer_regressions(case):
    _run(case)


# --------------------------------------------------------------------------- the checks are not vacuous
class _Tamper(Transform):
    def __init__(self, key):
        super().__init__()
        self.key = key

    def _call(self, td):
        td.set(self.key, td.get(self.key) + 1.0)
        return td

    def _reset(self, td, td_reset):
        return self._call(td_reset)


@pytest.mark.parametrize("key", [K.ROBOT_STATE, K.TRUE_POS, K.TRUE_PREV_VEL])
def test_check_catches_a_transform_that_edits_protected_keys(key):
    case = Case()
    policy, mode = make_policy(case)
    env, base, snap, hostile, defense = build_stack(case, mode)
    env.transform.insert(2, _Tamper(key))
    td = env.reset()
    with pytest.raises(AssertionError, match=key):
        check_step(td, snap.records[-1], defense)


def test_check_catches_nan_values_and_bad_actions():
    case = Case()
    policy, mode = make_policy(case)
    env, base, snap, hostile, defense = build_stack(case, mode)
    td = policy(env.reset())
    check_action(td, mode, base.num_actions)
    td.set(K.ACTION_VALUE, torch.full_like(td.get(K.ACTION_VALUE), float("nan")))
    with pytest.raises(AssertionError, match="non-finite action value"):
        check_action(td, mode, base.num_actions)
    td.set(K.ACTION, torch.full_like(td.get(K.ACTION), base.num_actions))
    with pytest.raises(AssertionError, match="out of range"):
        check_action(td, mode, base.num_actions)
    mask = td.get(K.OBS_MASK)
    bad = td.get(K.OBS_POS).clone()
    bad[mask] = float("inf")
    td.set(K.OBS_POS, bad)
    td.set(defense.state_key("known"), mask.clone())  # inf on known tracks
    with pytest.raises(AssertionError, match="non-finite position"):
        check_step(td, snap.records[-1], defense)
    td.set(K.OBS_POS, torch.where(mask.unsqueeze(-1), 0.0, bad))  # a phantom at the origin for unknown rows
    td.set(defense.state_key("known"), torch.zeros_like(mask))
    with pytest.raises(AssertionError, match="no known track"):
        check_step(td, snap.records[-1], defense)


def test_hostile_values_reach_the_defense_input():
    """Without the defense's sanitising the planner would see them: the received key holds them."""
    case = Case(pos_value="nan", defense="none", obstacles=4)
    policy, mode = make_policy(case)
    env, base, snap, hostile, defense = build_stack(case, mode)
    td = env.reset()
    mask = td.get(K.OBS_MASK)
    assert torch.isnan(td.get(K.RECEIVED_POS)[mask]).all()
    # never validly measured: no known track, so the rows are absent (NaN, active), not a phantom at zero
    assert not td.get(defense.state_key("known")).any()
    assert torch.isnan(td.get(K.OBS_POS)[mask]).all() and td.get(K.DEFENSE_ACTIVE)[mask].all()
    assert hostile.hits == int(mask.sum())
