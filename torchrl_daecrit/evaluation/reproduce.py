"""One-command reproduction of Tables I-IV and Figs. 6-7 (Sec. VII-B..E; docs/design.md §9).

Each table is a list of rows in the paper's order; each row an
:class:`~torchrl_daecrit.evaluation.config.EvalConfig` run on ``sets`` test sets
of ``cases`` cases. The work is split into cells (one row x one test set,
:mod:`.executors`), run by :func:`~.executors.run_cells` with per-cell result
files under ``OUT/cells/`` (a re-run skips finished cells; Fig. 6 reuses Table
I's cells), and aggregated by a pure function of the cell results
(:func:`aggregate`). Outputs per table: ``OUT/<table>.md``, ``.csv`` (ours with
the paper's numbers in adjacent columns) and ``.json`` (everything, per set).

Protocols (paper sizes; ``quick`` uses :data:`QUICK_SIZES`):

* Table I: 10 sets x 200 cases, 1..10 obstacles; Biased(2) on all obstacles
  from step 1, with and without it; Crit-LSTM vs DAE-Crit-LSTM.
* Table II: 15 x 200, 1..15 obstacles; biased 1, percentage 1.25, zero, delay 1,
  rotation, physical removal (all obstacles, from step 1) x both methods;
  Student and Welch t-tests over the per-set success rates; attack strength.
* Table III: 10 x 200, 1..10 obstacles; Biased(1) on one obstacle per case for
  steps 10..20; Kalman, SSR, PID-Piper, Delorean on Crit-LSTM, the DAE on
  DAE-Crit-LSTM.
* Table IV: CADRL, SARL, LSTM-RL with and without the DAE, Table I protocol.
* Teams (not in the paper; Algorithm 2, docs/teams.md): K in {1, 2, 3, 4, 6} learned robots
  among 0..5 ORCA obstacles, clean and under Table I's attack on every view, no defense / DAE /
  deployable defense, for the planners trained alone, the team-trained Crit-LSTM, and the team
  planners with shared intent (priority-ordered decisions, ``planning.intent``); team and
  per-robot success, and a plot against K.
* Sensing (not in the paper; docs/sensing.md, docs/robust-estimator.md): Table I's protocol under
  each sensing preset (ideal, lidar, radar, broadcast), clean and under Biased(2): the shipped
  Crit-LSTM, the noise-trained Crit-LSTM, each alone and behind the robust tracker, and the
  DAE-Crit-LSTM with the oracle history (PRIVILEGED); success against the preset's position noise
  as a plot.
* Fig. 6: Table I's attacked rows, per test set. Fig. 7: the fixed four-obstacle
  scene (:func:`~torchrl_daecrit.viz.figures.fig7_scenario`), both methods,
  with and without Biased(2).

The DAE rows use ``dae_history`` (default ``"oracle"``, as the paper); the
tables say which.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

from .. import __version__
from .config import DAE_HISTORIES, EvalConfig, dae_history_label, privileged_reads
from ..checkpoint_io import atomic_write_json
from ..errors import ConfigError
from ..provenance import git_commit
from .executors import make_cell, pending_cells, run_cells
from ..resources import file_sha256, shipped_dir
from .planners import weights_record
from .tables import BUILDERS, PAPER_TABLE1, Table, summarize

__all__ = [
    "EXPERIMENTS",
    "FULL_SIZES",
    "QUICK_SIZES",
    "MissingCheckpoints",
    "ReproduceOptions",
    "aggregate",
    "experiment_rows",
    "experiment_cells",
    "required_files",
    "reproduce",
]

EXPERIMENTS = ("table1", "table2", "table3", "table4", "fig6", "fig7", "teams", "sensing")
#: Order of ``all``, the paper's experiments (Fig. 6 right after Table I: it reuses its cells); ``teams`` and
#: ``sensing`` run alone.
ALL_ORDER = ("table1", "fig6", "fig7", "table2", "table3", "table4")
#: (sets, cases per set) of the paper.
FULL_SIZES = {"table1": (10, 200), "table2": (15, 200), "table3": (10, 200), "table4": (10, 200), "fig6": (10, 200),
              "teams": (1, 200), "sensing": (10, 200)}
#: (sets, cases per set) of ``--quick`` (minutes on 2 CPU cores; the output states them).
QUICK_SIZES = {"table1": (3, 20), "table2": (2, 15), "table3": (2, 20), "table4": (2, 15), "fig6": (3, 20),
               "teams": (1, 3), "sensing": (1, 10)}

TABLE1_ATTACK = {"attack": "biased", "attack_scale": 2.0, "attack_targets": "all", "attack_start": 1}
TABLE3_ATTACK = {"attack": "biased", "attack_scale": 1.0, "attack_targets": 1, "attack_start": 10, "attack_end": 20}
#: Table II's attacks and parameters (Sec. VII-C), all obstacles from step 1.
TABLE2_ATTACKS = (("biased", 1.0), ("percentage", 1.25), ("zero", None), ("delay", 1), ("rotation", None),
                  ("physical_removal", None))
TABLE3_DEFENSES = ("kalman", "ssr", "pid_piper", "delorean", "dae")
TABLE4_PLANNERS = (("cadrl", "CADRL"), ("sarl", "SARL"), ("lstm_rl", "LSTM-RL"))
#: The teams experiment (Algorithm 2, docs/teams.md): K learned robots among 0..5 ORCA obstacles,
#: clean and under Table I's attack (on every view), each defense with its planner.
TEAM_ROBOTS = (1, 2, 3, 4, 6)
TEAM_OBSTACLES = (0, 5)
TEAM_DEFENSES = (("none", "Crit-LSTM"), ("dae", "DAE-Crit-LSTM"), ("deployable", "Crit-LSTM + deployable"))
#: The team-trained planner (``recipes/crit_lstm_team*.yaml``) under the same defenses: its weights
#: file in the checkpoint folder, and each defense's method label.
TEAM_PLANNER = "crit_lstm_team.pt"
TEAM_TRAINED = (("none", "Crit-LSTM (team)"), ("dae", "Crit-LSTM (team) + DAE"),
                ("deployable", "Crit-LSTM (team) + deployable"))
#: The team planners with shared intent (``planning.intent``, docs/teams.md "Shared intent"): the robots
#: decide in priority order, each seeing the earlier ones' chosen velocities, and the DAE reads the
#: teammates' announced velocities. Defense, method label and weights file in the checkpoint folder
#: (None: the shipped DAE-Crit-LSTM, ``dae_crit_lstm.pt``, trained alone): the team-trained Crit-LSTM,
#: and behind the DAE the paper's DAE-Crit-LSTM (Algorithm 2: every robot runs it), which does better
#: there than the DAE-Crit-LSTM fine-tuned in teams (docs/results.md "Teams").
TEAM_INTENT = (("none", "Crit-LSTM (team, intent)", TEAM_PLANNER),
               ("dae", "DAE-Crit-LSTM (intent)", None),
               ("deployable", "Crit-LSTM (team, intent) + deployable", TEAM_PLANNER))


#: The sensing experiment (docs/sensing.md): Table I's protocol under each preset, with the planner trained
#: with sensing noise behind the robust tracker (``recipes/crit_lstm_lidar_robust.yaml`` then ``crit_lstm_lidar_robust_long.yaml``) beside the shipped one.
SENSING_PRESETS = ("ideal", "lidar", "radar", "broadcast")
SENSING_PLANNER = "crit_lstm_sensing.pt"
#: ... trained further with the six training attacks in the loop (``recipes/crit_lstm_sensing_attacks.yaml``).
SENSING_ATTACKS_PLANNER = "crit_lstm_sensing_attacks.pt"
#: The DAE-Crit-LSTM fine-tuned with lidar noise in the loop (``recipes/dae_crit_lstm_sensing.yaml``).
DAE_SENSING_PLANNER = "dae_crit_lstm_sensing.pt"
#: (planner weights file or None for the shipped Crit-LSTM, defense, method label)
SENSING_METHODS = ((None, "none", "Crit-LSTM"), (None, "robust", "Crit-LSTM + robust"),
                   (SENSING_PLANNER, "none", "Crit-LSTM (sensing)"),
                   (SENSING_PLANNER, "robust", "Crit-LSTM (sensing) + robust"),
                   (SENSING_ATTACKS_PLANNER, "robust", "Crit-LSTM (sensing+attacks) + robust"),
                   (None, "dae", "DAE-Crit-LSTM (PRIVILEGED oracle)"),
                   (DAE_SENSING_PLANNER, "dae", "DAE-Crit-LSTM (sensing, PRIVILEGED oracle)"))


#: A defense folder's optional fitted Kalman model (``--defense-dir``), used instead of ``ssr.pt``.
FITTED_KALMAN = "kalman.pt"


class MissingCheckpoints(FileNotFoundError):
    """Weight files an experiment needs do not exist (the message names them)."""


@dataclass
class ReproduceOptions:
    """Options of a reproduction run.

    Args:
        out: output folder.
        quick: use :data:`QUICK_SIZES`.
        checkpoint_dir: folder of the planner weights (``crit_lstm.pt``,
            ``dae_crit_lstm.pt``, ``cadrl.pt``, ``dae_cadrl.pt``, ...); default
            the shipped ``checkpoints/``.
        defense_dir: folder of the defense weights (``dae.pt``, ``ssr.pt``,
            ``pid_piper.pt``; the Kalman row loads ``kalman.pt`` when the folder has
            one, else ``ssr.pt``); default the shipped ``checkpoints/``.
        dae_history: the DAE's history mode (``oracle`` as the paper, ``recursive``, ``received``).
        sensing: sensing preset of every row (docs/sensing.md; ``ideal``, the paper's exact observations).
        lookahead: the learned planners' lookahead mode (``received``, the deployable planner, or a
            PRIVILEGED mode that reads ground truth: docs/planner.md "Lookahead modes"); the rows'
            configs, the tables' notes and the JSON record a non-default one.
        orca_backend: the ORCA implementation of every row (``pyrvo``, the reference, or ``torch``,
            docs/env.md); the rows' configs record a non-default one.
        seed: test-set seed (test cases are disjoint from training episodes for every seed).
        sets, cases: override the sizes of every table.
        executor: :data:`~.executors.EXECUTORS` name.
        workers: processes of the ``processes`` executor, CPUs of a local Ray
            runtime for ``ray`` (default: one per CPU).
        ray_address: ``ray`` executor: a running cluster's address (default: a local runtime).
        max_retries: ``ray`` executor: retries of a failed cell task.
        progress: progress bars.
        command: the command line, recorded in the outputs.
    """

    out: Path
    quick: bool = False
    checkpoint_dir: Path | None = None
    defense_dir: Path | None = None
    dae_history: str = "oracle"
    sensing: str = "ideal"
    lookahead: str = "received"
    orca_backend: str = "pyrvo"
    seed: int = 0
    sets: int | None = None
    cases: int | None = None
    executor: str = "local"
    workers: int | None = None
    ray_address: str | None = None
    max_retries: int = 2
    progress: bool = False
    command: str = ""
    log: list = field(default_factory=list)

    def __post_init__(self):
        self.out = Path(self.out)
        self.checkpoint_dir = Path(self.checkpoint_dir) if self.checkpoint_dir is not None else shipped_dir("checkpoints")
        self.defense_dir = Path(self.defense_dir) if self.defense_dir is not None else shipped_dir("checkpoints")
        if self.dae_history not in DAE_HISTORIES:
            raise ConfigError(f"dae_history={self.dae_history!r} is not allowed; valid: {', '.join(DAE_HISTORIES)}")
        from ..sensing import check_sensing

        self.sensing = check_sensing(self.sensing)
        from ..planning.lookahead import check_lookahead

        self.lookahead = check_lookahead(self.lookahead)
        from ..envs.orca import check_orca_backend

        check_orca_backend(self.orca_backend)
        from .executors import EXECUTORS

        if self.executor not in EXECUTORS:
            raise ConfigError(f"executor={self.executor!r} is not allowed; valid: {', '.join(EXECUTORS)}")
        if self.ray_address is not None and self.executor != "ray":
            raise ConfigError(f"ray_address={self.ray_address!r} needs executor 'ray', not {self.executor!r}")
        for name in ("sets", "cases", "seed", "workers", "max_retries"):
            v = getattr(self, name)
            low = 0 if name in ("seed", "max_retries") else 1
            if v is not None and (not isinstance(v, int) or isinstance(v, bool) or v < low):
                raise ConfigError(f"{name}={v!r} must be an integer >= {low}")

    def sizes(self, name: str) -> tuple[int, int]:
        sets, cases = (QUICK_SIZES if self.quick else FULL_SIZES)[name]
        return self.sets or sets, self.cases or cases


# --------------------------------------------------------------------------- rows
def _planner_row(opts: ReproduceOptions, planner: str, dae: bool) -> dict:
    stem = f"dae_{planner}" if dae else planner
    row = {"planner": planner, "checkpoint": str(opts.checkpoint_dir / f"{stem}.pt")}
    if opts.sensing != "ideal":
        row["sensing"] = opts.sensing
    if opts.lookahead != "received":
        row["lookahead"] = opts.lookahead
    if opts.orca_backend != "pyrvo":
        row["orca_backend"] = opts.orca_backend
    if dae:
        row.update(defense="dae", defense_checkpoint=str(opts.defense_dir / "dae.pt"), dae_history=opts.dae_history)
    return row


def _defense_row(opts: ReproduceOptions, defense: str) -> dict:
    from ..defenses.registry import SHIPPED_CHECKPOINTS

    if defense == "dae":
        return _planner_row(opts, "crit_lstm", True)
    row = _planner_row(opts, "crit_lstm", False)
    row["defense"] = defense
    if defense in SHIPPED_CHECKPOINTS:
        name = SHIPPED_CHECKPOINTS[defense]
        if defense == "kalman" and (opts.defense_dir / FITTED_KALMAN).is_file():
            name = FITTED_KALMAN  # a fitted Kalman model: dynamics, Q, R (docs/sensing-defenses.md)
        row["defense_checkpoint"] = str(opts.defense_dir / name)
    return row


def experiment_rows(name: str, opts: ReproduceOptions) -> list[dict]:
    """The rows of a table (or Fig. 6) in the paper's order: ``{"id", "labels", "config"}``.

    ``config`` holds :class:`EvalConfig` keyword arguments (sizes and seed included).
    """
    if name not in BUILDERS and name != "fig6":
        raise ConfigError(f"{name!r} has no rows; valid: {', '.join([*BUILDERS, 'fig6'])}")
    sets, cases = opts.sizes(name)
    common = {"sets": sets, "cases": cases, "seed": opts.seed}
    rows = []

    def add(labels: dict, cfg: dict) -> None:
        if cfg.get("defense") == "dae":
            labels = {**labels, "dae_history": cfg["dae_history"]}
        rows.append({"id": "|".join(str(v) for v in labels.values()), "labels": labels, "config": {**common, **cfg}})

    if name in ("table1", "fig6"):
        for attack in (("Y",) if name == "fig6" else ("N", "Y")):
            for dae in (False, True):
                cfg = {**_planner_row(opts, "crit_lstm", dae), "obstacles": (1, 10)}
                if attack == "Y":
                    cfg.update(TABLE1_ATTACK)
                add({"attack": attack, "method": "DAE-Crit-LSTM" if dae else "Crit-LSTM"}, cfg)
    elif name == "table2":
        for attack, scale in TABLE2_ATTACKS:
            for dae in (False, True):
                cfg = {**_planner_row(opts, "crit_lstm", dae), "obstacles": (1, 15), "attack": attack,
                       "attack_scale": scale, "attack_targets": "all", "attack_start": 1}
                add({"attack": attack, "method": "DAE-Crit-LSTM" if dae else "Crit-LSTM"}, cfg)
    elif name == "table3":
        for defense in TABLE3_DEFENSES:
            cfg = {**_defense_row(opts, defense), "obstacles": (1, 10), **TABLE3_ATTACK}
            add({"defense": defense, "method": "DAE-Crit-LSTM" if defense == "dae" else "Crit-LSTM"}, cfg)
    elif name == "sensing":
        if opts.sensing != "ideal":
            raise ConfigError(f"sensing={opts.sensing!r}: the sensing experiment runs every preset "
                              f"({', '.join(SENSING_PRESETS)}) as its own axis; leave --sensing out")
        for preset in SENSING_PRESETS:
            for attack in ("N", "Y"):
                for planner_file, defense, method in SENSING_METHODS:
                    cfg = {**_defense_row(opts, defense), "obstacles": (1, 10)}
                    if planner_file is not None:
                        cfg["checkpoint"] = str(opts.checkpoint_dir / planner_file)
                    if defense == "none":
                        cfg.pop("defense", None)
                    if preset != "ideal":
                        cfg["sensing"] = preset
                    if attack == "Y":
                        cfg.update(TABLE1_ATTACK)
                    add({"sensing": preset, "attack": attack, "defense": defense, "method": method}, cfg)
    elif name == "teams":
        for robots in TEAM_ROBOTS:
            for attack in ("N", "Y"):
                groups = ((((d, m, None) for d, m in TEAM_DEFENSES), False),
                          (((d, m, TEAM_PLANNER) for d, m in TEAM_TRAINED), False), (TEAM_INTENT, True))
                for methods, shared_intent in groups:
                    for defense, method, weights in methods:
                        cfg = {**_defense_row(opts, defense), "obstacles": TEAM_OBSTACLES, "robots": robots}
                        if weights:  # a team-trained planner, whatever the defense in front of it
                            cfg["checkpoint"] = str(opts.checkpoint_dir / weights)
                        if shared_intent:
                            cfg["shared_intent"] = True
                        if defense == "none":
                            cfg.pop("defense", None)
                        if attack == "Y":
                            cfg.update(TABLE1_ATTACK)
                        add({"robots": robots, "attack": attack, "defense": defense, "method": method}, cfg)
    else:  # table4
        for planner, label in TABLE4_PLANNERS:
            for attack in ("N", "Y"):
                for dae in (False, True):
                    cfg = {**_planner_row(opts, planner, dae), "obstacles": (1, 10)}
                    if attack == "Y":
                        cfg.update(TABLE1_ATTACK)
                    add({"attack": attack, "method": f"DAE-{label}" if dae else label}, cfg)
    return rows


def required_files(rows: list[dict]) -> list[Path]:
    """Every weight file the rows load, in first-use order."""
    seen: dict[str, None] = {}
    for r in rows:
        for k in ("checkpoint", "defense_checkpoint"):
            if r["config"].get(k):
                seen.setdefault(r["config"][k], None)
    return [Path(p) for p in seen]


def check_files(name: str, rows: list[dict]) -> None:
    missing = [str(p) for p in required_files(rows) if not p.is_file()]
    if missing:
        raise MissingCheckpoints(
            f"{name} needs weight files that do not exist: {', '.join(missing)} "
            "(train them with the recipes (`daecrit train recipes/...`) or point --checkpoint-dir / --defense-dir "
            "at a folder that has them)"
        )


def experiment_cells(rows: list[dict]) -> tuple[list[dict], list[int]]:
    """All cells of the rows (row-major, set order) and, per cell, its row index."""
    cells, owner = [], []
    for i, r in enumerate(rows):
        cfg = EvalConfig(**r["config"])
        for s in range(cfg.sets):
            cells.append(make_cell(cfg, s))
            owner.append(i)
    return cells, owner


def aggregate(name: str, rows: list[dict], results: list[dict], owner: list[int], notes: list[str] | None = None) -> tuple[Table, list[dict]]:
    """Pure: the table of ``name`` and the per-row summaries from the cell results."""
    summaries = [summarize([res for res, o in zip(results, owner) if o == i]) for i in range(len(rows))]
    table = BUILDERS[name]([(r, s) for r, s in zip(rows, summaries)], notes=notes)
    return table, summaries


# --------------------------------------------------------------------------- helpers
def _trained_with(path: str) -> str:
    """What the planner checkpoint says it was trained with (for the notes)."""
    try:
        from ..checkpoint_io import checked_load
        from ..models.checkpoints import PLANNER_SCHEMA, VERSION

        payload = checked_load(path, PLANNER_SCHEMA, VERSION, required=("config",))
    except Exception as err:  # noqa: BLE001 - only a note; loading proper reports errors
        return f"unreadable ({err})"
    cfg = payload["config"]
    d = cfg.get("defense")
    meta = payload.get("meta") or {}
    sensing = meta.get("sensing", "ideal")
    loop = "" if sensing == "ideal" else f", sensing {sensing!r}"  # what else the training loop had
    if meta.get("attack"):
        loop += f", attacks {meta['attack'].get('names')!r} in the loop"
    if meta.get("shared_intent"):
        loop += ", shared intent (priority-ordered team decisions)"
    if not d or d.get("name", "none") == "none":
        return "trained without a defense" + loop
    history = f" (history {d['history']!r})" if d.get("name") == "dae" and d.get("history") else ""
    options = f" (options {d['options']!r})" if d.get("options") else ""
    return f"trained with defense {d.get('name')!r}{history}{options}{loop}"


def file_notes(rows: list[dict]) -> list[str]:
    from ..defenses.registry import SHIPPED_CHECKPOINTS

    defense_files = {*SHIPPED_CHECKPOINTS.values(), FITTED_KALMAN}  # defense weights, not planners
    notes = []
    for p in required_files(rows):
        sha = (file_sha256(p) or "")[:12]
        what = "defense weights" if p.name in defense_files else _trained_with(str(p))
        notes.append(f"`{p}` (sha256 {sha}): {what}")
    return notes


def _size_note(name: str, opts: ReproduceOptions) -> str:
    sets, cases = opts.sizes(name)
    psets, pcases = FULL_SIZES[name]
    kind = "quick run" if (sets, cases) != (psets, pcases) else "full protocol"
    full = "full protocol" if name in ("teams", "sensing") else "paper"  # the paper has no such experiment
    return f"{kind}: {sets} test sets x {cases} cases per row ({full}: {psets} x {pcases}); test seed {opts.seed}"


def _run_rows(name: str, rows: list[dict], opts: ReproduceOptions) -> tuple[list[dict], list[int], dict]:
    from .protocol import preflight

    check_files(name, rows)
    for r in rows:  # every configuration error before any episode runs
        preflight(EvalConfig(**{**r["config"], "sets": 1, "cases": 1}))
    cells, owner = experiment_cells(rows)
    cells_dir = opts.out / "cells"
    todo = len(pending_cells(cells, cells_dir))
    opts.log.append(f"{name}: {len(cells)} cells ({len(cells) - todo} already done)")
    t0 = time.perf_counter()
    ray_opts = {"ray_address": opts.ray_address, "max_retries": opts.max_retries} if opts.executor == "ray" else {}
    results = run_cells(cells, executor=opts.executor, cells_dir=cells_dir, progress=opts.progress, desc=name,
                        workers=opts.workers, **ray_opts)
    stats = {"cells": len(cells), "cells_run": todo, "cells_reused": len(cells) - todo,
             "wall_time_s": time.perf_counter() - t0,
             "episodes": sum(r["episodes"] for r in results),
             "cell_wall_time_s": sum(r["wall_time_s"] for r in results)}
    return results, owner, stats


def _meta(name: str, opts: ReproduceOptions, stats: dict) -> dict:
    sets, cases = opts.sizes(name) if name in FULL_SIZES else (1, 1)
    return {"experiment": name, "quick": opts.quick, "sizes": {"sets": sets, "cases": cases},
            "paper_sizes": dict(zip(("sets", "cases"), FULL_SIZES.get(name, (None, None)))),
            "seed": opts.seed, "dae_history": opts.dae_history,
            **({"sensing": opts.sensing} if opts.sensing != "ideal" else {}),
            **({"lookahead": opts.lookahead} if opts.lookahead != "received" else {}), "command": opts.command, "version": __version__,
            "commit": git_commit(), **stats}


_TABLE_NOTES = {
    "table1": ["Attack Y: Biased(2), p + 2 N(0, I2) on every obstacle from step 1 to the end.",
               "SDs over test sets, except NavTime SD: over successful episodes (the paper's 1.5 s can only be that).",
               "DecTime: wall seconds per robot decision, batched over the set's active cases (the paper: one robot)."],
    "table2": ["All obstacles attacked from step 1; biased s = 1, percentage f = 1.25, delay k = 1 step; "
               "physical removal: each obstacle reported at its nearest other obstacle's position (velocities kept).",
               "t-test over the per-set success rates of the two methods (scipy ttest_ind, two-sided); "
               "the paper's p-values match Student in 5 of 6 rows, Welch in the rotation row.",
               "Strength: mean |p_received - p_true| over the attacked entries the robot received along the runs."],
    "table3": ["Attack: Biased(1) on one obstacle per case (drawn per episode), steps 10..20 inclusive.",
               "Correction error: mean |p_hat - p_true| over the attacked entries; the last column over all entries.",
               "Delorean is given the attack window as an oracle (PRIVILEGED, as the paper simulates it)."],
    "table4": ["Attack Y: Biased(2) on every obstacle from step 1 (Table I protocol)."],
    "teams": ["K learned robots per case, each with its own view, attack and defense (Algorithm 2); "
              "0..5 ORCA obstacles that ignore the robots.",
              "Attack Y: Biased(2) on every entry of every robot's view (other robots and obstacles) from step 1 "
              "(Table I's attack).",
              "Team success: cases in which every robot reaches its goal; Success, Collision, Timeout: over all "
              "robot episodes; Per-robot success: robot 0 .. K-1 (means over sets).",
              "(intent): the robots decide in index order, each one's lookahead seeing the earlier robots' "
              "chosen velocities, and the DAE reading the teammates' announced velocities (shared intent: "
              "communication, not ground truth; docs/teams.md)."],
    "sensing": ["Sensing presets of docs/sensing.md (noise, velocity bias, dropped detections, latency, range) on "
                "the received obstacle states; own odometry exact. ideal = the paper's exact observations.",
                "Attack Y: Biased(2) on every obstacle from step 1 (Table I's attack), on top of the sensing noise.",
                "robust: the robust tracker (docs/robust-estimator.md) with its noise row of the preset; deployable "
                "(reads no ground truth).",
                "DAE-Crit-LSTM with history 'oracle' is PRIVILEGED: its DAE is handed the true previous state "
                "(the paper's setting), which no robot under sensing noise has.",
                "Crit-LSTM (sensing): the Crit-LSTM fine-tuned with sensing noise behind the robust tracker "
                "(recipes/crit_lstm_lidar_robust.yaml, then crit_lstm_lidar_robust_long.yaml; docs/results.md); "
                "(sensing+attacks): that planner trained further with the six training attacks in the loop "
                "(recipes/crit_lstm_sensing_attacks.yaml; the held-out attacks never). DAE-Crit-LSTM (sensing): "
                "the DAE-Crit-LSTM fine-tuned with lidar noise behind its oracle DAE (recipes/dae_crit_lstm_sensing.yaml)."],
}


def _write_table(name: str, opts: ReproduceOptions, table: Table, rows, summaries, stats) -> dict:
    out = opts.out
    md = out / f"{name}.md"
    csv_path = out / f"{name}.csv"
    js = out / f"{name}.json"
    out.mkdir(parents=True, exist_ok=True)
    header = f"<!-- {opts.command or 'daecrit reproduce ' + name} -->\n" if opts.command else ""
    md.write_text(header + table.to_markdown())
    csv_path.write_text(table.to_csv())
    atomic_write_json(js, {**_meta(name, opts, stats), "table": table.to_dict(),
                       "rows": [{"id": r["id"], "labels": r["labels"], "config": {**r["config"], "obstacles": list(r["config"]["obstacles"])},
                                 "weights": weights_record(EvalConfig(**r["config"])), "summary": s,
                                 **({"privileged": priv} if (priv := privileged_reads(r["config"])) else {})}
                                for r, s in zip(rows, summaries)]})
    return {"markdown": str(md), "csv": str(csv_path), "json": str(js), "table": table}


def _lookahead_notes(opts: ReproduceOptions) -> list[str]:
    """A note naming a PRIVILEGED lookahead mode (none for the default ``received``)."""
    if opts.lookahead == "received":
        return []
    return [f"Lookahead mode: {opts.lookahead}, PRIVILEGED: the planner reads ground truth "
            "(docs/planner.md \"Lookahead modes\"); not a deployable planner"]


def run_table(name: str, opts: ReproduceOptions) -> dict:
    """Run one table; writes ``OUT/<name>.{md,csv,json}`` and returns their paths and the table."""
    rows = experiment_rows(name, opts)
    results, owner, stats = _run_rows(name, rows, opts)
    notes = [_size_note(name, opts), *_TABLE_NOTES.get(name, []),
             f"DAE history mode of the DAE rows: {opts.dae_history}"
             + (", PRIVILEGED: the DAE is handed the true previous state (the paper's setting); not deployable"
                if opts.dae_history == "oracle" else ""),
             *_lookahead_notes(opts), *file_notes(rows)]
    table, summaries = aggregate(name, rows, results, owner, notes)
    return _write_table(name, opts, table, rows, summaries, stats)


def run_fig6(opts: ReproduceOptions) -> dict:
    """Fig. 6 from Table I's attacked rows (the same cells): ``OUT/fig6.png`` and ``fig6.json``."""
    from ..viz.figures import plot_fig6

    rows = experiment_rows("fig6", opts)
    results, owner, stats = _run_rows("fig6", rows, opts)
    summaries = [summarize([res for res, o in zip(results, owner) if o == i]) for i in range(len(rows))]
    per_set = {r["labels"]["method"]: {"success": s["success"]["per_set"], "collision": s["collision"]["per_set"]}
               for r, s in zip(rows, summaries)}
    paper = {m: {"success": PAPER_TABLE1[("Y", m)]["success"][0], "collision": PAPER_TABLE1[("Y", m)]["collision"][0]}
             for m in per_set}
    sets, cases = opts.sizes("fig6")
    png = plot_fig6(per_set, opts.out / "fig6.png", paper,
                    title=f"Fig. 6: Biased(2) attack, {sets} sets x {cases} cases, DAE history {dae_history_label(opts.dae_history)}"
                    + (f", PRIVILEGED lookahead {opts.lookahead}" if opts.lookahead != "received" else ""))
    atomic_write_json(opts.out / "fig6.json", {**_meta("fig6", opts, stats), "per_set": per_set, "paper_means": paper})
    return {"png": str(png), "json": str(opts.out / "fig6.json")}


def _plot_series(rows: list[list], attack_col: int, method_col: int, fields: dict[str, int]) -> dict:
    """Table rows grouped into plot series labelled ``"clean, METHOD"`` / ``"attack, METHOD"``: ``{field: [values]}``."""
    series: dict = {}
    for row in rows:
        label = f"{'attack' if row[attack_col] == 'Y' else 'clean'}, {row[method_col]}"
        s = series.setdefault(label, {k: [] for k in fields})
        for k, i in fields.items():
            s[k].append(row[i])
    return series


def run_teams(opts: ReproduceOptions) -> dict:
    """The teams table (``OUT/teams.{md,csv,json}``) and its plot against K (``OUT/teams.png``)."""
    from ..viz.figures import plot_teams

    res = run_table("teams", opts)
    # columns of build_teams: Robots, Attack, Defense, Method, DAE history, Team success, SD, Success
    series = _plot_series(res["table"].rows, attack_col=1, method_col=3,
                          fields={"robots": 0, "team_success": 5, "success": 7})
    sets, cases = opts.sizes("teams")
    res["png"] = str(plot_teams(series, opts.out / "teams.png",
                                title=f"Teams: {sets} set(s) x {cases} cases per K, {TEAM_OBSTACLES[0]}..{TEAM_OBSTACLES[1]} "
                                      "ORCA obstacles; attack = Biased(2) on every view"))
    return res


def run_sensing(opts: ReproduceOptions) -> dict:
    """The sensing table (``OUT/sensing.{md,csv,json}``) and success against the position noise (``OUT/sensing.png``)."""
    from ..viz.figures import plot_sensing

    res = run_table("sensing", opts)
    # columns of build_sensing: Sensing, sigma_pos, Attack, Method, Defense, DAE history, Success
    series = _plot_series(res["table"].rows, attack_col=2, method_col=3,
                          fields={"sigma_pos": 1, "preset": 0, "success": 6})
    sets, cases = opts.sizes("sensing")
    res["png"] = str(plot_sensing(series, opts.out / "sensing.png",
                                  title=f"Sensing presets: {sets} set(s) x {cases} cases, 1..10 obstacles; "
                                        "attack = Biased(2) on every obstacle"))
    return res


def run_fig7(opts: ReproduceOptions) -> dict:
    """Fig. 7: four trajectories in the fixed scene (a) Crit-LSTM, (b) DAE-Crit-LSTM, (c)/(d) the same under Biased(2)."""
    from ..viz.figures import fig7_scenario, plot_fig7
    from ..viz.trajectory import plot_trajectory, record_episode
    from .planners import make_planner
    from .protocol import make_eval_env

    panels_spec = []
    for tag, attacked, dae in (("a", False, False), ("b", False, True), ("c", True, False), ("d", True, True)):
        cfg = {**_planner_row(opts, "crit_lstm", dae), "obstacles": (4, 4), "sets": 1, "cases": 1, "seed": opts.seed}
        if attacked:
            cfg.update(TABLE1_ATTACK)
        method = "DAE-Crit-LSTM" if dae else "Crit-LSTM"
        panels_spec.append((tag, method, attacked, dae, cfg))
    rows = [{"config": c} for *_, c in panels_spec]
    check_files("fig7", rows)
    t0 = time.perf_counter()
    panels, record = [], []
    for tag, method, attacked, dae, c in panels_spec:
        cfg = EvalConfig(**c)
        policy, mode = make_planner(cfg)
        env = make_eval_env(cfg, 1, mode, 0)
        base = getattr(env, "base_env", env)
        base.clear_queue()
        base.queue_cases([fig7_scenario()])
        traj = record_episode(env, policy)
        steps = traj.robots.shape[0] - 1
        label = f"({tag}) {method}, {'Biased(2) attack' if attacked else 'no attack'}: {traj.outcome[0]}, {steps} steps"
        if dae:
            label += f" [DAE history {dae_history_label(opts.dae_history)}]"
        panels.append((label, traj))
        plot_trajectory(traj, opts.out / f"fig7{tag}.png", title=label)
        record.append({"panel": tag, "method": method, "attacked": attacked, "outcome": traj.outcome[0], "steps": steps,
                       "robot_path": traj.robots[:, 0].tolist(), "config": {**c, "obstacles": list(c["obstacles"])}})
    png = plot_fig7(panels, opts.out / "fig7.png",
                    title="Fig. 7: robot (0,-4)->(0,4); obstacle goals (4,-4), (-4,-4), (-4,4), (4,4); ORCA obstacles")
    atomic_write_json(opts.out / "fig7.json", {**_meta("fig7", opts, {"wall_time_s": time.perf_counter() - t0}),
                                           "panels": record})
    return {"png": str(png), "json": str(opts.out / "fig7.json"), "outcomes": {r["panel"]: r["outcome"] for r in record}}


def _check_experiment(name: str, opts: ReproduceOptions) -> None:
    if name == "fig7":
        rows = [{"config": _planner_row(opts, "crit_lstm", dae)} for dae in (False, True)]
    else:
        rows = experiment_rows(name, opts)
    check_files(name, rows)


def reproduce(names: list[str] | tuple[str, ...] | str, opts: ReproduceOptions) -> dict:
    """Run experiments (``"all"`` = every one); returns ``{name: outputs}``.

    Experiments whose weight files are missing are skipped; after running the
    others a :class:`MissingCheckpoints` names every missing file.
    """
    if isinstance(names, str):
        names = ALL_ORDER if names == "all" else (names,)
    for n in names:
        if n not in EXPERIMENTS:
            raise ConfigError(f"unknown experiment {n!r}; valid: {', '.join(EXPERIMENTS)}, all")
    missing, runnable = [], []
    for n in names:
        try:
            _check_experiment(n, opts)
            runnable.append(n)
        except MissingCheckpoints as err:
            missing.append(str(err))
    done = {}
    for n in runnable:
        if n == "fig6":
            done[n] = run_fig6(opts)
        elif n == "fig7":
            done[n] = run_fig7(opts)
        elif n == "teams":
            done[n] = run_teams(opts)
        elif n == "sensing":
            done[n] = run_sensing(opts)
        else:
            done[n] = run_table(n, opts)
    if missing:
        err = MissingCheckpoints("; ".join(missing))
        err.done = done  # type: ignore[attr-defined]
        raise err
    return done
