"""scripts/bench_train.py's ``--threads``: the package's cases get N torch threads, the yardstick one."""
from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import torch

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "bench_train.py"
spec = importlib.util.spec_from_file_location("bench_train", SCRIPT)
bench_train = importlib.util.module_from_spec(spec)
spec.loader.exec_module(bench_train)


def test_reference_batch_runs_on_one_thread_and_restores_the_count(monkeypatch):
    seen = []
    monkeypatch.setattr(bench_train, "_reference_batch_s",
                        lambda blocks, per_block: seen.append(torch.get_num_threads()) or {"median_s": 1.0})
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        assert bench_train.reference_batch_s(blocks=1, per_block=1) == {"median_s": 1.0}
        assert seen == [1]
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)


def test_reference_batch_times_the_yardstick():
    out = bench_train.reference_batch_s(blocks=2, per_block=2)
    assert len(out["blocks_s"]) == 2 and out["median_s"] > 0


def test_threads_below_one_is_refused_by_name(tmp_path):
    proc = subprocess.run([sys.executable, str(SCRIPT), "--threads", "0", "--json", str(tmp_path / "b.json")],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert "--threads must be >= 1, got 0" in proc.stderr
    assert not (tmp_path / "b.json").exists()


def test_update_only_measures_the_update_against_the_yardstick(tmp_path):
    out = tmp_path / "u.json"
    proc = subprocess.run([sys.executable, str(SCRIPT), "--update-only", "--threads", "2", "--json", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    import json

    res = json.loads(out.read_text())
    assert res["torch_threads"] == 2 and res["current"]["torch_threads"] == 2
    assert res["current"]["cases"] == [] and "paper_scale_rl_30k_episodes_s_estimate" not in res
    ub = res["current"]["update_batch"]
    assert ub["median_s"] > 0 and ub["reference_batches_per_update"] > 0 and len(ub["reference_blocks_s"]) == 5
