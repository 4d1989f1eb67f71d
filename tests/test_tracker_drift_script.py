"""scripts/measure_tracker_drift.py: the robust tracker's error against time under an attack."""
import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "measure_tracker_drift.py"


def _error_of(*argv) -> str:
    """The message the script exits with for ``argv`` (run in-process: the argument checks come first)."""
    spec = importlib.util.spec_from_file_location("measure_tracker_drift", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    with pytest.raises(SystemExit) as exc:
        mod.main(list(argv))
    assert exc.value.code not in (0, None)
    return str(exc.value.code)


def test_exact_velocities_do_not_drift_and_noisy_ones_do(tmp_path):
    out = tmp_path / "drift.json"
    proc = subprocess.run([sys.executable, str(SCRIPT), "--presets", "ideal", "radar", "--batch", "6", "--steps", "8",
                           "--json", str(out)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    res = {r["preset"]: r["per_step"] for r in json.loads(out.read_text())["results"]}
    ideal = [row["mean_m"] for row in res["ideal"] if row["mean_m"] is not None]
    radar = [row["mean_m"] for row in res["radar"] if row["mean_m"] is not None]
    assert ideal and max(ideal) < 1e-4  # exact velocities: dead reckoning is exact
    assert radar and min(radar) > 0.01  # noisy velocities: the estimate is off
    assert "ideal" in proc.stdout and "radar" in proc.stdout


def test_bad_sizes_are_a_clear_error():
    assert "--batch 0" in _error_of("--batch", "0")


def _late_error(tmp_path, *extra):
    out = tmp_path / f"drift{len(extra)}.json"
    proc = subprocess.run([sys.executable, str(SCRIPT), "--presets", "lidar", "--attack", "slow_drift", "--batch", "20",
                           "--steps", "16", "--json", str(out), *extra], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    res = json.loads(out.read_text())
    assert res["results"][0]["attack_start"] == 1
    return res["defense_options"], [r["mean_m"] for r in res["results"][0]["per_step"][-5:]]


def test_defense_options_reach_the_tracker(tmp_path):
    plain_opts, plain = _late_error(tmp_path)
    opts, rolled = _late_error(tmp_path, "--defense-option", "rollback=12")
    assert plain_opts == {} and opts == {"rollback": 12}
    # A 5 cm/step drift: the anchors undo what the gate followed.
    assert sum(rolled) < 0.7 * sum(plain), (rolled, plain)


def test_a_bad_defense_option_is_a_clear_error():
    msg = _error_of("--defense-option", "rollback=1")
    assert "rollback" in msg and "got 1" in msg


def test_a_negative_attack_start_is_a_clear_error():
    assert "--attack-start -1" in _error_of("--attack-start", "-1")


def test_attack_start_zero_corrupts_the_first_fix(tmp_path):
    first = {}
    for start in ("0", "1"):
        out = tmp_path / f"start{start}.json"
        proc = subprocess.run([sys.executable, str(SCRIPT), "--presets", "ideal", "--attack", "zero", "--attack-start",
                               start, "--batch", "6", "--steps", "2", "--json", str(out)], capture_output=True, text=True,
                              timeout=300)
        assert proc.returncode == 0, proc.stderr
        first[start] = json.loads(out.read_text())["results"][0]["per_step"][0]["mean_m"]
    assert first["1"] < 1e-4 < 0.5 < first["0"], first  # a clean first fix is exact; a zeroed one is metres off
