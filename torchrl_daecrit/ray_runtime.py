"""The Ray runtime behind ``--executor ray`` (docs/distributed.md).

Ray is an optional extra (``pip install -e ".[distributed]"``) and is imported
only here, lazily: without it everything else runs single-process, and asking
for the Ray executor raises :class:`MissingExtra` naming the extra.

:func:`ensure_ray` reuses a runtime this process already has, else connects to
``address`` (a cluster head, ``host:6379`` or ``"auto"``) or starts a local
runtime with ``num_cpus`` CPUs (default ``os.cpu_count()``). What workers get
(:func:`runtime_env`): the environment variables of :data:`WORKER_ENV` (one
BLAS/OpenMP thread per task), and, on a cluster, this package's source as a
``py_modules`` entry so every node runs the driver's code. Weight files are
not assumed to exist on the workers: the driver puts each file's bytes in the
object store once (:func:`ship_files`) and a task whose path is missing (or
holds other bytes) writes them to a private per-user cache on its node, keyed
by their SHA-256 (:func:`localize`, :func:`weights_cache_dir`).

:func:`run_tasks` is the one Ray task loop of the package (submit, retry,
collect, report the failed tasks): the evaluation cells' ``ray`` executor and
multi-seed training both run on it. This module is core: it imports nothing
above it (no evaluation, no training), so both can build on it.
"""
from __future__ import annotations

import logging
import os
import stat
import tempfile
from pathlib import Path
from typing import Any, Callable, Sequence

from .errors import ConfigError
from .resources import file_sha256

__all__ = [
    "MissingExtra",
    "WORKER_ENV",
    "require_ray",
    "ensure_ray",
    "check_reachable",
    "init_kwargs",
    "shutdown_ray",
    "runtime_env",
    "ship_files",
    "localize",
    "write_shipped",
    "weights_cache_dir",
    "error_text",
    "run_tasks",
]

#: Environment of every Ray worker: one BLAS/OpenMP thread per task (each task holds one CPU).
WORKER_ENV = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
              "PYTHONWARNINGS": "ignore::DeprecationWarning,ignore::FutureWarning"}
#: Object-store size of a local runtime (results and weight files are small).
LOCAL_OBJECT_STORE_BYTES = 512 * 2**20
_INSTALL_HINT = 'pip install -e ".[distributed]"'
_STARTED = False  # whether ensure_ray started (or connected) the runtime this process holds


class MissingExtra(ImportError):
    """The optional ``distributed`` extra (ray) is not installed."""


def require_ray():
    """The ``ray`` module, or :class:`MissingExtra` naming the extra to install."""
    try:
        import ray
    except ImportError as err:
        raise MissingExtra(
            f"--executor ray needs the optional 'distributed' extra (ray is not installed: {err}); "
            f"install it with `{_INSTALL_HINT}` or use --executor local"
        ) from None
    return ray


def _package_dir() -> Path:
    return Path(__file__).resolve().parent


def runtime_env(address: str | None) -> dict:
    """The runtime_env of the job: :data:`WORKER_ENV`, plus this package's source on a cluster.

    A local runtime runs on this machine's interpreter and installation, so only
    the environment variables are needed; a cluster's nodes get the package
    (``py_modules``, ``__pycache__`` left out) and need its dependencies installed.
    """
    env: dict = {"env_vars": dict(WORKER_ENV)}
    if address is not None:
        env["py_modules"] = [str(_package_dir())]
        env["excludes"] = ["__pycache__", "*.pyc"]
    return env


def ensure_ray(address: str | None = None, num_cpus: int | None = None):
    """Make sure this process holds a Ray runtime; returns the ``ray`` module.

    Args:
        address: a running cluster's address (``host:6379`` from ``ray start
            --head``, or ``"auto"``); ``None`` starts a local runtime.
        num_cpus: CPUs of a local runtime (default ``os.cpu_count()``); not
            allowed with ``address`` (the cluster has its own).

    A runtime this process already holds (``ray.init`` called before, e.g. by a
    test fixture) is reused as it is.
    """
    global _STARTED
    ray = require_ray()
    if num_cpus is not None and (not isinstance(num_cpus, int) or isinstance(num_cpus, bool) or num_cpus < 1):
        raise ConfigError(f"num_cpus={num_cpus!r} must be an integer >= 1")
    if address is not None and (not isinstance(address, str) or not address.strip()):
        raise ConfigError(f"ray address {address!r} must be a non-empty string like HOST:6379 or 'auto'")
    kw = init_kwargs(address, num_cpus)
    if ray.is_initialized():
        return ray
    if address is not None:
        check_reachable(address)
    try:
        ray.init(**kw)
    except ConnectionError as err:
        raise ConfigError(f"cannot connect to the Ray cluster at {address!r} ({err}); start one with "
                         "`ray start --head` and pass the address it prints") from None
    _STARTED = True
    return ray


def check_reachable(address: str, timeout_s: float = 5.0) -> None:
    """Fail fast (ConfigError) when a ``HOST:PORT`` address has nothing listening (Ray itself waits minutes)."""
    import socket

    host, sep, port = address.rpartition(":")
    if "://" in address or not sep or not port.isdigit():
        return  # "auto" or a scheme: left to ray.init
    try:
        socket.create_connection((host or "127.0.0.1", int(port)), timeout=timeout_s).close()
    except OSError as err:
        raise ConfigError(f"cannot reach a Ray cluster at {address!r} ({err}); start one with `ray start --head` "
                         "and pass the address it prints") from None


def init_kwargs(address: str | None = None, num_cpus: int | None = None) -> dict:
    """The ``ray.init`` keyword arguments :func:`ensure_ray` uses (a local runtime, or ``address``)."""
    kw = dict(runtime_env=runtime_env(address), logging_level=logging.WARNING, log_to_driver=False)
    if address is None:  # "local": always a new runtime, never one left running on this machine
        kw.update(address="local", num_cpus=num_cpus or os.cpu_count() or 1, include_dashboard=False,
                  object_store_memory=LOCAL_OBJECT_STORE_BYTES)
    elif num_cpus is not None:
        raise ConfigError(f"num_cpus={num_cpus} (--workers) is for a local Ray runtime; "
                         f"the cluster at {address!r} has its own CPUs")
    else:
        kw["address"] = address
    return kw


def shutdown_ray() -> None:
    """Shut down the runtime if :func:`ensure_ray` started it (a reused one is left running)."""
    global _STARTED
    if not _STARTED:
        return
    import ray

    ray.shutdown()
    _STARTED = False


def ship_files(ray, files: dict[str, str]) -> dict[str, object]:
    """Put each weight file's bytes in the object store once: ``{sha256: path}`` -> ``{sha256: ref}``."""
    return {sha: ray.put(Path(path).read_bytes()) for sha, path in files.items()}


def weights_cache_dir() -> Path:
    """This user's private cache of shipped weight files on this node, created (mode 0700) if missing.

    ``$XDG_CACHE_HOME/torchrl-daecrit/weights`` (default ``~/.cache/...``), never a
    shared ``/tmp`` path another local user could create first. An existing
    folder is used only if it is a real directory (not a symlink), owned by this
    user and closed to group and others; otherwise :class:`ConfigError` names it.
    """
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    path = Path(base) / "torchrl-daecrit" / "weights"
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        path.mkdir(mode=0o700)
    except FileExistsError:
        pass
    else:
        os.chmod(path, 0o700)  # exactly 0700, whatever the umask
    st = os.lstat(path)
    uid = os.getuid() if hasattr(os, "getuid") else None
    if not stat.S_ISDIR(st.st_mode):
        raise ConfigError(f"weights cache {str(path)!r} is not a directory (a symlink or file); remove it")
    if uid is not None and st.st_uid != uid:
        raise ConfigError(f"weights cache {str(path)!r} is owned by uid {st.st_uid}, not by this user "
                          f"(uid {uid}); remove it")
    if uid is not None and st.st_mode & 0o077:
        raise ConfigError(f"weights cache {str(path)!r} has mode {stat.S_IMODE(st.st_mode):o}: group or others "
                          "can use it; run `chmod 700` on it or remove it")
    return path


def write_shipped(target: str | Path, ref) -> Path:
    """Write the shipped bytes ``ref`` to ``target`` atomically (temp file + ``os.replace``)."""
    import ray

    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", dir=target.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(ray.get(ref))
        os.replace(tmp, target)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return target


def localize(path: str | None, sha: str | None, ref) -> str | None:
    """A path on this node holding the file ``sha``: ``path`` itself if it has it, else a cached copy.

    Args:
        path: the driver's path of the file.
        sha: its SHA-256 (``None``: nothing to check, ``path`` is returned).
        ref: object-store reference of its bytes (from :func:`ship_files`).
    """
    if path is None or sha is None or ref is None:
        return path
    if Path(path).is_file() and file_sha256(path) == sha:
        return path
    target = weights_cache_dir() / f"{sha}{Path(path).suffix}"
    if not (target.is_file() and file_sha256(target) == sha):
        write_shipped(target, ref)
    return str(target)


def error_text(err: BaseException) -> tuple[str, str]:
    """``(one line, full text)`` of a task's error: the user exception inside a ``RayTaskError``,
    else the Ray error itself (e.g. ``WorkerCrashedError`` when the worker process died)."""
    cause = getattr(err, "cause", None)
    inner = cause if isinstance(cause, BaseException) else err
    lines = [ln.strip() for ln in str(inner).splitlines() if ln.strip()]
    line = f"{type(inner).__name__}: {lines[0] if lines else ''}"
    return line[:500], str(err)[-4000:]


def run_tasks(
    fn: Callable,
    args: Sequence[tuple],
    on_result: Callable[[int, Any], None],
    *,
    max_retries: int = 2,
    progress: bool = False,
    desc: str = "tasks",
) -> list[tuple[int, str, str]]:
    """The one Ray task loop: run ``fn(*args[i])`` as one Ray task per ``i``; returns the failed tasks.

    * **submit**: every task at once, each with ``num_cpus=1``; the runtime runs
      as many at a time as it has CPUs. ``fn`` must be importable (a module-level
      function; Ray pickles it by reference) and ``args`` picklable (object-store
      refs from ``ray.put`` / :func:`ship_files` travel as they are).
    * **retry**: a task whose worker process dies (crash, ``os._exit``, OOM
      kill) or whose ``fn`` raises is retried up to ``max_retries`` times
      (``retry_exceptions=True``).
    * **collect**: ``on_result(i, value)`` is called in this process as each
      task finishes, in completion order (write results as they arrive there).
    * **report**: a task that still fails does not stop the others; it is
      returned as ``(i, one-line error, full text)`` (:func:`error_text`),
      sorted by ``i``. An empty list means every task succeeded.

    If this process is interrupted (or ``on_result`` raises), the tasks still
    pending are cancelled and the exception propagates.

    Args:
        fn: the task body, ``fn(*args[i]) -> value``.
        args: one tuple of positional arguments per task.
        on_result: ``on_result(i, value)`` for each successful task.
        max_retries: retries of a failed task (integer >= 0) before it counts as failed.
        progress: show a progress bar (one step per finished task).
        desc: label of the progress bar.

    Needs a runtime: call :func:`ensure_ray` first.
    """
    if not isinstance(max_retries, int) or isinstance(max_retries, bool) or max_retries < 0:
        raise ConfigError(f"max_retries={max_retries!r} must be an integer >= 0")
    ray = require_ray()
    if not ray.is_initialized():
        raise RuntimeError("run_tasks needs a Ray runtime: call ensure_ray() first")
    task = ray.remote(num_cpus=1, max_retries=max_retries, retry_exceptions=True)(fn)
    pending = {task.remote(*a): i for i, a in enumerate(args)}
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(pending), desc=desc, unit="task")
    failures: list[tuple[int, str, str]] = []
    try:
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                i = pending.pop(ref)
                try:
                    value = ray.get(ref)
                except Exception as err:  # noqa: BLE001 - a failed task is reported, the others go on
                    failures.append((i, *error_text(err)))
                else:
                    on_result(i, value)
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
