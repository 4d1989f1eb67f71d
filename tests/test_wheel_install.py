"""Installs outside the checkout: the wheel ships the weights and recipes; results name the weights used.

The slow test builds the wheel from this tree, installs it into a fresh venv (its
dependencies come from the test's own venv through a ``.pth`` file, so nothing is
downloaded) and runs ``daecrit evaluate`` on the shipped weights from another folder.
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import tomllib
from pathlib import Path

import pytest

from torchrl_daecrit.errors import ConfigError
from torchrl_daecrit.evaluation.config import EvalConfig
from torchrl_daecrit.evaluation.planners import shipped_planner, weights_record
from torchrl_daecrit.resources import file_sha256, recipe_path, shipped_dir, shipped_file, shipped_recipes

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())


# --------------------------------------------------------------------------- packaging metadata
def test_pyproject_lists_every_subpackage_and_maps_the_data_folders():
    st = PYPROJECT["tool"]["setuptools"]
    found = {".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "torchrl_daecrit").rglob("__init__.py")}
    mapped = set(st["package-dir"])
    assert set(st["packages"]) == found | mapped, "pyproject's packages list is out of date"
    assert {st["package-dir"][m] for m in mapped} == {"checkpoints", "recipes"}
    assert PYPROJECT["project"]["license"] == "MIT"  # an SPDX expression


def test_shipped_files_resolve_in_the_checkout():
    assert shipped_dir("checkpoints") == ROOT / "checkpoints" and shipped_dir("recipes") == ROOT / "recipes"
    assert shipped_file("dae.pt").is_file() and shipped_planner("crit_lstm", "dae") == ROOT / "checkpoints" / "dae_crit_lstm.pt"
    assert "crit_lstm_fast" in shipped_recipes() and "tiny" in shipped_recipes()
    with pytest.raises(ValueError, match="'weights'"):
        shipped_dir("weights")


def test_recipe_name_falls_back_to_the_shipped_recipe(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    shipped = ROOT / "recipes" / "crit_lstm_fast.yaml"
    for name in ("recipes/crit_lstm_fast.yaml", "crit_lstm_fast.yaml", "crit_lstm_fast"):
        assert recipe_path(name) == shipped
    (tmp_path / "recipes").mkdir()
    (tmp_path / "recipes" / "crit_lstm_fast.yaml").write_text("name: mine\n")
    assert recipe_path("recipes/crit_lstm_fast.yaml") == Path("recipes/crit_lstm_fast.yaml")  # a real file wins
    for bad in ("no_such_recipe", "../recipes/tiny.yaml", str(tmp_path / "absent.yaml")):
        with pytest.raises(ConfigError, match="neither a file nor a shipped recipe") as err:
            recipe_path(bad)
        assert repr(bad) in str(err.value)


def test_train_finds_a_shipped_recipe_from_another_folder(tmp_path, monkeypatch, capsys):
    from torchrl_daecrit.cli import main

    monkeypatch.chdir(tmp_path)
    # the recipe is found (the error is the override's, not a missing file) ...
    assert main(["train", "recipes/tiny.yaml", "bogus_key=1", "--quiet"]) == 2
    assert "'bogus_key" in capsys.readouterr().err
    # ... while an unknown name is reported as such
    assert main(["train", "recipes/no_such.yaml", "--quiet"]) == 2
    assert "'recipes/no_such.yaml' is neither a file nor a shipped recipe" in capsys.readouterr().err


# --------------------------------------------------------------------------- weights in the results
def _entry(path: Path) -> dict:
    return {"path": str(path.resolve()), "sha256": file_sha256(path)}


def test_weights_record_names_planner_and_defense_files():
    rec = weights_record(EvalConfig(planner="crit_lstm", defense="dae", attack="biased"))
    assert rec == {"planner": _entry(ROOT / "checkpoints" / "dae_crit_lstm.pt"), "defense": _entry(ROOT / "checkpoints" / "dae.pt")}
    assert len(rec["planner"]["sha256"]) == 64
    assert weights_record(EvalConfig(planner="orca", defense="kalman"))["defense"] == _entry(ROOT / "checkpoints" / "ssr.pt")
    assert weights_record(EvalConfig(planner="orca", defense="delorean")) == {"planner": None, "defense": None}


def test_evaluate_result_records_the_shipped_weights():
    from torchrl_daecrit.evaluation.protocol import evaluate

    res = evaluate(EvalConfig(planner="crit_lstm", defense="dae", attack="biased", obstacles=(1, 3), sets=1, cases=2))
    assert res["weights"]["planner"] == _entry(ROOT / "checkpoints" / "dae_crit_lstm.pt")
    assert res["weights"]["defense"] == _entry(ROOT / "checkpoints" / "dae.pt")
    assert res["config"]["checkpoint"] is None  # the config stays what the user asked for


def test_sweep_rows_record_their_weights(tmp_path):
    from torchrl_daecrit.evaluation.sweep import run_sweep

    spec = {"name": "w", "planners": ["orca"], "defenses": ["none", "dae"], "sets": 1, "cases": 1, "obstacles": ["1-2"]}
    run_sweep(spec, tmp_path / "sweep")
    rows = json.loads((tmp_path / "sweep" / "sweep.json").read_text())["rows"]
    assert [r["weights"] for r in rows] == [{"planner": None, "defense": None},
                                            {"planner": None, "defense": _entry(ROOT / "checkpoints" / "dae.pt")}]


def test_reproduce_rows_record_their_weights(tmp_path):
    from torchrl_daecrit.evaluation.reproduce import ReproduceOptions, reproduce

    reproduce("table3", ReproduceOptions(out=tmp_path, quick=True, sets=1, cases=1, progress=False))
    rows = {r["labels"]["defense"]: r["weights"] for r in json.loads((tmp_path / "table3.json").read_text())["rows"]}
    ck = ROOT / "checkpoints"
    assert rows["kalman"] == {"planner": _entry(ck / "crit_lstm.pt"), "defense": _entry(ck / "ssr.pt")}
    assert rows["delorean"] == {"planner": _entry(ck / "crit_lstm.pt"), "defense": None}
    assert rows["dae"] == {"planner": _entry(ck / "dae_crit_lstm.pt"), "defense": _entry(ck / "dae.pt")}


# --------------------------------------------------------------------------- the wheel, installed elsewhere
def _copy_source(dest: Path) -> None:
    """The files a wheel build reads, without caches or build outputs of the checkout."""
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info")
    for name in ("torchrl_daecrit", "checkpoints", "recipes"):
        shutil.copytree(ROOT / name, dest / name, ignore=ignore)
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, dest / name)


def test_wheel_installs_weights_and_recipes_and_evaluates_from_another_folder(tmp_path):
    src, dist, venv, work = (tmp_path / d for d in ("src", "dist", "venv", "work"))
    _copy_source(src)
    run = lambda *cmd, **kw: subprocess.run(cmd, capture_output=True, text=True, timeout=300, **kw)  # noqa: E731
    r = run(sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", "-w", str(dist), str(src))
    assert r.returncode == 0, r.stderr
    (wheel,) = dist.glob("torchrl_daecrit-*.whl")
    r = run(sys.executable, "-m", "venv", "--without-pip", str(venv))
    assert r.returncode == 0, r.stderr
    py = venv / "bin" / "python"
    site = Path(run(str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])").stdout.strip())
    # the dependencies (torch, torchrl, ...) from this venv; its editable install of the package is not seen
    (site / "_deps_from_test_venv.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    r = run(sys.executable, "-m", "pip", "--python", str(py), "install", "-q", "--no-deps", str(wheel))
    assert r.returncode == 0, r.stderr

    work.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")} | {"OMP_NUM_THREADS": "1"}
    out = work / "eval.json"
    r = run(str(venv / "bin" / "daecrit"), "evaluate", "--planner", "crit_lstm", "--defense", "dae", "--attack", "biased",
            "--cases", "5", "--obstacles", "1-4", "--json", str(out), "--quiet", cwd=work, env=env)
    assert r.returncode == 0, r.stdout + r.stderr
    res = json.loads(out.read_text())
    assert 0.0 <= res["success"]["mean"] <= 1.0 and res["attack_strength"]["mean"] > 0.5
    installed = site / "torchrl_daecrit" / "checkpoints"
    assert res["weights"]["planner"] == _entry(installed / "dae_crit_lstm.pt")
    assert res["weights"]["defense"] == _entry(installed / "dae.pt")
    assert res["weights"]["planner"]["sha256"] == file_sha256(ROOT / "checkpoints" / "dae_crit_lstm.pt")

    probe = ("import torchrl_daecrit, json; from torchrl_daecrit.resources import recipe_path; "
             "from torchrl_daecrit.defenses import make_defense; make_defense('kalman'); "
             "print(json.dumps([torchrl_daecrit.__file__, str(recipe_path('recipes/crit_lstm_fast.yaml')), "
             "len(list((recipe_path('tiny').parent).glob('*.yaml')))]))")
    r = run(str(py), "-c", probe, cwd=work, env=env)
    assert r.returncode == 0, r.stderr
    pkg_file, recipe, n_recipes = json.loads(r.stdout)
    assert Path(pkg_file).is_relative_to(site), "the wheel, not the checkout, was imported"
    assert Path(recipe) == site / "torchrl_daecrit" / "recipes" / "crit_lstm_fast.yaml"
    assert n_recipes == len(list((ROOT / "recipes").glob("*.yaml")))
    shipped = {p.name for p in (ROOT / "checkpoints").iterdir() if p.suffix in (".pt", ".json")}
    assert {p.name for p in installed.iterdir()} >= shipped
