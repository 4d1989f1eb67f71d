"""scripts/ship_planner.py: a finished run's planner lands in checkpoints/ with a sidecar that says how to remake it."""
import json
import subprocess
import sys
from pathlib import Path

import torch

from torchrl_daecrit.models.registry import make_value_net
from torchrl_daecrit.models.checkpoints import load_planner, save_planner

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "ship_planner.py"


def _run(*args):
    return subprocess.run([sys.executable, str(SCRIPT), *map(str, args)], capture_output=True, text=True, timeout=120)


def test_ships_weights_and_sidecar(tmp_path):
    run = tmp_path / "runs" / "cadrl_fast"
    run.mkdir(parents=True)
    torch.manual_seed(5)
    net = make_value_net("cadrl")
    save_planner(run / "planner.pt", net, net="cadrl")
    metrics = {"recipe": "cadrl_fast", "commit": "abc1234", "episodes": 5024, "updates": 50240, "wall_s_rl": 1306.04,
               "il_total_s": 40.0, "il_counts": {"success": 900}, "final_eval": {"cases": 500, "success": 0.986},
               "validation": [{"episode": 1024, "success": 0.84}]}
    (run / "metrics.json").write_text(json.dumps(metrics))
    proc = _run(run, "cadrl", "--dest", tmp_path / "ck", "--note", "loaded")
    assert proc.returncode == 0, proc.stderr
    side = json.loads((tmp_path / "ck" / "cadrl.json").read_text())
    assert side["command"] == "daecrit train recipes/cadrl_fast.yaml --out runs/cadrl_fast --quiet"
    assert side["final_eval"]["success"] == 0.986 and side["episodes"] == 5024 and side["note"] == "loaded"
    assert "lookahead" not in side  # Algorithm 1's received lookahead: nothing to flag
    metrics["lookahead"] = "simulator (PRIVILEGED: ...)"
    (run / "metrics.json").write_text(json.dumps(metrics))
    assert _run(run, "cadrl", "--dest", tmp_path / "ck2").returncode == 0
    assert json.loads((tmp_path / "ck2" / "cadrl.json").read_text())["lookahead"].startswith("simulator (PRIVILEGED")
    assert "sensing" not in side  # exact observations: nothing to record
    metrics["sensing"] = ["ideal", "lidar"]
    (run / "metrics.json").write_text(json.dumps(metrics))
    assert _run(run, "cadrl", "--dest", tmp_path / "ck3").returncode == 0
    assert json.loads((tmp_path / "ck3" / "cadrl.json").read_text())["sensing"] == ["ideal", "lidar"]
    shipped, _ = load_planner(tmp_path / "ck" / "cadrl.pt")
    for a, b in zip(net.state_dict().values(), shipped.state_dict().values()):
        assert torch.equal(a, b)


def test_unfinished_run_is_a_clear_error(tmp_path):
    proc = _run(tmp_path / "nope", "cadrl", "--dest", tmp_path / "ck")
    assert proc.returncode != 0 and "planner.pt" in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "ck").exists()


def test_command_carries_the_runs_overrides(tmp_path):
    """The sidecar's command lists every key where the run's config.yaml differs from the shipped recipe."""
    import yaml

    from torchrl_daecrit.resources import recipe_path
    from torchrl_daecrit.training.config import load_recipe

    run = tmp_path / "runs" / "sarl_leg1"
    run.mkdir(parents=True)
    save_planner(run / "planner.pt", make_value_net("sarl"), net="sarl")
    cfg = load_recipe(recipe_path("sarl"), ["rl.episodes=5000", "sensing=[ideal, lidar]", "defense.options.rollback=12"])
    (run / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    metrics = {"recipe": "sarl", "episodes": 5024, "updates": 502400, "wall_s_rl": 1.0, "final_eval": {"success": 1.0},
               "validation": []}
    (run / "metrics.json").write_text(json.dumps(metrics))
    proc = _run(run, "sarl_paper5k", "--dest", tmp_path / "ck")
    assert proc.returncode == 0, proc.stderr
    command = json.loads((tmp_path / "ck" / "sarl_paper5k.json").read_text())["command"]
    assert command == ("daecrit train recipes/sarl.yaml 'sensing=[ideal, lidar]' defense.options.rollback=12 "
                       "rl.episodes=5000 --out runs/sarl_leg1 --quiet"), command
    # the listed overrides rebuild the run's config exactly
    import shlex

    args = shlex.split(command)[3:-3]
    assert load_recipe(recipe_path("sarl"), args) == cfg
