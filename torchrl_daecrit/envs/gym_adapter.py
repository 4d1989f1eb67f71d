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
"""
from __future__ import annotations

import gymnasium
import numpy as np
import torch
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
        self._td = None

    def _obs(self, td):
        get = lambda k: td[k][0].numpy()  # noqa: E731
        if self._form == "dict":
            return {
                K.ROBOT_STATE: get(K.ROBOT_STATE).astype(np.float32),
                K.OBS_POS: get(K.OBS_POS).astype(np.float32),
                K.OBS_VEL: get(K.OBS_VEL).astype(np.float32),
                K.OBS_RADIUS: get(K.OBS_RADIUS).astype(np.float32),
                K.OBS_MASK: get(K.OBS_MASK).astype(np.int8),
            }
        rows = np.concatenate(
            [get(K.OBS_POS), get(K.OBS_VEL), get(K.OBS_RADIUS)[:, None], get(K.OBS_MASK)[:, None].astype(np.float32)], -1
        )
        return np.concatenate([get(K.ROBOT_STATE), rows.reshape(-1)]).astype(np.float32)

    @staticmethod
    def _info(td) -> dict:
        return {
            "success": bool(td[K.SUCCESS].item()),
            "collision": bool(td[K.COLLISION].item()),
            "timeout": bool(td[K.TIMEOUT].item()),
            "d_min": float(td[K.D_MIN].item()),
            "episode_time": float(td[K.EPISODE_TIME].item()),
        }

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self._env.set_seed(seed)
        self._td = self._env.reset()
        return self._obs(self._td), self._info(self._td)

    def step(self, action):
        if self._td is None:
            raise RuntimeError("call reset() before step()")
        if np.ndim(action) != 0 or not self.action_space.contains(int(action)):
            raise ValueError(f"action {action!r} is not in Discrete({self.action_space.n})")
        self._td.set(K.ACTION, torch.tensor([int(action)]))
        out = self._env.step(self._td)["next"]
        self._td = out
        return (
            self._obs(out),
            float(out[K.REWARD].item()),
            bool(out[K.TERMINATED].item()),
            bool(out[K.TRUNCATED].item()),
            self._info(out),
        )
