"""The TorchRL transform contract (tests/transform_contract.py) over every attack and defense."""
from __future__ import annotations

import pytest
import torch

from transform_contract import CASES, TransformContract

torch.set_num_threads(1)


@pytest.mark.parametrize("case", sorted(CASES))
class TestTransformContract(TransformContract):
    pass


def test_contract_covers_every_registered_attack_and_defense():
    from torchrl_daecrit.attacks import ATTACKS
    from torchrl_daecrit.defenses import DEFENSE_NAMES

    assert {f"attack_{n}" for n in ATTACKS} <= set(CASES)
    assert {f"defense_{n}" for n in DEFENSE_NAMES if n != "dae"} <= set(CASES)
    assert {"defense_dae_oracle", "defense_dae_received", "defense_dae_recursive"} <= set(CASES)
