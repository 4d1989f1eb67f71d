"""Determinism: same seed -> identical evaluation JSON across two processes.

Only the wall-clock fields (``evaluation.protocol.TIMING_FIELDS``: ``dec_time``,
``wall_time_s``) may differ; docs/reliability.md lists what is nondeterministic.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import torch

from torchrl_daecrit.evaluation.protocol import TIMING_FIELDS
from torchrl_daecrit.models.registry import make_value_net
from torchrl_daecrit.models.checkpoints import save_planner


def _strip(result: dict) -> dict:
    return {k: v for k, v in result.items() if k not in TIMING_FIELDS}


def _evaluate(args: list[str], out: Path, hash_seed: str, threads: str) -> dict:
    env = dict(os.environ, PYTHONHASHSEED=hash_seed, OMP_NUM_THREADS=threads, MKL_NUM_THREADS=threads)
    proc = subprocess.run([sys.executable, "-m", "torchrl_daecrit.cli", "evaluate", *args, "--json", str(out), "--quiet"],
                          env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(out.read_text())


def test_same_seed_gives_identical_json_in_two_processes(tmp_path):
    ckpt = tmp_path / "planner.pt"
    with torch.random.fork_rng():
        torch.manual_seed(3)
        save_planner(ckpt, make_value_net("crit_lstm"), net="crit_lstm")
    args = ["--planner", "crit_lstm", "--checkpoint", str(ckpt), "--defense", "dae", "--dae-history", "recursive",
            "--attack", "biased", "--attack-scale", "2", "--attack-probability", "0.5", "--attack-targets", "2",
            "--obstacles", "1-6", "--sets", "2", "--cases", "5", "--seed", "11", "--per-case"]
    # different hash seeds and thread settings: neither may change a metric
    a = _evaluate(args, tmp_path / "a.json", "1", "1")
    b = _evaluate(args, tmp_path / "b.json", "2", "2")
    assert set(TIMING_FIELDS) <= set(a)
    assert _strip(a) == _strip(b)
    assert a["attack_strength"]["mean"] > 0 and a["correction_error"]["mean"] is not None
    assert len(a["outcomes"]) == 10
    c = _evaluate([*args[:-2], "12", "--per-case"], tmp_path / "c.json", "1", "1")  # another seed: other cases
    assert _strip(c)["outcomes"] != _strip(a)["outcomes"] or _strip(c)["attack_strength"] != a["attack_strength"]
