"""Environments: the batched CrowdNav-style simulator, its scenarios and ORCA."""
from __future__ import annotations

from .crowd import ACTION_MODES, MAX_OBSTACLES, CrowdNavEnv
from .orca import OrcaPolicy
from .scenarios import SCENARIOS, Scenario, crowdnav_case, test_case, training_case

__all__ = [
    "ACTION_MODES",
    "MAX_OBSTACLES",
    "CrowdNavEnv",
    "OrcaPolicy",
    "SCENARIOS",
    "Scenario",
    "crowdnav_case",
    "test_case",
    "training_case",
]
