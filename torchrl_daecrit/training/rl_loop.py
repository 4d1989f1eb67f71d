"""The value-RL stage (Algorithm 1 l. 13-45) as a plain TorchRL loop.

A single-process ``Collector`` over the batched env (with the optional frozen
defense transform) and the epsilon-greedy ``LookaheadPolicy`` yields whole
episodes (``trajs_per_batch=B``, ``traj_format="cat"``); success/collision
episodes (and, with ``rl.store_timeouts``, timeout episodes as truncations) go
into the learner's replay memory; per collected episode
``rl.batches_per_episode`` SGD steps on the TD(0) target of the target net,
which ``HardUpdate`` refreshes every ``rl.target_update`` episodes; epsilon
anneals per episode. With ``env.robots = K > 1`` (Algorithm 2, docs/teams.md) the K
robots of an episode act with the same net, and each robot's trajectory up to its own
terminal step goes into the replay memory (K trajectories per episode; the schedules
still count episodes, ``train/success`` etc. are per robot, ``train/team_success``
per episode). Metrics go to the logger every batch (flushed before the
checkpoint, so a killed run's log is complete), validation every
``validation.every`` episodes, a checkpoint every ``checkpoint.every``
episodes and at the end.

With ``rl.async: true`` the collector runs in a sampler thread (its own copy of the
value net; torch ops release the GIL, so env + lookahead and the updates share the
two cores) one collected batch ahead of the learner: after each batch's updates the
learner posts its weights, which the sampler loads before it collects the next
batch. The lag of each batch's policy behind the learner (in SGD updates) is
logged as ``train/policy_lag_updates``. The default, ``rl.async: false``, is the
strictly synchronous loop (a seeded run is reproducible; its lag is 0).
"""
from __future__ import annotations

import copy
import math
import queue
import threading
import time
from typing import Callable

import torch
from torchrl.collectors import Collector
from torchrl.envs import TransformedEnv

from .. import keys as K
from .envs import make_behaviour_policy, make_training_env, robots_of
from .imitation import REPLAY_KEYS, robot_trajectories
from .learner import Learner
from .progress import Progress

__all__ = ["RL_DOMAIN", "rl_stage", "split_episodes"]

#: Offset of the RL episode stream (disjoint from the imitation stream and the test sets).
RL_DOMAIN = 0


def split_episodes(batch) -> list:
    """The episodes of a ``traj_format="cat"`` collector batch, by its trajectory ids."""
    ids = batch["collector", "traj_ids"].reshape(-1)
    bounds = torch.nonzero(ids[1:] != ids[:-1]).flatten().add(1).tolist()
    starts, ends = [0] + bounds, bounds + [ids.numel()]
    return [batch[s:e] for s, e in zip(starts, ends)]


class AsyncSampler:
    """Runs ``collector`` in a thread, at most one batch ahead (see the module docstring).

    ``next()`` returns ``(batch, env_episode_counter, updates_of_policy)``; :meth:`post`
    hands the learner's weights (after ``updates`` SGD updates) to the sampler, which
    loads them into ``policy_net`` before it collects its next batch.
    """

    def __init__(self, collector, base_env, policy_net):
        self.collector, self.base, self.policy_net = collector, base_env, policy_net
        self._queue: queue.Queue = queue.Queue(maxsize=1)
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._pending: tuple[dict, int] | None = None
        self._policy_updates = 0
        self._thread = threading.Thread(target=self._run, name="rl-sampler", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        torch.set_num_threads(1)
        try:
            for batch in self.collector:
                # a copy: the collector may reuse its buffers while the learner reads this batch
                item = (batch.clone(), self.base._episode_counter, self._policy_updates)
                while not self._stop.is_set():
                    try:
                        self._queue.put(item, timeout=0.1)
                        break
                    except queue.Full:
                        continue
                if self._stop.is_set():
                    return
                with self._lock:
                    pending, self._pending = self._pending, None
                if pending is not None:
                    self.policy_net.load_state_dict(pending[0])
                    self._policy_updates = pending[1]
        except BaseException as err:  # handed to the learner thread
            self._queue.put(err)

    def next(self):
        while True:
            try:
                item = self._queue.get(timeout=1.0)
            except queue.Empty:
                if not self._thread.is_alive():
                    raise RuntimeError("the sampler thread stopped without a batch") from None
                continue
            if isinstance(item, BaseException):
                raise item
            return item

    def post(self, state_dict: dict, updates: int) -> None:
        weights = {k: v.detach().clone() for k, v in state_dict.items()}
        with self._lock:
            self._pending = (weights, updates)

    def close(self) -> None:
        self._stop.set()
        while self._thread.is_alive():
            try:
                self._queue.get(timeout=0.1)
            except queue.Empty:
                pass
            self._thread.join(timeout=0.1)


def _batches(collector, base, sampler: AsyncSampler | None):
    """``(batch, env_episode_counter, updates_of_policy or None)`` per collected batch."""
    if sampler is None:
        for batch in collector:
            yield batch, base._episode_counter, None
    else:
        while True:
            yield sampler.next()


def rl_stage(cfg: dict, learner: Learner, state: dict, logger, save: Callable[[], None],
             validate: Callable[[int, int, list], dict], quiet: bool = True) -> None:
    """Run value RL until ``state["episodes"]`` reaches ``rl.episodes`` (continuing a resumed ``state``).

    A curriculum ``env.robots: [K1, K2, ...]`` runs equal shares of ``rl.episodes`` with K1
    robots, then K2, ... (one env per phase; the episode stream, the schedules and the replay
    memory go on across the phases; a resumed run continues in its phase).
    """
    curriculum = cfg["env"].get("robots", 1)
    if not isinstance(curriculum, list):
        return _rl_phase(cfg, learner, state, logger, save, validate, quiet)
    total = cfg["rl"]["episodes"]
    for j, k in enumerate(curriculum):
        end = total * (j + 1) // len(curriculum)
        if state["episodes"] < end:
            _rl_phase(cfg, learner, state, logger, save, validate, quiet, robots=k, until=end)
    return None


def _rl_phase(cfg: dict, learner: Learner, state: dict, logger, save: Callable[[], None],
              validate: Callable[[int, int, list], dict], quiet: bool = True, robots: int | None = None,
              until: int | None = None) -> None:
    """Value RL with ``robots`` robots per episode (default: the recipe's) until ``until`` episodes (default ``rl.episodes``)."""
    rl = cfg["rl"]
    total = rl["episodes"] if until is None else until
    if state["episodes"] >= total:
        return
    B = cfg["env"]["batch"]
    robots = robots_of(cfg) if robots is None else robots
    env = make_training_env(cfg, B, "discrete", RL_DOMAIN + cfg["seed"], robots=robots)
    base = env.base_env if isinstance(env, TransformedEnv) else env
    base._episode_counter = state["env_episode_counter"]
    use_async = rl.get("async", False)
    # async: the sampler acts with its own copy of the net, refreshed after each batch's updates
    policy_net = copy.deepcopy(learner.value_net) if use_async else learner.value_net
    policy = make_behaviour_policy(policy_net, cfg, learner.explorer)
    collector = Collector(env, policy, frames_per_batch=B * 8, total_frames=-1, trajs_per_batch=B,
                          traj_format="cat", auto_register_policy_transforms=False)
    sampler = AsyncSampler(collector, base, policy_net) if use_async else None
    bar = Progress(total, f"value RL ({cfg['net']})", quiet, initial=state["episodes"])
    next_ckpt = (state["episodes"] // cfg["checkpoint"]["every"] + 1) * cfg["checkpoint"]["every"]
    every_val = cfg["validation"]["every"]
    next_val = (state["episodes"] // every_val + 1) * every_val if every_val else math.inf
    t_iter = time.perf_counter()
    try:
        for batch, env_counter, policy_updates in _batches(collector, base, sampler):
            t_sample = time.perf_counter() - t_iter  # async: the wait for the sampler
            lag = 0 if policy_updates is None else state["updates"] - policy_updates
            episodes = split_episodes(batch)
            outcome = {"success": 0, "collision": 0, "timeout": 0}
            keep = []
            team_success = 0
            for ep in episodes:
                if robots > 1:  # K trajectories per episode (Algorithm 2), rates per robot
                    trajs = robot_trajectories(ep, robots)
                    team_success += all(o == "success" for _, o in trajs)
                    for tr, o in trajs:
                        outcome[o] += 1
                        if o != "timeout" or rl["store_timeouts"]:
                            keep.append(tr.select(*REPLAY_KEYS))
                    continue
                last = ep[-1]["next"]
                o = "success" if last[K.SUCCESS].item() else "collision" if last[K.COLLISION].item() else "timeout"
                outcome[o] += 1
                if o != "timeout" or rl["store_timeouts"]:
                    keep.append(ep.select(*REPLAY_KEYS))
            if keep:
                learner.extend(torch.cat(keep, 0))
            n_eps = len(episodes)
            n_trajs = n_eps * robots
            t0 = time.perf_counter()
            losses = []
            if len(learner.rb) >= rl["batch_size"]:
                losses = learner.sgd_steps(n_eps * rl["batches_per_episode"])
                state["updates"] += len(losses)
            if sampler is not None:
                sampler.post(learner.value_net.state_dict(), state["updates"])
            t_update = time.perf_counter() - t0
            learner.end_episodes(n_eps)
            state["episodes"] += n_eps
            state["env_episode_counter"] = env_counter
            ep_now = state["episodes"]
            elapsed = time.perf_counter() - t_iter
            state["wall_s"] += elapsed
            metrics = {
                "train/success": outcome["success"] / n_trajs,
                "train/collision": outcome["collision"] / n_trajs,
                "train/timeout": outcome["timeout"] / n_trajs,
                "train/epsilon": learner.explorer.epsilon,
                "train/episodes_per_s": n_eps / max(elapsed, 1e-9),
                "train/sample_s_per_episode": t_sample / n_eps,
                "train/update_s_per_episode": t_update / n_eps,
                "train/wall_s": state["wall_s"],
                "train/replay_size": len(learner.rb),
                "train/policy_lag_updates": lag,
            }
            if robots > 1:
                metrics["train/team_success"] = team_success / n_eps
            if losses:
                metrics["train/loss"] = sum(losses) / len(losses)
            logger.log_metrics(metrics, step=ep_now)
            logger.experiment.flush()  # on disk before the checkpoint: a killed run's log is complete
            bar.update(n_eps, succ=f"{metrics['train/success']:.2f}", eps=f"{learner.explorer.epsilon:.2f}")
            if ep_now >= next_val:
                v = validate(cfg["validation"]["cases"], cfg["validation"]["seed"], cfg["validation"]["obstacles"])
                v["episode"] = ep_now
                state["validation"].append(v)
                logger.log_metrics({f"val/{k}": x for k, x in v.items() if x is not None and k != "episode"}, step=ep_now)
                next_val += every_val
            if ep_now >= next_ckpt or ep_now >= total:
                save()
                next_ckpt += cfg["checkpoint"]["every"]
            if ep_now >= total:
                break
            t_iter = time.perf_counter()
    finally:
        if sampler is not None:
            sampler.close()
        collector.shutdown()
        bar.close()
