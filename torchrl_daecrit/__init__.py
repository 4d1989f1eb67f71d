"""torchrl-daecrit: robust multi-robot motion planning under position deception attacks."""
from __future__ import annotations

from .gym_registration import register_envs as _register_envs

__version__ = "0.1.2"

_register_envs()
