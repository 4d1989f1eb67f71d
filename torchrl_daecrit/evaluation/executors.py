"""Evaluation cells and the executors that run them (docs/evaluation.md, docs/distributed.md).

A **cell** is one test set of one configuration: a plain, picklable dict with the
:class:`~torchrl_daecrit.evaluation.config.EvalConfig` fields (``sets`` left
out), the set index ``set`` and the SHA-256 of every weight file it loads. Its
**result** is a plain JSON dict (:func:`run_cell`): the per-set metrics of that
test set, a pure function of the cell except for the timing fields.

:func:`run_cells` runs a list of cells through an executor (``"local"``: a plain
loop in this process with a progress bar; ``"processes"``: a local process pool,
one torch thread per worker; ``"ray"``: one Ray task per cell, on a local Ray
runtime or a cluster, through :func:`torchrl_daecrit.ray_runtime.run_tasks`,
with the optional ``distributed`` extra). With ``cells_dir`` every result is
written atomically to ``cells_dir/<key>.json`` as soon as it is done, and cells
whose file already exists are read back instead of re-run, so an interrupted
reproduction resumes where it stopped. The key hashes the cell without the
file paths, so moving the weights does not invalidate results but retraining
them does. A file is reused only if it holds this cell, was written by this
package version (``version``) and has every result field; otherwise the cell
is recomputed (and the file overwritten) with a warning naming the file and
the reason, on the ``torchrl_daecrit.evaluation.executors`` logger. An
executor that reports failed cells (``ray``: after its retries) makes
:func:`run_cells` raise :class:`CellsFailed` once every other cell is done and
written.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import os
from pathlib import Path
from typing import Callable, Iterable

from .. import __version__
from ..checkpoint_io import atomic_write_json
from ..errors import ConfigError
from ..resources import file_sha256
from .config import EvalConfig

__all__ = [
    "EXECUTORS",
    "CellsFailed",
    "PATH_FIELDS",
    "cell_config",
    "cell_key",
    "make_cell",
    "pending_cells",
    "run_cell",
    "run_cells",
]

#: EvalConfig fields that are not part of a cell (a cell is one set; no per-case dump switch).
_NOT_IN_CELL = ("sets", "per_case", "extra")
#: Cell fields left out of the key (paths: the SHA-256 fields identify the files).
PATH_FIELDS = ("checkpoint", "defense_checkpoint")
#: Fields of every cell result (:func:`run_cell`); a cell file without one of them is recomputed.
RESULT_FIELDS = ("key", "cell", "version", "metrics", "per_robot", "outcomes", "nav_times", "steps",
                 "episodes", "wall_time_s")

log = logging.getLogger(__name__)


def make_cell(cfg: EvalConfig, set_index: int) -> dict:
    """The cell for test set ``set_index`` of ``cfg`` (a plain JSON-able dict)."""
    from .planners import defense_checkpoint, planner_checkpoint

    if not (isinstance(set_index, int) and not isinstance(set_index, bool) and set_index >= 0):
        raise ConfigError(f"set_index={set_index!r} must be an integer >= 0")
    d = cfg.to_dict()
    for k in _NOT_IN_CELL:
        d.pop(k, None)
    ckpt = planner_checkpoint(cfg)
    d["checkpoint"] = None if ckpt is None else str(ckpt)
    dfile = defense_checkpoint(cfg)
    d["defense_checkpoint"] = None if dfile is None else str(dfile)
    d["checkpoint_sha256"] = file_sha256(ckpt)
    d["defense_checkpoint_sha256"] = file_sha256(dfile)
    d["set"] = set_index
    return d


def cell_config(cell: dict) -> EvalConfig:
    """The one-set :class:`EvalConfig` of a cell (validated)."""
    names = {f.name for f in dataclasses.fields(EvalConfig)}
    kw = {k: v for k, v in cell.items() if k in names and k not in _NOT_IN_CELL}
    if isinstance(kw.get("obstacles"), list):
        kw["obstacles"] = tuple(kw["obstacles"])
    return EvalConfig(sets=1, **kw)


def _content(cell: dict) -> dict:
    """A cell without its file paths (:data:`PATH_FIELDS`; the SHA-256 fields identify the files)."""
    return {k: v for k, v in cell.items() if k not in PATH_FIELDS}


def cell_key(cell: dict) -> str:
    """Stable 20-hex-digit key of a cell (its content without the file paths)."""
    return hashlib.sha256(json.dumps(_content(cell), sort_keys=True).encode()).hexdigest()[:20]


def _check_weights(cell: dict) -> None:
    for path_key in PATH_FIELDS:
        path = cell.get(path_key)
        want = cell.get(f"{path_key}_sha256")
        if path is not None and want is not None and file_sha256(path) != want:
            raise ConfigError(f"{path_key} {path!r} changed since the cell was made (SHA-256 differs); rebuild the cells")


def run_cell(cell: dict, policy_cache: dict | None = None) -> dict:
    """Run one cell; returns its JSON result (a pure function of the cell except timing).

    Args:
        cell: from :func:`make_cell`.
        policy_cache: optional dict reused across calls to keep loaded planners.
    """
    from .planners import make_planner, planner_key
    from .protocol import evaluate_set

    cfg = cell_config(cell)
    _check_weights(cell)
    ident = (*planner_key(cfg), cell.get("checkpoint_sha256"))
    if policy_cache is not None and ident in policy_cache:
        policy, mode = policy_cache[ident]
    else:
        policy, mode = make_planner(cfg)
        if policy_cache is not None:
            policy_cache[ident] = (policy, mode)
    res = evaluate_set(cfg, int(cell["set"]), policy, mode)
    return {"key": cell_key(cell), "cell": dict(cell), "version": __version__, **res}


def stale_reason(data, cell: dict) -> str | None:
    """Why the content ``data`` of a cell file cannot stand for ``cell``'s result, or ``None`` if it can.

    It must be a JSON object with every :data:`RESULT_FIELDS` field (``metrics``
    an object), hold this cell (paths aside) and have been written by this
    package version.
    """
    if not isinstance(data, dict):
        return f"it holds a JSON {type(data).__name__}, not a cell result object"
    missing = [k for k in RESULT_FIELDS if k not in data]
    if missing:
        return f"it is not a complete cell result (missing {', '.join(missing)})"
    if not isinstance(data["metrics"], dict) or not isinstance(data["cell"], dict):
        return "its 'metrics' or 'cell' is not a JSON object"
    if data["version"] != __version__:
        return f"it was written by torchrl_daecrit {data['version']!r}, this is {__version__!r}"
    if _content(data["cell"]) != _content(cell):
        return "it holds another cell (its recorded config differs)"
    return None


def _read_done(cells_dir: Path | None, cell: dict, warn: bool = False) -> dict | None:
    """The finished result of ``cell`` in ``cells_dir``, or ``None`` (no file, or one not to reuse)."""
    if cells_dir is None:
        return None
    path = Path(cells_dir) / f"{cell_key(cell)}.json"
    if not path.exists():
        return None
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as err:
        reason = f"it cannot be read as JSON ({err})"
    else:
        reason = stale_reason(data, cell)
    if reason is None:
        return data
    if warn:
        log.warning("cell file %s is not reused, the cell is recomputed: %s", path, reason)
    return None


def pending_cells(cells: Iterable[dict], cells_dir: str | os.PathLike | None) -> list[int]:
    """Indices of the cells that have no reusable result in ``cells_dir`` (see :func:`stale_reason`)."""
    return [i for i, c in enumerate(cells) if _read_done(None if cells_dir is None else Path(cells_dir), c) is None]


def _run_local(cells: list[dict], on_result: Callable[[int, dict], None], progress: bool, desc: str,
               workers: int | None = None) -> None:
    it = range(len(cells))
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc=desc, unit="cell")
    cache: dict = {}
    for i in it:
        on_result(i, run_cell(cells[i], cache))


_WORKER_CACHE: dict = {}


def _worker_init() -> None:
    import torch

    torch.set_num_threads(1)


def _worker_run(cell: dict) -> dict:
    return run_cell(cell, _WORKER_CACHE)


def _run_processes(cells: list[dict], on_result: Callable[[int, dict], None], progress: bool, desc: str,
                   workers: int | None = None) -> None:
    """Cells in a pool of ``workers`` processes (default: one per CPU), one torch thread each."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    n = max(1, min(workers or os.cpu_count() or 1, len(cells)))
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(cells), desc=desc, unit="cell")
    with ProcessPoolExecutor(n, mp_context=mp.get_context("spawn"), initializer=_worker_init) as pool:
        futures = {pool.submit(_worker_run, c): i for i, c in enumerate(cells)}
        for fut in as_completed(futures):
            on_result(futures[fut], fut.result())
            if bar is not None:
                bar.update()
    if bar is not None:
        bar.close()


def _ray_cell_task(cell: dict, refs: dict, cell_fn: Callable | None) -> dict:
    """Body of one Ray task (runs on a worker): the cell with weight paths valid on this node."""
    import torch

    from ..ray_runtime import localize

    torch.set_num_threads(1)
    local = dict(cell)
    for k in PATH_FIELDS:
        local[k] = localize(cell.get(k), cell.get(f"{k}_sha256"), refs.get(k))
    res = (cell_fn or run_cell)(local, _WORKER_CACHE)
    res["cell"] = dict(cell)  # the driver's paths, whatever this node used
    return res


def _run_ray(cells: list[dict], on_result: Callable[[int, dict], None], progress: bool, desc: str,
             workers: int | None = None, *, ray_address: str | None = None, max_retries: int = 2,
             cell_fn: Callable | None = None) -> list[tuple[int, str, str]]:
    """Cells as Ray tasks (:func:`~torchrl_daecrit.ray_runtime.run_tasks`); returns the failures.

    Each task runs :func:`run_cell` (the local executor's code path) on one
    worker CPU with one torch thread. Weight files travel through the object
    store (:func:`~torchrl_daecrit.ray_runtime.ship_files`, once per SHA-256),
    so the workers need no shared filesystem; a result's ``cell`` is always the
    driver's cell. ``workers``: CPUs of a local runtime started here;
    ``ray_address``: a running cluster instead; ``cell_fn(cell, cache) ->
    result`` replaces :func:`run_cell` in the tasks (tests inject failures).
    """
    from ..ray_runtime import ensure_ray, run_tasks, ship_files

    if not isinstance(max_retries, int) or isinstance(max_retries, bool) or max_retries < 0:
        raise ConfigError(f"max_retries={max_retries!r} must be an integer >= 0")
    ray = ensure_ray(ray_address, workers)
    files: dict[str, str] = {}
    for c in cells:
        for k in PATH_FIELDS:
            if c.get(k) and c.get(f"{k}_sha256"):
                files.setdefault(c[f"{k}_sha256"], c[k])
    refs = ship_files(ray, files)
    args = [(c, {k: refs.get(c.get(f"{k}_sha256")) for k in PATH_FIELDS}, cell_fn) for c in cells]
    return run_tasks(_ray_cell_task, args, on_result, max_retries=max_retries, progress=progress, desc=desc)


#: name -> ``fn(cells, on_result(i, result), progress, desc, workers, **options)``; each result is
#: passed on as soon as it is done; ``fn`` may return failures ``[(i, error, detail)]``.
#: ``local``: this process, in order; ``processes``: a local process pool; ``ray``: Ray tasks.
EXECUTORS: dict[str, Callable] = {"local": _run_local, "processes": _run_processes, "ray": _run_ray}
#: Keyword options only the ``ray`` executor takes (see :func:`run_cells`).
_RAY_OPTIONS = ("ray_address", "max_retries", "cell_fn")


class CellsFailed(RuntimeError):
    """Some cells still failed after their retries; the others are done (and written).

    Attributes:
        failures: one dict per failed cell, in cell order: ``index``, ``key``,
            ``cell``, ``error`` (one line), ``detail`` (full text).
        results: the results in cell order, ``None`` for the failed cells.
    """

    def __init__(self, failures: list[dict], results: list[dict | None]):
        self.failures, self.results = failures, results
        done = sum(r is not None for r in results)
        super().__init__(f"{len(failures)} of {len(results)} cells failed ({done} done); "
                         + "; ".join(f"{f['key']}: {f['error']}" for f in failures))

    def report(self) -> str:
        """Human-readable lines: which cells failed and why."""
        lines = [f"{len(self.failures)} of {len(self.results)} cells failed after their retries "
                 f"({sum(r is not None for r in self.results)} done and kept):"]
        for f in self.failures:
            c = f["cell"]
            what = (f"planner={c.get('planner')} defense={c.get('defense')} attack={c.get('attack')} "
                    f"obstacles={c.get('obstacles')} seed={c.get('seed')} set={c.get('set')}")
            lines.append(f"  {f['key']} ({what}): {f['error']}")
        return "\n".join(lines)

    def to_dict(self) -> dict:
        return {"failed": len(self.failures), "cells": len(self.results),
                "done": sum(r is not None for r in self.results), "failures": self.failures}


def run_cells(
    cells: list[dict],
    executor: str = "local",
    cells_dir: str | os.PathLike | None = None,
    progress: bool = False,
    desc: str = "cells",
    workers: int | None = None,
    **options,
) -> list[dict]:
    """Run ``cells``; returns their results in the order of ``cells``.

    Args:
        cells: from :func:`make_cell`.
        executor: one of :data:`EXECUTORS`.
        cells_dir: folder of the per-cell result files (finished cells found
            there are not re-run; new results are written there atomically), or
            ``None`` to keep nothing.
        progress: show a progress bar.
        desc: label of the progress bar.
        workers: processes of the ``processes`` executor, CPUs of the local
            runtime of the ``ray`` executor (default: one per CPU).
        **options: ``ray`` executor only: ``ray_address`` (a cluster's address;
            default a local runtime), ``max_retries`` (default 2) and ``cell_fn``
            (``cell_fn(cell, cache) -> result`` run by each task instead of
            :func:`run_cell`).

    Raises:
        CellsFailed: cells that failed after their retries (the others are done).
    """
    if executor not in EXECUTORS:
        raise ConfigError(f"unknown executor {executor!r}; valid: {', '.join(EXECUTORS)}")
    unknown = [k for k in options if k not in _RAY_OPTIONS]
    if unknown:
        raise ConfigError(f"unknown run_cells option(s) {unknown}; valid: {', '.join(_RAY_OPTIONS)}")
    if executor != "ray":
        given = [k for k, v in options.items() if v is not None]
        if given:
            raise ConfigError(f"{', '.join(given)} only apply to executor='ray', not {executor!r}")
        options = {}
    folder = None if cells_dir is None else Path(cells_dir)
    results: list[dict | None] = [_read_done(folder, c, warn=True) for c in cells]
    todo = [i for i, r in enumerate(results) if r is None]

    def on_result(j: int, res: dict) -> None:
        i = todo[j]
        results[i] = res
        if folder is not None:
            atomic_write_json(folder / f"{res['key']}.json", res, indent=None)

    failed = []
    if todo:
        opts = {k: v for k, v in options.items() if v is not None}
        failed = EXECUTORS[executor]([cells[i] for i in todo], on_result, progress, desc, workers, **opts) or []
    if failed:
        failures = [{"index": todo[j], "key": cell_key(cells[todo[j]]), "cell": dict(cells[todo[j]]),
                     "error": err, "detail": detail} for j, err, detail in failed]
        raise CellsFailed(failures, results)
    return results  # type: ignore[return-value]
