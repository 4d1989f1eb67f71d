"""The paper's Tables I-IV: its numbers, and builders that put ours beside them [Sec. VII-B..E].

A builder takes the rows of one experiment in the paper's order, each a
``(spec, summary)`` pair: ``spec["labels"]`` names the row (attack shown or not,
method, strategy, DAE history) and ``summary`` is :func:`summarize` of that
row's per-set results. It returns a :class:`Table` (Markdown, CSV, dict) whose
rows and metric columns follow the paper's layout, each of our numbers followed
by the paper's. Everything here is a pure function of its inputs.

SDs: for the rates, the correction error and the attack strength, the SD (ddof
1) over test sets, as the paper. For NavTime the paper's SD (about 1.5 s) can
only be the spread over successful episodes (over sets it would be about 0.1
s), so ``NavTime SD`` is over successful episodes; DecTime SD is over sets.
"""
from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass, field

import numpy as np

from .config import dae_history_label
from .protocol import aggregate_sets
from .stats import ttest

__all__ = [
    "PAPER_TABLE1",
    "PAPER_TABLE2",
    "PAPER_TABLE3",
    "PAPER_TABLE4",
    "Column",
    "Table",
    "summarize",
    "build_table1",
    "build_table2",
    "build_table3",
    "build_table4",
    "build_teams",
    "build_sensing",
    "BUILDERS",
]

# --------------------------------------------------------------------------- paper numbers
#: Table I: (attack "N"/"Y", method) -> metric -> (mean, SD).
PAPER_TABLE1 = {
    ("N", "Crit-LSTM"): {"success": (0.981, 0.012), "collision": (0.005, 0.006), "timeout": (0.014, 0.008),
                         "nav_time": (11.412, 1.536), "dec_time": (0.076, 0.016)},
    ("N", "DAE-Crit-LSTM"): {"success": (0.980, 0.013), "collision": (0.004, 0.003), "timeout": (0.016, 0.010),
                             "nav_time": (11.249, 1.497), "dec_time": (0.079, 0.016)},
    ("Y", "Crit-LSTM"): {"success": (0.775, 0.031), "collision": (0.218, 0.030), "timeout": (0.007, 0.005),
                         "nav_time": (11.290, 1.513), "dec_time": (0.076, 0.016)},
    ("Y", "DAE-Crit-LSTM"): {"success": (0.981, 0.012), "collision": (0.004, 0.005), "timeout": (0.015, 0.009),
                             "nav_time": (11.252, 1.512), "dec_time": (0.078, 0.016)},
}
#: Table II: attack -> {"Crit-LSTM": (mean, SD), "DAE-Crit-LSTM": (mean, SD), "p": t-test p, "strength": m}.
PAPER_TABLE2 = {
    "biased": {"Crit-LSTM": (0.789, 0.035), "DAE-Crit-LSTM": (0.967, 0.025), "p": 1.530e-15, "strength": 1.457},
    "percentage": {"Crit-LSTM": (0.922, 0.030), "DAE-Crit-LSTM": (0.966, 0.025), "p": 1.760e-04, "strength": 2.832},
    "zero": {"Crit-LSTM": (0.787, 0.043), "DAE-Crit-LSTM": (0.968, 0.029), "p": 9.003e-14, "strength": 2.263},
    "delay": {"Crit-LSTM": (0.873, 0.073), "DAE-Crit-LSTM": (0.965, 0.029), "p": 1.050e-04, "strength": 0.162},
    "rotation": {"Crit-LSTM": (0.189, 0.243), "DAE-Crit-LSTM": (0.965, 0.027), "p": 5.218e-09, "strength": 3.629},
    "physical_removal": {"Crit-LSTM": (0.702, 0.098), "DAE-Crit-LSTM": (0.841, 0.094), "p": 4.730e-04,
                         "strength": 0.520},
}
#: Table III: defense -> (success, collision, timeout, correction error).
PAPER_TABLE3 = {
    "kalman": (0.879, 0.108, 0.013, 0.417),
    "ssr": (0.882, 0.022, 0.096, 0.413),
    "pid_piper": (0.807, 0.180, 0.012, 0.141),
    "delorean": (0.849, 0.136, 0.015, 0.533),
    "dae": (0.971, 0.015, 0.015, 0.057),
}
#: Table IV: (attack "N"/"Y", method) -> (success, collision, timeout).
PAPER_TABLE4 = {
    ("N", "CADRL"): (0.975, 0.021, 0.004), ("N", "DAE-CADRL"): (0.960, 0.035, 0.005),
    ("Y", "CADRL"): (0.748, 0.252, 0.000), ("Y", "DAE-CADRL"): (0.962, 0.031, 0.007),
    ("N", "SARL"): (0.976, 0.020, 0.003), ("N", "DAE-SARL"): (0.910, 0.089, 0.002),
    ("Y", "SARL"): (0.700, 0.298, 0.003), ("Y", "DAE-SARL"): (0.906, 0.093, 0.002),
    ("N", "LSTM-RL"): (0.565, 0.002, 0.433), ("N", "DAE-LSTM-RL"): (0.551, 0.017, 0.432),
    ("Y", "LSTM-RL"): (0.477, 0.142, 0.380), ("Y", "DAE-LSTM-RL"): (0.546, 0.020, 0.434),
}

ATTACK_NAMES = {"biased": "Biased", "percentage": "Percentage", "zero": "Zero Replacement", "delay": "Delay",
                "rotation": "Rotation", "physical_removal": "Physical Removal"}
DEFENSE_NAMES = {"kalman": "Kalman Filter", "ssr": "SSR", "pid_piper": "PID-Piper", "delorean": "Delorean",
                 "dae": "DAE"}


# --------------------------------------------------------------------------- table object
@dataclass(frozen=True)
class Column:
    """A table column: its header and the Markdown format of its numbers."""

    name: str
    fmt: str = ".3f"


@dataclass
class Table:
    """One reproduced table: headers, rows (str / number / None), notes."""

    key: str
    title: str
    columns: list[Column]
    rows: list[list]
    notes: list[str] = field(default_factory=list)

    @property
    def header(self) -> list[str]:
        return [c.name for c in self.columns]

    @staticmethod
    def _cell(value, fmt: str) -> str:
        if value is None or (isinstance(value, float) and not math.isfinite(value)):
            return "n/a"
        if isinstance(value, str):
            return value
        return format(value, fmt)

    def to_markdown(self) -> str:
        """GitHub Markdown: title, table, notes."""
        lines = [f"### {self.title}", "", "| " + " | ".join(self.header) + " |",
                 "|" + "|".join("---" for _ in self.columns) + "|"]
        for row in self.rows:
            lines.append("| " + " | ".join(self._cell(v, c.fmt) for v, c in zip(row, self.columns)) + " |")
        if self.notes:
            lines.append("")
            lines.extend(f"- {n}" for n in self.notes)
        return "\n".join(lines) + "\n"

    def to_csv(self) -> str:
        """CSV with full-precision numbers (empty for n/a)."""
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(self.header)
        for row in self.rows:
            w.writerow(["" if v is None else v for v in row])
        return buf.getvalue()

    def to_dict(self) -> dict:
        return {"key": self.key, "title": self.title, "columns": self.header, "rows": self.rows, "notes": self.notes}


# --------------------------------------------------------------------------- summaries
def summarize(results: list[dict]) -> dict:
    """Summary of one row from its per-set cell results (any order; sorted by set).

    Returns :func:`~torchrl_daecrit.evaluation.protocol.aggregate_sets` plus
    ``nav_time_episode_sd`` (SD over successful robot episodes, pooled over
    sets), ``sets``, ``cases`` (per set) and ``episodes``.
    """
    ordered = sorted(results, key=lambda r: r["cell"]["set"])
    agg = aggregate_sets(ordered)
    nav = [t for r in ordered for t in r.get("nav_times", [])]
    agg["nav_time_episode_sd"] = float(np.std(nav, ddof=1)) if len(nav) > 1 else None
    agg["sets"] = len(ordered)
    agg["cases"] = ordered[0]["cell"]["cases"] if ordered else 0
    agg["episodes"] = sum(r.get("episodes", 0) for r in ordered)
    return agg


def _m(summary: dict, metric: str, what: str = "mean"):
    return summary[metric][what]


def _history(spec: dict) -> str:
    h = spec["labels"].get("dae_history")
    return dae_history_label(h) if h else "-"


# --------------------------------------------------------------------------- builders
def build_table1(rows: list[tuple[dict, dict]], title: str | None = None, notes: list[str] | None = None) -> Table:
    """Table I: Attack (N/Y), Method, then Success/Collision/Timeout/NavTime/DecTime mean and SD, ours | paper."""
    metrics = (("success", "Success"), ("collision", "Collision"), ("timeout", "Timeout"),
               ("nav_time", "NavTime (s)"), ("dec_time", "DecTime (s)"))
    cols = [Column("Attack"), Column("Method"), Column("DAE history")]
    for _, label in metrics:
        f = ".4f" if label.startswith("DecTime") else ".3f"
        cols += [Column(f"{label} mean", f), Column(f"{label} SD", f),
                 Column(f"{label} mean (paper)", ".3f"), Column(f"{label} SD (paper)", ".3f")]
    out = []
    for spec, s in rows:
        lab = spec["labels"]
        paper = PAPER_TABLE1.get((lab["attack"], lab["method"]), {})
        row = [lab["attack"], lab["method"], _history(spec)]
        for m, _ in metrics:
            sd = s["nav_time_episode_sd"] if m == "nav_time" else _m(s, m, "sd")
            pm, psd = paper.get(m, (None, None))
            row += [_m(s, m), sd, pm, psd]
        out.append(row)
    return Table("table1", title or "Table I: Crit-LSTM vs DAE-Crit-LSTM, attack-free (N) and attacked (Y)", cols, out,
                 list(notes or []))


def build_table2(rows: list[tuple[dict, dict]], title: str | None = None, notes: list[str] | None = None) -> Table:
    """Table II: Attack type, Method, success Mean/SD, t-test p (Student, Welch) and attack strength, ours | paper.

    The t-test compares the per-set success rates of the two methods of the same
    attack (the first two rows found for it) and is shown on both rows.
    """
    cols = [Column("Attack Type"), Column("Method"), Column("DAE history"), Column("Mean"), Column("SD"),
            Column("Mean (paper)"), Column("SD (paper)"), Column("t-Test p (Student)", ".3e"),
            Column("t-Test p (Welch)", ".3e"), Column("t-Test p (paper)", ".3e"), Column("Strength"),
            Column("Strength (paper)")]
    by_attack: dict[str, list] = {}
    for spec, s in rows:
        by_attack.setdefault(spec["labels"]["attack"], []).append(s["success"]["per_set"])
    out = []
    for spec, s in rows:
        lab = spec["labels"]
        paper = PAPER_TABLE2.get(lab["attack"], {})
        pm, psd = paper.get(lab["method"], (None, None))
        groups = by_attack[lab["attack"]]
        t = ttest(groups[0], groups[1]) if len(groups) >= 2 else None
        out.append([ATTACK_NAMES.get(lab["attack"], lab["attack"]), lab["method"], _history(spec),
                    _m(s, "success"), _m(s, "success", "sd"), pm, psd,
                    t["student"]["p"] if t else None, t["welch"]["p"] if t else None, paper.get("p"),
                    _m(s, "attack_strength"), paper.get("strength")])
    return Table("table2", title or "Table II: success rates and significance under six attacks", cols, out,
                 list(notes or []))


def build_table3(rows: list[tuple[dict, dict]], title: str | None = None, notes: list[str] | None = None) -> Table:
    """Table III: Strategy, Success, Collision, Timeout, Correction Error (ours, SD over sets, paper)."""
    cols = [Column("Strategy"), Column("Planner"), Column("DAE history")]
    for label in ("Success", "Collision", "Timeout", "Correction Error"):
        cols += [Column(label), Column(f"{label} SD"), Column(f"{label} (paper)")]
    cols.append(Column("Correction Error (all entries)"))
    out = []
    for spec, s in rows:
        lab = spec["labels"]
        paper = PAPER_TABLE3.get(lab["defense"], (None,) * 4)
        row = [DEFENSE_NAMES.get(lab["defense"], lab["defense"]), lab["method"], _history(spec)]
        for i, m in enumerate(("success", "collision", "timeout", "correction_error")):
            row += [_m(s, m), _m(s, m, "sd"), paper[i]]
        row.append(_m(s, "correction_error_all"))
        out.append(row)
    return Table("table3", title or "Table III: recovery strategies under the biased attack (one obstacle, steps 10-20)",
                 cols, out, list(notes or []))


def build_table4(rows: list[tuple[dict, dict]], title: str | None = None, notes: list[str] | None = None) -> Table:
    """Table IV: Attack (N/Y), Method, Success/Collision/Timeout (ours, SD over sets, paper)."""
    cols = [Column("Attack"), Column("Method"), Column("DAE history")]
    for label in ("Success", "Collision", "Timeout"):
        cols += [Column(label), Column(f"{label} SD"), Column(f"{label} (paper)")]
    out = []
    for spec, s in rows:
        lab = spec["labels"]
        paper = PAPER_TABLE4.get((lab["attack"], lab["method"]), (None,) * 3)
        row = [lab["attack"], lab["method"], _history(spec)]
        for i, m in enumerate(("success", "collision", "timeout")):
            row += [_m(s, m), _m(s, m, "sd"), paper[i]]
        out.append(row)
    return Table("table4", title or "Table IV: the DAE with other DRL planners (Table I protocol)", cols, out,
                 list(notes or []))


def build_teams(rows: list[tuple[dict, dict]], title: str | None = None, notes: list[str] | None = None) -> Table:
    """Teams (Algorithm 2, docs/teams.md): Robots, Attack (N/Y), Defense, Method, team success, per-robot rates.

    ``Success`` etc. are over all robot episodes; ``Per-robot success`` lists robot 0..K-1's own
    rates (means over sets). No paper numbers: the paper reports no team table.
    """
    cols = [Column("Robots", "d"), Column("Attack"), Column("Defense"), Column("Method"), Column("DAE history"),
            Column("Team success"), Column("Team success SD"), Column("Success"), Column("Success SD"),
            Column("Collision"), Column("Timeout"), Column("Per-robot success")]
    out = []
    for spec, s in rows:
        lab = spec["labels"]
        per_robot = s.get("per_robot", {}).get("success", {}).get("mean") or [_m(s, "success")]
        out.append([lab["robots"], lab["attack"], lab["defense"], lab["method"], _history(spec),
                    _m(s, "team_success"), _m(s, "team_success", "sd"), _m(s, "success"), _m(s, "success", "sd"),
                    _m(s, "collision"), _m(s, "timeout"), " / ".join(f"{v:.3f}" for v in per_robot)])
    return Table("teams", title or "Teams: K learned robots, team and per-robot success (Algorithm 2)", cols, out,
                 list(notes or []))


def build_sensing(rows: list[tuple[dict, dict]], title: str | None = None, notes: list[str] | None = None) -> Table:
    """Sensing presets (docs/sensing.md): Sensing, its position noise SD, Attack (N/Y), Method, Defense, rates.

    No paper numbers: the paper evaluates exact observations only (``ideal``).
    """
    from ..sensing.presets import sensing_params

    cols = [Column("Sensing"), Column("sigma_pos (m)", ".2f"), Column("Attack"), Column("Method"), Column("Defense"),
            Column("DAE history"), Column("Success"), Column("Success SD"), Column("Collision"), Column("Timeout"),
            Column("CorrErr (all entries)")]
    out = []
    for spec, s in rows:
        lab = spec["labels"]
        out.append([lab["sensing"], float(sensing_params(lab["sensing"]).get("sigma_pos", 0.0)), lab["attack"],
                    lab["method"], lab["defense"], _history(spec), _m(s, "success"), _m(s, "success", "sd"),
                    _m(s, "collision"), _m(s, "timeout"), _m(s, "correction_error_all")])
    return Table("sensing", title or "Sensing presets: Table I's protocol with honest sensing noise", cols, out,
                 list(notes or []))


BUILDERS = {"table1": build_table1, "table2": build_table2, "table3": build_table3, "table4": build_table4,
            "teams": build_teams, "sensing": build_sensing}
