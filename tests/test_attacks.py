"""Tests of the position deception attacks (torchrl_daecrit.attacks; docs/attacks.md)."""
from __future__ import annotations

import doctest
import importlib
import math

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from tensordict import TensorDict, TensorDictBase
from torchrl.envs import Compose, RewardSum, Transform, TransformedEnv
from torchrl.envs.utils import check_env_specs

from mocks import LinearMockCrowd

from torchrl_daecrit import keys as K
from torchrl_daecrit.errors import ConfigError
from torchrl_daecrit.attacks import (
    ATTACKS,
    HELD_OUT,
    SCALE_ARG,
    TRAINING_ATTACKS,
    AttackMixture,
    AttackSchedule,
    Biased,
    Delay,
    NoAttack,
    Percentage,
    PhysicalRemoval,
    PositionAttack,
    Rotation,
    ZeroReplacement,
    dae_training_mixture,
    make_attack,
)

torch.set_num_threads(1)
PAD = 123.0  # value of padding rows in the mock env, so that any write to them shows


# --------------------------------------------------------------------------- mock env
class MockCrowd(LinearMockCrowd):
    """The shared mock (tests/mocks.py) with this file's defaults: 5 slots, lengths 5 + i, reward 1."""

    def __init__(self, batch_size: int = 4, n: int = 5, num_robots: int = 1, lengths=None, seed: int = 0, dt=0.25):
        lengths = [5 + i for i in range(batch_size)] if lengths is None else lengths
        super().__init__(batch_size, n, num_robots, lengths=lengths, seed=seed, pad=PAD, min_padding=0, dt=dt,
                         reward=1.0)


def make_env(attack, **kw) -> TransformedEnv:
    return TransformedEnv(MockCrowd(**kw), attack)


def hand_td(pos, true_pos=None, mask=None, step=1, prev=None, vel=None) -> TensorDict:
    """A one-observation tensordict over leading dims ``pos.shape[:-2]``."""
    b = pos.shape[:-2]
    true_pos = pos.clone() if true_pos is None else true_pos
    mask = torch.ones(pos.shape[:-1], dtype=torch.bool) if mask is None else mask
    return TensorDict(
        {
            K.OBS_POS: pos.clone(),
            K.TRUE_POS: true_pos.clone(),
            K.TRUE_PREV_POS: (true_pos if prev is None else prev).clone(),
            K.OBS_VEL: torch.zeros_like(pos) if vel is None else vel.clone(),
            K.TRUE_VEL: torch.zeros_like(pos) if vel is None else vel.clone(),
            K.TRUE_PREV_VEL: torch.zeros_like(pos) if vel is None else vel.clone(),
            K.OBS_MASK: mask,
            K.STEP_COUNT: torch.full((*b, 1), step, dtype=torch.int64),
            K.ROBOT_STATE: torch.zeros(*b, 9),
        },
        batch_size=b,
    )


P = torch.tensor([[[1.0, 2.0], [-3.0, 0.5], [PAD, PAD]]])  # [1, 3, 2], last row padding
M = torch.tensor([[True, True, False]])


# --------------------------------------------------------------------------- exact formulas
def test_biased_formula():
    out = Biased(0.5, seed=7)(hand_td(P, mask=M))
    noise = torch.randn(P.shape, generator=torch.Generator().manual_seed(7))
    exp = torch.where(M[..., None], P + 0.5 * noise, P)
    torch.testing.assert_close(out[K.OBS_POS], exp, rtol=0, atol=0)
    assert out[K.ATTACK_MASK].tolist() == M.tolist()


def test_percentage_formula():
    out = Percentage(1.25)(hand_td(P, mask=M))
    assert out[K.OBS_POS][0, :2].tolist() == [[1.25, 2.5], [-3.75, 0.625]]
    assert out[K.OBS_POS][0, 2].tolist() == [PAD, PAD]


def test_zero_formula():
    out = ZeroReplacement()(hand_td(P, mask=M))
    assert out[K.OBS_POS][0].tolist() == [[0.0, 0.0], [0.0, 0.0], [PAD, PAD]]


def test_rotation_formula():
    out = Rotation()(hand_td(P, mask=M))
    assert out[K.OBS_POS][0].tolist() == [[2.0, 1.0], [0.5, -3.0], [PAD, PAD]]


def test_delay_one_step_is_true_prev_pos():
    prev = torch.tensor([[[0.75, 2.0], [-3.0, 0.25], [PAD, PAD]]])
    out = Delay()(hand_td(P, mask=M, prev=prev))
    assert out[K.OBS_POS][0].tolist() == prev[0].tolist()
    assert out[K.ATTACK_MASK].tolist() == M.tolist()


def test_delay_k_steps_uses_history_and_earliest_position():
    env = make_env(Delay(3, start_step=0), batch_size=2, n=3, lengths=[30, 30])
    td = env.rollout(8, break_when_any_done=False)
    true = torch.cat([td[K.TRUE_POS][:, :1], td["next", K.TRUE_POS]], 1)  # t = 0..8
    recv = torch.cat([td[K.OBS_POS][:, :1], td["next", K.OBS_POS]], 1)
    mask = td[K.OBS_MASK][:, :1, :, None]
    for t in range(9):
        exp = true[:, max(t - 3, 0)]
        torch.testing.assert_close(torch.where(mask[:, 0], recv[:, t], exp), exp)


def test_physical_removal_nearest_other_and_single_obstacle():
    pos = torch.tensor([[[0.0, 0.0], [1.0, 0.0], [5.0, 0.0]], [[2.0, 2.0], [PAD, PAD], [PAD, PAD]]])
    vel = torch.tensor([[[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]], [[0.5, 0.5], [0.0, 0.0], [0.0, 0.0]]])
    mask = torch.tensor([[True, True, True], [True, False, False]])
    out = PhysicalRemoval()(hand_td(pos, mask=mask, vel=vel))
    assert out[K.OBS_POS][0].tolist() == [[1.0, 0.0], [0.0, 0.0], [1.0, 0.0]]
    assert out[K.OBS_POS][1].tolist() == pos[1].tolist()  # single obstacle: unchanged
    assert out[K.ATTACK_MASK].tolist() == [[True, True, True], [False, False, False]]
    assert out[K.OBS_VEL].tolist() == vel.tolist()  # velocities trusted by default
    out = PhysicalRemoval(copy_velocity=True)(hand_td(pos, mask=mask, vel=vel))
    assert out[K.OBS_VEL][0].tolist() == [[0.0, 1.0], [1.0, 0.0], [0.0, 1.0]]
    assert out[K.OBS_VEL][1].tolist() == vel[1].tolist()


def test_no_attack_marks_nothing():
    out = NoAttack()(hand_td(P, mask=M))
    assert out[K.OBS_POS].tolist() == P.tolist() and not out[K.ATTACK_MASK].any()


# --------------------------------------------------------------------------- user-defined attack
class Shift(PositionAttack):
    """A user attack written with one method: shift every position by +1 m in x."""

    name = "shift"

    def corrupt(self, pos, true_pos, ctx):
        return pos + torch.tensor([1.0, 0.0])


def test_user_defined_attack_in_env():
    env = make_env(Shift(), batch_size=2, n=3)
    check_env_specs(env)
    td = env.rollout(3, break_when_any_done=False)
    nxt = td["next"]
    m = nxt[K.OBS_MASK]
    diff = nxt[K.OBS_POS] - nxt[K.TRUE_POS]
    torch.testing.assert_close(diff[m], torch.tensor([1.0, 0.0]).expand_as(diff[m]))
    assert (diff[~m] == 0).all()
    assert (td[K.OBS_POS][:, 0] == td[K.TRUE_POS][:, 0]).all()  # reset (t = 0) is before start_step=1


def test_reset_observation_is_attacked_when_scheduled():
    env = make_env(ZeroReplacement(start_step=0), batch_size=2, n=3)
    td = env.reset()
    m = td[K.OBS_MASK]
    assert (td[K.OBS_POS][m] == 0).all() and torch.equal(td[K.ATTACK_MASK], m)
    assert (td[K.TRUE_POS][m] != 0).all()


def test_docstring_examples():
    for mod in ("base", "biased", "percentage", "zero", "delay", "rotation", "removal", "mixture", "registry",
                "slow_drift", "ghost_offset", "freeze"):
        res = doctest.testmod(importlib.import_module(f"torchrl_daecrit.attacks.{mod}"))
        assert res.failed == 0 and res.attempted > 0, mod


# --------------------------------------------------------------------------- properties
FACTORIES = {
    "biased": lambda **s: Biased(1.0, **s),
    "percentage": lambda **s: Percentage(1.25, **s),
    "zero": lambda **s: ZeroReplacement(**s),
    "delay": lambda **s: Delay(1, **s),
    "rotation": lambda **s: Rotation(**s),
    "removal": lambda **s: PhysicalRemoval(**s),
    "removal_vel": lambda **s: PhysicalRemoval(copy_velocity=True, **s),
    "mixture": lambda **s: dae_training_mixture(**s),
    "mixture_ep": lambda **s: dae_training_mixture(per="episode", **s),
}


@st.composite
def random_state(draw):
    lead = draw(st.sampled_from([(3,), (2, 3)]))
    n = draw(st.integers(1, 6))
    seed = draw(st.integers(0, 2**31 - 1))
    g = torch.Generator().manual_seed(seed)
    scale = draw(st.sampled_from([1.0, 10.0, 1e6]))
    pos = (torch.rand(*lead, n, 2, generator=g) * 2 - 1) * scale
    prev = pos + torch.rand(*lead, n, 2, generator=g) * 0.25
    counts = torch.randint(0, n + 1, lead, generator=g)
    mask = torch.arange(n) < counts.unsqueeze(-1)
    pos = torch.where(mask.unsqueeze(-1), pos, torch.full_like(pos, PAD))
    td = hand_td(pos, mask=mask, prev=prev, vel=torch.randn(*lead, n, 2, generator=g))
    td[K.STEP_COUNT] = torch.randint(0, 30, (*lead, 1), generator=g)
    return td


@settings(max_examples=40, deadline=None)
@given(
    state=random_state(),
    name=st.sampled_from(sorted(FACTORIES)),
    start=st.integers(0, 15),
    length=st.one_of(st.none(), st.integers(0, 10)),
    targets=st.sampled_from(["all", "nearest", 1, 2, (0,)]),
    probability=st.sampled_from([1.0, 0.5]),
    seed=st.integers(0, 1000),
)
def test_properties_random_states(state, name, start, length, targets, probability, seed):
    end = None if length is None else start + length
    if isinstance(targets, int):
        targets = min(targets, state[K.OBS_POS].shape[-2])
    attack = FACTORIES[name](start_step=start, end_step=end, targets=targets, probability=probability, seed=seed)
    before = state.clone()
    out = attack(state.clone())
    mask, am = before[K.OBS_MASK], out[K.ATTACK_MASK]
    # Ground truth and own state never change.
    for k in (*K.TRUTH_KEYS, K.ROBOT_STATE, K.OBS_MASK, K.STEP_COUNT):
        assert torch.equal(out[k], before[k]), k
    # Attacked entries are real and inside the schedule window.
    step = before[K.STEP_COUNT]
    window = (step >= start) & (True if end is None else step <= end)
    assert not (am & ~(mask & window)).any()
    if targets == (0,):
        assert not am[..., 1:].any()
    if isinstance(targets, int) or targets == "nearest":
        assert (am.sum(-1) <= (1 if targets == "nearest" else targets)).all()
    # Entries not attacked (padding included) are untouched.
    keep = ~am.unsqueeze(-1)
    assert torch.equal(torch.where(keep, out[K.OBS_POS], 0), torch.where(keep, before[K.OBS_POS], 0))
    if name != "removal_vel":
        assert torch.equal(out[K.OBS_VEL], before[K.OBS_VEL])
    # No NaN from finite input.
    assert not torch.isnan(out[K.OBS_POS]).any()


@settings(max_examples=25, deadline=None)
@given(state=random_state(), name=st.sampled_from(sorted(FACTORIES)), bad=st.sampled_from([math.nan, math.inf, -math.inf]))
def test_non_finite_inputs_pass_through(state, name, bad):
    n = state[K.OBS_POS].shape[-2]
    for key, axis in ((K.OBS_POS, 0), (K.TRUE_POS, 0), (K.TRUE_PREV_POS, 1)):
        state[key].view(-1, n, 2)[0, 0, axis] = bad  # only the first robot view
    state[K.OBS_MASK].view(-1, n)[0, 0] = True
    out = FACTORIES[name](seed=0, start_step=0)(state.clone())  # must not raise
    assert torch.isnan(out[K.OBS_POS].view(-1, n, 2)[1:]).sum() == 0  # other views stay finite-in, no-NaN-out
    assert torch.equal(out[K.TRUE_POS].nan_to_num(), state[K.TRUE_POS].nan_to_num())


# --------------------------------------------------------------------------- schedule in an env
def test_table3_schedule_one_obstacle_steps_10_to_20():
    env = make_env(Biased(1.0, targets=1, start_step=10, end_step=20, seed=3), batch_size=3, n=4, lengths=[40] * 3)
    td = env.rollout(30, break_when_any_done=False)
    am = torch.cat([td[K.ATTACK_MASK][:, :1], td["next", K.ATTACK_MASK]], 1)  # t = 0..30, [B, T, N]
    per_step = am.sum(-1)
    assert (per_step[:, 10:21] == 1).all()
    assert (per_step[:, :10] == 0).all() and (per_step[:, 21:] == 0).all()
    victim = am[:, 10:21].float().argmax(-1)
    assert (victim == victim[:, :1]).all()  # the same obstacle for the whole window
    recv = torch.cat([td[K.OBS_POS][:, :1], td["next", K.OBS_POS]], 1)
    true = torch.cat([td[K.TRUE_POS][:, :1], td["next", K.TRUE_POS]], 1)
    changed = (recv != true).any(-1)
    assert torch.equal(changed, am)


def test_probability_per_step_rate():
    attack = Rotation(probability=0.3, seed=0)
    td = hand_td(torch.rand(200, 10, 2) + 5.0)
    am = attack(td)[K.ATTACK_MASK].float().mean().item()
    assert 0.25 < am < 0.35


def test_explicit_ids_skip_padding_rows():
    out = ZeroReplacement(targets=[1, 2])(hand_td(P, mask=M))  # row 2 is padding
    assert out[K.ATTACK_MASK].tolist() == [[False, True, False]]
    assert out[K.OBS_POS][0].tolist() == [[1.0, 2.0], [0.0, 0.0], [PAD, PAD]]


def test_k_targets_larger_than_count_attacks_all_real():
    out = ZeroReplacement(targets=3, seed=0)(hand_td(P, mask=M))  # k = 3 = N, count = 2
    assert out[K.ATTACK_MASK].tolist() == M.tolist()
    assert out["attack_zero_targets"].tolist() == M.tolist()  # min(k, count) real obstacles


def test_nearest_target_is_nearest_to_robot():
    pos = torch.tensor([[[3.0, 0.0], [0.0, -3.5], [PAD, PAD]]])
    td = hand_td(pos, mask=M)
    td[K.ROBOT_STATE][..., K.RS_PY] = -4.0
    out = ZeroReplacement(targets="nearest")(td)
    assert out[K.ATTACK_MASK].tolist() == [[False, True, False]]


# --------------------------------------------------------------------------- composition
class CopyReceived(Transform):
    """Stand-in defense: copies OBS_POS to RECEIVED_POS (reset and step)."""

    def _call(self, td: TensorDictBase) -> TensorDictBase:
        td.set(K.RECEIVED_POS, td.get(K.OBS_POS).clone())
        return td

    def _reset(self, td, td_reset):
        return self._call(td_reset)

    def transform_observation_spec(self, spec):
        spec[K.RECEIVED_POS] = spec[K.OBS_POS].clone()
        return spec


@pytest.mark.parametrize("attack_first", [True, False])
def test_compose_with_other_transforms_both_orders(attack_first):
    attack = ZeroReplacement()
    ts = [attack, CopyReceived(), RewardSum()] if attack_first else [RewardSum(), CopyReceived(), attack]
    env = TransformedEnv(MockCrowd(batch_size=2, n=3), Compose(*ts))
    check_env_specs(env)
    nxt = env.rollout(3, break_when_any_done=False)["next"]
    m = nxt[K.OBS_MASK]
    assert (nxt[K.OBS_POS][m] == 0).all() and nxt[K.ATTACK_MASK].equal(m)
    if attack_first:  # the copy sees the attacked positions
        assert (nxt[K.RECEIVED_POS][m] == 0).all()
    else:
        assert torch.equal(nxt[K.RECEIVED_POS], nxt[K.TRUE_POS])
    assert "episode_reward" in nxt.keys()


def test_two_attacks_compose_in_order_and_or_masks():
    pos = torch.tensor([[[1.0, 2.0], [3.0, 4.0], [PAD, PAD]]])
    a = Compose(Percentage(2.0), Shift(targets=[1]))
    out = a(hand_td(pos, mask=M))
    assert out[K.OBS_POS][0, :2].tolist() == [[2.0, 4.0], [7.0, 8.0]]
    b = Compose(Shift(targets=[1]), Percentage(2.0))
    out = b(hand_td(pos, mask=M))
    assert out[K.OBS_POS][0, :2].tolist() == [[2.0, 4.0], [8.0, 8.0]]
    out = Compose(ZeroReplacement(targets=[0]), Shift(targets=[1]))(hand_td(pos, mask=M))
    assert out[K.ATTACK_MASK].tolist() == [[True, True, False]]


# --------------------------------------------------------------------------- state, resets, seeds
def test_partial_reset_keeps_other_rows_state():
    lengths = [4, 9, 9]
    env = make_env(Delay(2, targets=1, seed=5), batch_size=3, n=5, lengths=lengths)
    td = env.rollout(8, break_when_any_done=False)
    tk, hk = "attack_delay_targets", "attack_delay_true_pos_history"
    targets = td[tk]  # [B, T, N] at the root (t = 0..7)
    # Rows 1 and 2 never reset: same targets all along, exactly one real obstacle.
    assert (targets[1:] == targets[1:, :1]).all()
    assert (targets.sum(-1) == 1).all() and not (targets & ~td[K.OBS_MASK]).any()
    # Row 0 reset after its 4th step: its history restarts at the new reset position.
    t_reset = int((td[K.STEP_COUNT][0, 1:, 0] == 0).nonzero()[0]) + 1  # root index of its 2nd episode
    assert t_reset == lengths[0]
    hist = td[hk][0, t_reset]
    assert torch.equal(hist, td[K.TRUE_POS][0, t_reset].unsqueeze(0).expand_as(hist))
    # The delay of rows 1 and 2 stays exact across row 0's reset.
    true = td[K.TRUE_POS]
    recv = td["next", K.OBS_POS]
    for t in range(2, 8):
        m = td["next", K.ATTACK_MASK][1:, t - 1]
        exp = true[1:, t - 2]  # next at index t-1 is time t; true at time t-2
        assert torch.equal(recv[1:, t - 1][m], exp[m])


def test_partial_reset_redraws_targets_of_reset_rows_only():
    env = make_env(Rotation(targets=1, seed=0), batch_size=4, n=6, lengths=[1, 50, 50, 50])
    td = env.rollout(20, break_when_any_done=False)
    tk = "attack_rotation_targets"
    assert (td[tk][1:] == td[tk][1:, :1]).all()
    assert len({tuple(x) for x in td[tk][0].int().tolist()}) > 1  # row 0 re-draws each episode


def test_determinism_with_fixed_seed():
    def run(seed):
        env = make_env(dae_training_mixture(seed=seed), batch_size=3, n=4, seed=1)
        return env.rollout(6, break_when_any_done=False)["next", K.OBS_POS]

    assert torch.equal(run(11), run(11))
    assert not torch.equal(run(11), run(12))


def test_multi_robot_shapes_and_independent_draws():
    env = make_env(Biased(1.0, seed=0), batch_size=2, n=3, num_robots=3)
    check_env_specs(env)
    td = env.rollout(4, break_when_any_done=False)
    nxt = td["next"]
    assert nxt[K.ATTACK_MASK].shape == (2, 4, 3, 3)
    noise = nxt[K.OBS_POS] - nxt[K.TRUE_POS]
    m = nxt[K.OBS_MASK]
    assert torch.equal(nxt[K.ATTACK_MASK], m)
    assert not torch.allclose(noise[:, :, 0], noise[:, :, 1])  # each robot's view gets its own draws
    env = make_env(Delay(2, targets=1, seed=0), batch_size=2, n=3, num_robots=2)
    check_env_specs(env)
    td = env.rollout(3, break_when_any_done=False)
    assert td["next", "attack_delay_true_pos_history"].shape == (2, 3, 2, 2, 3, 2)


# --------------------------------------------------------------------------- mixture
def test_mixture_per_sample_frequencies_and_formulas():
    pos = torch.rand(3000, 1, 2) + 1.0
    new, applied = AttackMixture([Percentage(2.0), ZeroReplacement(), Rotation()], weights=[2, 1, 1]).apply_tensors(
        pos, generator=torch.Generator().manual_seed(0)
    )
    is_pct = (new == 2 * pos).all(-1)
    is_zero = (new == 0).all(-1)
    is_rot = (new == pos.flip(-1)).all(-1)
    assert applied.all() and (is_pct | is_zero | is_rot).all()
    assert abs(is_pct.float().mean().item() - 0.5) < 0.05
    assert abs(is_zero.float().mean().item() - 0.25) < 0.05


def test_mixture_per_episode_is_constant_within_episode():
    mix = AttackMixture([Percentage(2.0), ZeroReplacement()], per="episode", seed=1)
    env = make_env(mix, batch_size=6, n=3, lengths=[20] * 6)
    nxt = env.rollout(6, break_when_any_done=False)["next"]
    m = nxt[K.OBS_MASK]
    zero = (nxt[K.OBS_POS] == 0).all(-1)
    frac = torch.where(m, zero.float(), torch.nan).nanmean(dim=(1, 2))
    assert ((frac == 0) | (frac == 1)).all()  # one attack per row's episode
    assert nxt["attack_mixture_choice"].shape == (6, 6, 1)


def test_dae_training_mixture_members():
    mix = dae_training_mixture(seed=0)
    assert [type(a) for a in mix.attacks] == [Biased, Percentage, ZeroReplacement]
    assert mix.attacks[0].scale == 1.0 and mix.attacks[1].factor == 2.0


@pytest.mark.parametrize("name", sorted(HELD_OUT))
def test_training_mixtures_refuse_held_out_attacks(name):
    held = make_attack(name, seed=0)
    assert held.held_out
    with pytest.raises(ConfigError, match=f"{name}.*held out"):
        AttackMixture([Biased(1.0), held])
    with pytest.raises(ConfigError, match="held out"):
        dae_training_mixture(seed=0).__class__([held], per="episode")
    mix = AttackMixture([Biased(1.0), held], allow_held_out=True, seed=0)  # an evaluation-only mixture
    assert mix.held_out and not dae_training_mixture().held_out
    assert {a.name for a in dae_training_mixture().attacks} <= TRAINING_ATTACKS


def test_mixture_declares_the_union_of_its_members_keys():
    mix = AttackMixture([PhysicalRemoval(copy_velocity=True), Delay(1), make_attack("repel")], allow_held_out=True)
    assert {K.OBS_VEL, K.TRUE_PREV_POS, K.ROBOT_STATE} <= set(mix.in_keys)
    assert K.OBS_VEL in mix.out_keys and mix.in_keys_inv == [] and mix.out_keys_inv == []
    assert K.OBS_VEL not in dae_training_mixture().out_keys


class ReadsUndeclared(PositionAttack):
    """A buggy user attack: reads OBS_VEL without declaring it."""

    name = "buggy"

    def corrupt(self, pos, true_pos, ctx):
        return pos + ctx.get(K.OBS_VEL)


class ReadsDeclared(ReadsUndeclared):
    def reads(self):
        return (K.OBS_VEL,)


def test_reading_an_undeclared_key_is_an_error():
    td = hand_td(P, mask=M, vel=torch.ones_like(P))
    with pytest.raises(KeyError, match="obstacle_vel.*not in its in_keys"):
        ReadsUndeclared()(td.clone())
    out = ReadsDeclared()(td.clone())
    assert out[K.OBS_POS][0, 0].tolist() == [2.0, 3.0] and K.OBS_VEL in ReadsDeclared().in_keys
    with pytest.raises(KeyError, match="obstacle_vel.*not in its in_keys"):  # the ctx.vel shortcut too
        _ctx().vel


def _ctx():
    from torchrl_daecrit.attacks import AttackContext

    return AttackContext(mask=M, active=M, generator=torch.Generator(), declared=frozenset({K.OBS_POS}))


def test_history_attacks_refuse_offline_use_without_their_state():
    with pytest.raises(ConfigError, match="attack_delay_true_pos_history"):
        Delay(3)(hand_td(P, mask=M))
    with pytest.raises(ConfigError, match="attack_freeze_frozen"):
        make_attack("freeze")(hand_td(P, mask=M))
    env = make_env(Delay(3, seed=0), batch_size=2, n=3)
    step = env.rollout(4, break_when_any_done=False)[:, -1]  # root of the last step holds the state
    out = Delay(3)(step.exclude("next").clone())  # with its state it works offline
    assert torch.equal(out[K.OBS_POS][out[K.ATTACK_MASK]], step["attack_delay_true_pos_history"][..., -1, :, :][out[K.ATTACK_MASK]])


# --------------------------------------------------------------------------- registry
def test_registry_and_make_attack():
    paper = {"none", "biased", "percentage", "zero", "delay", "rotation", "physical_removal"}
    assert set(ATTACKS) == paper | {"slow_drift", "freeze", "ghost_offset", "repel"}
    assert HELD_OUT == {"slow_drift", "freeze", "ghost_offset", "repel"} and TRAINING_ATTACKS == paper
    assert all(ATTACKS[n].held_out == (n in HELD_OUT) for n in ATTACKS)
    assert {SCALE_ARG[n] for n in ("slow_drift", "ghost_offset", "repel")} == {"rate", "offset", "distance"}
    drift = make_attack("slow_drift", 0.02, targets=1, start=3, end=9, probability=0.5, seed=1)
    assert drift.rate == 0.02 and drift.schedule == AttackSchedule(3, 9, 1, 0.5)
    assert make_attack("ghost_offset", 0.5).offset == 0.5 and make_attack("repel", 2.0).distance == 2.0
    assert make_attack("freeze", start=4).schedule.start_step == 4
    a = make_attack("biased", 2.0, targets=1, start=10, end=20, probability=0.5, seed=0)
    assert isinstance(a, Biased) and a.scale == 2.0
    assert a.schedule == AttackSchedule(10, 20, 1, 0.5)
    assert make_attack("percentage", 1.25).factor == 1.25 and make_attack("delay", 3).steps == 3
    assert make_attack("physical_removal", copy_velocity=True).copy_velocity


@pytest.mark.parametrize(
    "build, match",
    [
        (lambda: Biased(-1.0), "-1.0"),
        (lambda: Biased(math.nan), "nan"),
        (lambda: Percentage(math.inf), "inf"),
        (lambda: Delay(0), "got 0"),
        (lambda: Rotation(start_step=5, end_step=3), "end_step=3"),
        (lambda: Rotation(start_step=-1), "-1"),
        (lambda: Rotation(probability=1.5), "1.5"),
        (lambda: Rotation(targets="some"), "'some'"),
        (lambda: Rotation(targets=0), "targets=0"),
        (lambda: Rotation(targets=[1, 1]), r"\[1, 1\]"),
        (lambda: make_attack("laser"), "laser.*biased, delay, freeze, ghost_offset, none, percentage, "
                                       "physical_removal, repel, rotation, slow_drift, zero"),
        (lambda: make_attack("zero", scale=2.0), "scale=2.0"),
        (lambda: make_attack("freeze", scale=2.0), "scale=2.0"),
        (lambda: make_attack("biased", colour=2), "colour"),
        (lambda: make_attack("slow_drift", -0.1), "rate must be a finite number >= 0"),
        (lambda: AttackMixture([Rotation(), make_attack("slow_drift")]), "slow_drift.*held out"),
        (lambda: PhysicalRemoval(copy_velocity=1), "copy_velocity"),
        (lambda: AttackMixture([Rotation()], weights=[-1]), "-1"),
        (lambda: AttackMixture([Rotation()], per="step"), "'step'"),
        (lambda: make_env(Biased(targets=5), n=3).observation_spec, "targets=5.*N=3"),
        (lambda: make_env(Biased(targets=[0, 4]), n=3).observation_spec, "id 4"),
        (lambda: Biased(targets=4)(hand_td(P)), "targets=4"),
    ],
)
def test_bad_input_raises_config_error(build, match):
    with pytest.raises(ConfigError, match=match):
        build()


# --------------------------------------------------------------------------- the real env
def test_with_crowdnav_env():
    crowd = pytest.importorskip("torchrl_daecrit.envs.crowd")
    def build():
        base = crowd.CrowdNavEnv(batch_size=2, obstacles=(1, 3), action_mode="velocity", seed=0)
        return TransformedEnv(base, Compose(Delay(1, seed=0), Biased(0.0, targets=1, start_step=2, seed=0)))

    check_env_specs(build())
    env = build()
    td = env.rollout(6, _still, break_when_any_done=False)
    nxt = td["next"]
    # Delay on every real obstacle from step 1; the zero-scale Biased ORs one more mark (no-op value).
    torch.testing.assert_close(
        torch.where(nxt[K.OBS_MASK].unsqueeze(-1), nxt[K.OBS_POS], 0.0),
        torch.where(nxt[K.OBS_MASK].unsqueeze(-1), nxt[K.TRUE_PREV_POS], 0.0),
    )
    assert torch.equal(nxt[K.ATTACK_MASK], nxt[K.OBS_MASK])
    assert torch.equal(td[K.OBS_POS][:, 0], td[K.TRUE_POS][:, 0])  # reset observation is clean
    # Same world as without the attacks: robot state and truth untouched.
    plain = crowd.CrowdNavEnv(batch_size=2, obstacles=(1, 3), action_mode="velocity", seed=0)
    ref = plain.rollout(6, _still, break_when_any_done=False)["next"]
    for k in (K.ROBOT_STATE, *K.TRUTH_KEYS):
        assert torch.equal(nxt[k], ref[k]), k


def _still(td):
    return td.set(K.ACTION, torch.zeros(*td.batch_size, 2))


if __name__ == "__main__":
    pytest.main([__file__, "-q"])
