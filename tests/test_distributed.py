"""Sweeps and multi-seed training on Ray (docs/distributed.md): same results as local, retries,
partial reports, the cell cache and the workers' private weights cache.

The Ray tests share one local runtime with 2 CPUs (module fixture, shut down
at the end) and are skipped only when ray is not importable (CI installs the
``distributed`` extra). A tiny planner is trained once (recipes/tiny.yaml) and
the cells are tiny (3 cases, 1-3 obstacles, one set per row).
"""
from __future__ import annotations

import json
import logging
import os
import shutil
import statistics
import sys
from pathlib import Path

import pytest
import yaml

from torchrl_daecrit import __version__
from torchrl_daecrit.cli import main
from torchrl_daecrit.errors import ConfigError
from torchrl_daecrit.evaluation.config import EvalConfig
from torchrl_daecrit.evaluation.executors import CellsFailed, make_cell, pending_cells, run_cells
from torchrl_daecrit.evaluation.protocol import TIMING_FIELDS
from torchrl_daecrit.evaluation.sweep import load_spec, run_sweep, sweep_rows, validate_spec
from torchrl_daecrit.ray_runtime import MissingExtra, init_kwargs, run_tasks, weights_cache_dir
from torchrl_daecrit.training.multi_seed import parse_seeds, seed_statistics

REPO = Path(__file__).resolve().parents[1]
TINY = str(REPO / "recipes" / "tiny.yaml")
try:
    import ray  # noqa: F401
    HAVE_RAY = True
except ImportError:
    HAVE_RAY = False
needs_ray = pytest.mark.skipif(not HAVE_RAY, reason="ray (the 'distributed' extra) is not installed")
#: Timing fields of the sweep / cell / training JSON (everything else must match bit for bit).
TIMING = {*TIMING_FIELDS, "cell_wall_time_s", "wall_s_rl", "il_total_s"}


# --------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def ckpt_dir(tmp_path_factory) -> Path:
    run = tmp_path_factory.mktemp("tiny_run")
    assert main(["train", TINY, "--out", str(run), "--quiet"]) == 0
    d = tmp_path_factory.mktemp("ckpts")
    for name in ("crit_lstm.pt", "dae_crit_lstm.pt"):
        shutil.copy(run / "planner.pt", d / name)
    return d


@pytest.fixture(scope="module")
def ray_local():
    """One local Ray runtime with 2 CPUs for the module (the library reuses it and leaves it running)."""
    import ray

    ray.init(**init_kwargs(num_cpus=2))
    yield ray
    ray.shutdown()


def _spec(ckpt_dir: Path, **kw) -> dict:
    """A 2 x 2 grid (defense none/dae x attack none/biased(2)), one set of 3 cases per row."""
    return {"name": "tiny2x2", "checkpoint_dir": str(ckpt_dir), "planners": ["crit_lstm"],
            "defenses": ["none", "dae"], "attacks": ["none", {"name": "biased", "scale": 2.0}],
            "obstacles": ["1-3"], "seeds": [0], "sets": 1, "cases": 3, **kw}


@pytest.fixture()
def spec_file(ckpt_dir, tmp_path) -> Path:
    p = tmp_path / "grid.yaml"
    p.write_text(yaml.safe_dump(_spec(ckpt_dir)))
    return p


def _strip(obj):
    """Drop the timing fields (and the DecTime columns of the table) everywhere."""
    if isinstance(obj, dict):
        out = {k: _strip(v) for k, v in obj.items() if k not in TIMING}
        if "columns" in out and "rows" in out and isinstance(out["rows"], list):
            keep = [i for i, c in enumerate(out["columns"]) if not str(c).startswith("DecTime")]
            out["columns"] = [out["columns"][i] for i in keep]
            out["rows"] = [[r[i] for i in keep] for r in out["rows"]]
        return out
    if isinstance(obj, list):
        return [_strip(v) for v in obj]
    return obj


# --------------------------------------------------------------------------- spec (no ray needed)
@pytest.mark.parametrize("patch, needle", [
    ({"planner": ["crit_lstm"]}, "'planner': unknown key"),
    ({"planners": ["crit_lsm"]}, "planners[0]: planner='crit_lsm' is not allowed"),
    ({"attacks": ["none", {"name": "biased", "scal": 2}]}, "attacks[1]: unknown key 'scal'"),
    ({"attacks": [{"name": "biased", "probability": 2.0}]}, "attacks[0]: attack_probability=2.0"),
    ({"defenses": [{"name": "dae", "history": "past"}]}, "defenses[0]: dae_history='past' is not allowed"),
    ({"obstacles": ["3-1"]}, "obstacles[0]: obstacles 3-1 invalid"),
    ({"seeds": [0, "one"]}, "seeds[1]: 'one' must be an integer >= 0"),
    ({"seeds": [1, 1]}, "lists a seed twice"),
    ({"sets": 0}, "sets: 0 must be an integer >= 1"),
    ({"scenario": "ring"}, "scenario: scenario='ring' is not allowed"),
])
def test_spec_errors_name_the_key_and_value(ckpt_dir, patch, needle):
    with pytest.raises(ValueError) as err:
        validate_spec({**_spec(ckpt_dir), **patch})
    assert needle in str(err.value)


def test_spec_expands_to_the_grid_in_axis_order(ckpt_dir, tmp_path):
    spec = validate_spec(_spec(ckpt_dir, seeds=[0, 4], obstacles=["1-3", 5]))
    rows = sweep_rows(spec)
    assert len(rows) == 2 * 2 * 2 * 2
    assert rows[0]["id"] == "crit_lstm|none|none|1-3|0" and rows[1]["id"] == "crit_lstm|none|none|1-3|4"
    assert rows[2]["labels"]["obstacles"] == "5-5" and rows[4]["labels"]["attack"] == "biased(scale=2.0)"
    dae = [r for r in rows if r["labels"]["defense"] == "dae"]
    assert {r["config"]["checkpoint"] for r in dae} == {str(ckpt_dir / "dae_crit_lstm.pt")}
    with pytest.raises(ValueError, match="appears twice"):
        sweep_rows(validate_spec(_spec(ckpt_dir, attacks=["none", "none"])))
    bad = tmp_path / "bad.yaml"
    bad.write_text("planners: [crit_lstm\n")
    with pytest.raises(ValueError, match="not valid YAML"):
        load_spec(bad)


def test_missing_extra_is_a_clear_error(spec_file, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` now fails as if not installed
    assert main(["sweep", str(spec_file), "--executor", "ray", "--out", str(spec_file.parent / "o")]) == 2
    assert 'pip install -e ".[distributed]"' in capsys.readouterr().err
    cell = make_cell(EvalConfig(planner="orca", cases=1), 0)
    with pytest.raises(MissingExtra, match="distributed"):
        run_cells([cell], executor="ray")
    with pytest.raises(ValueError, match="only apply to executor='ray'"):
        run_cells([cell], executor="local", ray_address="auto")


# --------------------------------------------------------------------------- sweep on Ray
@needs_ray
def test_sweep_on_ray_equals_local_bit_for_bit(ray_local, spec_file, tmp_path, monkeypatch):
    import torchrl_daecrit.evaluation.executors as ex

    for name in ("local", "ray"):
        (tmp_path / name).mkdir()
    monkeypatch.chdir(tmp_path / "local")  # same relative --out: the recorded command is the same too
    assert main(["sweep", str(spec_file), "--out", "res", "--quiet"]) == 0

    def not_here(*a, **k):
        raise AssertionError("the ray executor ran a cell in the driver process")

    monkeypatch.setattr(ex, "run_cell", not_here)  # cells must run in the Ray workers
    monkeypatch.chdir(tmp_path / "ray")
    assert main(["sweep", str(spec_file), "--out", "res", "--executor", "ray", "--quiet"]) == 0
    a = json.loads((tmp_path / "local" / "res" / "sweep.json").read_text())
    b = json.loads((tmp_path / "ray" / "res" / "sweep.json").read_text())
    assert a["cells"] == b["cells"] == 4 and b["cells_run"] == 4
    assert _strip(a) == _strip(b)
    assert a["rows"][0]["summary"]["success"]["per_set"] == b["rows"][0]["summary"]["success"]["per_set"]
    cells_a = sorted((tmp_path / "local" / "res" / "cells").glob("*.json"))
    cells_b = sorted((tmp_path / "ray" / "res" / "cells").glob("*.json"))
    assert [p.name for p in cells_a] == [p.name for p in cells_b] and len(cells_a) == 4
    for pa, pb in zip(cells_a, cells_b):
        assert _strip(json.loads(pa.read_text())) == _strip(json.loads(pb.read_text()))
        assert set(json.loads(pb.read_text())) == set(ex.RESULT_FIELDS)  # what the cell cache checks for


@needs_ray
def test_killed_task_is_retried_and_failed_cell_is_reported(ray_local, ckpt_dir, tmp_path):
    marks = str(tmp_path / "marks")
    Path(marks).mkdir()

    def flaky(cell, cache):  # pickled by value into the workers
        import os
        from pathlib import Path

        from torchrl_daecrit.evaluation.executors import run_cell

        tag = f"{cell['defense']}-{cell['attack']}"
        with open(Path(marks) / f"{tag}.attempts", "a") as fh:
            fh.write("x")
        if tag == "none-biased" and not (Path(marks) / "crashed").exists():
            (Path(marks) / "crashed").touch()
            os._exit(1)  # the worker process dies on the first attempt
        if tag == "dae-biased":
            raise RuntimeError("injected failure")
        return run_cell(cell, cache)

    out = tmp_path / "sweep"
    spec = _spec(ckpt_dir)
    with pytest.raises(CellsFailed) as info:
        run_sweep(spec, out, executor="ray", max_retries=1, cell_fn=flaky)
    err = info.value
    attempts = {p.stem: len(p.read_text()) for p in Path(marks).glob("*.attempts")}
    assert attempts == {"none-none": 1, "none-biased": 2, "dae-none": 1, "dae-biased": 2}  # 1 retry each
    assert [f["cell"]["defense"] + "-" + f["cell"]["attack"] for f in err.failures] == ["dae-biased"]
    assert err.failures[0]["error"] == "RuntimeError: injected failure"
    assert sum(r is not None for r in err.results) == 3
    report = err.report()
    assert "1 of 4 cells failed" in report and err.failures[0]["key"] in report and "injected failure" in report
    written = json.loads((out / "failed_cells.json").read_text())
    assert written["failed"] == 1 and written["done"] == 3 and written["failures"][0]["key"] == err.failures[0]["key"]
    assert len(list((out / "cells").glob("*.json"))) == 3 and not (out / "sweep.json").exists()
    # re-running runs only the failed cell (the crashed-then-retried one was kept)
    res = run_sweep(spec, out, executor="ray", max_retries=0)
    assert res["stats"]["cells_run"] == 1 and res["stats"]["cells_reused"] == 3
    assert not (out / "failed_cells.json").exists() and (out / "sweep.json").is_file()


@needs_ray
def test_reproduce_executor_ray_matches_local(ray_local, ckpt_dir, tmp_path, monkeypatch):
    outs = {}
    for name, extra in (("local", []), ("ray", ["--executor", "ray"])):
        (tmp_path / name).mkdir()
        monkeypatch.chdir(tmp_path / name)
        assert main(["reproduce", "table1", "--sets", "1", "--cases", "2", "--checkpoint-dir", str(ckpt_dir),
                     "--out", "rep", "--quiet", *extra]) == 0
        outs[name] = json.loads((tmp_path / name / "rep" / "table1.json").read_text())
    assert outs["ray"]["cells"] == 4 and _strip(outs["local"]) == _strip(outs["ray"])
    assert main(["reproduce", "table1", "--out", "x", "--ray-address", "auto"]) == 2  # needs --executor ray


@needs_ray
def test_bad_cluster_flags_fail_fast(spec_file, capsys):
    base = ["sweep", str(spec_file), "--executor", "ray", "--out", str(spec_file.parent / "o")]
    assert main([*base, "--ray-address", "127.0.0.1:1"]) == 2  # nothing listens there: no minutes-long wait
    assert "cannot reach a Ray cluster at '127.0.0.1:1'" in capsys.readouterr().err
    assert main([*base, "--ray-address", "127.0.0.1:1", "--workers", "2"]) == 2
    assert "has its own CPUs" in capsys.readouterr().err


@needs_ray
def test_weights_travel_through_the_object_store(ray_local, ckpt_dir, tmp_path, monkeypatch):
    from torchrl_daecrit.ray_runtime import localize, ship_files, weights_cache_dir
    from torchrl_daecrit.resources import file_sha256
    from torchrl_daecrit.training.config import load_recipe
    from torchrl_daecrit.training.multi_seed import _seed_task

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    src = ckpt_dir / "crit_lstm.pt"
    sha = file_sha256(src)
    ref = ship_files(ray_local, {sha: str(src)})[sha]
    assert localize(str(src), sha, ref) == str(src)  # the node has the file: used in place
    copy = localize(str(tmp_path / "elsewhere" / "crit_lstm.pt"), sha, ref)  # it does not: a cached copy
    assert copy != str(src) and file_sha256(copy) == sha
    assert Path(copy) == weights_cache_dir() / f"{sha}.pt"  # in this user's private cache, not a shared /tmp
    cfg = load_recipe(TINY, ["defense.name=dae", f"defense.checkpoint={tmp_path / 'absent.pt'}"])
    with pytest.raises(FileNotFoundError, match="filesystem every node shares"):
        _seed_task(cfg, str(tmp_path / "run"), {"path": str(tmp_path / "absent.pt"), "sha": sha, "ref": ref})


# --------------------------------------------------------------------------- multi-seed training
def test_parse_seeds_errors():
    assert parse_seeds("0, 2,5") == [0, 2, 5]
    for bad, needle in (("0,x", "'x' is not an integer"), ("1,1", "listed twice"), ("-1", "must be >= 0")):
        with pytest.raises(ValueError, match=needle):
            parse_seeds(bad)


def test_seed_statistics_is_mean_and_sd_across_seeds():
    metas = {s: {"final_eval": {"success": v, "collision": 1 - v, "timeout": 0.0, "nav_time": None},
                 "validation": [{"episode": 8, "success": v / 2}]} for s, v in ((0, 0.5), (1, 0.75), (2, 1.0))}
    st = seed_statistics([0, 1, 2], metas)
    assert st["final_eval"]["success"]["mean"] == pytest.approx(0.75)
    assert st["final_eval"]["success"]["sd"] == pytest.approx(statistics.stdev([0.5, 0.75, 1.0]))
    assert st["final_eval"]["nav_time"] == {"mean": None, "sd": None, "per_seed": [None] * 3}
    assert st["validation"][0]["episode"] == 8 and st["validation"][0]["success"]["mean"] == pytest.approx(0.375)


@pytest.fixture(scope="module")
def seeds_local(tmp_path_factory):
    out = tmp_path_factory.mktemp("seeds") / "local"
    assert main(["train", TINY, "--seeds", "0,1", "--out", str(out), "--quiet"]) == 0
    return out


def test_train_seeds_local_writes_runs_and_summary(seeds_local, capsys):
    out = seeds_local
    summary = json.loads((out / "seeds.json").read_text())
    metas = {}
    for s in (0, 1):
        assert yaml.safe_load((out / f"seed_{s}" / "config.yaml").read_text())["seed"] == s
        assert (out / f"seed_{s}" / "planner.pt").is_file()
        metas[s] = json.loads((out / f"seed_{s}" / "metrics.json").read_text())
    succ = [metas[s]["final_eval"]["success"] for s in (0, 1)]
    assert summary["final_eval"]["success"]["per_seed"] == succ
    assert summary["final_eval"]["success"]["mean"] == pytest.approx(sum(succ) / 2)
    assert summary["final_eval"]["success"]["sd"] == pytest.approx(statistics.stdev(succ))
    assert [v["episode"] for v in summary["validation"]] == [8, 16]
    assert summary["seeds_trained"] == [0, 1] and summary["seeds_reused"] == []
    assert metas[0]["final_eval"] != metas[1]["final_eval"] or metas[0]["validation"] != metas[1]["validation"]
    # a re-run reads the finished runs back
    assert main(["train", TINY, "--seeds", "0,1", "--out", str(out), "--quiet"]) == 0
    assert json.loads((out / "seeds.json").read_text())["seeds_reused"] == [0, 1]
    assert "2 already done" in capsys.readouterr().out
    assert main(["train", TINY, "seed=3", "--seeds", "0", "--out", str(out)]) == 2
    assert main(["train", TINY, "rl.episodes=8", "--seeds", "0", "--out", str(out)]) == 2  # other config there


@needs_ray
def test_train_seeds_on_ray_matches_local(ray_local, seeds_local, tmp_path):
    out = tmp_path / "ray"
    assert main(["train", TINY, "--seeds", "0,1", "--executor", "ray", "--out", str(out), "--quiet"]) == 0
    for s in (0, 1):
        local = json.loads((seeds_local / f"seed_{s}" / "metrics.json").read_text())
        remote = json.loads((out / f"seed_{s}" / "metrics.json").read_text())
        assert _strip(remote) == _strip(local)
        assert (out / f"seed_{s}" / "config.yaml").read_text() == (seeds_local / f"seed_{s}" / "config.yaml").read_text()
    a = json.loads((seeds_local / "seeds.json").read_text())
    b = json.loads((out / "seeds.json").read_text())
    assert a["final_eval"] == b["final_eval"] and a["validation"] == b["validation"]


# --------------------------------------------------------------------------- the generic Ray task loop
def test_run_tasks_rejects_bad_retries():
    with pytest.raises(ConfigError, match="max_retries=-1 must be an integer >= 0"):
        run_tasks(print, [()], lambda i, v: None, max_retries=-1)


@needs_ray
def test_run_tasks_collects_results_and_reports_failed_tasks(ray_local, tmp_path):
    marks = tmp_path / "marks"
    marks.mkdir()

    def body(x, fail_times):  # pickled by value into the workers
        from pathlib import Path

        f = Path(marks) / f"{x}"
        f.write_text(f.read_text() + "x" if f.exists() else "x")
        if len(f.read_text()) <= fail_times:
            raise ValueError(f"task {x} fails")
        return x * 10

    got = {}
    failures = run_tasks(body, [(0, 0), (1, 1), (2, 5), (3, 0)], got.__setitem__, max_retries=1)
    assert got == {0: 0, 1: 10, 3: 30}  # task 1 failed once and was retried
    assert [(i, line) for i, line, _ in failures] == [(2, "ValueError: task 2 fails")]
    assert "task 2 fails" in failures[0][2]
    assert {p.name: len(p.read_text()) for p in marks.iterdir()} == {"0": 1, "1": 2, "2": 2, "3": 1}


# --------------------------------------------------------------------------- the workers' weights cache
def test_weights_cache_is_private_to_this_user(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    d = weights_cache_dir()
    assert d == tmp_path / "cache" / "torchrl-daecrit" / "weights"
    assert d.is_dir() and (d.stat().st_mode & 0o777) == 0o700 and d.stat().st_uid == os.getuid()
    assert weights_cache_dir() == d  # an existing private folder is reused
    os.chmod(d, 0o777)  # group and others may write there: refused
    with pytest.raises(ConfigError, match="has mode 777: group or others can use it"):
        weights_cache_dir()
    os.chmod(d, 0o700)
    monkeypatch.setattr(os, "getuid", lambda: d.stat().st_uid + 1)  # created by another local user
    with pytest.raises(ConfigError, match=f"{d}.* is owned by uid"):
        weights_cache_dir()
    monkeypatch.undo()
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "other"))
    (tmp_path / "other" / "torchrl-daecrit").mkdir(parents=True)
    elsewhere = tmp_path / "theirs"
    elsewhere.mkdir(mode=0o700)
    (tmp_path / "other" / "torchrl-daecrit" / "weights").symlink_to(elsewhere)  # a planted symlink: refused
    with pytest.raises(ConfigError, match="is not a directory"):
        weights_cache_dir()


# --------------------------------------------------------------------------- the cell cache
@pytest.fixture()
def orca_cell_run(tmp_path, monkeypatch):
    """One ORCA cell run once into ``tmp_path/cells``; ``calls`` lists the cells run since.

    ``run_cell`` is replaced by a fake that returns a result of every field, so
    these tests exercise the cache alone.
    """
    import torchrl_daecrit.evaluation.executors as ex

    def fake_run_cell(c, cache=None):
        calls.append(c)
        return {"key": ex.cell_key(c), "cell": dict(c), "version": __version__, "metrics": {"success": 1.0},
                "per_robot": {"success": [1.0]}, "outcomes": ["success"], "nav_times": [9.5], "steps": 40,
                "episodes": 1, "wall_time_s": 0.1}

    calls: list = []
    monkeypatch.setattr(ex, "run_cell", fake_run_cell)
    assert set(fake_run_cell(make_cell(EvalConfig(planner="orca", cases=1), 0))) == set(ex.RESULT_FIELDS)
    cell = make_cell(EvalConfig(planner="orca", cases=1, obstacles=(1, 2)), 0)
    cells = tmp_path / "cells"
    first = run_cells([cell], cells_dir=cells)[0]
    calls.clear()
    return cell, cells / f"{first['key']}.json", first, calls


def test_a_finished_cell_of_this_version_is_reused(orca_cell_run, caplog):
    cell, path, first, calls = orca_cell_run
    with caplog.at_level(logging.WARNING):
        again = run_cells([cell], cells_dir=path.parent)[0]
    assert calls == [] and again == first and not caplog.records


@pytest.mark.parametrize("damage, reason", [
    (lambda d: {**d, "version": "0.0.1"}, f"written by torchrl_daecrit '0.0.1', this is '{__version__}'"),
    (lambda d: {k: v for k, v in d.items() if k != "metrics"}, "not a complete cell result (missing metrics)"),
    (lambda d: {**d, "cell": {**d["cell"], "cases": 7}}, "holds another cell"),
    (lambda d: [d], "holds a JSON list, not a cell result object"),
    (None, "cannot be read as JSON"),
])
def test_a_stale_or_malformed_cell_file_is_recomputed_with_a_warning(orca_cell_run, caplog, damage, reason):
    cell, path, first, calls = orca_cell_run
    data = json.loads(path.read_text())
    path.write_text('{"key": "trunc' if damage is None else json.dumps(damage(data)))
    assert pending_cells([cell], path.parent) == [0]
    with caplog.at_level(logging.WARNING, logger="torchrl_daecrit.evaluation.executors"):
        res = run_cells([cell], cells_dir=path.parent)[0]
    assert len(calls) == 1 and res == first
    msgs = [r.getMessage() for r in caplog.records]
    assert len(msgs) == 1 and str(path) in msgs[0] and "recomputed" in msgs[0] and reason in msgs[0]
    assert json.loads(path.read_text())["version"] == __version__ and pending_cells([cell], path.parent) == []


REPO = Path(__file__).resolve().parents[1]
SHIPPED_SWEEPS = sorted((REPO / "recipes" / "sweeps").glob("*.yaml"))


@pytest.mark.parametrize("path", SHIPPED_SWEEPS, ids=[p.stem for p in SHIPPED_SWEEPS])
def test_every_shipped_sweep_spec_builds_its_stacks(path, monkeypatch):
    """Each shipped sweep loads, and every distinct row builds its transform stack (defense options spelled
    right, checkpoints present, attacks and sensing valid) before any cell would run."""
    from torchrl_daecrit.evaluation.stack import eval_stack_kwargs, stack_transforms

    monkeypatch.chdir(REPO)  # the specs name checkpoints relative to the repository, as their commands run
    spec = load_spec(path)
    assert spec["name"] == path.stem
    rows = sweep_rows(spec)
    distinct = {json.dumps({k: v for k, v in r["config"].items() if k not in ("seed", "sets", "cases")},
                           sort_keys=True, default=str): r["config"] for r in rows}
    for cfg in distinct.values():
        ts = stack_transforms(**eval_stack_kwargs(EvalConfig(**cfg), 0))
        if cfg.get("defense", "none") != "none":
            assert ts, cfg
