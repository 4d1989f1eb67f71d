"""The repository stands alone: code, scripts, recipes and docs cite the paper and docs/ only.

No file may point at material a user of the package does not have: the project's
working notes or design card outside the repository (``../shared``, ``DESIGN.md``,
``notes/*.md``) or issue-tracker numbers. Cite the paper's sections (``Sec. VII-A``,
``Eq. 5``) or the repository's own pages (``docs/design.md §9``).
"""
from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: What is walked: the package, the scripts, the recipes, the docs, the README, the tests (but this file).
WALKED = ("torchrl_daecrit", "scripts", "recipes", "docs", "tests", "README.md", "pyproject.toml")
SUFFIXES = {".py", ".md", ".yaml", ".yml", ".toml", ".txt", ".json", ".cfg"}
#: Citations of material outside the repository.
FORBIDDEN = re.compile(
    r"\.\./shared|\bshared/(?:notes|data|paper|DESIGN)|\bDESIGN(?:\.md)?\b|\bnotes/[\w-]+(?:\.md)?"
    r"|\b(?:literature|crowdnav-anchor|training-calibration|torchrl)\.md\b|\bcrowdnav-anchor\b|\b[Ii]ssues? #?\d+"
)


def walked_files() -> list[Path]:
    out = []
    for name in WALKED:
        p = ROOT / name
        if p.is_file():
            out.append(p)
        elif p.is_dir():
            out += [f for f in sorted(p.rglob("*")) if f.is_file() and f.suffix in SUFFIXES and "__pycache__" not in f.parts]
    return [f for f in out if f != Path(__file__).resolve()]


def citations(text: str) -> list[tuple[int, str]]:
    return [(i, m.group(0)) for i, line in enumerate(text.splitlines(), 1) for m in FORBIDDEN.finditer(line)]


@pytest.mark.parametrize("text, found", [
    ("see DESIGN.md Sec. 5", ["DESIGN.md"]),
    ("(DESIGN Sec. 6)", ["DESIGN"]),
    ("notes/literature.md §1", ["notes/literature.md"]),
    ("read ../shared/data/x.json", ["../shared"]),
    ("the finding of literature.md §5.4", ["literature.md"]),
    ("CrowdNav's counts (crowdnav-anchor 1.6)", ["crowdnav-anchor"]),
    ("Acceptance (issue 9)", ["issue 9"]),
    ("fixed in Issue #12", ["Issue #12"]),
    ("Sec. VII-A; docs/design.md §9; docs/crowdnav-equivalence.md", []),
    ("the shared simulator; a design note; tissue 3", []),
])
def test_the_pattern_finds_citations_and_nothing_else(text, found):
    assert [c for _, c in citations(text)] == found


def test_walk_covers_the_package_docs_and_recipes():
    files = {f.relative_to(ROOT).as_posix() for f in walked_files()}
    assert {"README.md", "docs/design.md", "docs/crowdnav-equivalence.md", "torchrl_daecrit/envs/crowd.py",
            "recipes/crit_lstm_fast.yaml", "tests/test_env.py", "tests/data/README.md"} <= files
    assert "tests/test_standalone.py" not in files  # its own examples above


def test_no_citation_of_material_outside_the_repository():
    bad = [f"{f.relative_to(ROOT)}:{line}: {what!r}" for f in walked_files()
           for line, what in citations(f.read_text(encoding="utf-8", errors="replace"))]
    assert not bad, "cite the paper's sections or docs/ instead:\n" + "\n".join(bad)
