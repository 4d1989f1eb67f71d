"""``daecrit sweep SPEC.yaml``: a user-defined evaluation grid, run as cells (docs/distributed.md).

A spec lists the axes of a grid; every combination (planner x defense x attack
x obstacle range x test seed, in that order) is one row, run on ``sets`` test
sets of ``cases`` cases (Sec. VII-B protocol), one cell per set, through
:func:`~.executors.run_cells` (any executor; per-cell files under
``OUT/cells/``, re-runs skip finished cells). Rows are summarised exactly as
``daecrit reproduce`` does (:func:`~.tables.summarize`: mean, SD (ddof 1) and
per-set values), written to ``OUT/sweep.{json,md,csv}``.

The spec (YAML; every key checked, errors name the key and the value)::

    name: defenses_vs_biased        # optional, labels the outputs
    checkpoint_dir: checkpoints     # optional: P.pt / dae_P.pt per planner P (default: shipped weights)
    planners: [crit_lstm, {name: sarl, checkpoint: runs/sarl/planner.pt, label: SARL-mine}]
    defenses: [none, {name: dae, history: oracle}, {name: kalman, options: {Q: 0.05}}]  # default [none]
    attacks: [none, {name: biased, scale: 2.0, targets: all, start: 1},  # default [none]
              {name: physical_removal, options: {copy_velocity: true}}]
    obstacles: [1-10]               # LO-HI ranges, default [1-10]
    seeds: [0, 1]                   # test-set seeds, default [0]
    sets: 2                         # test sets per row, default 1
    cases: 50                       # cases per set, default 200
    scenario: circle_crossing       # optional, fixed for every row (also robots,
                                    # robot_visible, case_mode, max_steps)
    sensing: lidar                  # optional (docs/sensing.md): a preset or mapping for every
                                    # row, or a list of them: an axis (innermost), labelled
                                    # in a Sensing column; default ideal
    lookahead: [received, simulator]  # optional (docs/planner.md "Lookahead modes"): the learned
                                    # planners' lookahead mode of every row, or a list of them (an
                                    # axis, innermost, in a Lookahead column); all but received are
                                    # PRIVILEGED (read ground truth); default received
"""
from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import yaml

from .. import __version__
from .config import EvalConfig, parse_obstacle_range, privileged_reads
from ..checkpoint_io import atomic_write_json
from ..errors import ConfigError
from ..provenance import git_commit
from .executors import CellsFailed, pending_cells, run_cells
from .planners import weights_record
from .tables import Column, Table, summarize

__all__ = ["SPEC_KEYS", "load_spec", "validate_spec", "sweep_rows", "run_sweep", "write_failure_report"]

#: Top-level keys of a spec and what each holds.
SPEC_KEYS = {
    "name": "a label for the outputs",
    "checkpoint_dir": "folder of P.pt / dae_P.pt planner weights",
    "planners": "list of planner names or {name, checkpoint, label}",
    "defenses": "list of defense names or {name, checkpoint, history, options, label}",
    "attacks": "list of attack names or {name, scale, targets, start, end, probability, options, label}",
    "obstacles": "list of LO-HI obstacle ranges",
    "seeds": "list of test-set seeds",
    "sets": "test sets per row",
    "cases": "cases per set",
    "scenario": "fixed scenario", "robots": "fixed robots per scene", "robot_visible": "fixed robot visibility",
    "case_mode": "fixed case mode", "max_steps": "fixed episode step limit",
    "sensing": "sensing preset or mapping of every row, or a list of them (an axis)",
    "lookahead": "lookahead mode of every row, or a list of them (an axis; all but received are PRIVILEGED)",
}
_FIXED = ("scenario", "robots", "robot_visible", "case_mode", "max_steps")
#: Entry keys of each axis -> the EvalConfig field they set (``name`` sets the axis' own field).
_ENTRY_KEYS = {
    "planners": {"name": "planner", "checkpoint": "checkpoint", "label": None},
    "defenses": {"name": "defense", "checkpoint": "defense_checkpoint", "history": "dae_history",
                 "options": "defense_options", "label": None},
    "attacks": {"name": "attack", "scale": "attack_scale", "targets": "attack_targets", "start": "attack_start",
                "end": "attack_end", "probability": "attack_probability", "options": "attack_options", "label": None},
}
#: Metrics of the sweep table (mean and SD of each).
TABLE_METRICS = (("success", "Success"), ("collision", "Collision"), ("timeout", "Timeout"),
                 ("nav_time", "NavTime (s)"), ("dec_time", "DecTime (s)"), ("correction_error", "CorrErr"),
                 ("attack_strength", "Strength"))


def _err(where: str, msg: str) -> ConfigError:
    return ConfigError(f"sweep spec {where}: {msg}")


def _int(where: str, value: Any, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise _err(where, f"{value!r} must be an integer >= {low}")
    return value


def _entries(spec: dict, axis: str, default: list) -> list[dict]:
    raw = spec.get(axis, default)
    if isinstance(raw, (str, dict)):
        raw = [raw]
    if not isinstance(raw, list) or not raw:
        raise _err(axis, f"{raw!r} must be a non-empty list")
    allowed = _ENTRY_KEYS[axis]
    out = []
    for i, item in enumerate(raw):
        where = f"{axis}[{i}]"
        entry = {"name": item} if isinstance(item, str) else item
        if not isinstance(entry, dict):
            raise _err(where, f"{item!r} must be a name or a mapping with keys {', '.join(allowed)}")
        bad = [k for k in entry if k not in allowed]
        if bad:
            raise _err(where, f"unknown key {bad[0]!r}; valid: {', '.join(allowed)}")
        if not isinstance(entry.get("name"), str):
            raise _err(where, f"needs a 'name' string, got {entry.get('name')!r}")
        if "label" in entry and not isinstance(entry["label"], str):
            raise _err(f"{where}.label", f"{entry['label']!r} must be a string")
        kw = {allowed[k]: v for k, v in entry.items() if allowed[k] is not None}
        try:
            EvalConfig(**kw)  # the entry's values, checked alone so the error can name the entry
        except (ValueError, TypeError) as err:
            raise _err(where, str(err)) from None
        out.append(dict(entry))
    return out


def validate_spec(spec: Any) -> dict:
    """Check a spec (a mapping) and return it normalised: every axis a list of mappings, defaults filled.

    Raises ConfigError naming the bad key or value (``sweep spec attacks[1]: ...``).
    """
    if not isinstance(spec, dict):
        raise ConfigError(f"sweep spec must be a mapping of keys ({', '.join(SPEC_KEYS)}), got {type(spec).__name__}")
    for k in spec:
        if k not in SPEC_KEYS:
            raise _err(repr(k), f"unknown key; valid: {', '.join(SPEC_KEYS)}")
    if "planners" not in spec:
        raise _err("'planners'", "is required (a list of planner names, e.g. [crit_lstm])")
    out: dict = {"name": spec.get("name", "sweep")}
    if not isinstance(out["name"], str) or not out["name"]:
        raise _err("name", f"{out['name']!r} must be a non-empty string")
    cdir = spec.get("checkpoint_dir")
    if cdir is not None and not isinstance(cdir, str):
        raise _err("checkpoint_dir", f"{cdir!r} must be a folder path")
    out["checkpoint_dir"] = cdir
    out["planners"] = _entries(spec, "planners", [])
    out["defenses"] = _entries(spec, "defenses", ["none"])
    out["attacks"] = _entries(spec, "attacks", ["none"])
    obstacles = spec.get("obstacles", ["1-10"])
    if isinstance(obstacles, (str, int)):
        obstacles = [obstacles]
    if not isinstance(obstacles, list) or not obstacles:
        raise _err("obstacles", f"{obstacles!r} must be a non-empty list of LO-HI ranges")
    ranges = []
    for i, o in enumerate(obstacles):
        try:
            ranges.append(list(parse_obstacle_range(o if isinstance(o, (list, tuple)) else str(o))))
        except ValueError as err:
            raise _err(f"obstacles[{i}]", str(err)) from None
    out["obstacles"] = ranges
    seeds = spec.get("seeds", [0])
    seeds = [seeds] if isinstance(seeds, int) and not isinstance(seeds, bool) else seeds
    if not isinstance(seeds, list) or not seeds:
        raise _err("seeds", f"{seeds!r} must be a non-empty list of integers >= 0")
    out["seeds"] = [_int(f"seeds[{i}]", s, 0) for i, s in enumerate(seeds)]
    if len(set(out["seeds"])) != len(out["seeds"]):
        raise _err("seeds", f"{out['seeds']!r} lists a seed twice")
    out["sets"] = _int("sets", spec.get("sets", 1), 1)
    out["cases"] = _int("cases", spec.get("cases", 200), 1)
    fixed = {k: spec[k] for k in _FIXED if k in spec}
    for k, v in fixed.items():
        try:
            EvalConfig(**{k: v})
        except (ValueError, TypeError) as err:
            raise _err(k, str(err)) from None
    out.update(fixed)
    if "sensing" in spec:
        raw = spec["sensing"]
        items = raw if isinstance(raw, list) else [raw]
        if not items:
            raise _err("sensing", "[] must list at least one preset")
        checked = []
        for i, item in enumerate(items):
            where = f"sensing[{i}]" if isinstance(raw, list) else "sensing"
            if isinstance(item, (list, tuple)):
                raise _err(where, f"{item!r} must be a preset name or a mapping")
            try:
                checked.append(EvalConfig(sensing=item).sensing)
            except (ValueError, TypeError) as err:
                raise _err(where, str(err)) from None
        out["sensing"] = checked if isinstance(raw, list) else checked[0]
    if "lookahead" in spec:
        from ..planning.lookahead import check_lookahead

        raw = spec["lookahead"]
        items = raw if isinstance(raw, list) else [raw]
        if not items:
            raise _err("lookahead", "[] must list at least one mode")
        for i, item in enumerate(items):
            try:
                check_lookahead(item)
            except ConfigError as err:
                raise _err(f"lookahead[{i}]" if isinstance(raw, list) else "lookahead", str(err)) from None
        out["lookahead"] = list(items) if isinstance(raw, list) else items[0]
    return out


def load_spec(path: str | Path) -> dict:
    """Read and validate a spec file (:func:`validate_spec`)."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"sweep spec not found: {str(path)!r}")
    try:
        raw = yaml.safe_load(path.read_text())
    except yaml.YAMLError as err:
        raise ConfigError(f"sweep spec {str(path)!r} is not valid YAML: {err}") from None
    return validate_spec(raw)


def _label(entry: dict, axis: str) -> str:
    if "label" in entry:
        return entry["label"]
    options = [f"{k}={v}" for k, v in entry.get("options", {}).items()]
    if axis == "attacks" and entry["name"] != "none":
        params = [f"{k}={entry[k]}" for k in ("scale", "targets", "start", "end", "probability") if k in entry]
        params += options
        return f"{entry['name']}({', '.join(params)})" if params else entry["name"]
    if axis == "defenses":
        params = ([entry["history"]] if entry["name"] == "dae" and "history" in entry else []) + options
        return f"{entry['name']}({', '.join(params)})" if params else entry["name"]
    return entry["name"]


def _sensing_label(s) -> str:
    return s if isinstance(s, str) else "custom(" + ", ".join(f"{k}={v}" for k, v in s.items()) + ")"


def _row_config(spec: dict, planner: dict, defense: dict, attack: dict, obstacles: list, seed: int,
                sensing="ideal", lookahead="received") -> dict:
    cfg: dict = {"sets": spec["sets"], "cases": spec["cases"], "seed": seed, "obstacles": tuple(obstacles),
                 **{k: spec[k] for k in _FIXED if k in spec}}
    if sensing != "ideal":
        cfg["sensing"] = sensing
    if lookahead != "received":
        cfg["lookahead"] = lookahead
    for axis, entry in (("planners", planner), ("defenses", defense), ("attacks", attack)):
        cfg.update({_ENTRY_KEYS[axis][k]: v for k, v in entry.items() if _ENTRY_KEYS[axis][k] is not None})
    if "checkpoint" not in cfg and spec["checkpoint_dir"] and cfg["planner"] != "orca":
        stem = f"dae_{cfg['planner']}" if cfg.get("defense") == "dae" else cfg["planner"]
        cfg["checkpoint"] = str(Path(spec["checkpoint_dir"]) / f"{stem}.pt")
    return cfg


def sweep_rows(spec: dict) -> list[dict]:
    """The grid's rows, ``{"id", "labels", "config"}`` as :func:`.reproduce.experiment_rows` gives them."""
    rows, seen = [], set()
    sensing = spec.get("sensing", "ideal")
    labelled = "sensing" in spec
    lookaheads = spec.get("lookahead", "received")
    lookaheads = lookaheads if isinstance(lookaheads, list) else [lookaheads]
    for p in spec["planners"]:
        for d in spec["defenses"]:
            for a in spec["attacks"]:
                for o in spec["obstacles"]:
                    for s in spec["seeds"]:
                        for sn, la in ((x, y) for x in (sensing if isinstance(sensing, list) else [sensing])
                                       for y in lookaheads):
                            labels = {"planner": _label(p, "planners"), "defense": _label(d, "defenses"),
                                      "attack": _label(a, "attacks"), "obstacles": f"{o[0]}-{o[1]}", "seed": s}
                            if labelled:
                                labels["sensing"] = _sensing_label(sn)
                            if "lookahead" in spec:
                                labels["lookahead"] = la
                            rid = "|".join(str(v) for v in labels.values())
                            if rid in seen:
                                raise ConfigError(f"sweep spec: row {rid!r} appears twice (an axis lists the same "
                                                 "entry twice; give one a different 'label')")
                            seen.add(rid)
                            rows.append({"id": rid, "labels": labels,
                                         "config": _row_config(spec, p, d, a, o, s, sn, la)})
    return rows


def _table(name: str, rows: list[dict], summaries: list[dict], notes: list[str]) -> Table:
    cols = [Column("Planner"), Column("Defense"), Column("Attack"), Column("Obstacles"), Column("Seed")]
    sensed = any("sensing" in r["labels"] for r in rows)
    if sensed:
        cols.append(Column("Sensing"))
    looked = any("lookahead" in r["labels"] for r in rows)
    if looked:
        cols.append(Column("Lookahead"))
    for _, label in TABLE_METRICS:
        cols += [Column(f"{label} mean"), Column(f"{label} SD")]
    body = []
    for r, s in zip(rows, summaries):
        lab = r["labels"]
        line = [lab["planner"], lab["defense"], lab["attack"], lab["obstacles"], str(lab["seed"])]
        if sensed:
            line.append(lab.get("sensing", "ideal"))
        if looked:
            line.append(lab["lookahead"])
        for m, _ in TABLE_METRICS:
            line += [s[m]["mean"], s[m]["sd"]]
        body.append(line)
    return Table(key="sweep", title=f"Sweep {name}", columns=cols, rows=body, notes=notes)


def write_failure_report(path: str | Path, err: CellsFailed | None) -> None:
    """Write ``err``'s failed cells to ``path`` (JSON), or remove a stale report when ``err`` is ``None``."""
    path = Path(path)
    if err is None:
        path.unlink(missing_ok=True)
    else:
        atomic_write_json(path, err.to_dict())


def run_sweep(spec: dict | str | Path, out: str | Path, executor: str = "local", workers: int | None = None,
              progress: bool = False, command: str = "", **options) -> dict:
    """Run a sweep; writes ``OUT/sweep.{json,md,csv}`` and ``OUT/cells/``; returns paths, table, stats.

    Args:
        spec: a spec mapping or the path of a spec file.
        out: output folder.
        executor, workers, **options: as for :func:`~.executors.run_cells`
            (``ray_address``, ``max_retries``, ``cell_fn`` with ``executor="ray"``).
        progress: progress bar.
        command: the command line, recorded in the outputs.

    Raises:
        CellsFailed: after every other cell is done; ``OUT/failed_cells.json`` names the failed ones.
    """
    from .protocol import preflight
    from .reproduce import check_files, experiment_cells, file_notes

    spec = load_spec(spec) if isinstance(spec, (str, Path)) else validate_spec(spec)
    out = Path(out)
    rows = sweep_rows(spec)
    check_files("the sweep", rows)
    for r in rows:  # every configuration error before any episode runs
        try:
            preflight(EvalConfig(**{**r["config"], "sets": 1, "cases": 1}))
        except ValueError as err:
            raise ConfigError(f"sweep row {r['id']!r}: {err}") from None
    cells, owner = experiment_cells(rows)
    cells_dir = out / "cells"
    todo = len(pending_cells(cells, cells_dir))
    t0 = time.perf_counter()
    try:
        results = run_cells(cells, executor=executor, cells_dir=cells_dir, progress=progress, desc=spec["name"],
                            workers=workers, **options)
    except CellsFailed as err:
        write_failure_report(out / "failed_cells.json", err)
        raise
    write_failure_report(out / "failed_cells.json", None)
    stats = {"cells": len(cells), "cells_run": todo, "cells_reused": len(cells) - todo,
             "wall_time_s": time.perf_counter() - t0, "episodes": sum(r["episodes"] for r in results),
             "cell_wall_time_s": sum(r["wall_time_s"] for r in results)}
    summaries = [summarize([res for res, o in zip(results, owner) if o == i]) for i in range(len(rows))]
    notes = [f"{spec['sets']} test sets x {spec['cases']} cases per row; SDs over test sets (ddof 1)",
             *file_notes(rows)]
    privileged = sorted({r["config"].get("lookahead") for r in rows} - {None})
    if privileged:
        notes.append(f"Lookahead modes {', '.join(privileged)} are PRIVILEGED: the planner reads ground truth "
                     "(docs/planner.md \"Lookahead modes\")")
    if any(r["config"].get("defense") == "dae" and r["config"].get("dae_history", "oracle") == "oracle"
           for r in rows):
        notes.append("DAE rows with history oracle are PRIVILEGED: the DAE is handed the true previous state "
                     "(the paper's setting); not deployable")
    if any(r["config"].get("defense") == "delorean" for r in rows):
        notes.append("Delorean rows are PRIVILEGED: Delorean is given the attack window and mask (as the paper "
                     "simulates it)")
    table = _table(spec["name"], rows, summaries, notes)
    out.mkdir(parents=True, exist_ok=True)
    header = f"<!-- {command} -->\n" if command else ""
    (out / "sweep.md").write_text(header + table.to_markdown())
    (out / "sweep.csv").write_text(table.to_csv())
    meta = {"experiment": "sweep", "name": spec["name"], "spec": spec, "command": command, "version": __version__,
            "commit": git_commit(), **stats}
    rows_out = [{"id": r["id"], "labels": r["labels"], "config": {**r["config"], "obstacles": list(r["config"]["obstacles"])},
                 "weights": weights_record(EvalConfig(**r["config"])), "summary": s,
                 **({"privileged": priv} if (priv := privileged_reads(r["config"])) else {})}
                for r, s in zip(rows, summaries)]
    atomic_write_json(out / "sweep.json", {**meta, "table": table.to_dict(), "rows": rows_out})
    return {"json": str(out / "sweep.json"), "markdown": str(out / "sweep.md"), "csv": str(out / "sweep.csv"),
            "table": table, "stats": stats}
