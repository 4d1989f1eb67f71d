"""Tests of the deployable defense (GatedDeadReckoning), its fit and the held-out attacks (docs/deployable-defense.md)."""
from __future__ import annotations

import math

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from tensordict import TensorDict
from torchrl.envs import Compose, TransformedEnv
from torchrl.envs.utils import check_env_specs

from mocks import LinearMockCrowd, feed_frames

from torchrl_daecrit import keys as K
from torchrl_daecrit.attacks import (
    ATTACKS,
    HELD_OUT,
    TRAINING_ATTACKS,
    Freeze,
    GhostOffset,
    Repel,
    SlowDrift,
    dae_training_mixture,
    make_attack,
)
from torchrl_daecrit.errors import ConfigError
from torchrl_daecrit.defenses import DEFENSE_NAMES, NoDefense, make_defense
from torchrl_daecrit.defenses.deployable import DeadReckoningModel, GatedDeadReckoning

torch.set_num_threads(1)
DT = 0.25
PAD = 55.0


# --------------------------------------------------------------------------- mock env
class LinearCrowd(LinearMockCrowd):
    """The shared mock (tests/mocks.py), never done, padding rows set to PAD."""

    def __init__(self, batch_size: int = 3, n: int = 4, robots: int = 1, seed: int = 0):
        super().__init__(batch_size, n, robots, lengths=None, seed=seed, pad=PAD, min_padding=1, dt=DT)


def _obs(pos, vel, t, mask=None, **extra) -> TensorDict:
    pos = torch.as_tensor(pos, dtype=torch.float32)
    vel = torch.as_tensor(vel, dtype=torch.float32).expand_as(pos).clone()
    lead = pos.shape[:-2]
    mask = torch.ones(pos.shape[:-1], dtype=torch.bool) if mask is None else mask
    return TensorDict({K.OBS_POS: pos, K.OBS_VEL: vel, K.OBS_MASK: mask,
                       K.STEP_COUNT: torch.full((*lead, 1), t, dtype=torch.int64), **extra}, batch_size=lead)


_feed = feed_frames


def _track(p0, v, steps, offsets=None):
    """Frames of one obstacle ``[1, 1, 2]`` moving with v; received = true + offsets[t]."""
    p0, v = torch.tensor(p0), torch.tensor(v)
    frames, truth = [], []
    for t in range(steps):
        p = p0 + DT * t * v
        truth.append(p.clone())
        recv = p if offsets is None else p + offsets(t)
        frames.append(_obs(recv.reshape(1, 1, 2), v.reshape(1, 1, 2) * (t > 0), t))
    return frames, truth


def _defense(**kw):
    return GatedDeadReckoning(DeadReckoningModel.kinematic(DT, **kw))


# --------------------------------------------------------------------------- contract
@pytest.mark.parametrize("robots", [1, 2])
def test_contract_specs_reset_step_padding_and_state(robots):
    env = TransformedEnv(LinearCrowd(robots=robots), _defense())
    check_env_specs(env)
    td = env.rollout(6, break_when_any_done=False)
    defense = env.transform
    lead = (3, 6) if robots == 1 else (3, 6, robots)
    for key in (K.RECEIVED_POS, K.DEFENSE_ACTIVE, *defense.state_keys):
        assert key in td.keys() and key in td["next"].keys(), key
    assert td[K.DEFENSE_ACTIVE].shape == (*lead, 4)
    nxt = td["next"]
    m, pad = nxt[K.OBS_MASK], ~nxt[K.OBS_MASK]
    torch.testing.assert_close(nxt[K.RECEIVED_POS], nxt[K.TRUE_POS])
    torch.testing.assert_close(nxt[K.OBS_POS][m], nxt[K.TRUE_POS][m], atol=1e-5, rtol=0)
    assert (nxt[K.OBS_POS][pad] == PAD).all() and not nxt[K.DEFENSE_ACTIVE][pad].any()
    assert not nxt[K.DEFENSE_ACTIVE][m].any()  # clean, consistent: every received value accepted
    torch.testing.assert_close(nxt[defense.state_key("prev_est")][m], nxt[K.OBS_POS][m])


def test_contract_applied_at_reset_and_at_step():
    env = TransformedEnv(LinearCrowd(), Compose(GhostOffset(1.0, seed=0), _defense()))
    td = env.reset()
    m = td[K.OBS_MASK]
    assert torch.equal(td[K.OBS_POS][m], td[K.RECEIVED_POS][m]) and not td[K.DEFENSE_ACTIVE].any()
    nxt = env.step(env.rand_action(td))["next"]
    m = nxt[K.OBS_MASK]
    assert nxt[K.DEFENSE_ACTIVE][m].all()  # every ghost rejected at the step
    torch.testing.assert_close(nxt[K.OBS_POS][m], nxt[K.TRUE_POS][m], atol=1e-5, rtol=0)
    assert (nxt[K.RECEIVED_POS][m] - nxt[K.TRUE_POS][m]).norm(dim=-1).min() > 0.99


def test_contract_partial_reset_keeps_other_rows():
    env = TransformedEnv(LinearCrowd(), _defense())
    defense = env.transform
    td = env.reset()
    for _ in range(3):
        td = env.step(env.rand_action(td))["next"].exclude(K.REWARD)
    before = td.select(*defense.state_keys).clone()
    td.set("_reset", torch.tensor([[False], [True], [False]]))
    after = env.reset(td)
    for key in defense.state_keys:
        torch.testing.assert_close(after[key][[0, 2]], before[key][[0, 2]])
    m = after[K.OBS_MASK][1]
    torch.testing.assert_close(after[defense.state_key("track")][1][m], after[K.RECEIVED_POS][1][m].double())
    assert not after[defense.state_key("corr")][1].any()


def test_contract_swap_in_compose_and_registry():
    env = TransformedEnv(LinearCrowd(), Compose(NoDefense(state_prefix="a"), NoDefense(state_prefix="b")))
    new = make_defense("deployable", checkpoint=None)
    assert isinstance(new, GatedDeadReckoning) and "deployable" in DEFENSE_NAMES
    env.transform.pop(1)
    env.transform.insert(1, new)
    check_env_specs(env)
    assert all(k in env.rollout(3)["next"].keys() for k in new.state_keys)


# --------------------------------------------------------------------------- behaviour
def test_gate_rejects_an_inconsistent_received_position():
    frames, truth = _track([1.0, 2.0], [0.5, -0.3], 6, offsets=lambda t: torch.tensor([0.0, 0.3]) * (t == 3))
    out = _feed(_defense(), frames)
    est = torch.stack([o[K.OBS_POS][0, 0] for o in out])
    torch.testing.assert_close(est, torch.stack(truth), atol=1e-6, rtol=0)
    assert out[3][K.DEFENSE_ACTIVE][0, 0] and not out[2][K.DEFENSE_ACTIVE][0, 0]
    # without the gate (tau huge) the same frame leaks into the estimate
    leak = _feed(_defense(tau=1e9, leash=1e9), frames)[3][K.OBS_POS][0, 0]
    assert (leak - truth[3]).norm() > 0.1


def test_consistent_received_position_is_accepted_with_the_bounded_gain():
    off = torch.tensor([0.004, 0.0])
    frames, truth = _track([0.0, 0.0], [1.0, 0.0], 3, offsets=lambda t: off * (t == 1))
    out = _feed(_defense(gain=0.5), frames)
    torch.testing.assert_close(out[1][K.OBS_POS][0, 0], truth[1] + 0.5 * off, atol=1e-6, rtol=0)
    assert not out[1][K.DEFENSE_ACTIVE][0, 0]


def test_leash_and_gain_stop_a_slow_drift_attacker():
    rate = torch.tensor([0.004, 0.0])  # below tau = 0.01 per step
    frames, truth = _track([0.0, 0.0], [0.3, 0.2], 120, offsets=lambda t: rate * t)
    dev = [float((o[K.OBS_POS][0, 0] - p).norm()) for o, p in zip(_feed(_defense(leash=0.05), frames), truth)]
    assert max(dev) <= 0.05 + 1e-5
    # a gain alone (no leash) is walked away: the estimate follows the ramp with a lag
    free = [float((o[K.OBS_POS][0, 0] - p).norm()) for o, p in zip(_feed(_defense(leash=1e9), frames), truth)]
    assert free[-1] > 0.4


def test_never_re_anchors_to_a_persistent_offset_track():
    frames, truth = _track([2.0, -1.0], [-0.4, 0.4], 60, offsets=lambda t: torch.tensor([0.7, 0.7]) * (t > 0))
    out = _feed(_defense(), frames)
    assert max(float((o[K.OBS_POS][0, 0] - p).norm()) for o, p in zip(out, truth)) < 1e-5
    assert all(bool(o[K.DEFENSE_ACTIVE][0, 0]) for o in out[1:])


def _stopping_robot(offset_after=None):
    """A robot moving with v = (0.8, 0): its last move uses an unreported command (0.5, 0.5), then v = 0."""
    v, cmd = torch.tensor([0.8, 0.0]), torch.tensor([0.5, 0.5])
    p, frames, truth = torch.tensor([0.0, 0.0]), [], []
    for t in range(10):
        if 0 < t < 5:
            p, rv = p + DT * v, v
        elif t == 5:
            p, rv = p + DT * cmd, torch.zeros(2)  # terminal step: moved, but reports v = 0
        else:
            rv = torch.zeros(2)
        recv = p if offset_after is None or t < 5 else p + offset_after(t)
        frames.append(_obs(recv.reshape(1, 1, 2), rv.reshape(1, 1, 2), t))
        truth.append(p.clone())
    return frames, truth


def test_stop_event_jump_is_applied_once_confirmed():
    frames, truth = _stopping_robot()
    out = _feed(_defense(), frames)
    assert out[5][K.DEFENSE_ACTIVE][0, 0]  # the unreported move is rejected at first ...
    for t in range(6, 10):  # ... and applied once the next observation confirms it
        torch.testing.assert_close(out[t][K.OBS_POS][0, 0], truth[t], atol=1e-6, rtol=0)
    off = _feed(GatedDeadReckoning(DeadReckoningModel.kinematic(DT), stop_radius=0.0), frames)
    assert (off[9][K.OBS_POS][0, 0] - truth[9]).norm() > 0.15  # without it the parked robot stays off


def test_stop_event_needs_confirmation_and_a_stop():
    # noise at the stop (a different offset on the next step) is not confirmed
    frames, truth = _stopping_robot(offset_after=lambda t: torch.tensor([0.05 if t % 2 else -0.05, 0.0]))
    out = _feed(_defense(), frames)
    assert out[5][GatedDeadReckoning().state_key("pend_on")][0, 0]  # a candidate was formed at the stop ...
    err = (out[9][K.OBS_POS][0, 0] - truth[9]).norm()
    assert err > 0.15  # ... but not confirmed: the estimate stays on the prediction
    # a constant offset within stop_radius on a moving obstacle (no stop) is never accepted
    frames, truth = _track([1.0, 0.0], [0.4, 0.1], 30, offsets=lambda t: torch.tensor([0.2, 0.0]) * (t > 0))
    out = _feed(_defense(), frames)
    assert max(float((o[K.OBS_POS][0, 0] - p).norm()) for o, p in zip(out, truth)) < 1e-5


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, 1e30])
def test_non_finite_inputs_give_finite_outputs_and_last_finite_velocity(bad):
    frames, truth = _track([0.0, 1.0], [0.8, 0.0], 8)
    frames[4][K.OBS_POS][0, 0, 1] = bad
    frames[5][K.OBS_VEL][0, 0, 0] = bad  # the velocity of step 5 is lost: the defense reuses step 4's
    out = _feed(_defense(), frames)
    for t, o in enumerate(out):
        assert torch.isfinite(o[K.OBS_POS]).all(), t
        for key in GatedDeadReckoning().state_keys:
            v = o[key]
            assert not v.is_floating_point() or torch.isfinite(v).all(), key
    assert out[4][K.DEFENSE_ACTIVE][0, 0]
    torch.testing.assert_close(out[5][K.OBS_POS][0, 0], truth[5], atol=1e-5, rtol=0)  # same v before and after


def test_first_valid_observation_anchors_the_track():
    frames, truth = _track([1.0, 1.0], [0.2, 0.0], 5, offsets=lambda t: torch.tensor([math.nan if t < 2 else 0.0, 0.0]))
    out = _feed(_defense(), frames)
    for t in (0, 1):  # never validly seen: no known track, so absent (NaN), not dead-reckoned from (0, 0)
        assert out[t][K.DEFENSE_ACTIVE][0, 0] and torch.isnan(out[t][K.OBS_POS]).all()
    for t in (2, 3, 4):
        torch.testing.assert_close(out[t][K.OBS_POS][0, 0], truth[t], atol=1e-6, rtol=0)


@settings(max_examples=30, deadline=None)
@given(values=st.lists(st.sampled_from([0.0, 1.5, -3.0, 1e7, 1e30, math.nan, math.inf, -math.inf]),
                       min_size=24, max_size=24))
def test_property_outputs_finite_for_any_mix_of_bad_positions_and_velocities(values):
    vals = torch.tensor(values, dtype=torch.float32).reshape(6, 2, 1, 2)
    frames = [_obs(vals[t, 0].unsqueeze(0), vals[t, 1].unsqueeze(0), t) for t in range(6)]
    valid = (torch.isfinite(vals[:, 0]) & (vals[:, 0].abs() <= 1e6)).all(-1).reshape(6)
    for t, o in enumerate(_feed(_defense(), frames)):
        if valid[: t + 1].any():  # finite from the first valid position on (a known track)
            assert torch.isfinite(o[K.OBS_POS]).all()
        else:  # before it no track is known: absent (NaN), docs/defenses.md "Unknown tracks"
            assert torch.isnan(o[K.OBS_POS]).all()


def test_never_reads_true_keys():
    defense = _defense()
    assert not set(K.TRUTH_KEYS) & set(defense.in_keys)
    frames, _ = _track([0.5, 0.5], [0.3, -0.2], 8, offsets=lambda t: torch.tensor([0.9, 0.0]) * (t % 2))
    garbage = {k: torch.full((1, 1, 2), 1e3 * (i + 1)) for i, k in enumerate(K.TRUTH_KEYS)}
    poisoned = [f.clone().update(garbage) for f in frames]
    a, b = _feed(_defense(), frames), _feed(_defense(), poisoned)
    for x, y in zip(a, b):
        assert torch.equal(x[K.OBS_POS], y[K.OBS_POS])


def test_real_env_with_an_attack_is_corrected_exactly():
    from torchrl_daecrit.attacks import Biased
    from torchrl_daecrit.envs import CrowdNavEnv

    for robots in (1, 2):
        env = TransformedEnv(CrowdNavEnv(batch_size=2, obstacles=(2, 4), num_robots=robots, seed=0),
                             Compose(Biased(1.0, seed=0), make_defense("deployable")))
        check_env_specs(env)
        nxt = env.rollout(10, break_when_any_done=False)["next"]
        m = nxt[K.OBS_MASK]
        err = (nxt[K.OBS_POS] - nxt[K.TRUE_POS]).norm(dim=-1)[m]
        assert err.max() < 1e-3 and (nxt[K.RECEIVED_POS] - nxt[K.TRUE_POS]).norm(dim=-1)[m].mean() > 0.5


def test_bad_arguments_raise_config_error():
    for build, match in [
        (lambda: DeadReckoningModel.kinematic(tau=0.0), "tau must be"),
        (lambda: DeadReckoningModel.kinematic(gain=1.5), "gain must be <= 1"),
        (lambda: DeadReckoningModel.kinematic(leash=math.inf), "leash must be"),
        (lambda: DeadReckoningModel([[math.nan, 0], [0, 1]], torch.eye(2)), "A must be finite"),
        (lambda: GatedDeadReckoning(max_speed=-1.0), "max_speed"),
        (lambda: GatedDeadReckoning(model="x"), "DeadReckoningModel"),
        (lambda: GatedDeadReckoning(stop_radius=-0.1), "stop_radius"),
    ]:
        with pytest.raises(ConfigError, match=match):
            build()


# --------------------------------------------------------------------------- checkpoint and fit
def test_fit_identifies_the_kinematic_model_and_round_trips(tmp_path):
    from torchrl_daecrit.training.config import load_config
    from torchrl_daecrit.training.fit_deployable import DeployableFitConfig, fit_deployable
    from torchrl_daecrit.training.orca_data import OrcaData

    g = torch.Generator().manual_seed(0)
    trajs = []
    for _ in range(30):
        v = torch.randn(12, 2, generator=g) * 0.5
        v[0] = 0.0
        p = torch.randn(1, 2, generator=g) + DT * torch.cumsum(v, 0)
        trajs.append(torch.cat([p, v], -1))
    data = OrcaData(*(torch.zeros(1, 2),) * 3, torch.zeros(1, dtype=torch.int64), trajs, 30, 0)
    model, report = fit_deployable(data, data, DeployableFitConfig(tau_min=0.02, leash_min=0.07))
    torch.testing.assert_close(model.A, torch.eye(2, dtype=torch.float64), atol=1e-6, rtol=0)
    torch.testing.assert_close(model.B, DT * torch.eye(2, dtype=torch.float64), atol=1e-6, rtol=0)
    assert (model.tau, model.leash) == (0.02, 0.07)  # clean residuals ~1e-7: the floors apply
    # the previous velocity explains the motion far worse (why the current one is used)
    assert report["val_residual_previous_velocity"]["mean"] > 100 * report["val_residual_current_velocity"]["mean"]
    model.save(tmp_path / "d.pt")
    back = DeadReckoningModel.load(tmp_path / "d.pt")
    assert back.config == model.config and torch.equal(back.A, model.A)
    (tmp_path / "bad.pt").write_bytes(b"truncated")
    with pytest.raises(ValueError, match="bad.pt"):
        DeadReckoningModel.load(tmp_path / "bad.pt")
    assert load_config("recipes/deployable.yaml").config["model"] == "deployable"


def test_shipped_checkpoint_is_small_and_loads():
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "checkpoints" / "deployable.pt"
    assert path.stat().st_size < 10_000
    defense = make_defense("deployable")
    m = defense.model
    torch.testing.assert_close(m.A, torch.eye(2, dtype=torch.float64), atol=1e-6, rtol=0)
    assert 0 < m.tau <= 0.05 and 0 < m.leash <= 0.1 and 0 < m.gain <= 1


# --------------------------------------------------------------------------- unseen attacks
def _env_frames(attack, steps=5, robot=(0.0, 0.0)):
    """Applies ``attack`` to a hand-built sequence (3 obstacles, uniform motion); returns (outs, truths)."""
    p0 = torch.tensor([[[1.0, 0.0], [0.0, 2.0], [-3.0, -1.0]]])
    v = torch.tensor([[[0.5, 0.0], [0.0, -0.5], [0.2, 0.2]]])
    rs = torch.zeros(1, 9)
    rs[0, 0], rs[0, 1] = robot
    outs, truths, prev = [], [], None
    for t in range(steps):
        p = p0 + DT * t * v
        td = _obs(p, v, t, **{K.TRUE_POS: p.clone(), K.ROBOT_STATE: rs.clone()})
        if prev is None:
            res = attack._reset(td.empty(), td)
        else:
            res = attack._step(prev, td)
        outs.append(res.clone())
        truths.append(p)
        prev = res
    return outs, truths


def test_held_out_attacks_are_unseen_by_training():
    held = {"slow_drift": SlowDrift, "freeze": Freeze, "ghost_offset": GhostOffset, "repel": Repel}
    assert HELD_OUT == set(held) and {n: ATTACKS[n] for n in held} == held
    assert not HELD_OUT & TRAINING_ATTACKS
    mixture_types = {type(a) for a in dae_training_mixture().attacks}
    assert not mixture_types & set(held.values())
    with pytest.raises(ConfigError, match="valid names: .*slow_drift"):
        make_attack("nope")
    for build in (lambda: SlowDrift(-1.0), lambda: GhostOffset(math.nan), lambda: Repel(True)):
        with pytest.raises(ConfigError, match="must be a finite number >= 0"):
            build()


def test_slow_drift_formula():
    outs, truths = _env_frames(SlowDrift(0.1, start_step=2, seed=0), steps=6)
    u = None
    for t, (o, p) in enumerate(zip(outs, truths)):
        off = o[K.OBS_POS] - p
        if t < 2:
            assert torch.equal(off, torch.zeros_like(off)) and not o[K.ATTACK_MASK].any()
            continue
        step_u = off / (0.1 * (t - 2 + 1))
        torch.testing.assert_close(step_u.norm(dim=-1), torch.ones(1, 3))
        u = step_u if u is None else u
        torch.testing.assert_close(step_u, u)  # one direction per entry for the whole episode
    assert (u[0, 0] - u[0, 1]).norm() > 1e-3  # entries draw their own directions


def test_freeze_formula():
    outs, truths = _env_frames(Freeze(start_step=2), steps=6)
    for t, o in enumerate(outs):
        expect = truths[t] if t < 2 else truths[1]
        torch.testing.assert_close(o[K.OBS_POS], expect)
    assert outs[3][K.ATTACK_MASK].all()


def test_ghost_offset_formula_is_velocity_consistent():
    outs, truths = _env_frames(GhostOffset(0.8, seed=3), steps=5)
    offs = [o[K.OBS_POS] - p for o, p in zip(outs, truths)]
    torch.testing.assert_close(offs[0], torch.zeros_like(offs[0]))
    for off in offs[1:]:
        torch.testing.assert_close(off, offs[1])
        torch.testing.assert_close(off.norm(dim=-1), torch.full((1, 3), 0.8))
    # received track moves exactly with the received velocity
    torch.testing.assert_close(outs[3][K.OBS_POS] - outs[2][K.OBS_POS], DT * outs[3][K.OBS_VEL])


def test_repel_formula():
    outs, truths = _env_frames(Repel(0.5), steps=3, robot=(0.0, 0.5))
    rel = truths[2] - torch.tensor([0.0, 0.5])
    expect = truths[2] + 0.5 * rel / rel.norm(dim=-1, keepdim=True)
    torch.testing.assert_close(outs[2][K.OBS_POS], expect)
    with pytest.raises(KeyError, match="robot_state"):
        Repel(0.5).apply_tensors(torch.ones(1, 2))
