"""Result files name every input a deployed robot does not have as PRIVILEGED (docs/evaluation.md).

The DAE's ``oracle`` history (the true previous state), Delorean's attack window and mask, and the
lookahead modes other than ``received`` read ground truth; ``evaluate``'s JSON and printout, the
sweep's notes and rows, and the reproduced tables (tests/test_reproduce.py) say so.
"""
from __future__ import annotations

import json

import pytest

from torchrl_daecrit.cli import main
from torchrl_daecrit.evaluation.config import EvalConfig, dae_history_label, privileged_reads
from torchrl_daecrit.evaluation.protocol import evaluate
from torchrl_daecrit.evaluation.sweep import run_sweep

ORACLE = "DAE history 'oracle' (the true previous state)"


@pytest.mark.parametrize("cfg, want", [
    ({"planner": "crit_lstm"}, []),
    ({"planner": "crit_lstm", "defense": "dae"}, [ORACLE]),  # oracle is the default history
    ({"planner": "crit_lstm", "defense": "dae", "dae_history": "received"}, []),
    ({"planner": "crit_lstm", "defense": "dae", "dae_history": "recursive"}, []),
    ({"planner": "crit_lstm", "defense": "delorean"}, ["Delorean's attack window and mask (the attacker's schedule)"]),
    ({"planner": "crit_lstm", "defense": "robust"}, []),
    ({"planner": "crit_lstm", "lookahead": "simulator"}, ["lookahead 'simulator' (the true next state)"]),
    ({"planner": "crit_lstm", "defense": "dae", "lookahead": "true_reward"},
     ["lookahead 'true_reward' (the true next state)", ORACLE]),
])
def test_privileged_reads_of_a_config(cfg, want):
    assert privileged_reads(EvalConfig(**cfg).to_dict()) == want


def test_history_label_marks_only_the_oracle():
    assert dae_history_label("oracle") == "oracle (PRIVILEGED)"
    assert dae_history_label("received") == "received" and dae_history_label("recursive") == "recursive"


def _tiny(**kw) -> EvalConfig:
    return EvalConfig(planner="orca", defense="dae", obstacles=(1, 1), sets=1, cases=2, seed=3, **kw)


def test_evaluate_records_what_it_reads(capsys, tmp_path):
    assert evaluate(_tiny())["privileged"] == [ORACLE]
    assert "privileged" not in evaluate(_tiny(dae_history="received"))
    out = tmp_path / "r.json"
    assert main(["evaluate", "--planner", "orca", "--defense", "dae", "--obstacles", "1-1", "--sets", "1",
                 "--cases", "2", "--quiet", "--json", str(out)]) == 0
    assert f"PRIVILEGED (not deployable): reads {ORACLE}" in capsys.readouterr().out
    assert json.loads(out.read_text())["privileged"] == [ORACLE]
    assert main(["evaluate", "--planner", "orca", "--defense", "dae", "--dae-history", "received", "--obstacles",
                 "1-1", "--sets", "1", "--cases", "2", "--quiet"]) == 0
    assert "PRIVILEGED" not in capsys.readouterr().out


def test_sweep_notes_and_rows_name_the_privileged_rows(tmp_path):
    spec = {"name": "priv", "planners": ["orca"], "obstacles": ["1-1"], "seeds": [3], "sets": 1, "cases": 2,
            "defenses": ["none", {"name": "dae", "history": "received"}, "dae", "delorean"]}
    res = run_sweep(spec, tmp_path / "sweep")
    md = (tmp_path / "sweep" / "sweep.md").read_text()
    assert "DAE rows with history oracle are PRIVILEGED" in md and "Delorean rows are PRIVILEGED" in md
    rows = json.loads((tmp_path / "sweep" / "sweep.json").read_text())["rows"]
    assert [r.get("privileged") for r in rows] == [
        None, None, [ORACLE], ["Delorean's attack window and mask (the attacker's schedule)"]]
    assert res["stats"]["cells"] == 4
    # a sweep without such rows has neither note
    res = run_sweep({**spec, "name": "plain", "defenses": ["none", {"name": "dae", "history": "received"}]},
                    tmp_path / "plain")
    assert "PRIVILEGED" not in (tmp_path / "plain" / "sweep.md").read_text()
