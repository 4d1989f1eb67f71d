"""Build a value network by name, wrapped as a ``TensorDictModule`` (Sec. VI-B; Table IV).

Every net maps ``(SELF_STATE [*b, 6], JOINT_STATE [*b, N, 13], JOINT_MASK [*b, N])``
to ``STATE_VALUE [*b, 1]``; the features are written by
``models.features.JointStateFeatures`` and ``make_value_model`` chains the two, the
one pipeline that the planner and the loss evaluate.
"""
from __future__ import annotations

from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn

from .. import keys as K
from ..errors import ConfigError
from .cadrl import CADRLValue
from .crit_lstm import CritLSTMValue
from .features import JointStateFeatures
from .lstm_rl import LSTMRLValue
from .sarl import SARLValue

__all__ = ["VALUE_NETS", "make_value_net", "make_value_model", "VALUE_IN_KEYS", "VALUE_OUT_KEYS"]

VALUE_NETS: dict[str, type[nn.Module]] = {
    "crit_lstm": CritLSTMValue,
    "lstm_rl": LSTMRLValue,
    "sarl": SARLValue,
    "cadrl": CADRLValue,
}
VALUE_IN_KEYS = [K.SELF_STATE, K.JOINT_STATE, K.JOINT_MASK]
VALUE_OUT_KEYS = [K.STATE_VALUE]


def make_value_net(name: str, **kwargs) -> TensorDictModule:
    """The value net ``name`` (``crit_lstm``, ``lstm_rl``, ``sarl``, ``cadrl``) as a TensorDictModule.

    It reads the features (``VALUE_IN_KEYS``) and holds all the weights: its
    ``state_dict`` is what planner checkpoints store.

    Args:
        name: which network.
        **kwargs: passed to the network's constructor (layer sizes).
    """
    if name not in VALUE_NETS:
        raise ConfigError(f"unknown value net {name!r}; valid names: {sorted(VALUE_NETS)}")
    return TensorDictModule(VALUE_NETS[name](**kwargs), in_keys=list(VALUE_IN_KEYS), out_keys=list(VALUE_OUT_KEYS))


def make_value_model(value_net: nn.Module) -> TensorDictSequential:
    """``TensorDictSequential(JointStateFeatures(), value_net)``: observation -> ``STATE_VALUE``.

    Args:
        value_net: a ``TensorDictModule`` reading ``VALUE_IN_KEYS`` (from
            :func:`make_value_net`), or a plain ``nn.Module`` with
            ``forward(self_state, rows, mask) -> value [..., 1]`` (then wrapped in one).

    The features module has no parameters, so the model's weights are
    ``value_net``'s (shared, not copied). A model this function built is returned
    as it is.
    """
    if isinstance(value_net, TensorDictSequential) and isinstance(value_net[0], JointStateFeatures):
        return value_net
    if isinstance(value_net, TensorDictModule):
        if list(value_net.in_keys) != VALUE_IN_KEYS:
            raise ValueError(f"value_net must read {VALUE_IN_KEYS}, got in_keys {list(value_net.in_keys)}")
    elif isinstance(value_net, nn.Module):
        value_net = TensorDictModule(value_net, in_keys=list(VALUE_IN_KEYS), out_keys=list(VALUE_OUT_KEYS))
    else:
        raise TypeError(f"value_net must be an nn.Module or TensorDictModule, got {type(value_net).__name__}")
    return TensorDictSequential(JointStateFeatures(), value_net)
