"""Sensing models: measurement noise, bias, dropouts, latency and range as TorchRL transforms (docs/sensing.md).

They act on the received observation *before* the attacks (the stack of
:mod:`torchrl_daecrit.evaluation.stack`): ``make_sensing("lidar", seed=0)`` is a
``Compose`` to put first in a ``TransformedEnv``; ``ideal`` (the default) adds nothing.
"""
from .base import SensingTransform
from .bias import VelocityBias
from .dropout import Dropout
from .latency import Latency
from .mixture import SensingMixture
from .noise import GaussianNoise
from .presets import (IDEAL, PRESETS, SENSING_KEYS, check_sensing, is_ideal, make_sensing, sensing_params,
                      sensing_transforms)
from .range_limit import RangeLimit

__all__ = ["Dropout", "GaussianNoise", "IDEAL", "Latency", "PRESETS", "RangeLimit", "SENSING_KEYS", "SensingMixture",
           "SensingTransform", "VelocityBias", "check_sensing", "is_ideal", "make_sensing", "sensing_params",
           "sensing_transforms"]
