"""The value-learning loss (Algorithm 1 l. 41) as a TorchRL ``LossModule``.

``V(s_t)`` is regressed (MSE) on the TD(0) target ``r_t + gamma^(dt v_pref)
V'(s_{t+1})`` of the target network ``V'`` (terminal steps: ``r_t``; a timeout is
a truncation and bootstraps), or on a stored Monte-Carlo ``value_target``
(imitation, Eq. 12). ``HardUpdate`` copies ``V -> V'`` (every 50 episodes).

Value RL evaluates the same maths on pre-built inputs (``training.learner``):
:meth:`ValueLoss.inputs_of` turns stored observations into the net's weight-free
inputs once (the features, and for the LSTM nets the criticality- or
distance-sorted rows and their lengths: the sort key is a function of the state,
not of the weights), :meth:`ValueLoss.value_of_inputs` runs the rest of the net
(LSTM + MLP) and :meth:`ValueLoss.target_of_inputs` is :meth:`ValueLoss.td_target`
with the same arithmetic.
"""
from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.objectives import LossModule

from .. import keys as K
from ..models.registry import make_value_model

__all__ = ["ValueLoss", "OBS_KEYS", "VALUE_TARGET", "net_inputs", "net_value"]

#: The observation keys a transition keeps (the planner's inputs).
OBS_KEYS = (K.ROBOT_STATE, K.OBS_POS, K.OBS_VEL, K.OBS_RADIUS, K.OBS_MASK)
VALUE_TARGET = "value_target"


def net_inputs(net: torch.nn.Module, self_state: torch.Tensor, rows: torch.Tensor, mask: torch.Tensor) -> dict:
    """The weight-free inputs of ``net`` (a value net module) for features ``[M, ...]``.

    A net with ``prepare_inputs`` (the LSTM nets: sorted rows and lengths) builds
    its own; any other net reads the features as they are.
    """
    if hasattr(net, "prepare_inputs"):
        return net.prepare_inputs(self_state, rows, mask)
    return {"self_state": self_state, "rows": rows, "mask": mask}


def net_value(net: torch.nn.Module, inputs: dict) -> torch.Tensor:
    """``V [M, 1]`` of :func:`net_inputs`' output: ``net.forward`` without the weight-free part."""
    if hasattr(net, "value_from_inputs"):
        return net.value_from_inputs(**inputs)
    return net(inputs["self_state"], inputs["rows"], inputs["mask"])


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

    # ---------------------------------------------------------- pre-built inputs (value RL)
    def inputs_of(self, obs: TensorDictBase) -> dict:
        """The value net's weight-free inputs of the observations ``obs [M]`` (``OBS_KEYS``)."""
        with torch.no_grad():
            features = self.value_model[0]
            feats = features.features(*(obs.get(k) for k in features.in_keys))
            return net_inputs(self.value_network.module, *feats)

    def value_of_inputs(self, inputs: dict, params: TensorDictParams | None = None) -> torch.Tensor:
        """``V [M, 1]`` of :meth:`inputs_of`' output; the online net (which holds
        ``value_network_params``) unless ``params`` are given."""
        if params is None:
            return net_value(self.value_network.module, inputs)
        with params.to_module(self.value_network, preserve_module_state=False):
            return net_value(self.value_network.module, inputs)

    def target_of_inputs(self, next_inputs: dict, reward: torch.Tensor, terminated: torch.Tensor) -> torch.Tensor:
        """:meth:`td_target` of pre-built next-state inputs (same arithmetic), ``[M, 1]``."""
        with torch.no_grad():
            v_next = self.value_of_inputs(next_inputs, self.target_value_network_params)
            reward = reward.reshape(v_next.shape)
            term = terminated.reshape(v_next.shape)
            return reward + self.discount * (~term).to(v_next.dtype) * v_next

    def loss_of_inputs(self, inputs: dict, target: torch.Tensor) -> torch.Tensor:
        """MSE of the online ``V`` of pre-built inputs against ``target`` (as :meth:`forward`)."""
        pred = self.value_of_inputs(inputs)
        return torch.nn.functional.mse_loss(pred, target.reshape(pred.shape).detach())

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        pred = self._value(td, self.value_network_params)
        target = td[VALUE_TARGET].reshape(pred.shape) if VALUE_TARGET in td.keys() else self.td_target(td)
        loss = torch.nn.functional.mse_loss(pred, target.detach())
        return TensorDict({"loss_value": loss}, batch_size=[])
