"""torchrl-daecrit: robust multi-robot motion planning under position deception attacks."""
from __future__ import annotations

__version__ = "0.1.0"
