"""The Ray runtime behind ``--executor ray`` (issue 10; docs/distributed.md).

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
holds other bytes) writes them to a per-node cache keyed by their SHA-256
(:func:`localize`).
"""
from __future__ import annotations

import logging
import os
import tempfile
from pathlib import Path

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
    "error_text",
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
        raise ValueError(f"num_cpus={num_cpus!r} must be an integer >= 1")
    if address is not None and (not isinstance(address, str) or not address.strip()):
        raise ValueError(f"ray address {address!r} must be a non-empty string like HOST:6379 or 'auto'")
    kw = init_kwargs(address, num_cpus)
    if ray.is_initialized():
        return ray
    if address is not None:
        check_reachable(address)
    try:
        ray.init(**kw)
    except ConnectionError as err:
        raise ValueError(f"cannot connect to the Ray cluster at {address!r} ({err}); start one with "
                         "`ray start --head` and pass the address it prints") from None
    _STARTED = True
    return ray


def check_reachable(address: str, timeout_s: float = 5.0) -> None:
    """Fail fast (ValueError) when a ``HOST:PORT`` address has nothing listening (Ray itself waits minutes)."""
    import socket

    host, sep, port = address.rpartition(":")
    if "://" in address or not sep or not port.isdigit():
        return  # "auto" or a scheme: left to ray.init
    try:
        socket.create_connection((host or "127.0.0.1", int(port)), timeout=timeout_s).close()
    except OSError as err:
        raise ValueError(f"cannot reach a Ray cluster at {address!r} ({err}); start one with `ray start --head` "
                         "and pass the address it prints") from None


def init_kwargs(address: str | None = None, num_cpus: int | None = None) -> dict:
    """The ``ray.init`` keyword arguments :func:`ensure_ray` uses (a local runtime, or ``address``)."""
    kw = dict(runtime_env=runtime_env(address), logging_level=logging.WARNING, log_to_driver=False)
    if address is None:  # "local": always a new runtime, never one left running on this machine
        kw.update(address="local", num_cpus=num_cpus or os.cpu_count() or 1, include_dashboard=False,
                  object_store_memory=LOCAL_OBJECT_STORE_BYTES)
    elif num_cpus is not None:
        raise ValueError(f"num_cpus={num_cpus} (--workers) is for a local Ray runtime; "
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


def _cache_dir() -> Path:
    return Path(tempfile.gettempdir()) / "daecrit-weights"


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
    from .evaluation.executors import file_sha256

    if path is None or sha is None or ref is None:
        return path
    if Path(path).is_file() and file_sha256(path) == sha:
        return path
    target = _cache_dir() / f"{sha}{Path(path).suffix}"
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
