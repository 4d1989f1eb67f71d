"""The value-learning loss (Algorithm 1 l. 41) as a TorchRL ``LossModule``.

``V(s_t)`` is regressed (MSE) on the TD(0) target ``r_t + gamma^(dt v_pref)
V'(s_{t+1})`` of the target network ``V'`` (terminal steps: ``r_t``; a timeout is
a truncation and bootstraps), or on a stored Monte-Carlo ``value_target``
(imitation, Eq. 12). ``HardUpdate`` copies ``V -> V'`` (every 50 episodes).
"""
from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.objectives import LossModule

from .. import keys as K
from ..models.registry import make_value_model

__all__ = ["ValueLoss", "OBS_KEYS", "VALUE_TARGET"]

#: The observation keys a transition keeps (the planner's inputs).
OBS_KEYS = (K.ROBOT_STATE, K.OBS_POS, K.OBS_VEL, K.OBS_RADIUS, K.OBS_MASK)
VALUE_TARGET = "value_target"


class ValueLoss(LossModule):
    """MSE between ``V(s)`` and its target; owns the target network parameters.

    ``V`` is the value model ``models.make_value_model(value_net)``: the features
    module (``models.features.JointStateFeatures``) then the value net, the same
    pipeline the lookahead planner evaluates, here on the stored observations
    (``OBS_KEYS``). The parameters are the value net's (``value_network_params``
    and ``target_value_network_params``, swapped in for each evaluation).

    Args:
        value_net: the ``TensorDictModule`` from ``models.make_value_net``.
        gamma, dt, v_pref: discount per step ``gamma ** (dt * v_pref)``.
    """

    value_network: TensorDictModule
    value_network_params: TensorDictParams
    target_value_network_params: TensorDictParams
    value_model: TensorDictSequential

    def __init__(self, value_net: TensorDictModule, gamma: float = 0.9, dt: float = 0.25, v_pref: float = 1.0):
        super().__init__()
        self.convert_to_functional(value_net, "value_network", create_target_params=True)
        # Like ``value_network``, kept out of the registered submodules (its weights are the params above).
        self.__dict__["value_model"] = make_value_model(self.value_network)
        self.discount = float(gamma ** (dt * v_pref))

    def _value(self, td: TensorDictBase, params: TensorDictParams) -> torch.Tensor:
        """``V(s) [*b, 1]`` of the observations in ``td`` (not modified) under ``params``."""
        with params.to_module(self.value_network, preserve_module_state=False):
            return self.value_model(td.select(*OBS_KEYS)).get(K.STATE_VALUE)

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
