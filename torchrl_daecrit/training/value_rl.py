"""Two-stage value training (Algorithm 1 l. 9-45) as a plain TorchRL loop.

Stages, in the style of TorchRL's sota-implementations:

1. **Imitation**: ORCA demonstrations (``imitation.collect_demonstrations``), MC
   value targets, ``epochs`` of SGD (lr 0.01).
2. **Value RL**: a single-process ``Collector`` over the batched env (with the
   optional frozen defense transform) and the epsilon-greedy
   ``LookaheadPolicy`` yields whole episodes (``trajs_per_batch=B``,
   ``traj_format="cat"``); success/collision episodes (and, with
   ``rl.store_timeouts``, timeout episodes as truncations) go into a
   ``TensorDictReplayBuffer(LazyTensorStorage(capacity))`` seeded with the
   demonstrations; per collected episode ``rl.batches_per_episode`` SGD steps
   on the TD(0) target of the target net, which ``HardUpdate`` refreshes every
   ``rl.target_update`` episodes; eps 0.5 -> 0.1 linearly over 4000 episodes.

A checkpoint (``train_state.pt``: networks, optimizer, replay buffer, epsilon
schedule and generator, episode counters, RNG states) is written atomically every
``checkpoint.every`` episodes and at the end; ``resume=True`` continues from it.
TensorBoard logs (``torchrl.record.loggers.TensorboardLogger``) go to ``RUN/tb``.
"""
from __future__ import annotations

import copy
import math
import time
import warnings
from pathlib import Path

import torch
import yaml
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import Compose, TransformedEnv
from torchrl.objectives import HardUpdate
from torchrl.record.loggers import TensorboardLogger

from .. import __version__
from .. import keys as K
from ..envs.crowd import CrowdNavEnv
from ..evaluation.config import EvalConfig
from ..evaluation.protocol import evaluate
from ..models.registry import make_value_net
from ..planning.exploration import EpsilonGreedy, with_exploration
from ..planning.lookahead import LookaheadPolicy
from ..checkpoint_io import atomic_write_json, atomic_write_text, load_state_into
from ..provenance import git_commit
from .checkpoints import load_planner_into, load_train_state, save_planner, save_train_state
from .imitation import collect_demonstrations, fit_imitation
from .loss import OBS_KEYS, ValueLoss

__all__ = ["ValueTrainer", "RL_DOMAIN", "IL_DOMAIN"]

#: Offsets of the training-episode streams (disjoint from each other and from tests).
RL_DOMAIN = 0
IL_DOMAIN = 1_000_003
NEXT_KEYS = (*OBS_KEYS, K.REWARD, K.TERMINATED)


class _Progress:
    def __init__(self, total: int, desc: str, quiet: bool, initial: int = 0):
        self.bar = None
        if not quiet:
            from tqdm import tqdm

            self.bar = tqdm(total=total, desc=desc, initial=initial, unit="ep", dynamic_ncols=True)

    def update(self, n: int, **postfix) -> None:
        if self.bar is not None:
            self.bar.update(n)
            if postfix:
                self.bar.set_postfix(postfix, refresh=False)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


class ValueTrainer:
    """Runs one recipe in ``run_dir``; see the module docstring.

    Args:
        cfg: a resolved config (``training.config.load_recipe``).
        run_dir: output folder (``config.yaml``, ``tb/``, ``train_state.pt``,
            ``planner.pt``, ``metrics.json``).
        quiet: no progress bars.
        resume: continue from ``run_dir/train_state.pt``.
    """

    def __init__(self, cfg: dict, run_dir: str | Path, quiet: bool = False, resume: bool = False):
        self.cfg = cfg
        self.run_dir = Path(run_dir)
        self.quiet = quiet
        self.resume = resume
        self.run_dir.mkdir(parents=True, exist_ok=True)
        torch.set_num_threads(1)
        torch.manual_seed(cfg["seed"])
        self.value_net = make_value_net(cfg["net"])
        self.loss = ValueLoss(self.value_net)
        rl = cfg["rl"]
        # HardUpdate copies when its counter reaches the interval, i.e. every interval + 1 steps.
        self.updater = HardUpdate(self.loss, value_network_update_interval=rl["target_update"] - 1)
        self.optim = torch.optim.SGD(self.loss.value_network_params.values(True, True), lr=rl["lr"], momentum=rl["momentum"])
        self.rb = TensorDictReplayBuffer(storage=LazyTensorStorage(rl["capacity"]), batch_size=rl["batch_size"])
        self.explorer = EpsilonGreedy(81, rl["eps_start"], rl["eps_end"], rl["eps_decay"], seed=cfg["seed"] + 17)
        self.logger = TensorboardLogger(exp_name="tb", log_dir=str(self.run_dir))
        self.state = {"phase": "start", "episodes": 0, "env_episode_counter": 0, "updates": 0, "wall_s": 0.0,
                      "validation": [], "il_counts": None}

    # ------------------------------------------------------------------ envs
    def _transforms(self) -> list:
        d = self.cfg["defense"]
        if d["name"] == "none":
            return []
        from ..defenses.registry import make_defense

        kw = {"checkpoint": d["checkpoint"]} if d["checkpoint"] else {}
        if d["name"] == "dae":
            kw["history"] = d["history"]
        return [make_defense(d["name"], **kw)]

    def _env(self, batch: int, action_mode: str, seed: int):
        e = self.cfg["env"]
        base = CrowdNavEnv(batch_size=batch, obstacles=tuple(e["obstacles"]), scenario=e["scenario"],
                           robot_visible=e["robot_visible"], action_mode=action_mode, seed=seed)
        ts = self._transforms()
        return TransformedEnv(base, Compose(*ts)) if ts else base

    def _eval_config(self, cases: int, seed: int, obstacles) -> EvalConfig:
        d = self.cfg["defense"]
        return EvalConfig(planner=self.cfg["net"], defense=d["name"], defense_checkpoint=d["checkpoint"],
                          dae_history=d["history"], obstacles=tuple(obstacles), sets=1, cases=cases, seed=seed,
                          scenario=self.cfg["env"]["scenario"], robot_visible=self.cfg["env"]["robot_visible"])

    def validate(self, cases: int, seed: int, obstacles) -> dict:
        policy = LookaheadPolicy(self.value_net)
        res = evaluate(self._eval_config(cases, seed, obstacles), policy=policy, action_mode="discrete")
        return {m: res[m]["mean"] for m in ("success", "collision", "timeout", "nav_time")}

    # ------------------------------------------------------------------ checkpoints
    def _save(self) -> None:
        self.state["env_episode_counter"] = self.state.get("env_episode_counter", 0)
        save_train_state(
            self.run_dir / "train_state.pt",
            config=self.cfg,
            state=self.state,
            value_net=self.value_net,
            loss=self.loss,
            optimizer=self.optim,
            replay=self.rb,
            explorer=self.explorer,
            updater_counter=int(getattr(self.updater, "counter", 0)),
        )

    def _load(self) -> None:
        path = self.run_dir / "train_state.pt"
        # Every weight is checked against this run's net before anything is restored (errors name the file).
        payload = load_train_state(path, self.value_net)
        try:
            target = TensorDict(payload["target_params"]).unflatten_keys(".")
            if set(target.keys(True, True)) != set(self.loss.target_value_network_params.keys(True, True)):
                raise ValueError("its target-network parameters do not match this run's net")
        except (TypeError, ValueError, RuntimeError) as err:
            raise ValueError(f"cannot resume from {str(path)!r}: {err}") from err
        self.state = payload["state"]
        load_state_into(self.value_net, payload["value_net"], path, what=f"this run's {self.cfg['net']} net")
        self.loss.target_value_network_params.update_(target)
        try:
            self.optim.load_state_dict(payload["optimizer"])
        except (ValueError, KeyError, RuntimeError) as err:
            raise ValueError(f"cannot resume from {str(path)!r}: its optimizer state does not fit: {err}") from err
        if payload["replay"] is not None:
            self.rb.load_state_dict(payload["replay"])
        ex = payload["explorer"]
        self.explorer.steps_done = ex["steps_done"]
        self.explorer.set_epsilon(ex["eps"])
        self.explorer.generator.set_state(ex["generator"])
        self.updater.counter = payload["updater_counter"]
        torch.set_rng_state(payload["torch_rng"])

    # ------------------------------------------------------------------ stages
    def _copy_to_target(self) -> None:
        """Target net := online net (after imitation or a warm start)."""
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # "already initialized": we re-copy on purpose
            self.updater.init_()

    def _imitation(self) -> None:
        c = self.cfg["imitation"]
        init = self.cfg["init"]["checkpoint"]
        if init is not None:  # fine-tuning: start RL from a trained planner instead of imitation
            load_planner_into(self.value_net, init)
            self._copy_to_target()
            self.state.update(phase="il_done", init_checkpoint=str(init))
            self._save()
            return
        if c["episodes"] == 0:
            self.state["phase"] = "il_done"
            return
        t0 = time.perf_counter()
        bar = _Progress(c["episodes"], "imitation: ORCA demonstrations", self.quiet)
        env = self._env(min(64, c["episodes"]), "velocity", IL_DOMAIN + self.cfg["seed"])
        data, counts = collect_demonstrations(env, c["episodes"], safety_space=c["safety_space"],
                                              discount=self.loss.discount, progress=bar.update)
        bar.close()
        self.state["il_counts"] = counts
        collect_s = time.perf_counter() - t0
        self.logger.log_scalar("il/demo_success", counts["success"] / max(1, sum(counts.values())), step=0)
        bar = _Progress(c["epochs"], "imitation: value fit", self.quiet)
        gen = torch.Generator().manual_seed(self.cfg["seed"] + 3)

        def log(epoch, loss):
            self.logger.log_scalar("il/loss", loss, step=epoch)
            bar.update(1, loss=f"{loss:.4f}")

        fit_imitation(self.loss, data, c["epochs"], lr=c["lr"], batch_size=c["batch_size"], generator=gen, log=log)
        bar.close()
        # The replay memory starts with the demonstrations (Algorithm 1 l. 12), TD targets from here on.
        if data.shape[0]:
            keep = data.select(*OBS_KEYS, *(("next", k) for k in NEXT_KEYS))
            self.rb.extend(keep[-self.cfg["rl"]["capacity"]:])
        self._copy_to_target()
        self.state.update(phase="il_done", il_collect_s=collect_s, il_total_s=time.perf_counter() - t0,
                          il_samples=int(data.shape[0]))
        self._save()

    def _split_episodes(self, batch) -> list:
        ids = batch["collector", "traj_ids"].reshape(-1)
        bounds = torch.nonzero(ids[1:] != ids[:-1]).flatten().add(1).tolist()
        starts, ends = [0] + bounds, bounds + [ids.numel()]
        return [batch[s:e] for s, e in zip(starts, ends)]

    def _rl(self) -> None:
        rl, cfg = self.cfg["rl"], self.cfg
        total = rl["episodes"]
        if self.state["episodes"] >= total:
            return
        B = cfg["env"]["batch"]
        env = self._env(B, "discrete", RL_DOMAIN + cfg["seed"])
        base = env.base_env if isinstance(env, TransformedEnv) else env
        base._episode_counter = self.state["env_episode_counter"]
        policy = with_exploration(LookaheadPolicy(self.value_net), self.explorer)
        collector = Collector(env, policy, frames_per_batch=B * 8, total_frames=-1, trajs_per_batch=B,
                              traj_format="cat", auto_register_policy_transforms=False)
        bar = _Progress(total, f"value RL ({cfg['net']})", self.quiet, initial=self.state["episodes"])
        next_ckpt = (self.state["episodes"] // cfg["checkpoint"]["every"] + 1) * cfg["checkpoint"]["every"]
        every_val = cfg["validation"]["every"]
        next_val = (self.state["episodes"] // every_val + 1) * every_val if every_val else math.inf
        t_iter = time.perf_counter()
        try:
            for batch in collector:
                t_sample = time.perf_counter() - t_iter
                episodes = self._split_episodes(batch)
                outcome = {"success": 0, "collision": 0, "timeout": 0}
                keep = []
                for ep in episodes:
                    last = ep[-1]["next"]
                    o = "success" if last[K.SUCCESS].item() else "collision" if last[K.COLLISION].item() else "timeout"
                    outcome[o] += 1
                    if o != "timeout" or rl["store_timeouts"]:
                        keep.append(ep.select(*OBS_KEYS, *(("next", k) for k in NEXT_KEYS)))
                if keep:
                    self.rb.extend(torch.cat(keep, 0))
                n_eps = len(episodes)
                t0 = time.perf_counter()
                losses = []
                if len(self.rb) >= rl["batch_size"]:
                    for _ in range(n_eps * rl["batches_per_episode"]):
                        sample = self.rb.sample().exclude("index")
                        loss = self.loss(sample)["loss_value"]
                        self.optim.zero_grad()
                        loss.backward()
                        self.optim.step()
                        losses.append(float(loss.detach()))
                    self.state["updates"] += len(losses)
                t_update = time.perf_counter() - t0
                for _ in range(n_eps):
                    self.updater.step()
                self.explorer.step(n_eps)
                self.state["episodes"] += n_eps
                self.state["env_episode_counter"] = base._episode_counter
                ep_now = self.state["episodes"]
                elapsed = time.perf_counter() - t_iter
                self.state["wall_s"] += elapsed
                metrics = {
                    "train/success": outcome["success"] / n_eps,
                    "train/collision": outcome["collision"] / n_eps,
                    "train/timeout": outcome["timeout"] / n_eps,
                    "train/epsilon": self.explorer.epsilon,
                    "train/episodes_per_s": n_eps / max(elapsed, 1e-9),
                    "train/sample_s_per_episode": t_sample / n_eps,
                    "train/update_s_per_episode": t_update / n_eps,
                    "train/wall_s": self.state["wall_s"],
                    "train/replay_size": len(self.rb),
                }
                if losses:
                    metrics["train/loss"] = sum(losses) / len(losses)
                self.logger.log_metrics(metrics, step=ep_now)
                self.logger.experiment.flush()  # on disk before the checkpoint: a killed run's log is complete
                bar.update(n_eps, succ=f"{metrics['train/success']:.2f}", eps=f"{self.explorer.epsilon:.2f}")
                if ep_now >= next_val:
                    v = self.validate(cfg["validation"]["cases"], cfg["validation"]["seed"], cfg["validation"]["obstacles"])
                    v["episode"] = ep_now
                    self.state["validation"].append(v)
                    self.logger.log_metrics({f"val/{k}": x for k, x in v.items() if x is not None and k != "episode"}, step=ep_now)
                    next_val += every_val
                if ep_now >= next_ckpt or ep_now >= total:
                    self._save()
                    next_ckpt += cfg["checkpoint"]["every"]
                if ep_now >= total:
                    break
                t_iter = time.perf_counter()
        finally:
            collector.shutdown()
            bar.close()

    # ------------------------------------------------------------------ run
    def run(self) -> dict:
        """Run (or resume) every stage; return the final metrics (also in ``metrics.json``)."""
        atomic_write_text(self.run_dir / "config.yaml", yaml.safe_dump(self.cfg, sort_keys=False))
        resumed_from = None
        if self.resume and (self.run_dir / "train_state.pt").exists():
            self._load()
            resumed_from = self.state["episodes"]
        if self.state["phase"] == "start":
            self._imitation()
        self._rl()
        self.state["phase"] = "done"
        self._save()
        fe = self.cfg["final_eval"]
        final = self.validate(fe["cases"], fe["seed"], self.cfg["env"]["obstacles"]) if fe["cases"] else {}
        meta = {
            "recipe": self.cfg["name"],
            "commit": git_commit() or "unknown",
            "version": __version__,
            "episodes": self.state["episodes"],
            "resumed_from_episode": resumed_from,
            "updates": self.state["updates"],
            "wall_s_rl": self.state["wall_s"],
            "il_total_s": self.state.get("il_total_s"),
            "il_counts": self.state.get("il_counts"),
            "init_checkpoint": self.state.get("init_checkpoint"),
            "final_eval": {"cases": fe["cases"], "seed": fe["seed"], "obstacles": self.cfg["env"]["obstacles"], **final},
            "validation": self.state["validation"],
        }
        d = self.cfg["defense"]
        defense = None if d["name"] == "none" else copy.deepcopy(d)
        save_planner(self.run_dir / "planner.pt", self.value_net, net=self.cfg["net"], defense=defense, meta=meta)
        atomic_write_json(self.run_dir / "metrics.json", meta, indent=1)
        self.logger.log_metrics({f"final/{k}": v for k, v in final.items() if v is not None}, step=self.state["episodes"])
        return meta
