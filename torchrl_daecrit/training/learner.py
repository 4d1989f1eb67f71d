"""What value training learns with: the value net, its loss and target net, SGD, replay memory, epsilon.

Built in a fixed order from the recipe (so a seeded run draws the same initial
weights): ``make_value_net``, :class:`~.loss.ValueLoss` (online and target
parameters), ``HardUpdate`` (copies V -> V' every ``rl.target_update``
episodes), SGD, a ``TensorDictReplayBuffer(LazyTensorStorage(rl.capacity))`` and
the ``EpsilonGreedy`` schedule (its own generator, seed + 17).

The replay buffer holds the raw transitions (what ``train_state.pt`` saves). An
update batch does not read them: :class:`ReplayCache` keeps, per buffer row and
pre-stacked, the net's weight-free inputs of ``s_t`` and ``s_{t+1}`` (for the LSTM
nets the robot-frame features with the rows already sorted by criticality or
distance, and their lengths: the sort key depends on the state only, not on the
weights), the reward, ``terminated`` and the TD(0) target
``r + gamma^(dt v_pref) V'(s_{t+1})``. The target params only change when
``HardUpdate`` copies (every ``rl.target_update`` episodes), so the targets of
the whole buffer are computed once per copy and those of new rows at insertion,
with the same target params a per-batch target would use (Algorithm 1 l. 41).
An update samples indices with the buffer's own sampler (the same random
stream as ``rb.sample()``), gathers the pre-built tensors and runs only the
LSTM and the MLP (docs/training.md, "Speed").
"""
from __future__ import annotations

import warnings

import torch
from tensordict import TensorDictBase
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.objectives import HardUpdate

from .. import keys as K
from ..models.registry import make_value_net
from ..planning.exploration import EpsilonGreedy
from .loss import ValueLoss

__all__ = ["Learner", "ReplayCache"]

#: Rows per chunk when the cache (re)computes inputs or targets for many buffer rows at once.
CACHE_CHUNK = 2048


class ReplayCache:
    """Pre-built update inputs and TD targets, one row per replay-buffer row (module docstring).

    Args:
        loss: the run's :class:`~.loss.ValueLoss` (builds the inputs and targets).
        capacity: the replay buffer's capacity (rows).
    """

    def __init__(self, loss: ValueLoss, capacity: int):
        self.loss = loss
        self.capacity = int(capacity)
        self.data: dict[str, torch.Tensor] | None = None  # key -> [capacity, ...], allocated on first write
        self.synced = 0  # the buffer writer's write count the rows are built for
        self.targets_valid = False

    def _allocate(self, row: dict[str, torch.Tensor]) -> None:
        # ``empty``: the pages of rows never written are never touched.
        self.data = {k: torch.empty((self.capacity, *v.shape[1:]), dtype=v.dtype) for k, v in row.items()}
        self.data["target"] = torch.empty((self.capacity, 1), dtype=row["reward"].dtype)

    def _build(self, td: TensorDictBase) -> dict[str, torch.Tensor]:
        obs = self.loss.inputs_of(td)
        nxt = self.loss.inputs_of(td.get("next"))
        row = {f"obs.{k}": v for k, v in obs.items()}
        row.update({f"next.{k}": v for k, v in nxt.items()})
        row["reward"] = td.get(("next", K.REWARD)).reshape(-1, 1)
        row["terminated"] = td.get(("next", K.TERMINATED)).reshape(-1, 1)
        return row

    def write(self, index: torch.Tensor, td: TensorDictBase) -> None:
        """Build the rows of transitions ``td`` that the buffer wrote at ``index`` (and their targets)."""
        index = index.reshape(-1)
        if index.numel() == 0:
            return
        row = self._build(td)
        if self.data is None:
            self._allocate(row)
        for k, v in row.items():
            self.data[k][index] = v
        if self.targets_valid:
            self.data["target"][index] = self._targets(row)

    def _targets(self, row: dict[str, torch.Tensor]) -> torch.Tensor:
        nxt = {k[5:]: v for k, v in row.items() if k.startswith("next.")}
        return self.loss.target_of_inputs(nxt, row["reward"], row["terminated"])

    def rebuild(self, rb: TensorDictReplayBuffer) -> None:
        """Rebuild every row from the buffer's storage (after a restore or a write that bypassed the cache)."""
        n = len(rb)
        self.targets_valid = False
        for i in range(0, n, CACHE_CHUNK):
            idx = torch.arange(i, min(n, i + CACHE_CHUNK))
            self.write(idx, rb.storage.get(idx))
        self.synced = rb.writer._write_count

    def refresh_targets(self, n: int) -> None:
        """Targets of rows ``[0, n)`` with the current target params (after a target-network copy)."""
        for i in range(0, n, CACHE_CHUNK):
            sl = slice(i, min(n, i + CACHE_CHUNK))
            self.data["target"][sl] = self._targets({k: v[sl] for k, v in self.data.items() if k != "target"})
        self.targets_valid = True

    def batch(self, index: torch.Tensor) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
        """Online-net inputs and targets of the rows ``index`` (gathered from the pre-built tensors)."""
        inputs = {k[4:]: v[index] for k, v in self.data.items() if k.startswith("obs.")}
        return inputs, self.data["target"][index]


class Learner:
    """The learning parts of a value-training run (see the module docstring).

    Attributes:
        value_net, loss, updater, optim, rb, explorer: as built from ``cfg``.
        cache: the :class:`ReplayCache` of ``rb``.
    """

    def __init__(self, cfg: dict):
        rl = cfg["rl"]
        self.value_net = make_value_net(cfg["net"])
        self.loss = ValueLoss(self.value_net)
        # HardUpdate copies when its counter reaches the interval, i.e. every interval + 1 steps.
        self.updater = HardUpdate(self.loss, value_network_update_interval=rl["target_update"] - 1)
        # foreach: one fused kernel per update over all the params (the same arithmetic as the per-param loop).
        self.optim = torch.optim.SGD(self.loss.value_network_params.values(True, True), lr=rl["lr"], momentum=rl["momentum"],
                                     foreach=True)
        self.rb = TensorDictReplayBuffer(storage=LazyTensorStorage(rl["capacity"]), batch_size=rl["batch_size"])
        self.explorer = EpsilonGreedy(81, rl["eps_start"], rl["eps_end"], rl["eps_decay"], seed=cfg["seed"] + 17)
        self.capacity = rl["capacity"]
        self.batch_size = rl["batch_size"]
        self.cache = ReplayCache(self.loss, self.capacity)

    def extend(self, td: TensorDictBase) -> torch.Tensor:
        """Add transitions (``imitation.REPLAY_KEYS``) to the buffer and their pre-built rows to the cache.

        A write straight to ``rb`` is caught at the next update (the cache is then rebuilt).
        """
        before = self.rb.writer._write_count
        index = self.rb.extend(td)
        if before == self.cache.synced:
            self.cache.write(index, td)
            self.cache.synced = self.rb.writer._write_count
        return index

    def invalidate_cache(self) -> None:
        """The buffer or the target params changed outside this class: rebuild before the next update."""
        self.cache.synced = -1
        self.cache.targets_valid = False

    def sync_cache(self) -> None:
        """Make the cache match the buffer and the current target params."""
        if self.cache.synced != self.rb.writer._write_count:
            self.cache.rebuild(self.rb)
        if not self.cache.targets_valid:
            self.cache.refresh_targets(len(self.rb))

    def copy_to_target(self) -> None:
        """Target net := online net (after imitation or a warm start)."""
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # "already initialized": we re-copy on purpose
            self.updater.init_()
        self.cache.targets_valid = False

    def sample_index(self) -> torch.Tensor:
        """Indices of one batch, drawn by the buffer's sampler (the random stream of ``rb.sample()``)."""
        index, _ = self.rb.sampler.sample(self.rb.storage, self.batch_size)
        return index

    def sgd_steps(self, steps: int) -> list[float]:
        """``steps`` SGD steps on replay samples (TD(0) targets of the target net); the losses."""
        self.sync_cache()
        losses = []
        for _ in range(steps):
            inputs, target = self.cache.batch(self.sample_index())
            loss = self.loss.loss_of_inputs(inputs, target)
            self.optim.zero_grad()
            loss.backward()
            self.optim.step()
            losses.append(float(loss.detach()))
        return losses

    def end_episodes(self, n: int) -> None:
        """Per finished episode: one target-update tick; then the epsilon schedule advances ``n`` episodes."""
        for _ in range(n):
            if self.updater.counter == self.updater.value_network_update_interval:
                self.cache.targets_valid = False  # this tick copies V -> V'
            self.updater.step()
        self.explorer.step(n)
