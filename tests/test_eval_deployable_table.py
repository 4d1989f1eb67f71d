"""scripts/eval_deployable.py --table: one row per defense, planner and protocol; files of one protocol merge."""
import importlib.util
import json
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "eval_deployable.py"
spec = importlib.util.spec_from_file_location("eval_deployable", SCRIPT)
mod = importlib.util.module_from_spec(spec)
spec.loader.exec_module(mod)


def _cell(vals):
    return {"success": {"mean": sum(vals) / len(vals), "sd": None, "per_set": vals}}


def _write(path, checkpoint, results):
    proto = {"planner": "crit_lstm", "checkpoint": checkpoint, "dae_checkpoint": None, "scenario": "circle_crossing",
             "robots": 1, "sets": 2, "cases": 10, "seed": 0}
    path.write_text(json.dumps({"protocol": proto, "command": "x", "conditions": [], "results": results}))
    return str(path)


def test_rows_merge_across_files_and_split_by_planner(tmp_path):
    a = _write(tmp_path / "a.json", "checkpoints/ft.pt", {"deployable": {"clean": _cell([0.9, 1.0])}})
    b = _write(tmp_path / "b.json", "checkpoints/ft.pt", {"deployable": {"zero": _cell([0.8, 0.8])}})
    c = _write(tmp_path / "c.json", "checkpoints/base.pt", {"deployable": {"clean": _cell([0.5, 0.5])}})
    lines = mod.table([a, b, c]).strip().splitlines()
    assert lines[0] == "| defense [protocol] | clean | zero |"
    assert lines[2] == "| deployable [ft; circle_crossing, 1 robot(s), 2x10] | 0.950 | 0.800 |"
    assert lines[3] == "| deployable [base; circle_crossing, 1 robot(s), 2x10] | 0.500 | – |"
    assert len(lines) == 4
    first = mod.table([a], first_sets=1, sd=True).strip().splitlines()[2]
    assert first == "| deployable [ft; circle_crossing, 1 robot(s), 1x10] | 0.900 |"
