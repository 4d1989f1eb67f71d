"""The robust tracker (``--defense robust``, docs/robust-estimator.md): filter accuracy, gate, re-acquisition,
coasting, finiteness, the fitted table and its wiring."""
from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict

from torchrl_daecrit import keys as K
from torchrl_daecrit.defenses import RobustParams, RobustTracker, make_defense
from torchrl_daecrit.defenses.robust import CHI2_2_999, load_param_table, save_param_table
from torchrl_daecrit.errors import ConfigError

DT = 0.25
LIDAR = RobustParams(sigma_pos=0.05, sigma_vel=0.1, sigma_acc=0.1, gate=CHI2_2_999, dv_max=2.5, bias_gate=30.0)


def _obs(pos, vel, t, detected=None, radius=0.3):
    b, n = pos.shape[:2]
    td = TensorDict({K.OBS_POS: pos.float(), K.OBS_VEL: vel.float(), K.OBS_MASK: torch.ones(b, n, dtype=torch.bool),
                     K.OBS_RADIUS: torch.full((b, n), radius), K.STEP_COUNT: torch.full((b, 1), t)}, [b])
    if detected is not None:
        td.set(K.OBS_DETECTED, detected)
    return td


def _run(tracker, pos, vel, detected=None):
    """Feeds ``[T, B, N, 2]`` measurements step by step (offline use); returns the output tensordicts."""
    out, state = [], {}
    for t in range(pos.shape[0]):
        td = _obs(pos[t], vel[t], t, None if detected is None else detected[t])
        for k, v in state.items():
            td.set(k, v)
        td = tracker(td)
        state = {k: td.get(k) for k in tracker.state_keys}
        out.append(td)
    return out


def _cv_target(T, B, N=1, v=(0.6, -0.3), p0=(-2.0, 1.0)):
    t = torch.arange(T, dtype=torch.float64).reshape(T, 1, 1, 1)
    v = torch.tensor(v, dtype=torch.float64)
    pos = (torch.tensor(p0, dtype=torch.float64) + DT * t * v).expand(T, B, N, 2).clone()
    vel = v.expand(T, B, N, 2).clone()
    return pos, vel


def test_tracks_a_constant_velocity_target_under_noise():
    g = torch.Generator().manual_seed(0)
    T, B = 60, 200
    pos, vel = _cv_target(T, B)
    noisy_p = pos + 0.05 * torch.randn(pos.shape, generator=g, dtype=torch.float64)
    noisy_v = vel + 0.1 * torch.randn(vel.shape, generator=g, dtype=torch.float64)
    out = _run(RobustTracker(LIDAR, radius_k=0.0), noisy_p, noisy_v)
    est = torch.stack([o[K.OBS_POS] for o in out[20:]]).double()
    rms = (est - pos[20:]).pow(2).sum(-1).mean().sqrt()
    raw = (noisy_p[20:] - pos[20:]).pow(2).sum(-1).mean().sqrt()
    # Steady-state SD per axis of this filter is about 0.03 m (< sigma_pos = 0.05): rms over 2 axes ~0.045.
    assert rms < 0.06 and rms < 0.75 * raw, (float(rms), float(raw))
    v_est = torch.stack([o[K.OBS_VEL] for o in out[20:]]).double()
    assert (v_est - vel[20:]).pow(2).sum(-1).mean().sqrt() < 0.1  # filtered velocity beats the raw 0.14


def test_gate_rejects_an_impossible_jump_and_accepts_honest_noise():
    g = torch.Generator().manual_seed(1)
    T, B = 30, 2000
    pos, vel = _cv_target(T, B)
    noisy_p = pos + 0.05 * torch.randn(pos.shape, generator=g, dtype=torch.float64)
    noisy_v = vel + 0.1 * torch.randn(vel.shape, generator=g, dtype=torch.float64)
    jumped = noisy_p.clone()
    jumped[15, :10] += torch.tensor([2.0, 0.0], dtype=torch.float64)  # 8 m/s for one step: impossible
    out = _run(RobustTracker(LIDAR), jumped, noisy_v)
    assert out[15][K.DEFENSE_ACTIVE][:10].all()
    assert (out[15][K.OBS_POS][:10].double() - pos[15, :10]).norm(dim=-1).max() < 0.3
    rejected = torch.stack([o[K.DEFENSE_ACTIVE] for o in out[1:]])[:, 10:]
    rate = rejected.float().mean().item()
    assert rate < 0.005, rate  # chi-square 99.9 % gate: ~0.1 % of honest innovations rejected


def test_corrupted_first_fix_is_reacquired_within_k_steps():
    pos, vel = _cv_target(20, 4)
    recv = pos.clone()
    recv[0] += torch.tensor([3.0, -2.0], dtype=torch.float64)  # corrupted first fix
    recv[1] += torch.tensor([-4.0, 1.0], dtype=torch.float64)  # and a junk one (inconsistent with it)
    tracker = RobustTracker(LIDAR, reacquire=4)
    out = _run(tracker, recv, vel)
    err = [(o[K.OBS_POS].double() - pos[t]).norm(dim=-1).max().item() for t, o in enumerate(out)]
    assert err[1] > 1.0
    # clean, mutually consistent measurements from step 2: re-acquired after `reacquire` of them
    assert max(err[2 + tracker.reacquire - 1:]) < 0.02, err
    assert bool(out[-1][tracker.state_key("confirmed")].all())


def test_ghost_offset_from_step_one_does_not_capture_the_first_fix():
    pos, vel = _cv_target(30, 4)
    recv = pos.clone()
    recv[1:] += torch.tensor([1.0, 0.0], dtype=torch.float64)  # consistent with the velocities
    out = _run(RobustTracker(LIDAR), recv, vel)
    assert max((o[K.OBS_POS].double() - pos[t]).norm(dim=-1).max().item() for t, o in enumerate(out)) < 0.02


def test_white_noise_attack_from_step_zero_averages_out():
    g = torch.Generator().manual_seed(2)
    pos, vel = _cv_target(80, 200)
    recv = pos + torch.randn(pos.shape, generator=g, dtype=torch.float64)  # biased N(0, I) from step 0
    out = _run(RobustTracker(LIDAR), recv, vel)
    err_raw = (recv[60:] - pos[60:]).norm(dim=-1).mean()
    err = (torch.stack([o[K.OBS_POS] for o in out[60:]]).double() - pos[60:]).norm(dim=-1).mean()
    assert err < 0.25 * err_raw, (float(err), float(err_raw))


def _noisy(pos, vel, seed, attack_sd=0.0, start=1):
    g = torch.Generator().manual_seed(seed)
    p = pos + 0.05 * torch.randn(pos.shape, generator=g, dtype=torch.float64)
    p[start:] += attack_sd * torch.randn(p[start:].shape, generator=g, dtype=torch.float64)
    return p, vel + 0.1 * torch.randn(vel.shape, generator=g, dtype=torch.float64)


def _err(out, pos, steps):
    return (torch.stack([out[t][K.OBS_POS] for t in steps]).double() - pos[list(steps)]).norm(dim=-1).mean().item()


def test_white_fuse_uses_a_noise_attack_from_step_one_and_keeps_its_sigma_honest():
    pos, vel = _cv_target(60, 400)
    recv, v = _noisy(pos, vel, seed=5, attack_sd=1.0)  # biased N(0, I) on lidar noise from step 1
    plain = _run(RobustTracker(LIDAR, radius_k=0.0), recv, v)
    fused = _run(RobustTracker(LIDAR, radius_k=0.0, white_fuse=True), recv, v)
    late = range(40, 60)
    # Dead reckoning on 0.1 m/s velocity noise drifts; fusing the 1 m scatter with its own spread bounds the error.
    assert _err(fused, pos, late) < 0.7 * _err(plain, pos, late), (_err(fused, pos, late), _err(plain, pos, late))
    # The reported per-axis SD matches the actual error (mean norm of a 2-D Gaussian = 1.25 sigma).
    sigma = torch.stack([fused[t]["rt_sigma"] for t in late]).mean().item()
    assert 0.7 < _err(fused, pos, late) / (1.2533 * sigma) < 1.4, (_err(fused, pos, late), sigma)


@pytest.mark.parametrize("attack", ["clean", "zero", "ghost", "scale"])
def test_white_fuse_leaves_honest_noise_and_deterministic_attacks_alone(attack):
    pos, vel = _cv_target(50, 100)
    recv, v = _noisy(pos, vel, seed=6)
    if attack == "zero":
        recv[1:] = 0.0
    elif attack == "ghost":
        recv[1:] += torch.tensor([1.0, 0.0], dtype=torch.float64)
    elif attack == "scale":
        recv[1:] *= 1.25
    plain = _run(RobustTracker(LIDAR), recv, v)
    fused = _run(RobustTracker(LIDAR, white_fuse=True), recv, v)
    for a, b in zip(plain, fused):
        assert torch.equal(a[K.OBS_POS], b[K.OBS_POS]) and torch.equal(a[K.OBS_RADIUS], b[K.OBS_RADIUS])


def test_white_fuse_must_be_a_bool():
    with pytest.raises(ConfigError, match="white_fuse.*'yes'"):
        RobustTracker(LIDAR, white_fuse="yes")


def test_reconfirm_keeps_a_lost_track_from_being_captured_where_the_attack_crosses_the_truth():
    pos, vel = _cv_target(50, 200)  # passes through (0, 0) at t ~ 13
    recv, v = _noisy(pos, vel, seed=7)
    recv[1:] = 0.0  # zero replacement from step 1: the received point meets the truth once
    plain = _run(RobustTracker(LIDAR), recv, v)
    held = _run(RobustTracker(LIDAR, reconfirm=3), recv, v)
    late = range(20, 50)
    assert _err(held, pos, late) < 0.7 * _err(plain, pos, late), (_err(held, pos, late), _err(plain, pos, late))
    # Honest noise never loses a track, so the option changes nothing there.
    recv, v = _noisy(pos, vel, seed=8)
    for a, b in zip(_run(RobustTracker(LIDAR), recv, v), _run(RobustTracker(LIDAR, reconfirm=3), recv, v)):
        assert torch.equal(a[K.OBS_POS], b[K.OBS_POS])
    with pytest.raises(ConfigError, match="reconfirm.*-1"):
        RobustTracker(LIDAR, reconfirm=-1)


def _slow_drift(recv, rate=0.05, seed=3):
    """A ramp of ``rate`` m per step from step 1, in one random direction per entry (the ``slow_drift`` attack)."""
    g = torch.Generator().manual_seed(seed)
    angle = torch.rand(recv.shape[1:-1], generator=g, dtype=torch.float64) * (2 * math.pi)
    u = torch.stack([angle.cos(), angle.sin()], -1)
    return recv + rate * torch.arange(recv.shape[0], dtype=torch.float64).reshape(-1, 1, 1, 1) * u


def test_rollback_undoes_a_slow_drift_that_the_gate_followed():
    pos, vel = _cv_target(60, 200)
    recv, v = _noisy(pos, vel, seed=9)
    drifted = _slow_drift(recv)
    plain = _run(RobustTracker(LIDAR), drifted, v)
    rolled = _run(RobustTracker(LIDAR, rollback=12), drifted, v)
    # The gate follows 5 cm a step; the anchors, carried by the honest velocities, do not.
    for steps in (range(10, 20), range(40, 60)):
        assert _err(rolled, pos, steps) < 0.6 * _err(plain, pos, steps), (_err(rolled, pos, steps),
                                                                          _err(plain, pos, steps))
    assert any(bool(o[K.DEFENSE_ACTIVE].any()) for o in rolled[10:])
    # Under honest noise the anchors agree with the received positions: the error barely moves.
    clean_plain, clean_rolled = _run(RobustTracker(LIDAR), recv, v), _run(RobustTracker(LIDAR, rollback=12), recv, v)
    assert _err(clean_rolled, pos, range(5, 60)) < 1.15 * _err(clean_plain, pos, range(5, 60))


@pytest.mark.parametrize("bad", [1, -2, 101, True, 2.5])
def test_rollback_must_be_zero_or_a_window_of_two_to_a_hundred_steps(bad):
    with pytest.raises(ConfigError, match=f"rollback.*{bad!r}"):
        RobustTracker(LIDAR, rollback=bad)


def test_missing_detections_coast_with_growing_uncertainty():
    pos, vel = _cv_target(20, 3)
    recv, rv = pos.clone(), vel.clone()
    det = torch.ones(20, 3, 1, dtype=torch.bool)
    det[8:14] = False
    recv[8:14] = float("nan")
    rv[8:14] = float("nan")
    tracker = RobustTracker(LIDAR, radius_k=2.0, radius_cap=1.0)
    out = _run(tracker, recv, rv, det)
    for t in range(8, 14):
        assert torch.isfinite(out[t][K.OBS_POS]).all() and torch.isfinite(out[t][K.OBS_VEL]).all()
        assert (out[t][K.OBS_POS].double() - pos[t]).norm(dim=-1).max() < 0.05  # coasts on the prediction
    sig = [out[t][tracker.state_key("sigma")][0, 0].item() for t in range(7, 14)]
    assert all(b > a for a, b in zip(sig, sig[1:])), sig
    radius = [out[t][K.OBS_RADIUS][0, 0].item() for t in (7, 13)]
    assert radius[1] > radius[0] > 0.3
    assert out[13][K.OBS_RADIUS][0, 0].item() == pytest.approx(0.3 + 2.0 * sig[-1], rel=1e-5)


def test_radius_inflation_is_capped():
    pos, vel = _cv_target(3, 2)
    tracker = RobustTracker(LIDAR, radius_k=1e6, radius_cap=0.25)
    out = _run(tracker, pos, vel)
    assert torch.allclose(out[-1][K.OBS_RADIUS], torch.full((2, 1), 0.55))
    plain = _run(RobustTracker(LIDAR, radius_k=0.0), pos, vel)
    assert torch.equal(plain[-1][K.OBS_RADIUS], torch.full((2, 1), 0.3))


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, 1e30])
def test_stays_finite_under_nan_inf_and_huge_inputs(bad):
    g = torch.Generator().manual_seed(3)
    pos, vel = _cv_target(12, 4, N=3)
    pos = pos + 0.05 * torch.randn(pos.shape, generator=g, dtype=torch.float64)
    pos[3:, 0] = bad
    vel[5:, 1] = bad
    pos[7, 2, 0] = bad
    vel[7, 2, 1] = bad
    out = _run(RobustTracker(LIDAR), pos, vel)
    for o in out:
        for k in (K.OBS_POS, K.OBS_VEL, K.OBS_RADIUS):
            assert torch.isfinite(o[k]).all(), k
        for k in ("x", "P", "sigma"):
            assert torch.isfinite(o[RobustTracker(LIDAR).state_key(k)]).all(), k
    assert (out[-1][K.OBS_VEL].norm(dim=-1) <= 2.0 + 1e-5).all()  # the physical speed limit


def test_fitted_table_reloads_exactly(tmp_path):
    table = {"ideal": RobustParams(0.0, 0.0, 0.1022, 13.8155, 2.52, 13.8155),
             "lidar": RobustParams(0.05, 0.1, 0.1022049838947, 13.81551055796, 2.519949139820674, 30.77206974734)}
    save_param_table(tmp_path / "r.pt", table)
    back = load_param_table(tmp_path / "r.pt")
    assert back == table and list(back) == list(table)
    shipped = load_param_table(make_defense.__globals__["shipped_checkpoint"]("robust"))
    assert set(shipped) == {"ideal", "lidar", "radar", "broadcast"}
    for name, params in shipped.items():
        assert make_defense("robust", sensing=name).params == params
        assert params.gate >= CHI2_2_999


def test_table_errors_are_config_errors(tmp_path):
    with pytest.raises(ConfigError, match="'sonar'"):
        make_defense("robust", sensing="sonar")
    with pytest.raises(ConfigError, match="checkpoint=None"):
        make_defense("robust", checkpoint=None)
    with pytest.raises(ConfigError, match="confirm"):
        make_defense("robust", confirm=0)
    with pytest.raises(ConfigError, match="sigma_acc"):
        RobustParams(0.05, 0.1, -1.0)
    torch.save({"schema": "torchrl_daecrit.robust", "version": 1, "config": {"presets": ["a"], "columns": ["x"]},
                "state_dict": {"params": torch.zeros(1, 1)}, "meta": {}}, tmp_path / "bad.pt")
    with pytest.raises(ConfigError, match="bad.pt"):
        load_param_table(tmp_path / "bad.pt")


def test_mixture_picks_the_noisiest_preset():
    tracker = make_defense("robust", sensing=["ideal", "broadcast", "lidar"])
    assert tracker.params == make_defense("robust", sensing="broadcast").params


def test_eval_config_hands_its_sensing_preset_to_the_tracker():
    from torchrl_daecrit.evaluation.config import EvalConfig
    from torchrl_daecrit.evaluation.stack import eval_stack_kwargs, stack_transforms

    cfg = EvalConfig(planner="crit_lstm", defense="robust", sensing="radar")
    ts = stack_transforms(**eval_stack_kwargs(cfg, 0))
    assert isinstance(ts[-1], RobustTracker)
    assert ts[-1].params == make_defense("robust", sensing="radar").params


def test_fit_gives_every_preset_and_a_consistent_filter():
    from torchrl_daecrit.training.fit_robust import RobustFitConfig, fit_robust
    from torchrl_daecrit.training.orca_data import collect_orca_data

    train = collect_orca_data(1500, seed=0, batch_size=8, chunk_steps=40)
    val = collect_orca_data(1500, seed=1, batch_size=8, chunk_steps=40)
    table, report = fit_robust(train, val, RobustFitConfig(presets=["ideal", "lidar"]))
    assert list(table) == ["ideal", "lidar"]
    assert table["lidar"].sigma_pos == 0.05 and table["lidar"].sigma_acc > 0
    assert 1.5 < report["presets"]["lidar"]["val_nis_mean"] < 2.5  # consistent: E[NIS] = 2 dof
    assert report["presets"]["lidar"]["val_rejected_at_gate"] < 0.01


RADAR_BIAS = RobustParams(0.15, 0.1, 0.1, sigma_bias=0.05)


def _radar_with_bias(pos, vel, seed):
    """Radar-like sensing of ``[T, B, N, 2]`` tracks: 0.15 m / 0.1 m/s noise and a constant 0.05 m/s bias per track."""
    g = torch.Generator().manual_seed(seed)
    bias = 0.05 * torch.randn(1, *pos.shape[1:], generator=g, dtype=torch.float64)
    recv = pos + 0.15 * torch.randn(pos.shape, generator=g, dtype=torch.float64)
    return recv, vel + bias + 0.1 * torch.randn(vel.shape, generator=g, dtype=torch.float64), bias


def test_velocity_bias_state_makes_the_filter_consistent_and_removes_the_bias():
    """Radar-like sensing with a constant velocity bias per track (design item 13)."""
    from torchrl_daecrit.training.fit_robust import run_unattacked

    pos, vel = _cv_target(80, 300)
    recv, v, bias = _radar_with_bias(pos, vel, seed=11)
    ok = torch.ones(300, 80, dtype=torch.bool)
    runs = {}
    for name, params in {"folded": RobustParams(0.15, math.hypot(0.1, 0.05), 0.1),
                         "state": RADAR_BIAS}.items():
        tracker = RobustTracker(params)
        assert tracker.n_state == (6 if name == "state" else 4)
        runs[name] = run_unattacked(tracker, recv[:, :, 0].transpose(0, 1).float(), v[:, :, 0].transpose(0, 1).float(),
                                    ok, ok)  # [B, T, 2] tracks
    # Folding a persistent bias into white velocity noise biases the innovations; carrying it does not.
    assert runs["folded"]["nis"].mean() > 2.4, runs["folded"]["nis"].mean()
    assert 1.8 < runs["state"]["nis"].mean() < 2.2, runs["state"]["nis"].mean()
    # The bias is identified: after 80 steps the state's b is far closer to the true bias than zero is.
    tracker = RobustTracker(RADAR_BIAS)
    b_hat = _run(tracker, recv, v)[-1][tracker.state_key("x")][..., 4:6]
    err = (b_hat - bias[0]).norm(dim=-1).mean()
    assert err < 0.6 * bias.norm(dim=-1).mean(), (float(err), float(bias.norm(dim=-1).mean()))


def test_a_table_without_the_sigma_bias_column_reads_as_no_bias(tmp_path):
    from torchrl_daecrit.defenses.robust import ROBUST_SCHEMA, ROBUST_VERSION

    row = [0.15, 0.11, 0.1, 34.0, 2.5, 140.0]
    torch.save({"schema": ROBUST_SCHEMA, "version": ROBUST_VERSION,
                "config": {"presets": ["radar"], "columns": ["sigma_pos", "sigma_vel", "sigma_acc", "gate", "dv_max",
                                                             "bias_gate"]},
                "state_dict": {"params": torch.tensor([row], dtype=torch.float64)}, "meta": {}}, tmp_path / "v1.pt")
    back = load_param_table(tmp_path / "v1.pt")["radar"]
    assert back == RobustParams(*row) and back.sigma_bias == 0.0 and RobustTracker(back).n_state == 4
    with pytest.raises(ConfigError, match="sigma_bias"):
        RobustParams(0.15, 0.1, 0.1, sigma_bias=-0.1)


def test_velocity_bias_state_fit_keeps_the_radar_gate_at_the_chi_square_point():
    from torchrl_daecrit.training.fit_robust import RobustFitConfig, fit_robust
    from torchrl_daecrit.training.orca_data import collect_orca_data

    train = collect_orca_data(1500, seed=0, batch_size=8, chunk_steps=40)
    val = collect_orca_data(1500, seed=1, batch_size=8, chunk_steps=40)
    folded, rep_f = fit_robust(train, val, RobustFitConfig(presets=["radar"]))
    carried, rep_c = fit_robust(train, val, RobustFitConfig(presets=["radar"], velocity_bias_state=True))
    assert folded["radar"].sigma_bias == 0 and carried["radar"].sigma_bias == 0.05
    assert rep_f["presets"]["radar"]["val_nis_mean"] > 2.3  # the folded bias: inconsistent innovations
    assert 1.7 < rep_c["presets"]["radar"]["val_nis_mean"] < 2.3
    assert carried["radar"].gate < folded["radar"].gate


def test_a_lost_track_forgets_the_bias_an_attack_taught_it():
    """Zero replacement through the origin: the static points it passes read as a bias equal to the velocity."""
    pos, vel = _cv_target(50, 200)  # passes through (0, 0) at t ~ 13
    recv, v, bias = _radar_with_bias(pos, vel, seed=7)
    recv[1:] = 0.0
    runs = {}
    for forget in (True, False):
        tracker = RobustTracker(RADAR_BIAS)
        if not forget:
            tracker._forget_bias = lambda x, P, where: (x, P)
        out = _run(tracker, recv, v)
        runs[forget] = (_err(out, pos, range(30, 50)), out[-1][tracker.state_key("x")][..., 4:6].norm(dim=-1).mean())
    assert runs[True][0] < 0.85 * runs[False][0], runs
    assert runs[True][1] < 0.01 < runs[False][1], runs  # back to its prior mean; kept for ever without the rule


def test_forgetting_the_bias_keeps_what_the_velocity_sensor_measures():
    tracker = RobustTracker(RADAR_BIAS)
    g = torch.Generator().manual_seed(1)
    A = torch.randn(5, 6, 6, generator=g, dtype=torch.float64)
    P = A @ A.mT + 0.1 * torch.eye(6, dtype=torch.float64)
    x = torch.randn(5, 6, generator=g, dtype=torch.float64)
    where = torch.tensor([True, False, True, True, False])
    x2, P2 = tracker._forget_bias(x, P, where)
    H = torch.tensor([[0, 0, 1, 0, 1, 0], [0, 0, 0, 1, 0, 1]], dtype=torch.float64)  # the sensor sees v + b
    assert torch.allclose(x2 @ H.T, x @ H.T) and torch.allclose(H @ P2 @ H.T, H @ P @ H.T)
    assert torch.allclose(x2[where, 4:], torch.zeros(3, 2, dtype=torch.float64)) and torch.equal(x2[~where], x[~where])
    assert torch.allclose(P2[where][:, 4:, 4:], 0.05 ** 2 * torch.eye(2, dtype=torch.float64).expand(3, 2, 2))
    # The position block and its covariance with the measured v + b are kept; b is independent of p.
    assert torch.allclose(P2[where][:, :2, :2], P[where][:, :2, :2])
    assert torch.allclose(P2[where][:, :2] @ H.T, P[where][:, :2] @ H.T)
    assert torch.allclose(P2[where][:, :2, 4:], torch.zeros(3, 2, 2, dtype=torch.float64))
    assert (torch.linalg.eigvalsh(P2) > 0).all()


def test_mix_first_fix_averages_in_a_first_fix_that_a_noise_attack_corrupted():
    pos, vel = _cv_target(30, 400)
    early = range(4, 12)
    runs = {}
    for start in (0, 1):
        recv, v = _noisy(pos, vel, seed=12, attack_sd=1.0, start=start)  # biased N(0, I) from step `start`
        plain = _run(RobustTracker(LIDAR, white_fuse=True), recv, v)
        mixed = _run(RobustTracker(LIDAR, white_fuse=True, mix_first_fix=True), recv, v)
        runs[start] = (_err(plain, pos, early), _err(mixed, pos, early))
    # From step 0 the fix is one more noisy sample: mixing in the average of all of them cuts the error by a third ...
    assert runs[0][1] < 0.8 * runs[0][0], runs
    # ... and from step 1 (a clean fix) the mixture stays close to it.
    assert runs[1][1] < runs[0][1] and runs[1][1] < 0.35, runs
    # Honest noise never scatters that wide: nothing changes.
    recv, v = _noisy(pos, vel, seed=13)
    for a, b in zip(_run(RobustTracker(LIDAR), recv, v), _run(RobustTracker(LIDAR, mix_first_fix=True), recv, v)):
        assert torch.equal(a[K.OBS_POS], b[K.OBS_POS]) and torch.equal(a[K.OBS_RADIUS], b[K.OBS_RADIUS])
    with pytest.raises(ConfigError, match="mix_first_fix.*1"):
        RobustTracker(LIDAR, mix_first_fix=1)


def test_mix_first_fix_keeps_a_clean_fix_followed_by_a_consistent_offset():
    # Percentage from step 1 (p~ = 1.25 p, here a 0.56 m jump that then moves with the target): the later
    # positions scatter by the sensor's noise around a moving offset, so the fix is far outside their
    # scatter and fits neither hypothesis; it must not be averaged into the attacked positions.
    pos, vel = _cv_target(30, 400)
    recv, v = _noisy(pos, vel, seed=14)
    recv[1:] = 1.25 * recv[1:]
    early = range(2, 16)
    plain = _err(_run(RobustTracker(LIDAR, white_fuse=True, rollback=12), recv, v), pos, early)
    mixed = _err(_run(RobustTracker(LIDAR, white_fuse=True, rollback=12, mix_first_fix=True), recv, v), pos, early)
    assert mixed <= plain + 1e-3, (mixed, plain)
