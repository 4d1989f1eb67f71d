"""Unknown tracks in the defenses (docs/defenses.md, "Unknown tracks"; docs/sensing.md, "Missing, not zeroed").

An obstacle whose measurement is missing at reset (a sensing dropout or range limit: NaN and
``OBS_DETECTED`` False), or whose first received value is NaN/inf/huge, has no known track. Every
defense outputs it as NaN (absent for the planners), never as a made-up obstacle at the world
origin; its first valid measurement (re)acquires it exactly as a clean reset on that observation
would, and the known entries beside it are unaffected.
"""
from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import Compose, TransformedEnv

from mocks import feed_frames
from torchrl_daecrit import keys as K
from torchrl_daecrit.defenses import (
    DAE,
    DAEDefense,
    DeloreanDefense,
    KalmanDefense,
    NoDefense,
    PIDPiperDefense,
    PIDPiperLSTM,
    SSRDefense,
    make_defense,
)
from torchrl_daecrit.defenses.deployable import GatedDeadReckoning

torch.set_num_threads(1)
DT = 0.25


def _stub(module):
    """A freshly initialised model, the same weights at every call (without touching the global RNG)."""
    with torch.random.fork_rng():
        torch.manual_seed(0)
        return module()


DEFENSES = {
    "none": lambda: NoDefense(),
    "dae_oracle": lambda: DAEDefense(_stub(DAE), history="oracle"),
    "dae_recursive": lambda: DAEDefense(_stub(DAE), history="recursive"),
    "dae_received": lambda: DAEDefense(_stub(DAE), history="received"),
    "dae_shipped": lambda: make_defense("dae"),
    "kalman": lambda: make_defense("kalman"),
    "kalman_filterpy": lambda: KalmanDefense(backend="filterpy"),
    "ssr": lambda: make_defense("ssr"),
    "pid_piper": lambda: make_defense("pid_piper"),
    "pid_piper_stub": lambda: PIDPiperDefense(_stub(PIDPiperLSTM)),
    "delorean": lambda: DeloreanDefense(attack_start=1, attack_end=None),
    "deployable": lambda: make_defense("deployable"),
    "deployable_kinematic": lambda: GatedDeadReckoning(),
    "robust": lambda: make_defense("robust", sensing="lidar"),
    "ssr_kinematic": lambda: SSRDefense(),
}

# two obstacles on straight lines (far from the origin) and a padding row
P0 = torch.tensor([[[3.0, 2.0], [-2.5, 1.5], [9.0, 9.0]]])
V = torch.tensor([[[-0.4, 0.3], [0.5, 0.1], [0.0, 0.0]]])
MASK = torch.tensor([[True, True, False]])
T, ACQUIRE = 8, 3  # obstacle 0 is missing at steps 0..2 and measured from step 3


def _frame(t: int, missing=(), bad=math.nan) -> TensorDict:
    pos = P0 + DT * t * V
    vel = V * (t > 0)
    det = MASK.clone()
    pos, vel = pos.clone(), vel.clone()
    for j in missing:
        pos[0, j] = bad
        vel[0, j] = bad
        det[0, j] = False
    prev = P0 + DT * max(t - 1, 0) * V
    return TensorDict({
        K.OBS_POS: pos, K.OBS_VEL: vel, K.OBS_MASK: MASK.clone(), K.OBS_DETECTED: det,
        K.OBS_RADIUS: torch.full((1, 3), 0.3), K.STEP_COUNT: torch.full((1, 1), t, dtype=torch.int64),
        K.TRUE_PREV_POS: prev, K.TRUE_PREV_VEL: V * (t > 1), K.ATTACK_MASK: torch.zeros(1, 3, dtype=torch.bool),
    }, batch_size=[1])


_feed = feed_frames


@pytest.mark.parametrize("bad", [math.nan, math.inf, 1e30])
@pytest.mark.parametrize("name", sorted(DEFENSES))
def test_missing_at_reset_is_absent_then_acquired_as_at_a_clean_reset(name, bad):
    frames = [_frame(t, missing=(0,) if t < ACQUIRE else (), bad=bad) for t in range(T)]
    defense = DEFENSES[name]()
    out = _feed(defense, frames)
    known_key, prev_key = defense.state_key("known"), defense.state_key("prev_est")
    for t in range(ACQUIRE):  # no known track: NaN (absent), never the origin; active; prev_est NaN
        assert torch.isnan(out[t][K.OBS_POS][0, 0]).all(), (t, out[t][K.OBS_POS][0, 0])
        assert out[t][K.DEFENSE_ACTIVE][0, 0] and not out[t][known_key][0, 0]
        assert torch.isnan(out[t][prev_key][0, 0]).all()
    # acquired at its first valid measurement: the measurement passes through, as at a clean reset
    acq = out[ACQUIRE]
    assert acq[known_key][0, :2].all() and not acq[known_key][0, 2]
    assert torch.equal(acq[K.OBS_POS][0, 0], frames[ACQUIRE][K.OBS_POS][0, 0])
    assert not acq[K.DEFENSE_ACTIVE][0, 0]
    # ... and from there on it is exactly the track of a defense reset on that observation
    fresh = _feed(DEFENSES[name](), frames[ACQUIRE:])
    for a, b in zip(out[ACQUIRE:], fresh):
        for key in (K.OBS_POS, K.DEFENSE_ACTIVE, *defense.state_keys):
            torch.testing.assert_close(a[key][0, 0], b[key][0, 0], rtol=0, atol=0, msg=key)
        assert torch.isfinite(a[K.OBS_POS][0, :2]).all()
    # the known obstacle beside it is bit-identical to a run without any missing entry (no NaN leaks)
    clean = _feed(DEFENSES[name](), [_frame(t) for t in range(T)])
    for a, b in zip(out, clean):
        for key in (K.OBS_POS, K.DEFENSE_ACTIVE, *defense.state_keys):
            assert torch.equal(a[key][0, 1], b[key][0, 1]), key
        assert torch.equal(a[K.OBS_POS][0, 2], b[K.OBS_POS][0, 2])  # padding untouched


@pytest.mark.parametrize("name", sorted(DEFENSES))
def test_clean_reset_is_unchanged_and_every_track_known(name):
    """No invalid entry at reset (the paper's protocols): every real entry is known from the start."""
    defense = DEFENSES[name]()
    out = _feed(defense, [_frame(t) for t in range(T)])
    for o in out:
        assert torch.equal(o[defense.state_key("known")], MASK)
        assert torch.isfinite(o[K.OBS_POS]).all()
    assert torch.equal(out[0][K.OBS_POS], _frame(0)[K.OBS_POS])  # reset: the received positions pass through


def test_a_known_track_is_never_lost_and_an_overflowing_fallback_holds_the_last_estimate():
    # dt * v overflows float32: prev + dt * v is inf, so the track holds its last estimate (not zeros)
    defense = NoDefense(dt=1e36)
    frames = [_frame(0), _frame(1, missing=(0,)), _frame(2, missing=(0,))]
    frames[0].set(K.OBS_VEL, torch.full((1, 3, 2), 1e3))
    out = _feed(defense, frames)
    assert out[1][defense.state_key("known")][0, 0]
    torch.testing.assert_close(out[1][K.OBS_POS][0, 0], frames[0][K.OBS_POS][0, 0], rtol=0, atol=0)
    assert out[1][K.DEFENSE_ACTIVE][0, 0]
    # missing again: still known, coasting (its velocity was lost, so it stays in place)
    assert out[2][defense.state_key("known")][0, 0]
    torch.testing.assert_close(out[2][K.OBS_POS][0, 0], frames[0][K.OBS_POS][0, 0], rtol=0, atol=0)


@pytest.mark.parametrize("name", ["none", "kalman", "ssr", "pid_piper", "delorean", "deployable", "robust"])
def test_out_of_range_obstacles_are_absent_until_detected_in_the_env(name):
    """The whole stack: a range limit hides the far obstacles at reset; none of them is put at the origin."""
    from torchrl_daecrit.envs import CrowdNavEnv
    from torchrl_daecrit.sensing import RangeLimit

    kw = {"attack_start": 1, "attack_end": None} if name == "delorean" else {}
    defense = make_defense(name, **kw)
    env = TransformedEnv(CrowdNavEnv(batch_size=4, obstacles=(5, 8), action_mode="velocity", seed=1),
                         Compose(RangeLimit(4.0, seed=0), defense))
    td = env.reset()
    seen = torch.zeros_like(td[K.OBS_MASK])
    hidden_at_reset = td[K.OBS_MASK] & ~td[K.OBS_DETECTED]
    assert hidden_at_reset.any()
    acquired = 0
    for _ in range(12):
        det, mask, pos = td[K.OBS_DETECTED], td[K.OBS_MASK], td[K.OBS_POS]
        seen = seen | det
        assert torch.isnan(pos[mask & ~seen]).all()  # never measured: absent, not at (0, 0)
        assert torch.isfinite(pos[mask & seen]).all()  # measured once: a known track, finite
        assert torch.equal(td[defense.state_key("known")], mask & seen)
        acquired = int((hidden_at_reset & seen).sum())
        td = env.step(td.set(K.ACTION, torch.zeros(4, 2)))["next"]
    assert acquired > 0  # some hidden obstacle came into range and was acquired
