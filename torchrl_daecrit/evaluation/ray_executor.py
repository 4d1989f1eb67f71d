"""The ``ray`` executor of :func:`~.executors.run_cells`: one Ray task per cell (issue 10).

Each task runs :func:`~.executors.run_cell` (the local executor's code path) on
one worker CPU with one torch thread and returns the same per-cell JSON; the
driver writes each result atomically as it arrives (``run_cells``'
``on_result``). A task whose worker dies, or whose cell raises, is retried up
to ``max_retries`` times (``retry_exceptions=True``); a cell that still fails is
returned as a failure and the others carry on. Weight files travel through the
object store (:func:`~torchrl_daecrit.ray_runtime.ship_files`), so the workers
need no shared filesystem; a result's ``cell`` is always the driver's cell.
"""
from __future__ import annotations

from typing import Callable

from .executors import _PATH_FIELDS, run_cell

__all__ = ["run_ray"]

_WORKER_CACHE: dict = {}  # per worker process: loaded planners, reused across its tasks


def _cell_task(cell: dict, refs: dict, cell_fn: Callable | None) -> dict:
    """Body of one Ray task (runs on a worker)."""
    import torch

    from ..ray_runtime import localize

    torch.set_num_threads(1)
    local = dict(cell)
    for k in _PATH_FIELDS:
        local[k] = localize(cell.get(k), cell.get(f"{k}_sha256"), refs.get(k))
    res = (cell_fn or run_cell)(local, _WORKER_CACHE)
    res["cell"] = dict(cell)  # the driver's paths, whatever this node used
    return res


def run_ray(
    cells: list[dict],
    on_result: Callable[[int, dict], None],
    progress: bool,
    desc: str,
    workers: int | None = None,
    *,
    ray_address: str | None = None,
    max_retries: int = 2,
    cell_fn: Callable | None = None,
) -> list[tuple[int, str, str]]:
    """Run ``cells`` as Ray tasks; returns the failures ``(index, one-line error, full text)``.

    Args:
        cells, on_result, progress, desc: as for the other executors.
        workers: CPUs of a local runtime started here (default ``os.cpu_count()``).
        ray_address: a running cluster's address; ``None`` starts (or reuses) a local runtime.
        max_retries: retries of a failed task (worker death or exception) before it counts as failed.
        cell_fn: what each task runs, ``cell_fn(cell, cache) -> result`` (default
            :func:`~.executors.run_cell`; tests wrap it to inject failures).
    """
    from ..ray_runtime import ensure_ray, error_text, ship_files

    if not isinstance(max_retries, int) or isinstance(max_retries, bool) or max_retries < 0:
        raise ValueError(f"max_retries={max_retries!r} must be an integer >= 0")
    ray = ensure_ray(ray_address, workers)
    files: dict[str, str] = {}
    for c in cells:
        for k in _PATH_FIELDS:
            if c.get(k) and c.get(f"{k}_sha256"):
                files.setdefault(c[f"{k}_sha256"], c[k])
    refs = ship_files(ray, files)
    task = ray.remote(num_cpus=1, max_retries=max_retries, retry_exceptions=True)(_cell_task)
    pending = {task.remote(c, {k: refs.get(c.get(f"{k}_sha256")) for k in _PATH_FIELDS}, cell_fn): i
               for i, c in enumerate(cells)}
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(cells), desc=desc, unit="cell")
    failures: list[tuple[int, str, str]] = []
    try:
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                i = pending.pop(ref)
                try:
                    res = ray.get(ref)
                except Exception as err:  # noqa: BLE001 - a failed cell is reported, the others go on
                    failures.append((i, *error_text(err)))
                else:
                    on_result(i, res)
                if bar is not None:
                    bar.update()
    except BaseException:
        for ref in pending:
            ray.cancel(ref, force=True)
        raise
    finally:
        if bar is not None:
            bar.close()
    return sorted(failures)
