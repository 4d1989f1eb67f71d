"""Build a value network by name, wrapped as a ``TensorDictModule`` (DESIGN.md Sec. 5).

Every net maps ``(SELF_STATE [*b, 6], JOINT_STATE [*b, N, 13], OBS_MASK [*b, N])``
to ``STATE_VALUE [*b, 1]``; the rows are ``geometry.rotate_joint_state``'s.
"""
from __future__ import annotations

from tensordict.nn import TensorDictModule
from torch import nn

from .. import keys as K
from .cadrl import CADRLValue
from .crit_lstm import CritLSTMValue
from .lstm_rl import LSTMRLValue
from .sarl import SARLValue

__all__ = ["VALUE_NETS", "make_value_net", "VALUE_IN_KEYS", "VALUE_OUT_KEYS"]

VALUE_NETS: dict[str, type[nn.Module]] = {
    "crit_lstm": CritLSTMValue,
    "lstm_rl": LSTMRLValue,
    "sarl": SARLValue,
    "cadrl": CADRLValue,
}
VALUE_IN_KEYS = [K.SELF_STATE, K.JOINT_STATE, K.OBS_MASK]
VALUE_OUT_KEYS = [K.STATE_VALUE]


def make_value_net(name: str, **kwargs) -> TensorDictModule:
    """The value net ``name`` (``crit_lstm``, ``lstm_rl``, ``sarl``, ``cadrl``) as a TensorDictModule.

    Args:
        name: which network.
        **kwargs: passed to the network's constructor (layer sizes).
    """
    if name not in VALUE_NETS:
        raise ValueError(f"unknown value net {name!r}; valid names: {sorted(VALUE_NETS)}")
    return TensorDictModule(VALUE_NETS[name](**kwargs), in_keys=list(VALUE_IN_KEYS), out_keys=list(VALUE_OUT_KEYS))
