"""The value-learning loss (Algorithm 1 l. 41) as a TorchRL ``LossModule``.

``V(s_t)`` is regressed (MSE) on the TD(0) target ``r_t + gamma^(dt v_pref)
V'(s_{t+1})`` of the target network ``V'`` (terminal steps: ``r_t``; a timeout is
a truncation and bootstraps), or on a stored Monte-Carlo ``value_target``
(imitation, Eq. 12). ``HardUpdate`` copies ``V -> V'`` (every 50 episodes).
"""
from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import TensorDictModule
from torchrl.objectives import LossModule

from .. import keys as K
from ..geometry import rotate_joint_state

__all__ = ["ValueLoss", "state_features", "OBS_KEYS", "VALUE_TARGET"]

#: The observation keys a transition keeps (the planner's inputs).
OBS_KEYS = (K.ROBOT_STATE, K.OBS_POS, K.OBS_VEL, K.OBS_RADIUS, K.OBS_MASK)
VALUE_TARGET = "value_target"


def state_features(td: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``(self_state, joint rows, mask)`` of the observed state (non-finite rows masked out)."""
    pos, vel, rad, mask = td[K.OBS_POS], td[K.OBS_VEL], td[K.OBS_RADIUS], td[K.OBS_MASK]
    ok = mask & torch.isfinite(pos).all(-1) & torch.isfinite(vel).all(-1) & torch.isfinite(rad)
    rs = td[K.ROBOT_STATE]
    rel_clamp = lambda x: torch.where(ok.unsqueeze(-1), x, torch.zeros_like(x))  # noqa: E731
    p = rs[..., None, :2]
    pos = rel_clamp((pos - p).clamp(-1e3, 1e3)) + p
    vel = rel_clamp(vel.clamp(-1e2, 1e2))
    rad = torch.where(ok, rad.clamp(0.0, 1e2), torch.zeros_like(rad))
    self_state, rows = rotate_joint_state(rs, pos, vel, rad)
    return self_state, rows, ok


class ValueLoss(LossModule):
    """MSE between ``V(s)`` and its target; owns the target network parameters.

    Args:
        value_net: the ``TensorDictModule`` from ``models.make_value_net``.
        gamma, dt, v_pref: discount per step ``gamma ** (dt * v_pref)``.
    """

    value_network: TensorDictModule
    value_network_params: TensorDictParams
    target_value_network_params: TensorDictParams

    def __init__(self, value_net: TensorDictModule, gamma: float = 0.9, dt: float = 0.25, v_pref: float = 1.0):
        super().__init__()
        self.convert_to_functional(value_net, "value_network", create_target_params=True)
        self.discount = float(gamma ** (dt * v_pref))

    def _value(self, td: TensorDictBase, params: TensorDictParams) -> torch.Tensor:
        self_state, rows, mask = state_features(td)
        with params.to_module(self.value_network, preserve_module_state=False):
            return self.value_network.module(self_state, rows, mask)

    def td_target(self, td: TensorDictBase) -> torch.Tensor:
        """``r + discount * (1 - terminated) * V'(s')`` with the target parameters."""
        nxt = td.get("next")
        with torch.no_grad():
            v_next = self._value(nxt, self.target_value_network_params)
            reward = nxt[K.REWARD].reshape(v_next.shape)
            term = nxt[K.TERMINATED].reshape(v_next.shape)
            return reward + self.discount * (~term).to(v_next.dtype) * v_next

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        pred = self._value(td, self.value_network_params)
        target = td[VALUE_TARGET].reshape(pred.shape) if VALUE_TARGET in td.keys() else self.td_target(td)
        loss = torch.nn.functional.mse_loss(pred, target.detach())
        return TensorDict({"loss_value": loss}, batch_size=[])
