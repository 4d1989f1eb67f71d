"""One TorchRL transform contract for every observation transform of the stack.

Modelled on TorchRL's own transform suite (``TransformBase`` in torchrl's
test/transforms): every transform is checked alone on an env, inside
``SerialEnv`` / ``ParallelEnv`` (both nestings), without an env, inside a
``Compose``, inside a model, as a replay-buffer transform and for its (empty)
inverse, plus what this package needs on top: ``clone()`` and pickling give an
independent transform with the same output, the declared ``in_keys`` / state
keys are all it reads and the declared ``out_keys`` are all it writes, and a
partial reset keeps the state of the rows that were not reset.

The cases are :data:`CASES` (id -> zero-argument factory): every attack of the
registry (and a few variants with per-episode state), every defense of the
defense registry with the shipped checkpoints, the DAE's three histories and
every sensing transform (a missing detection is NaN where ``OBS_DETECTED`` is
False: outputs are compared NaN for NaN, and finite where detected).
A new transform joins with one line, e.g.::

    CASES["sensing_noise"] = lambda: SensingNoise(sigma=0.1, seed=0)

A transform whose state is a history it cannot rebuild offline says so with
``needs_history() -> True`` and must then raise ``ConfigError`` on a tensordict
without its state keys (replay-buffer samples of a rollout recorded without it).

The ``ParallelEnv`` checks start worker processes: they run for :data:`PARALLEL_CASES`
by default and for every case with ``DAECRIT_CONTRACT_PARALLEL=1``.
"""
from __future__ import annotations

import os
import pickle
from typing import Callable

import cloudpickle
import pytest
import torch
from tensordict import TensorDictBase
from torch import nn
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.envs import Compose, ParallelEnv, SerialEnv, TransformedEnv
from torchrl.envs.transforms import Transform
from torchrl.envs.utils import check_env_specs

from mocks import LinearMockCrowd

from torchrl_daecrit import keys as K
from torchrl_daecrit.attacks import ATTACKS, Delay, dae_training_mixture, make_attack
from torchrl_daecrit.defenses import DEFENSE_NAMES, make_defense
from torchrl_daecrit.defenses.registry import shipped_checkpoint
from torchrl_daecrit.errors import ConfigError
from torchrl_daecrit.sensing import Dropout, GaussianNoise, Latency, RangeLimit, VelocityBias, make_sensing

__all__ = ["CASES", "PARALLEL_CASES", "TransformContract", "mock_env"]

#: Small parameters for the attacks whose default would be a no-op on the mock's scale.
_ATTACK_OPTIONS = {"slow_drift": {"scale": 0.5}, "ghost_offset": {"scale": 0.5}, "repel": {"scale": 0.5}}

#: id -> factory of a fresh transform (seeded).
CASES: dict[str, Callable[[], Transform]] = {
    **{f"attack_{n}": (lambda n=n: make_attack(n, seed=0, **_ATTACK_OPTIONS.get(n, {}))) for n in ATTACKS},
    "attack_biased_k1_from_reset": lambda: make_attack("biased", 1.0, targets=1, start=0, seed=0),
    "attack_delay3": lambda: Delay(3, seed=0),
    "attack_removal_copy_velocity_nearest": lambda: make_attack("physical_removal", targets="nearest",
                                                                copy_velocity=True, seed=0),
    "attack_mixture_per_episode": lambda: dae_training_mixture(seed=0, per="episode"),
    **{f"defense_{n}": (lambda n=n: make_defense(n)) for n in DEFENSE_NAMES if n != "dae"},
    **{f"defense_dae_{h}": (lambda h=h: make_defense("dae", history=h)) for h in ("oracle", "received", "recursive")},
    "defense_robust_lidar": lambda: make_defense("robust", sensing="lidar"),
    "defense_robust_lidar_all_options": lambda: make_defense("robust", sensing="lidar", white_fuse=True,
                                                             reconfirm=3, rollback=12, mix_first_fix=True),
    "defense_robust_radar_velocity_bias_state": lambda: make_defense("robust", sensing="radar", rollback=12,
                                                                     checkpoint=shipped_checkpoint("robust").with_name("robust_vbias.pt")),
    "sensing_noise": lambda: GaussianNoise(sigma_pos=0.1, sigma_vel=0.1, seed=0),
    "sensing_velocity_bias": lambda: VelocityBias(0.2, seed=0),
    "sensing_dropout": lambda: Dropout(0.3, seed=0),
    "sensing_latency2": lambda: Latency(2, seed=0),
    "sensing_range": lambda: RangeLimit(5.0, seed=0),
    "sensing_mixture": lambda: make_sensing(["ideal", "lidar", "broadcast"], seed=0)[0],
}

#: The cases whose ParallelEnv checks run by default (one stateful attack, one learned defense).
PARALLEL_CASES = ("attack_delay3", "defense_dae_oracle")
_ALL_PARALLEL = os.environ.get("DAECRIT_CONTRACT_PARALLEL") == "1"

B, N = 3, 4


def mock_env(seed: int = 0) -> LinearMockCrowd:
    """The shared mock crowd: 3 rows (row 0's episodes last 2 steps, so rollouts reset it alone), 4 slots."""
    return LinearMockCrowd(batch_size=B, n=N, lengths=[2, 6, 6], seed=seed)


def _transformed_mock(factory: Callable[[], Transform]) -> Callable[[], TransformedEnv]:
    def make() -> TransformedEnv:
        return TransformedEnv(mock_env(), factory())

    return make


def _state_keys(t: Transform) -> list:
    return list(getattr(t, "state_keys", []))


def _needs_history(t: Transform) -> bool:
    return bool(getattr(t, "needs_history", lambda: False)())


def _still(td: TensorDictBase) -> TensorDictBase:
    return td.set(K.ACTION, torch.zeros(*td.batch_size, 2))


def _recorded_step(factory) -> tuple[Transform, TensorDictBase]:
    """A transform and the root of a mid-episode step recorded with it (its state keys included)."""
    env = _transformed_mock(factory)()
    td = env.rollout(3, break_when_any_done=False)
    return env.transform, td[:, -1].exclude("next")


def _plain_steps() -> TensorDictBase:
    """Steps of the mock without any transform (what a replay buffer of raw data holds), flattened."""
    env = mock_env()
    env.set_seed(0)
    return env.rollout(4, break_when_any_done=False).reshape(-1)


def _assert_same(a: TensorDictBase, b: TensorDictBase, keys) -> None:
    for k in keys:
        va, vb = a.get(k, None), b.get(k, None)
        assert (va is None) == (vb is None), k
        if va is not None:  # NaN (a missing detection) equals NaN
            assert torch.equal(va, vb) or (va.is_floating_point() and va.shape == vb.shape and torch.allclose(
                va, vb, rtol=0, atol=0, equal_nan=True)), k


class TransformContract:
    """The contract; a test module subclasses it and parametrises ``case`` over :data:`CASES`."""

    @pytest.fixture
    def factory(self, case) -> Callable[[], Transform]:
        return CASES[case]

    # ------------------------------------------------------------------ envs
    def test_single_trans_env_check(self, factory):
        crowd = pytest.importorskip("torchrl_daecrit.envs.crowd")
        env = TransformedEnv(crowd.CrowdNavEnv(batch_size=2, obstacles=(1, 3), action_mode="velocity", seed=0),
                             factory())
        check_env_specs(env)
        check_env_specs(TransformedEnv(mock_env(), factory()))

    def test_serial_trans_env_check(self, factory):
        env = SerialEnv(2, _transformed_mock(factory))
        try:
            check_env_specs(env)
        finally:
            env.close()

    def test_trans_serial_env_check(self, factory):
        env = TransformedEnv(SerialEnv(2, mock_env), factory())
        try:
            check_env_specs(env)
            td = env.rollout(2, _still, break_when_any_done=False)
            for k in env.transform.out_keys:
                assert k in td["next"].keys(), k
        finally:
            env.close()

    def _parallel_or_skip(self, case):
        if not (_ALL_PARALLEL or case in PARALLEL_CASES):
            pytest.skip("ParallelEnv check runs for PARALLEL_CASES only (set DAECRIT_CONTRACT_PARALLEL=1 for all)")

    def test_parallel_trans_env_check(self, case, factory):
        self._parallel_or_skip(case)
        env = ParallelEnv(2, _transformed_mock(factory), mp_start_method="fork")
        try:
            check_env_specs(env)
        finally:
            env.close()

    def test_trans_parallel_env_check(self, case, factory):
        self._parallel_or_skip(case)
        env = TransformedEnv(ParallelEnv(2, mock_env, mp_start_method="fork"), factory())
        try:
            check_env_specs(env)
        finally:
            env.close()

    def test_transform_env(self, factory):
        """Rollouts with automatic partial resets write every out_key at reset and at each step."""
        env = _transformed_mock(factory)()
        td = env.rollout(5, _still, break_when_any_done=False)
        for k in env.transform.out_keys:
            assert k in td.keys() and k in td["next"].keys(), k
        plain = mock_env().rollout(5, _still, break_when_any_done=False)
        for k in (K.ROBOT_STATE, *K.TRUTH_KEYS):  # the world is the one without the transform
            assert torch.equal(td["next", k], plain["next", k]), k
        for obs in (td, td["next"]):  # finite wherever a measurement exists
            detected = obs.get(K.OBS_DETECTED, torch.ones_like(obs[K.OBS_MASK]))
            assert (obs[K.OBS_POS].isfinite().all(-1) | ~detected).all()

    def test_partial_reset_keeps_untouched_rows(self, factory):
        env = _transformed_mock(factory)()
        keys = _state_keys(env.transform)
        td = env.reset()
        for _ in range(2):
            td = env.step(_still(td))["next"].exclude(K.REWARD)
        before = td.clone()
        td.set("_reset", torch.tensor([[False], [True], [False]]))
        after = env.reset(td)
        _assert_same(after[[0, 2]], before[[0, 2]], keys)
        for k in env.transform.out_keys:
            assert k in after.keys(), k
        assert int(after[K.STEP_COUNT][1]) == 0 and int(after[K.STEP_COUNT][0]) == 2

    # --------------------------------------------------------------- no env
    def test_transform_no_env(self, factory):
        t, td = _recorded_step(factory)
        out = t(td.clone())
        for k in t.out_keys:
            assert k in out.keys(), k
        # it writes nothing beyond its out_keys
        untouched = [k for k in td.keys(include_nested=True, leaves_only=True) if k not in t.out_keys]
        _assert_same(out, td, untouched)

    def test_declared_keys_cover_what_it_reads(self, factory):
        t, td = _recorded_step(factory)
        minimal = td.select(*t.in_keys, *_state_keys(t), strict=False)
        full_t, min_t = t, t.clone()
        full = full_t(td.clone())
        small = min_t(minimal.clone())
        _assert_same(small, full, t.out_keys)

    def test_transform_compose(self, factory):
        t, td = _recorded_step(factory)
        alone = t.clone()(td.clone())
        composed = Compose(t.clone())(td.clone())
        _assert_same(composed, alone, t.out_keys)
        env = TransformedEnv(mock_env(), Compose(factory()))
        check_env_specs(env)

    def test_transform_model(self, factory):
        t, td = _recorded_step(factory)
        alone = t.clone()(td.clone())
        model = nn.Sequential(t.clone(), nn.Identity())
        _assert_same(model(td.clone()), alone, t.out_keys)

    def test_transform_rb(self, factory):
        t = factory()
        rb = ReplayBuffer(storage=LazyTensorStorage(64), batch_size=5)
        rb.append_transform(t)
        rb.extend(_plain_steps())
        if _needs_history(t):
            with pytest.raises(ConfigError, match="state keys"):
                rb.sample()
            return
        sample = rb.sample()
        assert sample.batch_size == torch.Size([5])
        for k in t.out_keys:
            assert k in sample.keys(), k
        assert sample[K.OBS_POS].shape == (5, N, 2)

    def test_transform_inverse(self, factory):
        t = factory()
        assert list(t.in_keys_inv) == [] and list(t.out_keys_inv) == []
        td = _plain_steps()
        _assert_same(t.inv(td.clone()), td, td.keys(include_nested=True, leaves_only=True))

    # -------------------------------------------------------- copy and pickle
    def test_clone_is_independent_with_the_same_output(self, factory):
        t, td = _recorded_step(factory)
        c = t.clone()
        assert c is not t and c.parent is None
        first_t, first_c = t(td.clone()), c(td.clone())
        _assert_same(first_c, first_t, t.out_keys)
        second_t, second_c = t(td.clone()), c(td.clone())  # a shared generator would desynchronise these
        _assert_same(second_c, second_t, t.out_keys)

    @pytest.mark.parametrize("dumps, loads", [(pickle.dumps, pickle.loads), (cloudpickle.dumps, pickle.loads)],
                             ids=["pickle", "cloudpickle"])
    def test_pickle_round_trip(self, factory, dumps, loads):
        t, td = _recorded_step(factory)
        u = loads(dumps(t))
        assert type(u) is type(t) and u.in_keys == t.in_keys and u.out_keys == t.out_keys
        _assert_same(u(td.clone()), t(td.clone()), t.out_keys)
