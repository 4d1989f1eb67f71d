"""Tests of the position defenses (torchrl_daecrit.defenses; Sec. V, VII-D) and their fits."""
from __future__ import annotations

import math
import shutil

import numpy as np
import pytest
import torch
from filterpy.kalman import KalmanFilter
from hypothesis import given, settings
from hypothesis import strategies as st
from tensordict import TensorDict
from torchrl.envs import Compose, TransformedEnv
from torchrl.envs.utils import check_env_specs

from mocks import LinearMockCrowd

from torchrl_daecrit import keys as K
from torchrl_daecrit.errors import ConfigError
from torchrl_daecrit.defenses import (
    DAE,
    DEFENSE_NAMES,
    DAEDefense,
    DeloreanDefense,
    KalmanDefense,
    NoDefense,
    PIDPiperDefense,
    PIDPiperLSTM,
    PositionDefense,
    SSRDefense,
    SSRModel,
    dae_loss,
    make_defense,
    shipped_checkpoint,
)

torch.set_num_threads(1)
PAD = 77.0  # value of padding rows in the mock env, so that any write to them shows
DT = 0.25


# --------------------------------------------------------------------------- mock env
class MockCrowd(LinearMockCrowd):
    """The shared mock (tests/mocks.py) with this file's defaults: 4 slots, lengths 6 + 2 i."""

    def __init__(self, batch_size: int = 4, n: int = 4, num_robots: int = 1, lengths=None, seed: int = 0):
        lengths = [6 + 2 * i for i in range(batch_size)] if lengths is None else lengths
        super().__init__(batch_size, n, num_robots, lengths=lengths, seed=seed, pad=PAD, min_padding=1, dt=DT)


# --------------------------------------------------------------------------- helpers
def _stub_dae() -> DAE:
    return DAE("leaky_relu")


DEFENSES = {
    "none": lambda: NoDefense(),
    "dae_oracle": lambda: DAEDefense(_stub_dae(), history="oracle"),
    "dae_recursive": lambda: DAEDefense(_stub_dae(), history="recursive"),
    "dae_received": lambda: DAEDefense(_stub_dae(), history="received"),
    "kalman": lambda: KalmanDefense(),
    "kalman_filterpy": lambda: KalmanDefense(backend="filterpy"),
    "ssr": lambda: SSRDefense(),
    "pid_piper": lambda: PIDPiperDefense(PIDPiperLSTM()),
    "delorean": lambda: DeloreanDefense(attack_start=2, attack_end=5),
}
ALWAYS_ON = {"dae_oracle", "dae_recursive", "dae_received", "kalman", "kalman_filterpy"}


def _obs_td(pos, vel=None, t=0, mask=None, **extra) -> TensorDict:
    """One hand-built observation ``[*b, N, 2]`` for ``forward`` use."""
    pos = torch.as_tensor(pos, dtype=torch.float32)
    vel = torch.zeros_like(pos) if vel is None else torch.as_tensor(vel, dtype=torch.float32)
    mask = torch.ones(pos.shape[:-1], dtype=torch.bool) if mask is None else mask
    lead = pos.shape[:-2]
    d = {K.OBS_POS: pos, K.OBS_VEL: vel, K.OBS_MASK: mask,
         K.STEP_COUNT: torch.full((*lead, 1), t, dtype=torch.int64), **extra}
    return TensorDict(d, batch_size=lead)


def _feed(defense: PositionDefense, frames: list[TensorDict]) -> list[TensorDict]:
    """Runs a defense over a sequence of observations: reset on the first, steps after."""
    out, state = [], None
    for i, td in enumerate(frames):
        td = td.clone()  # the defense writes in place; keep the caller's frames intact
        if i == 0:
            res = defense._reset(td.empty(), td)
        else:
            res = defense._step(state, td)
        out.append(res.clone())
        state = res
    return out


# --------------------------------------------------------------------------- contract
@pytest.mark.parametrize("name", sorted(DEFENSES))
@pytest.mark.parametrize("robots", [1, 2])
def test_contract_specs_reset_step_and_padding(name, robots):
    env = TransformedEnv(MockCrowd(batch_size=3, num_robots=robots), DEFENSES[name]())
    check_env_specs(env)
    td = env.rollout(8, break_when_any_done=False)
    lead = (3, 8) if robots == 1 else (3, 8, robots)
    defense = env.transform
    # applied at reset: the first frame carries the bookkeeping and state keys
    for key in (K.RECEIVED_POS, K.DEFENSE_ACTIVE, *defense.state_keys):
        assert key in td.keys(), key
        assert key in td["next"].keys(), key
    assert td[K.DEFENSE_ACTIVE].shape == (*lead, 4)
    # received copy = what the env sent; output at reset = received (no history yet)
    nxt = td["next"]
    torch.testing.assert_close(nxt[K.RECEIVED_POS], nxt[K.TRUE_POS])
    # padding rows untouched, outputs finite on real rows
    pad = ~nxt[K.OBS_MASK]
    assert (nxt[K.OBS_POS][pad] == PAD).all()
    assert torch.isfinite(nxt[K.OBS_POS][nxt[K.OBS_MASK]]).all()
    assert not nxt[K.DEFENSE_ACTIVE][pad].any()
    # at a step, the always-on defenses rewrite every real entry
    if name in ALWAYS_ON:
        assert nxt[K.DEFENSE_ACTIVE][nxt[K.OBS_MASK]].all()
    # the state follows the output
    prev_est = nxt[defense.state_key("prev_est")]
    torch.testing.assert_close(prev_est[nxt[K.OBS_MASK]], nxt[K.OBS_POS][nxt[K.OBS_MASK]])


@pytest.mark.parametrize("name", sorted(DEFENSES))
def test_contract_reset_output_is_received(name):
    env = TransformedEnv(MockCrowd(batch_size=2), DEFENSES[name]())
    td = env.reset()
    m = td[K.OBS_MASK]
    assert torch.equal(td[K.OBS_POS][m], td[K.RECEIVED_POS][m])
    assert not td[K.DEFENSE_ACTIVE].any()


@pytest.mark.parametrize("name", sorted(DEFENSES))
def test_contract_partial_reset_keeps_other_rows(name):
    env = TransformedEnv(MockCrowd(batch_size=3, lengths=[50, 50, 50]), DEFENSES[name]())
    defense = env.transform
    td = env.reset()
    for _ in range(4):
        td = env.step(env.rand_action(td))
        td = td["next"].clone()  # step_mdp-like: the next observation becomes the root
        td = td.exclude(K.REWARD)
    before = td.select(*defense.state_keys).clone()
    td.set("_reset", torch.tensor([[False], [True], [False]]))
    after = env.reset(td)
    for key in defense.state_keys:
        torch.testing.assert_close(after[key][[0, 2]], before[key][[0, 2]])
    assert after[K.STEP_COUNT][1].item() == 0
    # row 1 re-initialised from its new observation
    m = after[K.OBS_MASK][1]
    torch.testing.assert_close(after[defense.state_key("prev_est")][1][m], after[K.RECEIVED_POS][1][m])


@pytest.mark.parametrize("name", sorted(DEFENSES))
def test_contract_swap_in_compose(name):
    old = Compose(NoDefense(state_prefix="first"), NoDefense(state_prefix="old"))
    env = TransformedEnv(MockCrowd(batch_size=2), old)
    new = DEFENSES[name]()
    env.transform.pop(1)
    env.transform.insert(1, new)
    assert env.transform[1] is new and new.parent is not None
    check_env_specs(env)
    td = env.rollout(4, break_when_any_done=False)
    assert all(k in td["next"].keys() for k in new.state_keys)
    assert "old_prev_est" not in td.keys() and "first_prev_est" in td.keys()


def test_contract_with_real_env_and_attack():
    from torchrl_daecrit.attacks import Biased
    from torchrl_daecrit.envs import CrowdNavEnv

    for robots in (1, 2):
        for defense in (KalmanDefense(), DeloreanDefense(attack_start=1, attack_end=4), SSRDefense()):
            env = TransformedEnv(CrowdNavEnv(batch_size=2, obstacles=(1, 3), num_robots=robots, seed=0),
                                 Compose(Biased(1.0, seed=0), defense))
            check_env_specs(env)


def test_swap_is_one_line_and_registry_names():
    assert set(DEFENSE_NAMES) == {"none", "dae", "kalman", "ssr", "pid_piper", "delorean", "deployable", "robust"}
    kinds = {"none": NoDefense, "dae": DAEDefense, "kalman": KalmanDefense, "ssr": SSRDefense,
             "pid_piper": PIDPiperDefense, "delorean": DeloreanDefense}
    for name, cls in kinds.items():
        assert type(make_defense(name)) is cls
    assert make_defense("dae", history="recursive").history == "recursive"
    assert make_defense("kalman", checkpoint=None).model.A.equal(torch.eye(2, dtype=torch.float64))
    # the Kalman filter uses the identified SSR model as dynamics
    ssr = SSRModel.load(shipped_checkpoint("ssr"))
    assert make_defense("kalman").model.A.equal(ssr.A)
    with pytest.raises(ConfigError, match="valid names: none, dae, kalman, ssr, pid_piper, delorean"):
        make_defense("kalmann")
    with pytest.raises(ConfigError, match="needs a checkpoint"):
        make_defense("dae", checkpoint=None)


@pytest.mark.parametrize(
    "build, match",
    [
        (lambda: DAEDefense(DAE(), history="future"), "history must be one of"),
        (lambda: DAE(activation="gelu"), "activation must be one of"),
        (lambda: SSRDefense(threshold=1.0, off_threshold=2.0), "off_threshold"),
        (lambda: SSRDefense(window=0), "window"),
        (lambda: KalmanDefense(Q=-1.0), "Q must be symmetric positive"),
        (lambda: KalmanDefense(R=[[1.0, 2.0]]), "R must be a finite scalar or a 2x2"),
        (lambda: KalmanDefense(backend="numba"), "backend"),
        (lambda: DeloreanDefense(attack_start=5, attack_end=3), "attack_end"),
        (lambda: NoDefense(dt=0.0), "dt must be a positive"),
        (lambda: PIDPiperDefense(PIDPiperLSTM(), tau=0.0), "tau must be > 0"),
        (lambda: NoDefense(state_prefix="a b"), "state_prefix"),
        (lambda: NoDefense(max_abs=0), "max_abs"),
    ],
)
def test_bad_arguments_raise_config_error(build, match):
    with pytest.raises(ConfigError, match=match):
        build()


# --------------------------------------------------------------------------- non-finite
BAD = [math.nan, math.inf, -math.inf, 1e30]


@pytest.mark.parametrize("name", sorted(DEFENSES))
@pytest.mark.parametrize("bad", BAD)
def test_non_finite_received_positions_give_finite_outputs(name, bad):
    pos = torch.tensor([[[1.0, 2.0], [-1.0, 0.5], [3.0, 3.0]]])  # [1, 3, 2]
    vel = torch.tensor([[[0.5, 0.0], [0.0, -0.5], [0.2, 0.2]]])
    mask = torch.tensor([[True, True, False]])
    truth = {K.TRUE_PREV_POS: pos, K.TRUE_PREV_VEL: vel, K.ATTACK_MASK: torch.tensor([[True, False, False]])}
    frames = []
    for t in range(8):
        p = pos + DT * t * vel
        if t in (0, 3, 4, 6):
            p = p.clone()
            p[0, 0, 0] = bad  # obstacle 0
        frames.append(_obs_td(p, vel, t, mask, **truth))
    defense = DEFENSES[name]()
    for t, out in enumerate(_feed(defense, frames)):
        known = out[defense.state_key("known")]
        # obstacle 0 is invalid at reset: no known track (NaN, absent) until its valid value at t = 1
        assert known[0].tolist() == [t != 0, True, False], t
        tracked = known | ~mask  # the known tracks, and the padding row (never written)
        est = out[K.OBS_POS]
        assert torch.isfinite(est[tracked]).all(), (t, est)
        if t == 0:
            assert torch.isnan(est[0, 0]).all() and torch.isnan(out[defense.state_key("prev_est")][0, 0]).all()
        if t in (0, 3, 4, 6):
            assert out[K.DEFENSE_ACTIVE][0, 0], t
        for key in defense.state_keys:
            v = out[key]
            assert not v.is_floating_point() or torch.isfinite(v[tracked]).all(), key


@settings(max_examples=30, deadline=None)
@given(
    name=st.sampled_from(sorted(DEFENSES)),
    values=st.lists(st.sampled_from([0.0, 1.5, -3.0, 1e7, math.nan, math.inf, -math.inf]), min_size=12, max_size=12),
)
def test_property_outputs_finite_for_any_mix_of_bad_inputs(name, values):
    defense = DEFENSES[name]()
    vals = torch.tensor(values, dtype=torch.float32).reshape(6, 1, 2)  # 6 steps, 1 obstacle
    frames = [_obs_td(vals[t].unsqueeze(0), torch.ones(1, 1, 2), t,
                      **{K.TRUE_PREV_POS: torch.zeros(1, 1, 2), K.TRUE_PREV_VEL: torch.ones(1, 1, 2)})
              for t in range(6)]
    valid = (torch.isfinite(vals) & (vals.abs() <= 1e6)).all(-1).reshape(6)
    for t, out in enumerate(_feed(defense, frames)):
        # finite from the first valid value on; before it the track is unknown: NaN (absent), never zeros
        if valid[: t + 1].any():
            assert torch.isfinite(out[K.OBS_POS]).all()
        else:
            assert torch.isnan(out[K.OBS_POS]).all() and out[K.DEFENSE_ACTIVE].all()


# --------------------------------------------------------------------------- Kalman
def _filterpy_reference(z_seq, u_seq, ok_seq, F, B, Q, R, P0):
    """An independent filterpy loop over one track."""
    kf = KalmanFilter(dim_x=2, dim_z=2, dim_u=3)
    kf.F, kf.B, kf.H, kf.Q, kf.R = F, B, np.eye(2), Q, R
    kf.x, kf.P = z_seq[0].reshape(2, 1).astype(np.float64), P0.copy()
    out = [kf.x.reshape(2).copy()]
    for z, u, ok in zip(z_seq[1:], u_seq[:-1], ok_seq[1:]):
        kf.predict(u=np.array([[u[0]], [u[1]], [1.0]]))
        if ok:
            kf.update(z.reshape(2, 1).astype(np.float64))
        out.append(kf.x.reshape(2).copy())
    return np.stack(out)


@pytest.mark.parametrize("backend", ["torch", "filterpy"])
def test_kalman_matches_filterpy_to_1e5(backend):
    g = torch.Generator().manual_seed(3)
    T, B, N = 30, 2, 3
    model = SSRModel([[0.99, 0.01], [-0.02, 1.0]], [[0.25, 0.0], [0.01, 0.24]], [0.001, -0.002])
    Q, R, P0 = [[0.06, 0.01], [0.01, 0.05]], 1.0, 0.01
    kf = KalmanDefense(model, Q=Q, R=R, P0=P0, backend=backend)
    true = torch.cumsum(torch.randn(T, B, N, 2, generator=g) * 0.2, 0) + 2.0
    z = true + torch.randn(T, B, N, 2, generator=g)
    vel = torch.randn(T, B, N, 2, generator=g)
    ok = torch.rand(T, B, N, generator=g) > 0.1
    ok[0] = True
    z_in = torch.where(ok.unsqueeze(-1), z, torch.full_like(z, math.nan))
    outs = _feed(kf, [_obs_td(z_in[t], vel[t], t) for t in range(T)])
    est = torch.stack([o[K.OBS_POS] for o in outs])  # [T, B, N, 2]
    Bm = np.concatenate([model.B.numpy(), model.c.numpy()[:, None]], 1)
    for b in range(B):
        for j in range(N):
            ref = _filterpy_reference(z[:, b, j].double().numpy(), vel[:, b, j].double().numpy(), ok[:, b, j].numpy(),
                                      model.A.numpy(), Bm, np.array(Q), np.eye(2) * R, np.eye(2) * P0)
            np.testing.assert_allclose(est[:, b, j].double().numpy(), ref, atol=1e-5, rtol=0)
    # and it filters: under the noise, the estimate beats the raw measurement
    assert (est[5:] - true[5:]).norm(dim=-1).mean() < (z[5:] - true[5:]).norm(dim=-1).mean()


# --------------------------------------------------------------------------- SSR
def test_ssr_switches_after_threshold_and_back_after_residual_falls():
    ssr = SSRDefense(SSRModel.kinematic(DT), threshold=1.0, window=4, off_threshold=0.5, off_steps=2)
    v = torch.tensor([[[1.0, 0.0]]])
    T = 18
    true = [torch.tensor([[[DT * t, 0.0]]]) for t in range(T)]
    offsets = {2: 0.45, 8: 1.2, 9: 1.2}  # a sub-threshold glitch, then a 2-step attack
    frames = [_obs_td(true[t] + torch.tensor([0.0, offsets.get(t, 0.0)]), v, t) for t in range(T)]
    outs = _feed(ssr, frames)
    rec = [bool(o["ssr_recovery"][0, 0]) for o in outs]
    total = [float(o["ssr_residuals"][0, 0].sum()) for o in outs]
    # the glitch accumulates 0.45 + 0.45 = 0.9 <= 1: the sensor stays trusted
    assert total[3] == pytest.approx(0.9, abs=1e-5) and not any(rec[:8])
    for t in range(8):
        torch.testing.assert_close(outs[t][K.OBS_POS], frames[t][K.OBS_POS])
    # t = 8: the window sum crosses 1 -> the model prediction replaces the sensor
    assert rec[8] and total[8] == pytest.approx(1.2, abs=1e-5)
    torch.testing.assert_close(outs[8][K.OBS_POS], true[8])
    for t in range(9, 14):
        assert rec[t] and outs[t][K.DEFENSE_ACTIVE][0, 0]
        torch.testing.assert_close(outs[t][K.OBS_POS], outs[t - 1][K.OBS_POS] + DT * v)
    # the attack ends at t = 10; t = 12 drops t = 8 from the window, t = 13 drops t = 9:
    # two steps below 0.5 (t = 13, 14) -> back to the sensor at t = 14
    assert total[12] == pytest.approx(1.2, abs=1e-5) and total[13] < 0.5 and total[14] < 0.5
    assert not rec[14] and not any(rec[14:])
    torch.testing.assert_close(outs[14][K.OBS_POS], frames[14][K.OBS_POS])
    assert not outs[14][K.DEFENSE_ACTIVE][0, 0]


def test_ssr_fit_recovers_known_model():
    g = torch.Generator().manual_seed(0)
    A, B, c = torch.tensor([[0.99, 0.0], [0.0, 0.98]]), 0.25 * torch.eye(2), torch.tensor([0.01, -0.02])
    p = torch.randn(500, 2, generator=g) * 3
    v = torch.randn(500, 2, generator=g)
    model, stats = SSRModel.fit(p, v, p @ A.T + v @ B.T + c)
    torch.testing.assert_close(model.A.float(), A, atol=1e-5, rtol=0)
    torch.testing.assert_close(model.B.float(), B, atol=1e-5, rtol=0)
    torch.testing.assert_close(model.c.float(), c, atol=1e-5, rtol=0)
    assert stats["residual_max"] < 1e-5


# --------------------------------------------------------------------------- Delorean
def test_delorean_replays_exactly_the_buffered_increments():
    W, start, end = 4, 8, 14
    dl = DeloreanDefense(window=W, attack_start=start, attack_end=end)
    T = 18
    incs = torch.tensor([[0.1 * (t % 5), 0.05 * t - 0.3] for t in range(T)])  # varied motion
    true = torch.cumsum(incs, 0)
    frames = []
    for t in range(T):
        attacked = start <= t <= end and t != 10  # the attack mask may drop a step: the replay is latched
        recv = true[t] + (torch.tensor([5.0, -5.0]) if attacked else 0.0)
        frames.append(_obs_td(recv.reshape(1, 1, 2), torch.zeros(1, 1, 2), t,
                              **{K.ATTACK_MASK: torch.tensor([[attacked]])}))
    outs = _feed(dl, frames)
    est = torch.stack([o[K.OBS_POS][0, 0] for o in outs])
    torch.testing.assert_close(est[:start], true[:start])  # trusted before the window
    buffered = [true[t] - true[t - 1] for t in range(start - W, start)]  # the last W trusted increments, oldest first
    expected = true[start - 1].clone()
    for k, t in enumerate(range(start, end + 1)):
        expected = expected + buffered[k % W]
        torch.testing.assert_close(est[t], expected, atol=1e-6, rtol=0)
        assert outs[t][K.DEFENSE_ACTIVE][0, 0]
    torch.testing.assert_close(est[end + 1:], true[end + 1:])  # the sensor is trusted again after the window
    assert not outs[end + 1][K.DEFENSE_ACTIVE].any()


def test_delorean_outside_window_ignores_attack_mask():
    dl = DeloreanDefense(window=3, attack_start=5, attack_end=6)
    frames = [_obs_td(torch.full((1, 1, 2), float(t)), t=t, **{K.ATTACK_MASK: torch.ones(1, 1, dtype=torch.bool)})
              for t in range(5)]
    outs = _feed(dl, frames)
    assert not any(bool(o[K.DEFENSE_ACTIVE].any()) for o in outs)


# --------------------------------------------------------------------------- DAE
class _Predictor(DAE):
    """A DAE stand-in that ignores p̃_t: p̂_t = p_{t-1} + dt v_{t-1} (what the fitted DAE learns, §5.4)."""

    def forward(self, z):
        return torch.cat([z[..., :4], z[..., 0:2] + DT * z[..., 2:4]], -1)


def test_dae_history_modes_feed_the_right_previous_state():
    v = torch.tensor([[[1.0, 0.0]]])
    true = [torch.tensor([[[DT * t, 0.0]]]) for t in range(4)]
    recv = [true[0], true[1] + 3.0, true[2] + 3.0, true[3] + 3.0]  # persistent attack from t=1
    frames = [_obs_td(recv[t], v, t, **{K.TRUE_PREV_POS: true[max(t - 1, 0)],
                                        K.TRUE_PREV_VEL: v if t else torch.zeros_like(v)}) for t in range(4)]
    out = {h: [o[K.OBS_POS] for o in _feed(DAEDefense(_Predictor(), history=h), frames)] for h in
           ("oracle", "recursive", "received")}
    for t in (1, 2, 3):
        torch.testing.assert_close(out["oracle"][t], true[t])  # true p_{t-1} + dt v
        torch.testing.assert_close(out["recursive"][t], true[t])  # own previous output (drift-free here)
        torch.testing.assert_close(out["received"][t], recv[t - 1] + DT * v)  # previous received (attacked)
    with pytest.raises(KeyError, match="history='oracle'"):
        _feed(DAEDefense(_Predictor(), history="oracle"), [_obs_td(recv[t], v, t) for t in range(2)])


def test_dae_architecture_and_loss():
    m = DAE()
    enc = [l.out_features for l in m.encoder if isinstance(l, torch.nn.Linear)]
    dec = [l.out_features for l in m.decoder if isinstance(l, torch.nn.Linear)]
    assert m.encoder[0].in_features == 6 and enc == [5, 4, 3] and dec == [4, 5, 6]
    z = torch.zeros(2, 6)
    z_hat = z.clone()
    z_hat[0, 4:6] = torch.tensor([3.0, 4.0])  # ||.|| = 5 on one of two samples
    loss, l_rec, l_pos = dae_loss(z, z_hat, lam=8.0)
    assert l_rec.item() == pytest.approx(2.5) and l_pos.item() == pytest.approx(2.5)
    assert loss.item() == pytest.approx(2.5 + 8 * 2.5)


def test_shipped_oracle_dae_clean_error_on_orca_data_below_015():
    from torchrl_daecrit.envs import CrowdNavEnv, OrcaPolicy

    env = TransformedEnv(CrowdNavEnv(batch_size=8, obstacles=(1, 10), seed=4242, action_mode="velocity"),
                         DAEDefense.from_checkpoint(shipped_checkpoint("dae"), history="oracle"))
    with torch.no_grad():
        td = env.rollout(40, OrcaPolicy(), break_when_any_done=False)
    nxt = td["next"]
    err = torch.linalg.vector_norm(nxt[K.OBS_POS] - nxt[K.TRUE_POS], dim=-1)
    sel = nxt[K.OBS_MASK] & (nxt[K.STEP_COUNT] >= 1)
    assert sel.sum() > 500
    assert err[sel].mean() < 0.15


# --------------------------------------------------------------------------- PID-Piper
def test_pid_piper_cusum_enters_and_leaves_recovery():
    model = PIDPiperLSTM()
    for p in model.parameters():
        torch.nn.init.zeros_(p)  # increment 0: the prediction holds the newest history position
    pp = PIDPiperDefense(model, tau=1.0, drift=0.1, release=0.1)
    offsets = {3: 0.6, 4: 1.3, 5: 2.0, 6: 0.65, 7: 0.65, 8: 0.65}
    frames = [_obs_td(torch.tensor([[[offsets.get(t, 0.0), 0.0]]]), t=t) for t in range(9)]
    outs = _feed(pp, frames)
    rec = [bool(o["pidp_recovery"][0, 0]) for o in outs]
    cus = [float(o["pidp_cusum"][0, 0]) for o in outs]
    x = [float(o[K.OBS_POS][0, 0, 0]) for o in outs]
    # t=3: r = 0.6, S = 0.5 <= tau: the received value passes
    assert not rec[3] and cus[3] == pytest.approx(0.5) and x[3] == pytest.approx(0.6)
    # t=4: r = 0.7, S = 1.1 > tau: recovery, the prediction (0.6) replaces 1.3
    assert rec[4] and cus[4] == pytest.approx(1.1) and x[4] == pytest.approx(0.6)
    assert rec[5] and x[5] == pytest.approx(0.6) and outs[5][K.DEFENSE_ACTIVE][0, 0]
    # t=6: r = 0.05 < b + release: back to the sensor, S cleared
    assert not rec[6] and cus[6] == 0.0 and x[6] == pytest.approx(0.65)
    assert not any(rec[6:])


# --------------------------------------------------------------------------- checkpoints
@pytest.mark.parametrize("name, load", [("dae", DAE.load), ("ssr", SSRModel.load), ("pid_piper", PIDPiperLSTM.load)])
def test_shipped_checkpoints_load_small_and_weights_only(name, load):
    path = shipped_checkpoint(name)
    assert path.stat().st_size < 100_000 and path.with_suffix(".json").is_file()
    payload = torch.load(path, weights_only=True)
    assert {"schema", "version", "config", "state_dict"} <= set(payload)
    assert load(path) is not None


def test_truncated_checkpoint_error_names_the_file(tmp_path):
    bad = tmp_path / "dae_truncated.pt"
    data = shipped_checkpoint("dae").read_bytes()
    bad.write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match="dae_truncated.pt.*truncated"):
        DAEDefense.from_checkpoint(bad)
    with pytest.raises(FileNotFoundError, match="missing.pt"):
        DAEDefense.from_checkpoint(tmp_path / "missing.pt")


def test_mismatched_checkpoint_errors_name_the_file(tmp_path):
    other = tmp_path / "ssr_as_dae.pt"
    shutil.copy(shipped_checkpoint("ssr"), other)
    with pytest.raises(ValueError, match="ssr_as_dae.pt.*schema 'torchrl_daecrit.ssr'"):
        DAE.load(other)
    # right schema, wrong tensors
    payload = torch.load(shipped_checkpoint("dae"), weights_only=True)
    payload["state_dict"]["encoder.0.weight"] = torch.zeros(7, 6)
    wrong = tmp_path / "dae_shapes.pt"
    torch.save(payload, wrong)
    with pytest.raises(ValueError, match="dae_shapes.pt.*does not match DAE"):
        DAE.load(wrong)
    payload["version"] = 99
    torch.save(payload, wrong)
    with pytest.raises(ValueError, match="dae_shapes.pt.*version 99"):
        DAE.load(wrong)
    torch.save({"weights": torch.zeros(3)}, wrong)
    with pytest.raises(ValueError, match="dae_shapes.pt.*not a torchrl_daecrit checkpoint"):
        PIDPiperDefense.from_checkpoint(wrong)


def test_save_load_roundtrip_is_atomic_and_exact(tmp_path):
    m = DAE("relu", standardise=False)
    path = tmp_path / "sub" / "m.pt"
    m.save(path, meta={"note": "x"})
    assert [p.name for p in path.parent.iterdir()] == ["m.pt"]  # no temp file left
    m2 = DAE.load(path)
    assert m2.activation == "relu" and not m2.standardise
    z = torch.randn(5, 6, generator=torch.Generator().manual_seed(0))
    torch.testing.assert_close(m(z), m2(z))


# --------------------------------------------------------------------------- data + fits
@pytest.fixture(scope="module")
def small_data():
    from torchrl_daecrit.training.orca_data import collect_orca_data

    return collect_orca_data(1500, seed=5, batch_size=8, chunk_steps=30), collect_orca_data(800, seed=6, batch_size=8,
                                                                                           chunk_steps=30)


def test_orca_data_is_consistent_and_seeded(small_data):
    from torchrl_daecrit.training.orca_data import collect_orca_data

    train, _ = small_data
    assert len(train) >= 1500 and train.z.shape == (len(train), 6)
    # every trajectory transition is a sample (p_{t-1}, v_{t-1}, p_t)
    tr = train.trajectories[0]
    z_tr = torch.cat([tr[:-1, 0:2], tr[:-1, 2:4], tr[1:, 0:2]], -1)
    d = torch.cdist(z_tr.double(), train.z.double(), compute_mode="donot_use_mm_for_euclid_dist").min(-1).values
    assert (d < 1e-6).all()
    # kinematics: p_t ~ p_{t-1} + dt v_{t-1} up to the velocity change within one step
    assert (train.p - train.p_prev - DT * train.v_prev).norm(dim=-1).mean() < 0.05
    again = collect_orca_data(1500, seed=5, batch_size=8, chunk_steps=30)
    assert torch.equal(again.z, train.z)


def test_training_corruptions_are_the_papers_three():
    from torchrl_daecrit.training.fit_dae import TRAINING_ATTACKS, corrupt

    p = torch.tensor([[1.0, -2.0], [3.0, 0.5]])
    g = torch.Generator().manual_seed(0)
    assert TRAINING_ATTACKS == ("biased1", "percentage2", "zero")
    torch.testing.assert_close(corrupt(p, "percentage2", g), 2 * p)
    torch.testing.assert_close(corrupt(p, "zero", g), torch.zeros_like(p))
    noise = corrupt(torch.zeros(4000, 2), "biased1", g)
    assert abs(noise.std().item() - 1.0) < 0.05
    with pytest.raises(ValueError, match="unknown training attack"):
        corrupt(p, "rotation", g)


def test_fit_dae_keeps_best_clean_validation_seed(small_data):
    from torchrl_daecrit.training.fit_dae import DAEFitConfig, fit_dae

    train, val = small_data
    model, report = fit_dae(train, val, DAEFitConfig(updates=30, seeds=3, log_every=10))
    vals = [r["val_l_pos"]["clean"] for r in report["runs"]]
    assert report["best_val_l_pos"] == min(vals) and report["best_seed"] == vals.index(min(vals))
    log = report["runs"][0]["log"]
    assert len(log) == 4 and {"loss", "l_rec", "l_pos", "attack"} <= set(log[0])
    with torch.no_grad():
        l_pos = dae_loss(val.z, model(val.z))[2].item()
    assert l_pos == pytest.approx(min(vals), rel=1e-5)
    # seeded: the same config gives the same weights
    model2, _ = fit_dae(train, val, DAEFitConfig(updates=30, seeds=3, log_every=10))
    assert all(torch.equal(a, b) for a, b in zip(model.state_dict().values(), model2.state_dict().values()))


def test_fit_pid_piper_and_ssr_small(small_data):
    from torchrl_daecrit.training.fit_pid_piper import PIDPiperFitConfig, fit_pid_piper
    from torchrl_daecrit.training.fit_ssr import fit_ssr

    train, val = small_data
    model, report = fit_pid_piper(train, val, PIDPiperFitConfig(updates=40, seeds=1, batch_size=64))
    assert float(model.drift) == pytest.approx(report["runs"][0]["val"]["p99_t_ge_2"])
    ssr, rep = fit_ssr(train, val)
    assert rep["val"]["residual_mean"] < 0.05
    torch.testing.assert_close(ssr.B, 0.25 * torch.eye(2, dtype=torch.float64), atol=0.02, rtol=0)


def test_fit_cli_writes_checkpoint_and_sidecar(tmp_path):
    import json

    from torchrl_daecrit.cli import main

    out = tmp_path / "ssr.pt"
    recipe = tmp_path / "ssr.yaml"
    recipe.write_text("stage: dae\nmodel: ssr\nout: never.pt\n")
    assert main(["train", str(recipe), f"out={out}", "samples=300", "val_samples=200", "--quiet"]) == 0
    side = json.loads(out.with_suffix(".json").read_text())
    assert side["command"] == f"daecrit train {recipe} out={out} samples=300 val_samples=200"
    assert side["data"]["train"]["samples"] >= 300 and "residual_mean" in side["summary"]["val"]
    assert isinstance(SSRDefense.from_checkpoint(out).model, SSRModel)


def test_fit_recipe_overrides_and_unknown_keys(tmp_path):
    from torchrl_daecrit.training.config import load_config

    recipe = tmp_path / "dae.yaml"
    recipe.write_text("stage: dae\nmodel: dae\nout: checkpoints/dae.pt\nseeds: 10\n")
    cfg = load_config(str(recipe), ["seeds=3", "standardise=false", "out=x.pt"]).config
    assert (cfg["seeds"], cfg["standardise"], cfg["out"], cfg["samples"]) == (3, False, "x.pt", 138_500)
    with pytest.raises(ValueError, match="unknown config key 'sedes'"):
        load_config(str(recipe), ["sedes=3"])
    with pytest.raises(ValueError, match="'seeds' must be an integer"):
        load_config(str(recipe), ["seeds=many"])
    recipe.write_text("stage: dae\nmodel: transformer\nout: k.pt\n")
    with pytest.raises(ValueError, match="'model'='transformer' is not allowed"):
        load_config(str(recipe))


# --------------------------------------------------------------------------- declared keys and state hooks
class _ReadsTruth(NoDefense):
    """A buggy defense: reads TRUE_POS without declaring it in oracle_keys."""

    def advance_state(self, inp, state):
        return inp.get(K.TRUE_POS), inp.mask.clone(), {}


class _DeclaresTruth(_ReadsTruth):
    oracle_keys = (K.TRUE_POS,)


def test_defense_reads_only_declared_keys_and_declares_its_writes():
    env = TransformedEnv(LinearMockCrowd(batch_size=2, n=3), _ReadsTruth())
    with pytest.raises(KeyError, match="true_obstacle_pos.*not in its in_keys"):
        env.rollout(2)
    env = TransformedEnv(LinearMockCrowd(batch_size=2, n=3), _DeclaresTruth())
    nxt = env.rollout(2)["next"]
    assert torch.equal(nxt[K.OBS_POS][nxt[K.OBS_MASK]], nxt[K.TRUE_POS][nxt[K.OBS_MASK]])
    d = make_defense("dae", history="oracle")
    assert {K.TRUE_PREV_POS, K.TRUE_PREV_VEL} <= set(d.in_keys)
    assert K.TRUE_PREV_POS not in make_defense("dae", history="recursive").in_keys
    assert d.out_keys == [K.OBS_POS, K.RECEIVED_POS, K.DEFENSE_ACTIVE, *d.state_keys] and d.in_keys_inv == []
    specs = d.state_specs(env.observation_spec[K.OBS_POS])
    assert list(specs) == d.state_keys and specs["dae_prev_recv"].shape == (2, 3, 2)


def test_defense_weights_file_names_the_file_each_defense_loads():
    from pathlib import Path

    from torchrl_daecrit.defenses.registry import SHIPPED_CHECKPOINTS, defense_weights_file, shipped_checkpoint

    assert defense_weights_file("none") is None
    assert defense_weights_file("delorean") is None  # no weights
    assert defense_weights_file("dae") == shipped_checkpoint("dae")
    assert defense_weights_file("kalman").name == SHIPPED_CHECKPOINTS["kalman"]
    assert defense_weights_file("dae", "runs/x/dae.pt") == Path("runs/x/dae.pt")
