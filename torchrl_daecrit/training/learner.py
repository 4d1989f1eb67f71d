"""What value training learns with: the value net, its loss and target net, SGD, replay memory, epsilon.

Built in a fixed order from the recipe (so a seeded run draws the same initial
weights): ``make_value_net``, :class:`~.loss.ValueLoss` (online and target
parameters), ``HardUpdate`` (copies V -> V' every ``rl.target_update``
episodes), SGD, a ``TensorDictReplayBuffer(LazyTensorStorage(rl.capacity))`` and
the ``EpsilonGreedy`` schedule (its own generator, seed + 17).
"""
from __future__ import annotations

import warnings

import torch
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.objectives import HardUpdate

from ..models.registry import make_value_net
from ..planning.exploration import EpsilonGreedy
from .loss import ValueLoss

__all__ = ["Learner"]


class Learner:
    """The learning parts of a value-training run (see the module docstring).

    Attributes:
        value_net, loss, updater, optim, rb, explorer: as built from ``cfg``.
    """

    def __init__(self, cfg: dict):
        rl = cfg["rl"]
        self.value_net = make_value_net(cfg["net"])
        self.loss = ValueLoss(self.value_net)
        # HardUpdate copies when its counter reaches the interval, i.e. every interval + 1 steps.
        self.updater = HardUpdate(self.loss, value_network_update_interval=rl["target_update"] - 1)
        self.optim = torch.optim.SGD(self.loss.value_network_params.values(True, True), lr=rl["lr"], momentum=rl["momentum"])
        self.rb = TensorDictReplayBuffer(storage=LazyTensorStorage(rl["capacity"]), batch_size=rl["batch_size"])
        self.explorer = EpsilonGreedy(81, rl["eps_start"], rl["eps_end"], rl["eps_decay"], seed=cfg["seed"] + 17)
        self.capacity = rl["capacity"]

    def copy_to_target(self) -> None:
        """Target net := online net (after imitation or a warm start)."""
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # "already initialized": we re-copy on purpose
            self.updater.init_()

    def sgd_steps(self, steps: int) -> list[float]:
        """``steps`` SGD steps on replay samples (TD(0) targets of the target net); the losses."""
        losses = []
        for _ in range(steps):
            sample = self.rb.sample().exclude("index")
            loss = self.loss(sample)["loss_value"]
            self.optim.zero_grad()
            loss.backward()
            self.optim.step()
            losses.append(float(loss.detach()))
        return losses

    def end_episodes(self, n: int) -> None:
        """Per finished episode: one target-update tick; then the epsilon schedule advances ``n`` episodes."""
        for _ in range(n):
            self.updater.step()
        self.explorer.step(n)
