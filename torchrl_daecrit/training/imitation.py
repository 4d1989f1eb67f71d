"""Imitation stage (Algorithm 1 l. 9-10): ORCA demonstrations and the value pre-fit.

The ORCA robot (safety space 0.15, CrowdNav's ``il_policy``) runs seeded training
episodes in a batched env; every step becomes a transition ``(s_t, r_t, s_{t+1},
terminated)`` with the discounted Monte-Carlo return ``sum_t' gamma^((t'-t) dt
v_pref) r_t'`` (Eq. 12) as ``value_target``. Only episodes that end in success
or collision are kept (timeouts are dropped, as in CrowdNav). The value net is
then fitted with SGD (momentum 0.9) on MSE for ``epochs`` passes.

:func:`imitation_stage` is the stage as a training run runs it: the
demonstrations from the recipe's env (defense in the loop), the fit, and the
replay memory seeded with the demonstrations (Algorithm 1 l. 12).
"""
from __future__ import annotations

import time
from typing import Callable

import torch
from tensordict import TensorDict, TensorDictBase

from .. import keys as K
from ..envs.orca import OrcaPolicy
from .loss import OBS_KEYS, VALUE_TARGET, ValueLoss

__all__ = ["collect_demonstrations", "discounted_returns", "fit_imitation", "episode_transitions", "imitation_stage",
           "robot_trajectories", "IL_DOMAIN", "REPLAY_KEYS"]

#: Offset of the imitation episode stream (disjoint from the RL stream and the test sets).
IL_DOMAIN = 1_000_003
#: What a replay-memory transition keeps: the observation and the next step's observation, reward, terminated.
REPLAY_KEYS = (*OBS_KEYS, *(("next", k) for k in (*OBS_KEYS, K.REWARD, K.TERMINATED)))


def discounted_returns(rewards: torch.Tensor, discount: float) -> torch.Tensor:
    """``G_t = sum_{t' >= t} discount^(t'-t) r_t'`` along the last dim."""
    out = torch.zeros_like(rewards)
    g = torch.zeros_like(rewards[..., 0])
    for t in range(rewards.shape[-1] - 1, -1, -1):
        g = rewards[..., t] + discount * g
        out[..., t] = g
    return out


def episode_transitions(steps: list[TensorDictBase], row: int, length: int) -> TensorDictBase:
    """Stack the first ``length`` transitions of env row ``row`` from per-step tds."""
    obs = [s.get("obs")[row] for s in steps[:length]]
    nxt = [s.get("next")[row] for s in steps[:length]]
    td = torch.stack(obs, 0)
    td.set("next", torch.stack(nxt, 0))
    return td


def num_robots(env) -> int:
    """The learned robots per episode of a (possibly transformed) ``CrowdNavEnv``."""
    base = getattr(env, "base_env", env)
    return int(getattr(base, "K", 1))


def robot_trajectories(ep: TensorDictBase, num_robots: int) -> list[tuple[TensorDictBase, str]]:
    """The per-robot trajectories of one ``num_robots``-robot episode ``ep [T]`` (Algorithm 2).

    ``ep`` holds the steps of one env row, its per-robot leaves ``[T, K, ...]`` (the
    observation keys and ``("next", ...)`` with the reward and the robots' outcome
    flags). Robot k's trajectory is its own view of steps ``0..T_k-1``, ``T_k - 1`` its
    terminal step (a finished robot stops contributing transitions), with
    ``("next", TERMINATED)`` its own success or collision (a timeout is a truncation);
    the returned pairs are ``(transitions [T_k] with REPLAY_KEYS, outcome)``, robot 0 first.
    """
    nxt = ep.get("next")
    succ, coll, tout = (nxt.get(k).reshape(ep.shape[0], num_robots) for k in (K.SUCCESS, K.COLLISION, K.TIMEOUT))
    finished = succ | coll | tout
    keys = (*OBS_KEYS, *(("next", k) for k in (*OBS_KEYS, K.REWARD)))
    sel = ep.select(*keys)
    out = []
    for k in range(num_robots):
        hit = torch.nonzero(finished[:, k]).flatten()
        length = int(hit[0]) + 1 if hit.numel() else ep.shape[0]
        tr = sel.apply(lambda x: x[:length, k], batch_size=[length])
        term = (succ[:length, k] | coll[:length, k]).reshape(length, 1)
        tr.set(("next", K.TERMINATED), term)
        last = length - 1
        outcome = "success" if succ[last, k] else "collision" if coll[last, k] else "timeout"
        out.append((tr, outcome))
    return out


def collect_demonstrations(
    env,
    episodes: int,
    safety_space: float = 0.15,
    discount: float = 0.9 ** 0.25,
    progress: Callable[[int], None] | None = None,
) -> tuple[TensorDictBase, dict]:
    """Run ``episodes`` ORCA-robot episodes; return kept transitions and outcome counts.

    ``env`` is a (possibly transformed, e.g. DAE in the loop) ``CrowdNavEnv`` with
    ``action_mode="velocity"``; its seeded training stream supplies the episodes,
    ``B = env.batch_size`` at a time (the surplus of the last batch is dropped).
    With K learned robots every robot's demonstration is a trajectory
    (:func:`robot_trajectories`; the counts are per robot).
    """
    policy = OrcaPolicy(safety_space=safety_space)
    B = int(env.batch_size[0])
    robots = num_robots(env)
    kept: list[TensorDictBase] = []
    counts = {"success": 0, "collision": 0, "timeout": 0}
    done_eps = 0
    while done_eps < episodes:
        use = min(B, episodes - done_eps)
        td = env.reset()
        steps: list[TensorDictBase] = []
        lengths = torch.zeros(B, dtype=torch.long)
        finished = torch.zeros(B, dtype=torch.bool)
        while not finished.all():
            obs = td.select(*OBS_KEYS).clone()
            td = policy(td)
            out = env.step(td)["next"]
            nxt = out.select(*OBS_KEYS, K.REWARD, K.TERMINATED, K.TRUNCATED, K.SUCCESS, K.COLLISION, K.TIMEOUT)
            steps.append(TensorDict({"obs": obs, "next": nxt.clone()}, batch_size=[B]))
            lengths += (~finished).long()
            finished = out[K.DONE].reshape(B)
            td = out
        for b in range(use):
            if robots > 1:  # each robot's ORCA demonstration is a trajectory (Algorithm 2)
                for tr, outcome in robot_trajectories(episode_transitions(steps, b, int(lengths[b])), robots):
                    counts[outcome] += 1
                    if outcome != "timeout":
                        rewards = tr["next", K.REWARD].reshape(-1)
                        tr.set(VALUE_TARGET, discounted_returns(rewards, discount).reshape(-1, 1))
                        kept.append(tr)
                continue
            last = steps[lengths[b] - 1]["next"][b]
            outcome = "success" if last[K.SUCCESS].item() else "collision" if last[K.COLLISION].item() else "timeout"
            counts[outcome] += 1
            if outcome == "timeout":
                continue
            tr = episode_transitions(steps, b, int(lengths[b]))
            rewards = tr["next", K.REWARD].reshape(-1)
            tr.set(VALUE_TARGET, discounted_returns(rewards, discount).reshape(-1, 1))
            kept.append(tr)
        done_eps += use
        if progress is not None:
            progress(use)
    data = torch.cat(kept, 0) if kept else TensorDict({}, batch_size=[0])
    return data, counts


def fit_imitation(
    loss: ValueLoss,
    data: TensorDictBase,
    epochs: int,
    lr: float = 0.01,
    batch_size: int = 100,
    momentum: float = 0.9,
    generator: torch.Generator | None = None,
    log: Callable[[int, float], None] | None = None,
) -> list[float]:
    """``epochs`` passes of SGD on the MC targets; returns the mean loss per epoch."""
    n = data.shape[0]
    if n == 0 or epochs == 0:
        return []
    params = list(loss.value_network_params.values(True, True))
    opt = torch.optim.SGD(params, lr=lr, momentum=momentum)
    history = []
    for epoch in range(epochs):
        perm = torch.randperm(n, generator=generator)
        total, count = 0.0, 0
        for i in range(0, n, batch_size):
            batch = data[perm[i : i + batch_size]]
            out = loss(batch.select(*OBS_KEYS, VALUE_TARGET))
            opt.zero_grad()
            out["loss_value"].backward()
            opt.step()
            total += float(out["loss_value"].detach()) * batch.shape[0]
            count += batch.shape[0]
        history.append(total / count)
        if log is not None:
            log(epoch, history[-1])
    return history



def imitation_stage(cfg: dict, learner, logger, state: dict, quiet: bool = True) -> None:
    """Run the imitation stage of recipe ``cfg`` on ``learner``; records counts and timings in ``state``.

    ``imitation.episodes`` ORCA episodes from the seeded stream ``IL_DOMAIN +
    seed`` (at most 64 in parallel), ``imitation.epochs`` of SGD (generator
    seed + 3), the kept transitions (the last ``rl.capacity``) into
    ``learner.rb``, and the target net := the online net.
    """
    from .envs import make_training_env, robots_of
    from .progress import Progress

    c = cfg["imitation"]
    t0 = time.perf_counter()
    bar = Progress(c["episodes"], "imitation: ORCA demonstrations", quiet)
    env = make_training_env(cfg, min(64, c["episodes"]), "velocity", IL_DOMAIN + cfg["seed"], robots=robots_of(cfg, 0))
    data, counts = collect_demonstrations(env, c["episodes"], safety_space=c["safety_space"],
                                          discount=learner.loss.discount, progress=bar.update)
    bar.close()
    state["il_counts"] = counts
    collect_s = time.perf_counter() - t0
    logger.log_scalar("il/demo_success", counts["success"] / max(1, sum(counts.values())), step=0)
    bar = Progress(c["epochs"], "imitation: value fit", quiet)
    gen = torch.Generator().manual_seed(cfg["seed"] + 3)

    def log(epoch, loss):
        logger.log_scalar("il/loss", loss, step=epoch)
        bar.update(1, loss=f"{loss:.4f}")

    fit_imitation(learner.loss, data, c["epochs"], lr=c["lr"], batch_size=c["batch_size"], generator=gen, log=log)
    bar.close()
    # The replay memory starts with the demonstrations (Algorithm 1 l. 12), TD targets from here on.
    if data.shape[0]:
        learner.rb.extend(data.select(*REPLAY_KEYS)[-cfg["rl"]["capacity"]:])
    learner.copy_to_target()
    state.update(phase="il_done", il_collect_s=collect_s, il_total_s=time.perf_counter() - t0,
                 il_samples=int(data.shape[0]))
