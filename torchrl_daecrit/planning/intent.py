"""Shared intent for teams of learned robots: decide in priority order, broadcast the choice.

In Algorithm 2 every robot of a team picks its action at the same time, and each robot's
one-step lookahead (Sec. VI, Eq. 10) assumes the others keep their received velocity. Two
robots that swerve on the same step can therefore swerve into each other: that is where
most team collisions come from (docs/teams.md, "Where teams fail").

:class:`SharedIntentPolicy` wraps a :class:`~.lookahead.LookaheadPolicy` for K-robot
tensordicts (leading dims ``[*b, K]``). Robots decide one after the other in index order
(robot 0 first, a fixed priority); once robot ``k`` has chosen, its action velocity
(zero for a robot that has finished, which the env parks) is broadcast, and every later
robot's lookahead uses it in place of robot ``k``'s received velocity, for the step's
collision check and for the propagated next state alike. This is a communication round
per step, as in communication-based multi-robot planners; it reads no ground truth: the
intents are the other robots' own decisions. The attacks of this library tamper with
positions (docs/attacks.md), so the intents are taken as received intact, like the
velocities.

The rows of robot ``i``'s view are the other robots in index order, then the obstacles
(``CrowdNavEnv``'s view order, docs/teams.md), so robot ``k < i`` is row ``k`` of robot
``i``'s view. With one robot (``ROBOT_STATE [B, 9]``, a single-robot env) the policy is the
wrapped one.
"""
from __future__ import annotations

import time

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase

from .. import keys as K
from . import lookahead as _lookahead
from .exploration import EpsilonGreedy, with_exploration
from .lookahead import LookaheadPolicy

__all__ = ["SharedIntentPolicy", "acting_policy"]

_DONE_KEYS = (K.SUCCESS, K.COLLISION, K.TIMEOUT)


class SharedIntentPolicy(TensorDictModuleBase):
    """Priority-ordered team decisions with broadcast intents (module docstring).

    Writes ``ACTION`` (int64 ``[*b, K]``), ``ACTION_VALUE`` (``[*b, K, 1]``) and
    ``DECISION_TIME`` (``[*b, K, 1]``, wall seconds per robot decision) like the
    wrapped policy.

    Args:
        policy: the :class:`LookaheadPolicy` every robot runs (the deployable
            ``"received"`` lookahead; the PRIVILEGED modes are single-robot only).
        explorer: optional :class:`~.exploration.EpsilonGreedy` (training): applied to each
            robot's action inside the priority loop, before it is broadcast, so that the
            intent the later robots see is the action taken.
    """

    def __init__(self, policy: LookaheadPolicy, explorer: EpsilonGreedy | None = None):
        super().__init__()
        if not isinstance(policy, LookaheadPolicy):
            raise TypeError(f"SharedIntentPolicy wraps a LookaheadPolicy, got {type(policy).__name__}")
        if policy.lookahead_mode != "received":
            raise ValueError(f"SharedIntentPolicy needs the 'received' lookahead, got {policy.lookahead_mode!r}")
        if explorer is not None and not isinstance(explorer, EpsilonGreedy):
            raise TypeError(f"explorer must be an EpsilonGreedy or None, got {type(explorer).__name__}")
        self.policy = policy
        self.explorer = explorer
        self.in_keys = list(policy.in_keys)
        self.out_keys = list(policy.out_keys)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        start = time.perf_counter()
        rs = tensordict.get(K.ROBOT_STATE)
        if rs.dim() < 3:  # a single-robot env's rows ([B, 9], no robot dim): nobody to share with
            out = self.policy(tensordict)
            return out if self.explorer is None else self.explorer(out)
        lead, Kr = rs.shape[:-2], rs.shape[-2]
        pos, rad, mask = (tensordict.get(k) for k in (K.OBS_POS, K.OBS_RADIUS, K.OBS_MASK))
        vel = tensordict.get(K.OBS_VEL).clone()
        if Kr > 1 and pos.shape[-2] < Kr - 1:
            raise ValueError(f"{Kr} robots need >= {Kr - 1} view rows for the others, got OBS_POS {tuple(pos.shape)}")
        done = torch.zeros((*lead, Kr), dtype=torch.bool, device=rs.device)
        for key in _DONE_KEYS:
            if key in tensordict.keys():
                done |= tensordict.get(key).reshape(*lead, Kr)
        pol = self.policy
        actions, values = [], []
        with torch.no_grad():
            for k in range(Kr):
                state = rs[..., k, :]
                _, _, q = pol.lookahead(state, pos[..., k, :, :], vel[..., k, :, :], rad[..., k, :], mask[..., k, :])
                a = pol.greedy_action(q, state)
                if self.explorer is not None:
                    a = self.explorer(TensorDict({K.ACTION: a}, batch_size=a.shape)).get(K.ACTION)
                actions.append(a)
                values.append(q.gather(-1, a.unsqueeze(-1)))
                intent = pol.action_velocities(state).gather(-2, a[..., None, None].expand(*a.shape, 1, 2)).squeeze(-2)
                intent = torch.where(done[..., k, None], torch.zeros_like(intent), intent).to(vel.dtype)
                if k + 1 < Kr:
                    vel[..., k + 1 :, k, :] = intent.unsqueeze(-2)  # row k of every later robot's view
        n = max(rs[..., 0].numel(), 1)
        elapsed = (time.perf_counter() - start) / n
        tensordict.set(K.ACTION, torch.stack(actions, -1))
        tensordict.set(K.ACTION_VALUE, torch.stack(values, -2))
        tensordict.set(K.DECISION_TIME, torch.full((*lead, Kr, 1), elapsed, dtype=torch.float32, device=rs.device))
        return tensordict


def acting_policy(value_net, *, lookahead: str = "received", shared_intent: bool = False,
                  explorer: EpsilonGreedy | None = None) -> TensorDictModuleBase:
    """The policy a planner acts with: the one-step lookahead in mode ``lookahead`` over ``value_net``,
    wrapped in a :class:`SharedIntentPolicy` with ``shared_intent``; ``explorer`` (training) runs
    after it, or inside the priority loop with ``shared_intent``."""
    policy = _lookahead.LookaheadPolicy(value_net, lookahead=lookahead)
    if shared_intent:
        return SharedIntentPolicy(policy, explorer=explorer)
    return policy if explorer is None else with_exploration(policy, explorer)
