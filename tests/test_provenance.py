"""git_commit: the commit stamped into results, checkpoints and sidecars."""
import re
import subprocess
from pathlib import Path

import pytest

from torchrl_daecrit import provenance
from torchrl_daecrit.provenance import git_commit

ROOT = Path(__file__).resolve().parents[1]


def test_commit_of_this_checkout():
    if not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout.strip()
    assert git_commit(short=False) == head
    short = git_commit()
    assert re.fullmatch(r"[0-9a-f]{7,}", short) and head.startswith(short)


def test_none_without_git(monkeypatch):
    def no_git(*a, **k):
        raise FileNotFoundError("git")

    monkeypatch.setattr(provenance.subprocess, "run", no_git)
    assert git_commit() is None
