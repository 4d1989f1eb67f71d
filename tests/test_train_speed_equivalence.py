"""The fast value-RL updates keep the maths: pre-built (sorted) inputs, cached TD targets, index sampling.

The reference is the per-batch update as it was before the cache (``rb.sample()``, the features
and the criticality sort on the raw observations, a target-net forward per batch), kept here as
``reference_sgd_steps``.
"""
from __future__ import annotations

import copy
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict

from torchrl_daecrit import keys as K
from torchrl_daecrit.models.registry import make_value_net
from torchrl_daecrit.training.config import load_recipe
from torchrl_daecrit.training.learner import Learner
from torchrl_daecrit.training.loss import ValueLoss, net_inputs, net_value

TINY = Path(__file__).resolve().parents[1] / "recipes" / "tiny.yaml"


def observations(batch: int, n: int, g: torch.Generator) -> dict:
    robot = torch.cat([torch.randn(batch, 4, generator=g), torch.full((batch, 1), 0.3),
                       torch.randn(batch, 2, generator=g) * 4, torch.ones(batch, 1),
                       torch.rand(batch, 1, generator=g) * 6], -1)
    mask = torch.rand(batch, n, generator=g) < 0.7
    mask[0] = False  # a state without any obstacle
    mask[1] = True  # and one with every row real
    return {
        K.ROBOT_STATE: robot,
        K.OBS_POS: torch.randn(batch, n, 2, generator=g) * 3,
        K.OBS_VEL: torch.randn(batch, n, 2, generator=g),
        K.OBS_RADIUS: torch.full((batch, n), 0.3),
        K.OBS_MASK: mask,
    }


def transitions(batch: int, n: int = 6, seed: int = 0) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    nxt = observations(batch, n, g)
    nxt[K.REWARD] = torch.randn(batch, 1, generator=g) * 0.1
    nxt[K.TERMINATED] = torch.rand(batch, 1, generator=g) < 0.2
    return TensorDict({**observations(batch, n, g), "next": nxt}, batch_size=[batch])


def reference_sgd_steps(learner: Learner, steps: int) -> list[float]:
    """The update loop before the cache: sample a TensorDict, features + sort + target forward per batch."""
    losses = []
    for _ in range(steps):
        sample = learner.rb.sample().exclude("index")
        loss = learner.loss(sample)["loss_value"]
        learner.optim.zero_grad()
        loss.backward()
        learner.optim.step()
        losses.append(float(loss.detach()))
    return losses


@pytest.mark.parametrize("net", ["crit_lstm", "lstm_rl", "sarl", "cadrl"])
def test_prebuilt_inputs_give_the_forward_value(net):
    torch.manual_seed(0)
    vnet = make_value_net(net)
    loss = ValueLoss(vnet)
    obs = TensorDict(observations(40, 7, torch.Generator().manual_seed(1)), batch_size=[40])
    expected = loss._value(obs, loss.value_network_params)
    inputs = loss.inputs_of(obs)
    # Same ops on the same batch: the same floats (the sort is done once, before, instead of in forward).
    assert torch.equal(loss.value_of_inputs(inputs), expected)
    assert torch.equal(net_value(vnet.module, net_inputs(vnet.module, *loss.value_model[0].features(
        *(obs.get(k) for k in loss.value_model[0].in_keys)))), expected)


def test_sort_key_does_not_depend_on_the_weights():
    """The stored sorted rows of a state are the same whatever the net's weights."""
    obs = TensorDict(observations(30, 8, torch.Generator().manual_seed(2)), batch_size=[30])
    torch.manual_seed(0)
    a = ValueLoss(make_value_net("crit_lstm")).inputs_of(obs)
    torch.manual_seed(1)
    b = ValueLoss(make_value_net("crit_lstm")).inputs_of(obs)
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    assert (a["length"] == obs[K.OBS_MASK].sum(-1)).all()
    # real rows first, zeroed padding after
    pad = torch.arange(8) >= a["length"].unsqueeze(-1)
    assert (a["seq"][pad] == 0).all()


def _learner(overrides=()) -> Learner:
    torch.manual_seed(0)
    return Learner(load_recipe(TINY, ["rl.batch_size=32", "rl.capacity=500", *overrides]))


def test_cached_targets_equal_the_per_batch_targets():
    lr = _learner()
    lr.rb.extend(transitions(300))  # a direct write (as imitation does): the cache is rebuilt
    lr.copy_to_target()
    with torch.no_grad():  # target params != online params
        for p in lr.loss.target_value_network_params.values(True, True):
            p.add_(0.05)
    lr.extend(transitions(120, seed=1))  # 300 + 120 > capacity 500: wraps around
    lr.sync_cache()
    for _ in range(3):
        idx = lr.sample_index()
        per_batch = lr.loss.td_target(lr.rb.storage.get(idx))
        _, cached = lr.cache.batch(idx)
        torch.testing.assert_close(cached, per_batch, rtol=1e-6, atol=1e-7)
    # Rows added after the targets were computed get theirs at insertion, with the same target params.
    lr.extend(transitions(50, seed=2))
    idx = torch.arange(420, 470) % 500
    torch.testing.assert_close(lr.cache.batch(idx)[1], lr.loss.td_target(lr.rb.storage.get(idx)), rtol=1e-6, atol=1e-7)
    # ... and exactly the targets a full recomputation gives.
    full = copy.deepcopy(lr.cache.data["target"][:500])
    lr.invalidate_cache()
    lr.sync_cache()
    assert torch.equal(lr.cache.data["target"][:500], full)


def test_losses_match_the_per_batch_update_loop_across_target_copies():
    ref, new = _learner(["rl.target_update=2"]), _learner(["rl.target_update=2"])
    data = transitions(200)
    ref.rb.extend(data.clone())
    new.rb.extend(data.clone())
    for lr in (ref, new):
        lr.copy_to_target()
    got, want = [], []
    for it in range(4):
        more = transitions(30, seed=10 + it)
        ref.rb.extend(more.clone())
        new.extend(more.clone())
        torch.manual_seed(100 + it)
        want += reference_sgd_steps(ref, 5)
        torch.manual_seed(100 + it)
        got += new.sgd_steps(5)
        ref.end_episodes(1)
        new.end_episodes(1)  # every second tick copies V -> V': the cached targets are refreshed
    torch.testing.assert_close(torch.tensor(got), torch.tensor(want), rtol=1e-5, atol=1e-7)
    for a, b in zip(ref.value_net.parameters(), new.value_net.parameters()):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)
    assert not torch.equal(torch.tensor(got[:5]), torch.tensor(got[-5:]))


def test_a_stale_cache_is_never_used():
    lr = _learner()
    lr.extend(transitions(100))
    lr.copy_to_target()
    lr.sync_cache()
    lr.rb.extend(transitions(40, seed=3))  # bypasses the cache
    lr.sync_cache()
    idx = torch.arange(100, 140)
    torch.testing.assert_close(lr.cache.batch(idx)[1], lr.loss.td_target(lr.rb.storage.get(idx)), rtol=1e-6, atol=1e-7)
