"""Run-state holes: overwriting a finished run, a rejected resume override, malformed recipes,
stale temp files and the replay storage size, unsafe net_kwargs, integer weights."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from torchrl_daecrit import checkpoint_io
from torchrl_daecrit.errors import ConfigError
from torchrl_daecrit.models.checkpoints import PLANNER_SCHEMA, VERSION, check_net_kwargs, load_planner, save_planner
from torchrl_daecrit.models.registry import make_value_net
from torchrl_daecrit.training.checkpoints import load_train_state, pad_replay, trim_replay
from torchrl_daecrit.training.config import load_config, load_recipe
from torchrl_daecrit.training.value_rl import ValueTrainer

ROOT = Path(__file__).resolve().parents[1]
TINY = ROOT / "recipes" / "tiny.yaml"
#: The quickest complete run: imitation only (2 episodes, 1 epoch), no RL, no evaluation.
QUICK = ["imitation.episodes=2", "imitation.epochs=1", "rl.episodes=0", "validation.every=0", "final_eval.cases=0"]


def _cli(*args):
    env = dict(os.environ, OMP_NUM_THREADS="1")
    return subprocess.run([sys.executable, "-m", "torchrl_daecrit.cli", "train", *map(str, args)], env=env,
                          capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished quick run (its folder and its files' bytes)."""
    run = tmp_path_factory.mktemp("finished") / "run"
    ValueTrainer(load_recipe(TINY, QUICK), run, quiet=True).run()
    return run


def _snapshot(run: Path) -> dict:
    return {p.name: p.read_bytes() for p in run.iterdir() if p.is_file()}


# --------------------------------------------------------------------------- 1. no silent overwrite
def test_training_into_a_finished_run_is_refused_and_changes_nothing(finished):
    before = _snapshot(finished)
    with pytest.raises(ConfigError, match="already holds a run.*--resume.*--force"):
        ValueTrainer(load_recipe(TINY, QUICK), finished, quiet=True).run()
    assert _snapshot(finished) == before
    assert json.loads((finished / "metrics.json").read_text())["il_counts"] is not None


def test_cli_refuses_an_existing_run_dir_with_exit_2_and_force_starts_over(tmp_path):
    run = tmp_path / "run"
    assert _cli(TINY, *QUICK, "--out", run, "--quiet").returncode == 0
    first = _snapshot(run)
    again = _cli(TINY, *QUICK, "--out", run, "--quiet")
    assert again.returncode == 2 and "Traceback" not in again.stderr
    assert "--force" in again.stderr and "--resume" in again.stderr
    assert _snapshot(run) == first
    forced = _cli(TINY, *QUICK, "imitation.episodes=3", "--out", run, "--quiet", "--force")
    assert forced.returncode == 0, forced.stderr[-2000:]
    meta = json.loads((run / "metrics.json").read_text())
    assert sum(meta["il_counts"].values()) == 3  # the new run, not the old one
    assert len(list((run / "tb").glob("events.out.tfevents.*"))) == 1  # the old log went with --force


def test_resume_and_force_together_is_an_error(finished):
    with pytest.raises(ConfigError, match="not both"):
        ValueTrainer(load_recipe(TINY, QUICK), finished, quiet=True, resume=True, force=True).run()


# --------------------------------------------------------------------------- 2. validate before writing
def test_a_rejected_resume_override_leaves_the_run_resumable(tmp_path):
    run = tmp_path / "run"
    assert _cli(TINY, *QUICK, "--out", run, "--quiet").returncode == 0
    before = _snapshot(run)
    bad = _cli("--resume", run, "net=sarl", "--quiet")
    assert bad.returncode == 2 and "Traceback" not in bad.stderr and "does not match" in bad.stderr
    assert _snapshot(run) == before  # config.yaml still says crit_lstm
    ok = _cli("--resume", run, "--quiet")
    assert ok.returncode == 0, ok.stderr[-2000:]


def test_a_bad_init_checkpoint_writes_nothing(tmp_path):
    save_planner(tmp_path / "cadrl.pt", make_value_net("cadrl"), net="cadrl")
    cfg = load_recipe(TINY, [f"init.checkpoint={tmp_path / 'cadrl.pt'}", *QUICK, "imitation.episodes=0"])
    with pytest.raises(ValueError, match="cadrl"):
        ValueTrainer(cfg, tmp_path / "run", quiet=True).run()
    assert not (tmp_path / "run").exists() or not any((tmp_path / "run").iterdir())


# --------------------------------------------------------------------------- 3. malformed recipes
@pytest.mark.parametrize(
    "text, overrides, needle",
    [
        ("name: [unclosed\n", [], "not valid YAML (line"),
        ("- a\n- b\n", [], "got a list"),
        ("just a string\n", [], "got a str"),
        ("name: !!python/object:os.system {}\n", [], "YAML tag"),
        ("name: !!python/object/apply:os.system ['true']\n", [], "YAML tag"),
        ("env: 5\n", ["env.batch=2"], "'env' must be a mapping"),
        ("stage: nonsense\n", [], "'stage'='nonsense'"),
        ("stage: dae\nmodel: ssr\nout: x.pt\nsamples: -3\n", [], "'samples'=-3"),
    ],
)
def test_malformed_recipes_are_one_line_config_errors(tmp_path, text, overrides, needle):
    bad = tmp_path / "bad.yaml"
    bad.write_text(text)
    with pytest.raises(ConfigError) as err:
        load_config(bad, overrides)
    assert needle in str(err.value) and "\n" not in str(err.value)
    proc = _cli(bad, *overrides, "--out", tmp_path / "run")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and needle in proc.stderr


# --------------------------------------------------------------------------- 4. temp files, replay size
def test_atomic_write_removes_its_temp_file_on_an_exception(tmp_path):
    class Boom(Exception):
        pass

    def write(fh):
        fh.write(b"partial")
        raise Boom

    with pytest.raises(Boom):
        checkpoint_io._atomic_write(tmp_path / "x.pt", write, binary=True)
    assert list(tmp_path.iterdir()) == []


def test_stale_temp_files_are_removed_when_a_run_opens_its_folder(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    stale = [run / ".train_state.pt.abc123.tmp", run / ".planner.pt.x.tmp", run / ".metrics.json.y.tmp"]
    for f in stale:
        f.write_bytes(b"\0" * 1000)
    other = run / "notes.tmp"
    other.write_text("not ours")
    ValueTrainer(load_recipe(TINY, QUICK), run, quiet=True).run()
    assert not any(f.exists() for f in stale) and other.exists()


def _buffer(capacity: int, rows: int) -> TensorDictReplayBuffer:
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(capacity), batch_size=4)
    g = torch.Generator().manual_seed(0)
    rb.extend(TensorDict({"obs": torch.randn(rows, 3, generator=g), "next": {"r": torch.randn(rows, 1, generator=g)}},
                         batch_size=[rows]))
    return rb


def test_replay_memory_is_saved_up_to_its_length_and_restored_exactly():
    rb = _buffer(1000, 37)
    saved = trim_replay(rb.state_dict())
    assert saved["_storage"]["_storage"]["obs"].shape == (37, 3)
    back = TensorDictReplayBuffer(storage=LazyTensorStorage(1000), batch_size=4)
    back.load_state_dict(pad_replay(saved, 1000))
    assert len(back) == 37 and back.writer._cursor == rb.writer._cursor
    torch.testing.assert_close(back.storage._storage[:37].to_dict(), rb.storage._storage[:37].to_dict())
    torch.manual_seed(5)
    a = rb.sample()
    torch.manual_seed(5)
    b = back.sample()
    assert torch.equal(a["obs"], b["obs"]) and torch.equal(a["index"], b["index"])
    # further writes land where the original's would
    more = TensorDict({"obs": torch.ones(5, 3), "next": {"r": torch.ones(5, 1)}}, batch_size=[5])
    rb.extend(more.clone())
    back.extend(more.clone())
    assert len(back) == len(rb) == 42
    torch.testing.assert_close(back.storage._storage[:42].to_dict(), rb.storage._storage[:42].to_dict())


def test_train_state_file_is_small_for_a_small_run(finished):
    size = (finished / "train_state.pt").stat().st_size
    replay = load_train_state(finished / "train_state.pt")["replay"]
    n = replay["_storage"]["_len"]
    assert 0 < n < 1000 and replay["_storage"]["_storage"]["robot_state"].shape[0] == n
    assert size < 2_000_000, size  # the 100k-row storage alone was ~20 MB


def test_a_shrunk_capacity_on_resume_is_a_clear_error(finished, tmp_path):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(finished, run)
    cfg = load_recipe(TINY, [*QUICK, "rl.capacity=16", "rl.batch_size=16"])
    with pytest.raises(ConfigError, match="cannot resume.*replay memory.*rl.capacity=16"):
        ValueTrainer(cfg, run, quiet=True, resume=True).run()


# --------------------------------------------------------------------------- 5. net_kwargs
@pytest.mark.parametrize(
    "net, kwargs, needle",
    [
        ("crit_lstm", {"hidden": 200000}, "'hidden'=200000"),
        ("crit_lstm", {"dims": [150, 100000, 1]}, "'dims'"),
        ("crit_lstm", {"hiden": 50}, "unknown key 'hiden'"),
        ("sarl", {"mlp1_dims": [150] * 100}, "'mlp1_dims'"),
        ("cadrl", {"far": float("inf")}, "'far'"),
        ("lstm_rl", {"hidden": True}, "'hidden'=True"),
    ],
)
def test_planner_net_kwargs_are_checked_before_a_net_is_built(tmp_path, monkeypatch, net, kwargs, needle):
    path = tmp_path / "p.pt"
    checkpoint_io.atomic_save({"schema": PLANNER_SCHEMA, "version": VERSION,
                               "config": {"net": net, "net_kwargs": kwargs, "defense": None}, "state_dict": {}}, path)
    import torchrl_daecrit.models.checkpoints as mc

    monkeypatch.setattr(mc, "make_value_net", lambda *a, **k: pytest.fail("a net was built"))
    with pytest.raises(ConfigError, match=needle) as err:
        load_planner(path)
    assert "p.pt" in str(err.value)


def test_sane_net_kwargs_pass():
    assert check_net_kwargs("crit_lstm", {"hidden": 64, "dims": [64, 1]}) == {"hidden": 64, "dims": [64, 1]}
    net = make_value_net("crit_lstm", hidden=8, dims=[8, 1])
    assert net.module.hidden == 8


# --------------------------------------------------------------------------- 7. integer weights
def test_integer_weights_are_refused_naming_the_key_and_dtype(tmp_path):
    net = make_value_net("cadrl")
    sd = {k: v.clone() for k, v in net.state_dict().items()}
    key = next(iter(sd))
    sd[key] = (sd[key] * 100).to(torch.int64)
    path = tmp_path / "ints.pt"
    checkpoint_io.atomic_save({"schema": PLANNER_SCHEMA, "version": VERSION,
                               "config": {"net": "cadrl", "net_kwargs": {}, "defense": None}, "state_dict": sd}, path)
    with pytest.raises(ConfigError, match=f"{key!r} has dtype torch.int64"):
        load_planner(path)
