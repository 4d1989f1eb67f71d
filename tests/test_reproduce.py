"""Evaluation protocol, cells/executors, statistics, paper tables and `daecrit reproduce` (Sec. VII-B..E).

A tiny planner is trained once per session (recipes/tiny.yaml, seconds) and
copied to ``crit_lstm.pt`` / ``dae_crit_lstm.pt`` of a temporary checkpoint
folder, so nothing depends on the shipped planner weights; the defenses use the
shipped ``checkpoints/dae.pt`` etc. of the repository.
"""
from __future__ import annotations

import csv
import io
import json
import pickle
import shutil
import time
from pathlib import Path

import pytest
import scipy.stats
import torch

from torchrl_daecrit import keys as K
from torchrl_daecrit.cli import main
from torchrl_daecrit.envs.crowd import MAX_OBSTACLES
from torchrl_daecrit.evaluation.config import EvalConfig
from torchrl_daecrit.evaluation.executors import cell_key, make_cell, run_cell, run_cells
from torchrl_daecrit.evaluation.planners import make_planner
from torchrl_daecrit.evaluation.protocol import METRICS, TIMING_FIELDS, evaluate, make_eval_env
from torchrl_daecrit.evaluation.reproduce import ReproduceOptions, aggregate, experiment_cells, experiment_rows, reproduce
from torchrl_daecrit.evaluation.stats import ttest, ttest_from_stats
from torchrl_daecrit.evaluation.tables import PAPER_TABLE1, PAPER_TABLE2, build_table2, build_table3, build_table4
from torchrl_daecrit.viz.figures import FIG7_OBSTACLE_GOALS, fig7_scenario

REPO = Path(__file__).resolve().parents[1]


# --------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="session")
def ckpt_dir(tmp_path_factory) -> Path:
    run = tmp_path_factory.mktemp("tiny_run")
    assert main(["train", str(REPO / "recipes" / "tiny.yaml"), "--out", str(run), "--quiet"]) == 0
    d = tmp_path_factory.mktemp("ckpts")
    for name in ("crit_lstm.pt", "dae_crit_lstm.pt"):
        shutil.copy(run / "planner.pt", d / name)
    return d


@pytest.fixture(scope="session")
def table1_quick(ckpt_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("rep")
    t0 = time.perf_counter()
    rc = main(["reproduce", "table1", "--quick", "--checkpoint-dir", str(ckpt_dir), "--out", str(out), "--quiet"])
    return rc, out, time.perf_counter() - t0


def _cfg(ckpt_dir: Path, **kw) -> EvalConfig:
    base = dict(planner="crit_lstm", checkpoint=str(ckpt_dir / "crit_lstm.pt"), obstacles=(1, 6), sets=1, cases=6, seed=5)
    return EvalConfig(**{**base, **kw})


def _strip_timing(res: dict) -> dict:
    res = json.loads(json.dumps(res))
    for f in TIMING_FIELDS:
        res.pop(f, None)
        res.get("metrics", {}).pop(f, None)
    return res


# --------------------------------------------------------------------------- reproduce table1 --quick
def test_reproduce_table1_quick_runs_fast_with_the_papers_layout(table1_quick):
    rc, out, elapsed = table1_quick
    assert rc == 0 and elapsed < 120
    rows = list(csv.reader(io.StringIO((out / "table1.csv").read_text())))
    header, body = rows[0], rows[1:]
    assert header[:3] == ["Attack", "Method", "DAE history"]
    metric_cols = header[3:]
    for i, label in enumerate(("Success", "Collision", "Timeout", "NavTime (s)", "DecTime (s)")):
        assert metric_cols[4 * i: 4 * i + 4] == [f"{label} mean", f"{label} SD", f"{label} mean (paper)",
                                                 f"{label} SD (paper)"]
    assert [(r[0], r[1]) for r in body] == [("N", "Crit-LSTM"), ("N", "DAE-Crit-LSTM"), ("Y", "Crit-LSTM"),
                                            ("Y", "DAE-Crit-LSTM")]
    # the oracle history reads the true previous state: the cell, the note and the JSON rows say PRIVILEGED
    assert [r[2] for r in body] == ["-", "oracle (PRIVILEGED)", "-", "oracle (PRIVILEGED)"]
    col = header.index("Success mean (paper)")
    assert [float(r[col]) for r in body] == [PAPER_TABLE1[(r[0], r[1])]["success"][0] for r in body]
    for r in body:  # our rates are rates and add up to 1
        s, c, t = (float(r[header.index(f"{m} mean")]) for m in ("Success", "Collision", "Timeout"))
        assert s + c + t == pytest.approx(1.0)
    md = (out / "table1.md").read_text()
    assert "quick run: 3 test sets x 20 cases per row (paper: 10 x 200)" in md
    assert "DAE history mode of the DAE rows: oracle, PRIVILEGED: the DAE is handed the true previous state" in md
    meta = json.loads((out / "table1.json").read_text())
    assert [r.get("privileged") for r in meta["rows"]] == [
        None, ["DAE history 'oracle' (the true previous state)"], None, ["DAE history 'oracle' (the true previous state)"]]
    assert meta["sizes"] == {"sets": 3, "cases": 20} and meta["cells"] == 12
    assert len(list((out / "cells").glob("*.json"))) == 12


def test_rerun_skips_finished_cells(table1_quick, ckpt_dir, tmp_path):
    _, out, _ = table1_quick
    work = tmp_path / "rep"
    shutil.copytree(out, work)
    files = sorted((work / "cells").glob("*.json"))
    files[0].unlink()
    before = {f.name: f.read_text() for f in files[1:]}
    opts = ReproduceOptions(out=work, quick=True, checkpoint_dir=ckpt_dir)
    reproduce("table1", opts)
    assert opts.log == ["table1: 12 cells (11 already done)"]
    assert files[0].is_file()
    assert {f.name: f.read_text() for f in files[1:]} == before  # untouched
    assert _strip_timing(json.loads(files[0].read_text())) == _strip_timing(json.loads((out / "cells" / files[0].name).read_text()))
    old = list(csv.reader(io.StringIO((out / "table1.csv").read_text())))
    new = list(csv.reader(io.StringIO((work / "table1.csv").read_text())))
    success = old[0].index("Success mean")
    assert [r[success] for r in old] == [r[success] for r in new]


def test_aggregation_is_a_pure_function_of_cell_results(table1_quick, ckpt_dir):
    _, out, _ = table1_quick
    opts = ReproduceOptions(out=out, quick=True, checkpoint_dir=ckpt_dir)
    rows = experiment_rows("table1", opts)
    cells, owner = experiment_cells(rows)
    results = [json.loads((out / "cells" / f"{cell_key(c)}.json").read_text()) for c in cells]
    a, _ = aggregate("table1", rows, results, owner)
    order = list(reversed(range(len(cells))))
    b, _ = aggregate("table1", rows, [results[i] for i in order], [owner[i] for i in order])
    assert a.to_csv() == b.to_csv()


# --------------------------------------------------------------------------- evaluate JSON
def test_evaluate_json_schema(ckpt_dir, tmp_path):
    path = tmp_path / "e.json"
    rc = main(["evaluate", "--planner", "crit_lstm", "--checkpoint", str(ckpt_dir / "crit_lstm.pt"), "--defense", "dae",
               "--attack", "biased", "--attack-scale", "2", "--obstacles", "1-4", "--sets", "2", "--cases", "3",
               "--seed", "2", "--json", str(path), "--quiet"])
    assert rc == 0
    res = json.loads(path.read_text())
    for m in ("success", "collision", "timeout", "nav_time", "dec_time", "correction_error", "attack_strength", *METRICS):
        assert set(res[m]) == {"mean", "sd", "per_set"} and len(res[m]["per_set"]) == 2
        assert all(v is None or isinstance(v, float) for v in res[m]["per_set"])
    assert 0 <= res["success"]["mean"] <= 1 and res["attack_strength"]["mean"] > 1.0
    assert res["correction_error"]["mean"] < res["attack_strength"]["mean"]  # the DAE corrects
    assert set(res["per_robot"]) == {"success", "collision", "timeout"}
    assert len(res["per_robot"]["success"]["mean"]) == 1
    assert res["config"]["defense"] == "dae" and res["config"]["dae_history"] == "oracle" and res["version"]


def test_same_seed_gives_identical_json_except_timing(ckpt_dir):
    cfg = _cfg(ckpt_dir, defense="dae", attack="biased", attack_scale=2.0, per_case=True, sets=2, cases=3)
    a, b = evaluate(cfg), evaluate(cfg)
    assert _strip_timing(a) == _strip_timing(b)
    cell = make_cell(cfg, 1)
    assert _strip_timing(run_cell(cell)) == _strip_timing(run_cell(cell))
    other = evaluate(_cfg(ckpt_dir, defense="dae", attack="biased", attack_scale=2.0, per_case=True, sets=2, cases=3,
                          seed=6))
    assert _strip_timing(other)["attack_strength"] != _strip_timing(a)["attack_strength"]


# --------------------------------------------------------------------------- statistics
def test_ttest_reproduces_known_scipy_values():
    r = ttest([0.1, 0.2, 0.3], [0.4, 0.5, 0.6])
    # pooled SD 0.1, t = -0.3 / (0.1 sqrt(2/3)) = -3.6742, df 4
    assert r["student"]["t"] == pytest.approx(-3.674234614, rel=1e-8)
    assert r["student"]["p"] == pytest.approx(0.0213116411, rel=1e-8)
    a, b = [0.79, 0.75, 0.81, 0.77, 0.80], [0.97, 0.99, 0.95, 0.96]
    assert r["n"] == [3, 3]
    w = ttest(a, b)
    assert w["welch"]["p"] == pytest.approx(scipy.stats.ttest_ind(a, b, equal_var=False).pvalue, rel=1e-12)
    assert w["levene_p"] == pytest.approx(scipy.stats.levene(a, b).pvalue, rel=1e-12)
    # The paper's Table II from its means/SDs (n = 15): Student matches the biased row, Welch the rotation row.
    biased = ttest_from_stats(*PAPER_TABLE2["biased"]["Crit-LSTM"], 15, *PAPER_TABLE2["biased"]["DAE-Crit-LSTM"], 15)
    assert biased["student"]["p"] == pytest.approx(1.23e-15, rel=0.01)
    rot = ttest_from_stats(*PAPER_TABLE2["rotation"]["Crit-LSTM"], 15, *PAPER_TABLE2["rotation"]["DAE-Crit-LSTM"], 15)
    assert rot["welch"]["p"] == pytest.approx(PAPER_TABLE2["rotation"]["p"], rel=0.01)
    assert ttest([0.5], [0.6, 0.7])["student"]["p"] is None
    with pytest.raises(ValueError, match="non-finite"):
        ttest([0.1, float("nan")], [0.2, 0.3])


def _fake_summary(success: list[float], strength=1.0, corr=0.1) -> dict:
    mean = sum(success) / len(success)
    s = {m: {"mean": 0.0, "sd": 0.0, "per_set": [0.0] * len(success)} for m in METRICS}
    s["success"] = {"mean": mean, "sd": 0.01, "per_set": success}
    s["attack_strength"]["mean"] = strength
    s["correction_error"]["mean"] = corr
    return s


def test_table_builders_follow_the_papers_rows():
    opts = ReproduceOptions(out=Path("/nonexistent"), quick=True)
    rows2 = experiment_rows("table2", opts)
    succ = {"Crit-LSTM": [0.7, 0.8], "DAE-Crit-LSTM": [0.95, 0.97]}
    t2 = build_table2([(r, _fake_summary(succ[r["labels"]["method"]])) for r in rows2])
    assert [(r[0], r[1]) for r in t2.rows][:4] == [("Biased", "Crit-LSTM"), ("Biased", "DAE-Crit-LSTM"),
                                                  ("Percentage", "Crit-LSTM"), ("Percentage", "DAE-Crit-LSTM")]
    assert [r[0] for r in t2.rows[::2]] == ["Biased", "Percentage", "Zero Replacement", "Delay", "Rotation",
                                            "Physical Removal"]
    p = t2.header.index("t-Test p (Student)")
    assert t2.rows[0][p] == pytest.approx(scipy.stats.ttest_ind(succ["Crit-LSTM"], succ["DAE-Crit-LSTM"]).pvalue)
    assert t2.rows[0][t2.header.index("t-Test p (paper)")] == 1.530e-15
    assert {r["config"]["attack_scale"] for r in rows2 if r["labels"]["attack"] == "percentage"} == {1.25}
    rows3 = experiment_rows("table3", opts)
    t3 = build_table3([(r, _fake_summary([0.9, 0.9])) for r in rows3])
    assert [r[0] for r in t3.rows] == ["Kalman Filter", "SSR", "PID-Piper", "Delorean", "DAE"]
    assert [r[2] for r in t3.rows] == ["-", "-", "-", "-", "oracle (PRIVILEGED)"]
    assert all(r["config"]["attack_targets"] == 1 and (r["config"]["attack_start"], r["config"]["attack_end"]) == (10, 20)
               for r in rows3)
    rows4 = experiment_rows("table4", opts)
    t4 = build_table4([(r, _fake_summary([0.9, 0.9])) for r in rows4])
    assert [(r[0], r[1]) for r in t4.rows][:4] == [("N", "CADRL"), ("N", "DAE-CADRL"), ("Y", "CADRL"), ("Y", "DAE-CADRL")]
    assert [r[1] for r in t4.rows[::4]] == ["CADRL", "SARL", "LSTM-RL"]
    assert t4.rows[2][t4.header.index("Success (paper)")] == 0.748
    assert "| Biased | Crit-LSTM |" in t2.to_markdown()


# --------------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    "argv, needles",
    [
        (["evaluate", "--attack", "nope"], ["'nope'", "biased", "physical_removal"]),
        (["evaluate", "--defense", "nope"], ["'nope'", "dae", "pid_piper", "delorean"]),
        (["evaluate", "--planner", "nope"], ["'nope'", "crit_lstm", "sarl", "cadrl"]),
        (["reproduce", "table9", "--out", "/tmp/x"], ["table9", "table1", "fig7", "all"]),
        (["reproduce", "table1", "--out", "/tmp/x", "--executor", "nope"], ["'nope'", "local"]),
        (["reproduce", "table1", "--out", "/tmp/x", "--dae-history", "nope"], ["'nope'", "oracle", "recursive"]),
    ],
)
def test_unknown_names_list_the_valid_ones(argv, needles, capsys):
    assert main(argv + ["--quiet"]) == 2
    err = capsys.readouterr().err
    assert all(n in err for n in needles) and "Traceback" not in err


def test_process_executor_gives_the_local_results(ckpt_dir, tmp_path):
    cells = [make_cell(_cfg(ckpt_dir, defense="dae", attack="delay", cases=2), 1)]
    local = run_cells(cells, executor="local")
    pooled = run_cells(cells, executor="processes", workers=1, cells_dir=tmp_path / "cells")
    assert [_strip_timing(r) for r in pooled] == [_strip_timing(r) for r in local]
    assert sorted(p.stem for p in (tmp_path / "cells").glob("*.json")) == sorted(cell_key(c) for c in cells)


def test_run_cells_rejects_unknown_executor():
    with pytest.raises(ValueError, match="local"):
        run_cells([], executor="ray-cluster")


def test_missing_checkpoint_names_the_file(ckpt_dir, tmp_path, capsys):
    missing = tmp_path / "nowhere" / "crit.pt"
    assert main(["evaluate", "--planner", "crit_lstm", "--checkpoint", str(missing), "--quiet"]) == 2
    assert str(missing) in capsys.readouterr().err
    out = tmp_path / "rep4"
    assert main(["reproduce", "table4", "--quick", "--checkpoint-dir", str(ckpt_dir), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert str(ckpt_dir / "cadrl.pt") in err and str(ckpt_dir / "dae_lstm_rl.pt") in err and "Traceback" not in err
    assert not (out / "cells").exists()  # nothing ran


def test_obstacle_range_beyond_the_env_maximum_is_rejected_before_any_work(monkeypatch, capsys):
    import torchrl_daecrit.evaluation.protocol as protocol

    def boom(*a, **k):
        raise AssertionError("work started")

    monkeypatch.setattr(protocol, "make_planner", boom)
    monkeypatch.setattr(protocol, "run_cases", boom)
    bad = f"1-{MAX_OBSTACLES + 1}"
    assert main(["evaluate", "--planner", "orca", "--obstacles", bad, "--quiet"]) == 2
    err = capsys.readouterr().err
    assert bad in err and str(MAX_OBSTACLES) in err
    with pytest.raises(ValueError, match=str(MAX_OBSTACLES)):
        EvalConfig(obstacles=(1, MAX_OBSTACLES + 1))


# --------------------------------------------------------------------------- cells
def test_cells_are_plain_picklable_and_keyed_by_content(ckpt_dir, tmp_path):
    cfg = _cfg(ckpt_dir, defense="dae", attack="biased", attack_scale=2.0)
    cell = make_cell(cfg, 3)
    assert json.loads(json.dumps(cell)) == cell and pickle.loads(pickle.dumps(cell)) == cell
    assert cell["set"] == 3 and len(cell["checkpoint_sha256"]) == 64 and cell["defense_checkpoint_sha256"]
    moved = tmp_path / "elsewhere.pt"
    shutil.copy(ckpt_dir / "crit_lstm.pt", moved)
    assert cell_key(make_cell(_cfg(ckpt_dir, defense="dae", attack="biased", attack_scale=2.0, checkpoint=str(moved)), 3)) == cell_key(cell)
    assert cell_key(make_cell(cfg, 4)) != cell_key(cell)
    payload = torch.load(moved, weights_only=True)
    payload["meta"]["retrained"] = True
    torch.save(payload, moved)
    assert cell_key(make_cell(_cfg(ckpt_dir, checkpoint=str(moved), defense="dae", attack="biased", attack_scale=2.0), 3)) != cell_key(cell)


# --------------------------------------------------------------------------- multi-robot
def test_multi_robot_views_and_defense_states_are_per_robot(ckpt_dir):
    cfg = _cfg(ckpt_dir, robots=2, obstacles=(3, 3), defense="dae", dae_history="recursive", attack="biased",
               attack_scale=2.0)
    policy, mode = make_planner(cfg)
    env = make_eval_env(cfg, 3, mode)
    td = env.reset()
    td = env.step(policy(td))["next"]  # step 1: attacked
    truth, sent = td[K.TRUE_POS], td[K.RECEIVED_POS]  # [B, K, N, 2]; robot i sees the other robot first
    assert sent.shape == (3, 2, 4, 2)
    torch.testing.assert_close(truth[:, 0, 1:], truth[:, 1, 1:])  # the same obstacles...
    assert (sent[:, 0, 1:] - sent[:, 1, 1:]).abs().min() > 0  # ...received with each robot's own noise
    state = td["dae_prev_est"]
    assert state.shape == (3, 2, 4, 2) and not torch.equal(state[:, 0, 1:], state[:, 1, 1:])


def test_multi_robot_reports_per_robot_and_team_success(ckpt_dir):
    res = evaluate(_cfg(ckpt_dir, robots=2, obstacles=(1, 3), sets=2, cases=5, per_case=True))
    per = res["per_robot"]["success"]
    assert len(per["mean"]) == 2 and len(per["per_set"]) == 2 and len(per["per_set"][0]) == 2
    for s in range(2):
        cases = res["outcomes"][5 * s: 5 * s + 5]
        assert per["per_set"][s] == [sum(c[k] == "success" for c in cases) / 5 for k in range(2)]
        assert res["team_success"]["per_set"][s] == sum(all(o == "success" for o in c) for c in cases) / 5
        assert res["success"]["per_set"][s] == pytest.approx(sum(per["per_set"][s]) / 2)


# --------------------------------------------------------------------------- figures, bench
def test_fig7_scene_and_figures(ckpt_dir, table1_quick, tmp_path):
    sc = fig7_scenario()
    assert sc.robot_pos.tolist() == [[0.0, -4.0]] and sc.robot_goal.tolist() == [[0.0, 4.0]]
    assert sc.obstacle_goal.tolist() == [list(g) for g in FIG7_OBSTACLE_GOALS]
    assert (sc.obstacle_pos == -sc.obstacle_goal).all()
    _, out, _ = table1_quick
    work = tmp_path / "figs"
    shutil.copytree(out, work)
    opts = ReproduceOptions(out=work, quick=True, checkpoint_dir=ckpt_dir)
    done = reproduce(["fig6", "fig7"], opts)
    assert opts.log == ["fig6: 6 cells (6 already done)"]  # Fig. 6 reuses Table I's cells
    for name in ("fig6.png", "fig7.png", "fig7a.png", "fig7d.png"):
        assert (work / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert set(done["fig7"]["outcomes"]) == {"a", "b", "c", "d"}
    panels = json.loads((work / "fig7.json").read_text())["panels"]
    assert [p["attacked"] for p in panels] == [False, False, True, True]


def test_bench_eval_writes_json(ckpt_dir, tmp_path):
    import runpy
    import sys

    out = tmp_path / "bench.json"
    argv = sys.argv
    sys.argv = ["bench_eval.py", "--json", str(out), "--cases", "3", "--attacks", "delay", "--checkpoint-dir", str(ckpt_dir)]
    try:
        with pytest.raises(SystemExit) as exc:
            runpy.run_path(str(REPO / "scripts" / "bench_eval.py"), run_name="__main__")
    finally:
        sys.argv = argv
    assert exc.value.code == 0
    res = json.loads(out.read_text())
    assert res["measured"]["episodes"] == 6 and res["measured"]["episodes_per_s"] > 0
    assert res["full_protocol"]["episodes"] == 36000
    assert res["full_protocol"]["extrapolated_wall_time_s"] == pytest.approx(36000 / res["measured"]["episodes_per_s"])
