"""Training: recipe validation, the TD target, target-network updates, an end-to-end tiny run, kill + resume."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict

from torchrl_daecrit import keys as K
from torchrl_daecrit.models.registry import make_value_net
from torchrl_daecrit.models.checkpoints import load_planner
from torchrl_daecrit.training.checkpoints import load_train_state
from torchrl_daecrit.training.config import DEFAULTS, apply_overrides, load_recipe, validate_config
from torchrl_daecrit.training.imitation import discounted_returns
from torchrl_daecrit.training.loss import ValueLoss

ROOT = Path(__file__).resolve().parents[1]
TINY = ROOT / "recipes" / "tiny.yaml"


def transition(batch: int, n: int = 3, terminated: bool = True, reward: float = 1.0) -> TensorDict:
    g = torch.Generator().manual_seed(0)
    obs = lambda: {  # noqa: E731
        K.ROBOT_STATE: torch.tensor([0.0, -4.0, 0.0, 0.0, 0.3, 0.0, 4.0, 1.0, 1.57]).expand(batch, 9).clone(),
        K.OBS_POS: torch.randn(batch, n, 2, generator=g) * 3,
        K.OBS_VEL: torch.randn(batch, n, 2, generator=g),
        K.OBS_RADIUS: torch.full((batch, n), 0.3),
        K.OBS_MASK: torch.ones(batch, n, dtype=torch.bool),
    }
    nxt = obs()
    nxt[K.REWARD] = torch.full((batch, 1), reward)
    nxt[K.TERMINATED] = torch.full((batch, 1), terminated)
    return TensorDict({**obs(), "next": nxt}, batch_size=[batch])


def test_td_target_of_terminal_step_is_its_reward():
    loss = ValueLoss(make_value_net("crit_lstm"))
    td = transition(5, terminated=True, reward=-0.25)
    assert torch.allclose(loss.td_target(td), torch.full((5, 1), -0.25))


def test_td_target_bootstraps_non_terminal_and_truncated_steps():
    loss = ValueLoss(make_value_net("crit_lstm"))
    td = transition(4, terminated=False, reward=0.0)
    with torch.no_grad():
        # Perturb the target params away from the online ones: the target must use the target net.
        for p in loss.target_value_network_params.values(True, True):
            p.add_(0.1)
    v_next = loss._value(td["next"], loss.target_value_network_params)
    assert torch.allclose(loss.td_target(td), loss.discount * v_next)
    assert loss.discount == pytest.approx(0.9 ** 0.25)


def test_discounted_returns_match_eq12():
    r = torch.tensor([0.0, -0.05, 1.0])
    d = 0.9 ** 0.25
    assert torch.allclose(discounted_returns(r, d), torch.tensor([-0.05 * d + d * d, -0.05 + d, 1.0]))


@pytest.mark.parametrize(
    "override, needle",
    [
        (["rl.episodez=5"], "'rl.episodez'"),
        (["bogus=1"], "'bogus'"),
        (["rl.lr=fast"], "'rl.lr'"),
        (["net=transformer"], "'transformer'"),
        (["env.obstacles=[5, 2]"], "[5, 2]"),
        (["rl.eps_start=1.5"], "rl.eps_start"),
        (["env.batch"], "key=value"),
    ],
)
def test_recipe_errors_name_the_key_and_value(override, needle):
    with pytest.raises(ValueError) as err:
        load_recipe(TINY, override)
    assert needle in str(err.value)


def test_unknown_key_in_recipe_file(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nrl: {episodes: 3, gamma: 0.5}\n")
    with pytest.raises(ValueError, match="'rl.gamma'"):
        load_recipe(bad)


def test_every_shipped_recipe_validates():
    recipes = sorted((ROOT / "recipes").glob("*.yaml"))
    assert len(recipes) >= 2
    import yaml

    for r in recipes:
        if (yaml.safe_load(r.read_text()) or {}).get("stage") == "dae":
            continue
        cfg = load_recipe(r)
        assert set(cfg) == set(DEFAULTS)


def test_overrides_and_defaults_are_paper_values():
    cfg = validate_config(apply_overrides({}, ["rl.episodes=7"]))
    assert cfg["rl"]["episodes"] == 7
    assert cfg["rl"]["batches_per_episode"] == 100 and cfg["rl"]["target_update"] == 50
    assert cfg["rl"]["eps_start"] == 0.5 and cfg["rl"]["eps_end"] == 0.1 and cfg["rl"]["eps_decay"] == 4000
    assert cfg["imitation"]["lr"] == 0.01 and cfg["rl"]["lr"] == 0.001 and cfg["rl"]["capacity"] == 100000
    assert cfg["rl"]["async"] is False  # strictly synchronous unless asked for


def test_target_network_copied_every_target_update_episodes(tmp_path):
    from torchrl_daecrit.training.value_rl import ValueTrainer

    cfg = load_recipe(TINY, ["rl.target_update=3"])
    tr = ValueTrainer(cfg, tmp_path, quiet=True)
    online = tr.loss.value_network_params
    target = tr.loss.target_value_network_params
    copies = []
    for step in range(1, 10):
        with torch.no_grad():
            for p in online.values(True, True):
                p.add_(0.01)
        tr.updater.step()
        same = all(torch.equal(a, b) for a, b in zip(online.values(True, True), target.values(True, True)))
        copies.append(same)
    assert copies == [False, False, True] * 3


def _train(args, **kw):
    env = dict(os.environ, OMP_NUM_THREADS="1")
    return subprocess.run([sys.executable, "-m", "torchrl_daecrit.cli", "train", *args], env=env,
                          capture_output=True, text=True, **kw)


def test_tiny_recipe_runs_end_to_end(tmp_path):
    out = tmp_path / "run"
    proc = _train([str(TINY), "--out", str(out), "--quiet"], timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert list((out / "tb").glob("events.out.tfevents.*"))
    assert (out / "config.yaml").is_file() and load_recipe(out / "config.yaml")["name"] == "tiny"
    net, payload = load_planner(out / "planner.pt")
    assert payload["config"]["net"] == "crit_lstm"
    meta = json.loads((out / "metrics.json").read_text())
    assert meta["episodes"] >= 16 and meta["updates"] > 0 and meta["il_counts"]
    assert 0.0 <= meta["final_eval"]["success"] <= 1.0
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    ea = EventAccumulator(str(out / "tb"))
    ea.Reload()
    tags = set(ea.Tags()["scalars"])
    assert {"il/loss", "train/loss", "train/success", "train/epsilon", "train/episodes_per_s", "val/success"} <= tags
    assert {e.value for e in ea.Scalars("train/policy_lag_updates")} == {0.0}  # synchronous: no lag


def test_async_sampling_trains_with_a_bounded_policy_lag(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from torchrl_daecrit.training.value_rl import ValueTrainer

    cfg = load_recipe(TINY, ["rl.async=true", "validation.every=0", "final_eval.cases=0"])
    meta = ValueTrainer(cfg, tmp_path, quiet=True).run()
    assert meta["episodes"] >= 16 and meta["updates"] > 0
    ea = EventAccumulator(str(tmp_path / "tb"))
    ea.Reload()
    lags = [e.value for e in ea.Scalars("train/policy_lag_updates")]
    per_batch = cfg["env"]["batch"] * cfg["rl"]["batches_per_episode"]  # updates per collected batch
    # the sampler collects the next batch while the learner updates: behind by one batch's updates, at most two
    assert max(lags) > 0 and max(lags) <= 2 * per_batch, lags
    assert all(torch.isfinite(torch.tensor([e.value for e in ea.Scalars("train/loss")])))


def _logged_episodes(tb_dir: Path) -> int:
    """Largest episode a run logged to TensorBoard (train/* scalars are logged every batch, before the checkpoint)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    ea = EventAccumulator(str(tb_dir))
    ea.Reload()
    if "train/episodes_per_s" not in ea.Tags()["scalars"]:
        return 0
    return max(e.step for e in ea.Scalars("train/episodes_per_s"))


def test_sigkill_then_resume_continues_from_checkpoint(tmp_path):
    """SIGKILL mid-run, then `--resume`: at most one checkpoint interval is lost, the run finishes and reports."""
    out = tmp_path / "run"
    every = 8
    args = [str(TINY), "rl.episodes=400", f"checkpoint.every={every}", "validation.every=0", "--out", str(out), "--quiet"]
    env = dict(os.environ, OMP_NUM_THREADS="1")
    proc = subprocess.Popen([sys.executable, "-m", "torchrl_daecrit.cli", "train", *args], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    state_file = out / "train_state.pt"
    deadline = time.time() + 240
    saved = 0
    try:
        while time.time() < deadline:
            if state_file.exists():
                try:
                    saved = load_train_state(state_file)["state"]["episodes"]
                except (ValueError, RuntimeError):
                    saved = 0  # being replaced right now
                if saved >= 16:
                    break
            time.sleep(0.2)
        assert saved >= 16, "no RL checkpoint appeared in time"
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == -signal.SIGKILL
    at_kill = load_train_state(state_file)["state"]["episodes"]  # the atomic write left a whole file
    assert saved <= at_kill < 400 and at_kill % every == 0
    # Work lost = episodes the killed process had finished (and logged) beyond its last checkpoint.
    logged = _logged_episodes(out / "tb")
    assert logged >= saved, "the killed run's TensorBoard log shows no progress: the loss bound is not checked"
    assert logged - at_kill <= every, f"killed at episode >= {logged}, last checkpoint {at_kill}: more than one interval lost"

    # `--resume DIR key=value`: the override applies (argparse would otherwise read it as RECIPE).
    res = _train(["--resume", str(out), f"rl.episodes={at_kill + every}", "--quiet"], timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    meta = json.loads((out / "metrics.json").read_text())
    assert meta["resumed_from_episode"] == at_kill
    assert meta["episodes"] == at_kill + every
    final = meta["final_eval"]
    assert final["cases"] == 4 and all(final[m] is not None for m in ("success", "collision", "timeout"))
    assert final["success"] + final["collision"] + final["timeout"] == pytest.approx(1.0)
    # ... and printed: the final metrics are reported on stdout too
    assert f"{at_kill + every} RL episodes; final eval (4 cases): success {final['success']}" in res.stdout
    done = load_train_state(state_file)["state"]
    assert done["phase"] == "done" and done["episodes"] == at_kill + every
    net, payload = load_planner(out / "planner.pt")
    assert payload["meta"]["resumed_from_episode"] == at_kill


def test_init_checkpoint_fine_tunes_from_a_planner_instead_of_imitation(tmp_path):
    from torchrl_daecrit.models.checkpoints import save_planner
    from torchrl_daecrit.training.value_rl import ValueTrainer

    torch.manual_seed(123)
    src = make_value_net("crit_lstm")
    save_planner(tmp_path / "init.pt", src, net="crit_lstm")
    cfg = load_recipe(TINY, [f"init.checkpoint={tmp_path / 'init.pt'}", "imitation.episodes=0", "rl.episodes=0",
                             "final_eval.cases=0", "validation.every=0"])
    trainer = ValueTrainer(cfg, tmp_path / "run", quiet=True)
    meta = trainer.run()
    assert meta["init_checkpoint"] == str(tmp_path / "init.pt") and meta["il_counts"] is None
    net, _ = load_planner(tmp_path / "run" / "planner.pt")
    for (k, a), b in zip(src.state_dict().items(), net.state_dict().values()):
        torch.testing.assert_close(a, b, msg=k)
    # the target network starts from the loaded weights too
    for k, v in trainer.loss.target_value_network_params.flatten_keys(".").items():
        torch.testing.assert_close(v.data, trainer.loss.value_network_params.flatten_keys(".")[k].data, msg=k)
    assert any(not torch.equal(a, b) for a, b in zip(src.state_dict().values(), make_value_net("crit_lstm").state_dict().values()))


def test_init_checkpoint_errors_name_the_problem(tmp_path):
    with pytest.raises(ValueError, match="imitation.episodes"):
        load_recipe(TINY, ["init.checkpoint=x.pt"])
    from torchrl_daecrit.models.checkpoints import save_planner
    from torchrl_daecrit.training.value_rl import ValueTrainer

    save_planner(tmp_path / "cadrl.pt", make_value_net("cadrl"), net="cadrl")
    for path, needle in [(tmp_path / "missing.pt", "missing.pt"), (tmp_path / "cadrl.pt", "cadrl")]:
        cfg = load_recipe(TINY, [f"init.checkpoint={path}", "imitation.episodes=0", "rl.episodes=0", "final_eval.cases=0"])
        with pytest.raises((ValueError, FileNotFoundError), match=needle):
            ValueTrainer(cfg, tmp_path / "run", quiet=True).run()


def test_lookahead_key_choices_and_rules():
    from torchrl_daecrit.planning.lookahead import LOOKAHEAD_MODES
    from torchrl_daecrit.training.config import _CHOICES

    assert _CHOICES["lookahead"] == LOOKAHEAD_MODES
    assert load_recipe(TINY)["lookahead"] == "received"  # the default: Algorithm 1's deployable planner
    with pytest.raises(ValueError, match="'lookahead'='oracle'"):
        load_recipe(TINY, ["lookahead=oracle"])
    with pytest.raises(ValueError, match=r"'lookahead'='simulator'.*'env.robots'=2"):
        load_recipe(TINY, ["lookahead=simulator", "env.robots=2"])
    with pytest.raises(ValueError, match=r"'lookahead'='simulator_clean'.*robot_visible'=True"):
        load_recipe(TINY, ["lookahead=simulator_clean", "env.robot_visible=true"])


def test_privileged_lookahead_trains_acts_and_is_named(tmp_path, monkeypatch):
    """``lookahead: simulator``: the training env exposes the next state, the behaviour policy and
    validation use the mode, and the run's metrics and planner file name it PRIVILEGED."""
    from torchrl_daecrit.planning import lookahead as la
    from torchrl_daecrit.training import envs
    from torchrl_daecrit.training.value_rl import ValueTrainer

    modes = []

    class Spy(la.LookaheadPolicy):
        def __init__(self, *a, **kw):
            super().__init__(*a, **kw)
            modes.append(self.lookahead_mode)

    # the behaviour policy, validation and the final evaluation import it from the module when built
    monkeypatch.setattr(la, "LookaheadPolicy", Spy)
    cfg = load_recipe(TINY, ["lookahead=simulator", "imitation.episodes=4", "rl.episodes=8", "validation.every=8",
                             "final_eval.cases=2"])
    env = envs.make_training_env(cfg, 2, "discrete", 0)
    assert K.TRUE_NEXT_POS in env.reset().keys()
    meta = ValueTrainer(cfg, tmp_path, quiet=True).run()
    assert modes and set(modes) == {"simulator"}  # behaviour policy, validation and final evaluation
    assert "PRIVILEGED" in meta["lookahead"]
    assert "PRIVILEGED" in json.loads((tmp_path / "metrics.json").read_text())["lookahead"]
    _, payload = load_planner(tmp_path / "planner.pt")
    assert payload["meta"]["lookahead"].startswith("simulator (PRIVILEGED")


def test_threads_key_sets_the_trainers_torch_threads(tmp_path):
    """``threads: N`` gives the training process N torch threads; the default stays one."""
    from torchrl_daecrit.training.value_rl import ValueTrainer

    before = torch.get_num_threads()
    try:
        assert load_recipe(TINY)["threads"] == 1
        ValueTrainer(load_recipe(TINY, ["threads=2"]), tmp_path / "two", quiet=True)
        assert torch.get_num_threads() == 2
        ValueTrainer(load_recipe(TINY), tmp_path / "one", quiet=True)
        assert torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(before)
