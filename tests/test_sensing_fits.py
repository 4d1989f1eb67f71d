"""Defense fits under a sensing preset (docs/sensing-defenses.md): sensed inputs, true targets.

Tiny sample counts: the whole file runs in a few seconds.
"""
from __future__ import annotations

import hashlib
import json

import pytest
import torch

from torchrl_daecrit.defenses.kalman import DEFAULT_Q, DEFAULT_R, KalmanDefense, KalmanModel
from torchrl_daecrit.defenses.registry import make_defense
from torchrl_daecrit.defenses.ssr import SSRModel
from torchrl_daecrit.errors import ConfigError
from torchrl_daecrit.training.fit_dae import DAEFitConfig, dae_fit_inputs, fit_dae
from torchrl_daecrit.training.fit_kalman import fit_kalman
from torchrl_daecrit.training.fit_pid_piper import PIDPiperFitConfig, fit_pid_piper, pid_piper_windows
from torchrl_daecrit.training.fit_ssr import fit_ssr
from torchrl_daecrit.training.orca_data import collect_orca_data

SMALL = {"batch_size": 4, "chunk_steps": 40}


def _sha(tensors) -> str:
    h = hashlib.sha256()
    for t in tensors:
        h.update(t.detach().contiguous().numpy().tobytes())
    return h.hexdigest()


def _same(a: torch.Tensor, b: torch.Tensor) -> bool:
    return a.shape == b.shape and bool(((a == b) | (a.isnan() & b.isnan())).all())


@pytest.fixture(scope="module")
def ideal():
    return collect_orca_data(300, seed=3, **SMALL), collect_orca_data(100, seed=4, **SMALL)


@pytest.fixture(scope="module")
def lidar():
    return (collect_orca_data(600, seed=3, sensing="lidar", **SMALL),
            collect_orca_data(300, seed=4, sensing="lidar", **SMALL))


@pytest.fixture(scope="module")
def radar():
    return collect_orca_data(600, seed=3, sensing="radar", **SMALL)


# ----------------------------------------------------------------------------------------- ideal: unchanged
#: sha256 of the data made by the code before the sensing key existed (same seeds/sizes).
_BEFORE = {"data": "48e0b9cb7ed12e7ea95a9cdae3cb82c6c12ebcdc69376cfb943dbe982ecaa3b0"}


def test_ideal_data_and_fits_are_bit_identical_to_the_exact_data_code(ideal):
    train, val = ideal
    explicit = collect_orca_data(300, seed=3, sensing="ideal", **SMALL)
    for d in (train, explicit):
        assert _sha([d.p_prev, d.v_prev, d.p, d.episode, *d.trajectories]) == _BEFORE["data"]
        assert d.sensed_p is None and d.sensed_trajectories is None and bool(d.sensed_ok("p", "p_prev").all())
    # The fits on sensing="ideal" data are the fits on the data of the exact path. (Their weights'
    # bits depend on the CPU's float32 kernels, so they are compared within this run, not to hashes
    # recorded on another machine; the data's bits do not, and match the code before.)
    def fits(d):
        pid = fit_pid_piper(d, val, PIDPiperFitConfig(updates=10, seeds=1))[0]
        return [fit_dae(d, val, DAEFitConfig(updates=20, seeds=2))[0], fit_ssr(d, val)[0], pid]

    for a, b in zip(fits(train), fits(explicit)):
        assert _sha(a.state_dict().values()) == _sha(b.state_dict().values())


# ----------------------------------------------------------------------------------------- sensed data
def test_sensed_samples_are_aligned_with_the_truth_and_missing_stays_nan(lidar, radar):
    train, _ = lidar
    r_prev, r_vel, r_p = train.received
    for sensed, true, sd in ((r_p, train.p, 0.05), (r_prev, train.p_prev, 0.05), (r_vel, train.v_prev, 0.1)):
        ok = torch.isfinite(sensed).all(-1)
        err = (sensed[ok] - true[ok]).std(0)
        assert ((err > 0.6 * sd) & (err < 1.5 * sd)).all(), err  # the preset's noise, not a one-step shift
    # sensed p at t of one frame is sensed p_{t-1} of the next: the trajectories carry both
    tr, rec = train.trajectories[0], train.received_trajectories[0]
    assert tr.shape == rec.shape and len(train.sensed_trajectories) == len(train.trajectories)
    missing = ~radar.sensed_ok("p")
    assert missing.any() and radar.sensed_p[missing].isnan().all()  # dropped: NaN, never zero
    assert radar.summary()["sensed_missing"]["p"] == int(missing.sum())
    again = collect_orca_data(600, seed=3, sensing="radar", **SMALL)  # deterministic, NaN included
    assert all(_same(a, b) for a, b in zip((again.sensed_p, again.sensed_v_prev, again.p),
                                           (radar.sensed_p, radar.sensed_v_prev, radar.p)))


def test_bad_sensing_or_history_is_a_config_error_naming_it(tmp_path):
    from torchrl_daecrit.training.config import load_config

    with pytest.raises(ConfigError, match="'sonar'"):
        collect_orca_data(10, sensing="sonar")
    recipe = tmp_path / "r.yaml"
    recipe.write_text("stage: dae\nmodel: ssr\nout: x.pt\nsensing: sonar\n")
    with pytest.raises(ConfigError, match="'sensing'='sonar' is not allowed"):
        load_config(str(recipe))
    recipe.write_text("stage: dae\nmodel: dae\nout: x.pt\ndae_history: recursive\n")
    with pytest.raises(ConfigError, match="'dae_history'='recursive' is not allowed"):
        load_config(str(recipe))
    with pytest.raises(ConfigError, match="history='recursive'"):
        DAEFitConfig(history="recursive")
    recipe.write_text("stage: dae\nmodel: robust\nout: x.pt\nsensing: lidar\n")
    with pytest.raises(ConfigError, match="model='robust'"):
        load_config(str(recipe))
    recipe.write_text("stage: dae\nmodel: ssr\nout: x.pt\ndae_history: sensed\n")
    with pytest.raises(ConfigError, match="'dae_history'='sensed' is only used by model='dae'"):
        load_config(str(recipe))
    recipe.write_text("stage: dae\nmodel: ssr\nout: x.pt\n")
    assert load_config(str(recipe)).config["sensing"] == "ideal"
    from torchrl_daecrit.sensing import PRESETS
    from torchrl_daecrit.training.config import _FIT

    assert _FIT.choices["sensing"] == tuple(PRESETS)  # the schema's list follows the presets


# ----------------------------------------------------------------------------------------- the fits
def test_dae_fit_takes_sensed_inputs_and_true_targets(radar):
    z, hist, p_in = dae_fit_inputs(radar, "oracle")
    ok = radar.sensed_ok("p")
    assert len(z) == int(ok.sum()) < len(radar)  # missing p_t dropped
    assert torch.equal(z, radar.z[ok]) and torch.equal(hist, radar.z[ok][:, :4])
    assert torch.equal(p_in, radar.sensed_p[ok]) and not torch.equal(p_in, z[:, 4:6])
    z, hist, p_in = dae_fit_inputs(radar, "sensed")
    ok = radar.sensed_ok("p_prev", "v_prev", "p")
    assert torch.equal(hist, torch.cat([radar.sensed_p_prev, radar.sensed_v_prev], -1)[ok])
    assert torch.isfinite(hist).all() and torch.isfinite(p_in).all() and torch.equal(z, radar.z[ok])
    model, report = fit_dae(radar, radar, DAEFitConfig(updates=5, seeds=1, history="sensed"))
    assert report["defense_history"] == "received" and report["samples"]["train"] == len(z)
    assert all(torch.isfinite(v).all() for v in model.state_dict().values())


def test_ssr_fit_identifies_from_the_sensed_history_to_the_true_position(lidar):
    train, val = lidar
    model, report = fit_ssr(train, val)
    ok = train.sensed_ok("p_prev", "v_prev")
    ref, _ = SSRModel.fit(train.sensed_p_prev[ok], train.sensed_v_prev[ok], train.p[ok])
    truth, _ = SSRModel.fit(train.p_prev, train.v_prev, train.p)
    assert torch.equal(model.A, ref.A) and torch.equal(model.B, ref.B) and not torch.equal(model.B, truth.B)
    assert report["val"]["samples"] == int(val.sensed_ok("p_prev", "v_prev").sum())


def test_pid_piper_windows_are_received_and_complete(radar):
    from torchrl_daecrit.training.orca_data import OrcaData

    hp, hv, tgt, t = pid_piper_windows(radar, 10)
    assert torch.isfinite(hp).all() and torch.isfinite(hv).all()
    n_all = sum(tr.shape[0] - 1 for tr in radar.trajectories if tr.shape[0] >= 2)
    assert 0 < len(tgt) < n_all  # windows with a missing entry are left out
    # a known trajectory: received = truth + 100, with step 2 missing; history 2
    true = torch.arange(20.0).reshape(5, 4)
    rec = true + 100
    rec[2] = float("nan")
    one = torch.zeros(1, 2)
    data = OrcaData(one, one, one, torch.zeros(1, dtype=torch.int64), [true], 1, 0, "lidar", one, one, one, [rec])
    hp, hv, tgt, t = pid_piper_windows(data, 2)
    assert t.tolist() == [1, 2]  # the windows of t = 3 and 4 hold step 2
    assert torch.equal(hp[1], rec[0:2, 0:2]) and torch.equal(hv[0], rec[[0, 0], 2:4])
    assert torch.equal(tgt, true[1:3, 0:2])


def test_kalman_fit_and_the_defense_loads_it(lidar, tmp_path):
    train, val = lidar
    km, report = fit_kalman(train, val)
    r = torch.tensor(report["R"]).diagonal()
    assert ((r > 0.5 * 0.05**2) & (r < 2.0 * 0.05**2)).all(), r  # the lidar position noise, 0.05 m per axis
    q = torch.tensor(report["Q"]).diagonal()
    assert (q > 0).all() and (q < 0.05).all() and report["val"]["measurement_samples"] > 0
    path = tmp_path / "kalman.pt"
    km.save(path, meta={"x": 1})
    kf = make_defense("kalman", checkpoint=path)
    assert torch.equal(kf.Q, km.Q) and torch.equal(kf.R, km.R) and torch.equal(kf.F, km.dynamics.A)
    assert torch.equal(KalmanModel.load(path).Q, km.Q)
    assert torch.equal(make_defense("kalman", checkpoint=path, R=1.0).R, torch.eye(2, dtype=torch.float64))
    ssr = tmp_path / "ssr.pt"
    km.dynamics.save(ssr)
    kf = make_defense("kalman", checkpoint=ssr)  # an SSR file: the hand-set Q, R stay the default
    assert torch.equal(kf.Q, DEFAULT_Q * torch.eye(2, dtype=torch.float64))
    assert torch.equal(kf.R, DEFAULT_R * torch.eye(2, dtype=torch.float64))
    with pytest.raises(FileNotFoundError):
        KalmanDefense.from_checkpoint(tmp_path / "none.pt")
    junk = tmp_path / "junk.pt"
    junk.write_text("not a checkpoint")
    with pytest.raises(ConfigError, match="junk.pt"):
        make_defense("kalman", checkpoint=junk)


def test_fit_stage_writes_a_sensed_kalman_file_and_reproduce_picks_it_up(tmp_path):
    from torchrl_daecrit.evaluation.reproduce import ReproduceOptions, experiment_rows
    from torchrl_daecrit.training.config import load_config
    from torchrl_daecrit.training.fit_stage import run_fit

    out = tmp_path / "defs" / "kalman.pt"
    recipe = tmp_path / "k.yaml"
    recipe.write_text("stage: dae\nmodel: kalman\nsensing: lidar\nout: x.pt\n")
    run_fit(load_config(str(recipe), [f"out={out}", "samples=200", "val_samples=100"]), quiet=True)
    side = json.loads(out.with_suffix(".json").read_text())
    assert side["data"]["sensing"] == "lidar" and side["data"]["train"]["sensing"] == "lidar"
    assert side["config"]["sensing"] == "lidar" and len(side["summary"]["R"]) == 2
    assert not torch.equal(make_defense("kalman", checkpoint=out).R, DEFAULT_R * torch.eye(2, dtype=torch.float64))

    def kalman_file(folder):
        rows = experiment_rows("table3", ReproduceOptions(out=tmp_path / "t3", defense_dir=folder))
        return next(r["config"]["defense_checkpoint"] for r in rows if r["labels"]["defense"] == "kalman")

    assert kalman_file(out.parent) == str(out)
    assert kalman_file(tmp_path / "empty") == str(tmp_path / "empty" / "ssr.pt")  # no kalman.pt: the SSR file
