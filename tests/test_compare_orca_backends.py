"""scripts/compare_orca_backends.py: pyrvo against the torch ORCA backend, cell by cell and case by case."""
import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from torchrl_daecrit.evaluation import executors
from torchrl_daecrit.evaluation.config import EvalConfig

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "compare_orca_backends.py"
DATA = Path(__file__).resolve().parent / "data" / "orca_lp3_knife_edge.json"


@pytest.fixture(scope="module")
def mod():
    spec = importlib.util.spec_from_file_location("compare_orca_backends", SCRIPT)
    m = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(m)
    return m


def _write_cells(root: Path, cells: list[tuple[dict, list[str]]]) -> None:
    (root / "cells").mkdir(parents=True)
    for i, (cell, outcomes) in enumerate(cells):
        ok = outcomes.count("success") / len(outcomes)
        (root / "cells" / f"{i}.json").write_text(json.dumps({"cell": cell, "outcomes": outcomes, "metrics": {"success": ok}}))


def test_cells_pair_across_backends_and_differing_cases_are_listed(mod, tmp_path, capsys):
    base = {"planner": "crit_lstm", "attack": "biased", "defense": "none", "set": 0}
    a, b = tmp_path / "a", tmp_path / "b"
    _write_cells(a, [({**base, "checkpoint": "/x/crit_lstm.pt"}, ["success", "collision", "timeout"]),
                     ({**base, "set": 1}, ["success"] * 3),
                     ({**base, "set": 2}, ["success"])])
    _write_cells(b, [({**base, "orca_backend": "torch", "checkpoint": "/y/crit_lstm.pt"}, ["success", "success", "timeout"]),
                     ({**base, "set": 1, "orca_backend": "torch"}, ["success"] * 3)])
    rep = mod.compare(str(a), str(b))
    assert rep["compared"] == 2 and rep["identical"] == 1 and rep["only_a"] == 1 and rep["only_b"] == 0
    (d,) = rep["differing"]
    assert d["cases"] == [1] and d["outcomes_a"] == ["collision"] and d["outcomes_b"] == ["success"]
    out = tmp_path / "cmp.json"
    assert mod.main([str(a), str(b), "--json", str(out)]) == 0
    assert json.loads(out.read_text())["identical"] == 1
    assert "1 of 2 cells identical" in capsys.readouterr().out
    with pytest.raises(SystemExit, match="no cells"):
        mod.compare(str(tmp_path / "empty"), str(b))


def test_trace_follows_one_case_under_both_backends(mod):
    cell = executors.make_cell(EvalConfig(planner="crit_lstm", obstacles=(5, 5), sets=1, cases=3, seed=4), 0)
    t = mod.trace_case(cell, 1)
    assert t["outcomes"]["pyrvo"] == t["outcomes"]["torch"]
    # RVO2 computes in float32, the torch backend in float64: the worlds part at rounding level
    # from the first ORCA step on and stay within it on an ordinary case.
    assert t["first_state_diff_step"] == 1 and 0 < t["state_gap_there_m"] < 1e-5
    assert t["jump"] is None and t["first_action_diff_step"] is None
    assert t["decisions"]["pyrvo"] == t["decisions"]["torch"] > 1


def test_the_recorded_knife_edge_state(mod):
    """The state where Table II's two differing cells part (docs/results.md §1): RVO2's
    linearProgram3, whose exact solution lies within the agent's speed limit."""
    d = json.loads(DATA.read_text())
    pos, vel, goal = (np.asarray(d[k], dtype=np.float64) for k in ("pos", "vel", "goal"))
    rec = mod._orca_on_state(pos, vel, goal, d["agent"], d["radius"], d["max_speed"], d["dt"])
    assert rec["linear_program_3"] and not rec["collision_branch"] and rec["half_planes"] == 10
    assert rec["speed"]["torch_float64"] <= d["max_speed"] + 1e-9
    assert np.allclose(rec["velocity"]["torch_float64"], d["measured"]["velocity"]["torch_float64"], atol=1e-12)
    assert all(np.isfinite(v).all() and len(v) == 2 for v in rec["velocity"].values())
