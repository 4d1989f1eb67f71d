"""A single-env ``gymnasium.Env`` over :class:`CrowdNavEnv` (``torchrl_daecrit/CrowdNav-v0``).

>>> import gymnasium, torchrl_daecrit
>>> env = gymnasium.make("torchrl_daecrit/CrowdNav-v0", obstacles=(1, 5))
>>> obs, info = env.reset(seed=0)
>>> obs["obstacle_pos"].shape
(5, 2)

Observations are what the robot receives (own state, obstacle positions,
velocities, radii, mask), as a ``Dict`` space or, with ``observation="flat"``, one
float32 vector (robot 9, then N x (px, py, vx, vy, radius, mask)). Actions are
``Discrete(81)``. ``info`` holds ``success``, ``collision``, ``timeout``, ``d_min``
and ``episode_time``; the true obstacle state is not exposed.

The adapter drives the env's simulator step directly (``CrowdNavEnv._advance`` and
``_observation_arrays``, the code under ``env.step``) and builds numpy observations
from its arrays, without TorchRL's per-step tensordict work: observations, rewards
and outcomes are the ones ``env.step`` returns (a test compares them step by step).
"""
from __future__ import annotations

import gymnasium
import numpy as np
from gymnasium import spaces

from .. import keys as K
from ..errors import ConfigError
from .crowd import CrowdNavEnv, _as_batch

__all__ = ["CrowdNavGymEnv"]

OBSERVATION_FORMS = ("dict", "flat")


class CrowdNavGymEnv(gymnasium.Env):
    metadata = {"render_modes": []}

    def __init__(self, observation: str = "dict", **env_kwargs):
        if observation not in OBSERVATION_FORMS:
            raise ConfigError(f"unknown observation form {observation!r}; valid: {', '.join(OBSERVATION_FORMS)}")
        batch = _as_batch(env_kwargs.pop("batch_size", 1))
        if env_kwargs.get("num_robots", 1) != 1 or batch != 1:
            raise ConfigError("the gymnasium adapter is single-env, single-robot (batch_size=1, num_robots=1)")
        env_kwargs.setdefault("action_mode", "discrete")
        if env_kwargs["action_mode"] != "discrete":
            raise ConfigError(f"the gymnasium adapter uses Discrete actions, got action_mode={env_kwargs['action_mode']!r}")
        self._env = CrowdNavEnv(batch_size=1, **env_kwargs)
        self._form = observation
        n = self._env.N
        box = lambda *shape: spaces.Box(-np.inf, np.inf, shape=shape, dtype=np.float32)  # noqa: E731
        if observation == "dict":
            self.observation_space = spaces.Dict(
                {
                    K.ROBOT_STATE: box(9),
                    K.OBS_POS: box(n, 2),
                    K.OBS_VEL: box(n, 2),
                    K.OBS_RADIUS: box(n),
                    K.OBS_MASK: spaces.MultiBinary(n),
                }
            )
        else:
            self.observation_space = box(9 + 6 * n)
        self.action_space = spaces.Discrete(self._env.num_actions)
        self._started = False

    def _obs(self, arrays: dict) -> dict | np.ndarray:
        # The env's arrays are new at every step: rows of them can be handed out as they are.
        rs, pos, vel = arrays[K.ROBOT_STATE][0], arrays[K.OBS_POS][0], arrays[K.OBS_VEL][0]
        radius, mask = arrays[K.OBS_RADIUS][0], arrays[K.OBS_MASK][0]
        if self._form == "dict":
            return {K.ROBOT_STATE: rs, K.OBS_POS: pos, K.OBS_VEL: vel, K.OBS_RADIUS: radius, K.OBS_MASK: mask.astype(np.int8)}
        rows = np.concatenate([pos, vel, radius[:, None], mask[:, None].astype(np.float32)], -1)
        return np.concatenate([rs, rows.reshape(-1)])

    @staticmethod
    def _info(arrays: dict) -> dict:
        return {
            "success": bool(arrays[K.SUCCESS][0, 0]),
            "collision": bool(arrays[K.COLLISION][0, 0]),
            "timeout": bool(arrays[K.TIMEOUT][0, 0]),
            "d_min": float(arrays[K.D_MIN][0, 0]),
            "episode_time": float(arrays[K.EPISODE_TIME][0, 0]),
        }

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self._env.set_seed(seed)
        self._env._reset_rows([0])
        self._started = True
        arrays = self._env._observation_arrays()
        return self._obs(arrays), self._info(arrays)

    def step(self, action):
        if not self._started:
            raise RuntimeError("call reset() before step()")
        if np.ndim(action) != 0 or not self.action_space.contains(int(action)):
            raise ValueError(f"action {action!r} is not in Discrete({self.action_space.n})")
        env = self._env
        reward = env._advance(env._action_set_np[[int(action)]].reshape(1, 1, 2))  # a new array (fancy index)
        arrays = env._observation_arrays()
        return (
            self._obs(arrays),
            float(reward[0, 0]),
            bool(arrays[K.TERMINATED][0, 0]),
            bool(arrays[K.TRUNCATED][0, 0]),
            self._info(arrays),
        )
