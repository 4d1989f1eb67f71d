"""Epsilon-greedy exploration for the lookahead policy (Alg. 1 l. 20-22; Sec. VII-A).

With probability ``eps`` per robot row the greedy action is replaced by a uniform
random one. ``eps`` anneals linearly from ``eps_init`` to ``eps_end`` over
``annealing_num_steps`` calls of ``step()`` (CrowdNav and the paper: 0.5 -> 0.1
over 4000 episodes; call ``step()`` once per episode) or is set explicitly with
``set_epsilon``. The same rule as torchrl's ``EGreedyModule`` decides when to
explore: only under ``ExplorationType.RANDOM`` (the collectors' default) or when
no exploration type is set; ``DETERMINISTIC``, ``MODE`` and ``MEAN`` act greedily.
Unlike ``EGreedyModule`` the draws come from a seeded ``torch.Generator``, never
the global RNG. Only ``ACTION`` is replaced: ``ACTION_VALUE`` keeps the greedy
action's lookahead value.
"""
from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase, TensorDictSequential
from torchrl.envs.utils import ExplorationType, exploration_type

from .. import keys as K

__all__ = ["EpsilonGreedy", "linear_epsilon", "with_exploration"]


def linear_epsilon(step: int, eps_init: float = 0.5, eps_end: float = 0.1, annealing_num_steps: int = 4000) -> float:
    """``eps`` after ``step`` annealing steps of the linear schedule (CrowdNav's ``epsilon_decay``)."""
    if annealing_num_steps <= 0:
        return float(eps_end)
    frac = min(max(step, 0) / annealing_num_steps, 1.0)
    return float(eps_init + (eps_end - eps_init) * frac)


def _check_eps(name: str, value: float) -> float:
    value = float(value)
    if not 0.0 <= value <= 1.0:
        raise ValueError(f"{name} must be a probability in [0, 1], got {value}")
    return value


class EpsilonGreedy(TensorDictModuleBase):
    """Replace ``ACTION`` by a uniform random action with probability ``eps`` per row.

    Args:
        num_actions: size of the discrete action set (81).
        eps_init, eps_end: start and end of the linear schedule.
        annealing_num_steps: ``step()`` calls from ``eps_init`` to ``eps_end``.
        seed: seed of the private generator (ignored if ``generator`` is given).
        generator: a ``torch.Generator`` to draw from.
        action_key: the key holding the greedy action.
    """

    def __init__(
        self,
        num_actions: int,
        eps_init: float = 0.5,
        eps_end: float = 0.1,
        annealing_num_steps: int = 4000,
        *,
        seed: int | None = None,
        generator: torch.Generator | None = None,
        action_key: str = K.ACTION,
    ):
        super().__init__()
        if num_actions < 1:
            raise ValueError(f"num_actions must be >= 1, got {num_actions}")
        if annealing_num_steps < 0:
            raise ValueError(f"annealing_num_steps must be >= 0, got {annealing_num_steps}")
        self.num_actions = int(num_actions)
        self.eps_init = _check_eps("eps_init", eps_init)
        self.eps_end = _check_eps("eps_end", eps_end)
        self.annealing_num_steps = int(annealing_num_steps)
        self.steps_done = 0
        self._eps = self.eps_init
        if generator is None:
            generator = torch.Generator()
            if seed is not None:
                generator.manual_seed(int(seed))
            else:
                generator.seed()
        self.generator = generator
        self.in_keys = [action_key]
        self.out_keys = [action_key]

    @property
    def epsilon(self) -> float:
        return self._eps

    def set_epsilon(self, eps: float) -> None:
        """Set ``eps`` explicitly (the schedule resumes from here on the next ``step``)."""
        self._eps = _check_eps("eps", eps)

    def step(self, n: int = 1) -> None:
        """Advance the linear schedule by ``n`` steps (episodes)."""
        self.steps_done += int(n)
        self._eps = linear_epsilon(self.steps_done, self.eps_init, self.eps_end, self.annealing_num_steps)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if exploration_type() not in (ExplorationType.RANDOM, None) or self._eps <= 0.0:
            return tensordict
        key = self.in_keys[0]
        action = tensordict.get(key)
        gen_device = self.generator.device
        explore = torch.rand(action.shape, generator=self.generator, device=gen_device) < self._eps
        random = torch.randint(self.num_actions, action.shape, generator=self.generator, device=gen_device)
        tensordict.set(key, torch.where(explore.to(action.device), random.to(action), action))
        return tensordict


def with_exploration(policy: TensorDictModuleBase, explorer: EpsilonGreedy) -> TensorDictSequential:
    """``policy`` followed by ``explorer``, as one module for ``Collector`` / ``env.rollout``."""
    return TensorDictSequential(policy, explorer)
