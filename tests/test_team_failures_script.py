"""scripts/team_failures.py: whom colliding team robots hit, and how abruptly robots turn."""
import importlib.util
import json
from pathlib import Path

import pytest

from torchrl_daecrit.envs import crowd
from torchrl_daecrit.evaluation.config import EvalConfig

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "team_failures.py"
ROOT = SCRIPT.parents[1]


def _module():
    spec = importlib.util.spec_from_file_location("team_failures", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("robots,obstacles", [(3, (0, 0)), (1, (4, 6))])
def test_every_collision_gets_one_partner_of_the_right_kind(robots, obstacles):
    mod = _module()
    cfg = EvalConfig(planner="crit_lstm", checkpoint=str(ROOT / "checkpoints" / "crit_lstm.pt"), robots=robots,
                     obstacles=obstacles, sets=1, cases=12, seed=4)
    original = crowd.CrowdNavEnv._advance
    out = mod.team_failures(cfg)
    assert crowd.CrowdNavEnv._advance is original  # the hook is removed again
    partners = out["collisions_by_partner"]
    collided = round(out["metrics"]["collision"] * cfg.cases * robots)
    assert sum(partners.values()) == collided  # a robot collides once, then it is done
    hits = out["robot_collisions"]
    assert hits["count"] == partners["robot"] + partners["both"] and 0 <= hits["partner_parked"] <= hits["count"]
    if robots == 1:
        assert partners["robot"] == partners["both"] == 0
    if obstacles == (0, 0):
        assert partners["obstacle"] == partners["both"] == 0
    dv = out["velocity_change"]
    assert dv["robot_steps"] > 0 and 0.0 <= dv["q50"] <= dv["q90"] <= dv["q99"] <= 2.0 + 1e-9  # |v_t - v_{t-1}| <= 2 v_pref
    json.dumps(out)  # JSON-ready


def test_cli_writes_json(tmp_path):
    mod = _module()
    out = tmp_path / "f.json"
    assert mod.main(["--checkpoint", str(ROOT / "checkpoints" / "crit_lstm.pt"), "--robots", "2", "--obstacles", "1-2",
                     "--cases", "3", "--json", str(out)]) == 0
    res = json.loads(out.read_text())
    assert res["config"]["robots"] == 2 and set(res["collisions_by_partner"]) == {"robot", "obstacle", "both"}
