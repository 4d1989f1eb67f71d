"""``daecrit train RECIPE --seeds 0,1,2``: one training run per seed, locally or as Ray tasks.

Each seed is the recipe with ``seed=<s>`` (an ordinary, single-process
:class:`~.value_rl.ValueTrainer` run) in ``OUT/seed_<s>/``, laid out as any run
directory. ``OUT/seeds.json`` then reports, across seeds, the mean and SD (ddof
1, the evaluation's statistics) of the final evaluation's metrics and of each
validation round's metrics. A seed whose run directory already holds a finished
run of the same config is read back, not re-trained; a seed with a checkpoint
but no result resumes from it (so a retried Ray task continues where its worker
died). With ``executor="ray"`` each seed is one task (one CPU, retried up to
``max_retries`` times); its run directory must be on a filesystem the worker
sees (on a cluster: a shared one), as must a recipe's own weight paths; the
shipped default weights travel with the task (:func:`_seed_task`). The tasks run
on the package's one Ray task loop, :func:`torchrl_daecrit.ray_runtime.run_tasks`
(the evaluation cells' ``ray`` executor runs on it too).
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import yaml

from .. import __version__
from ..checkpoint_io import atomic_write_json
from ..errors import ConfigError
from .config import load_recipe

__all__ = ["parse_seeds", "train_seeds", "seed_statistics", "SeedsFailed", "SUMMARY_METRICS"]

#: Metrics summarised across seeds (those ValueTrainer.validate reports).
SUMMARY_METRICS = ("success", "collision", "timeout", "nav_time")


class SeedsFailed(RuntimeError):
    """Some seeds' runs failed (after their retries); the summary covers the others."""

    def __init__(self, failures: list[dict], summary_path: Path):
        self.failures, self.summary_path = failures, summary_path
        super().__init__(f"{len(failures)} seed run(s) failed: "
                         + "; ".join(f"seed {f['seed']}: {f['error']}" for f in failures)
                         + f" (the others are summarised in {summary_path})")


def parse_seeds(text: str | list) -> list[int]:
    """``"0,1,2"`` -> ``[0, 1, 2]``; ConfigError naming a bad or repeated seed."""
    items = text if isinstance(text, list) else [t.strip() for t in str(text).split(",")]
    seeds = []
    for t in items:
        try:
            s = int(t)
        except (TypeError, ValueError):
            raise ConfigError(f"--seeds {text!r}: {t!r} is not an integer (use e.g. --seeds 0,1,2)") from None
        if s < 0:
            raise ConfigError(f"--seeds {text!r}: seed {s} must be >= 0")
        if s in seeds:
            raise ConfigError(f"--seeds {text!r}: seed {s} is listed twice")
        seeds.append(s)
    if not seeds:
        raise ConfigError("--seeds needs at least one seed, e.g. --seeds 0,1,2")
    return seeds


def _stat(vals: list) -> dict:
    from ..evaluation.protocol import mean_sd

    mean, sd = mean_sd(vals)
    return {"mean": mean, "sd": sd, "per_seed": vals}


def seed_statistics(seeds: list[int], metas: dict[int, dict]) -> dict:
    """Mean/SD across seeds of the final evaluation and of each validation round (pure).

    Args:
        seeds: the seeds, in report order.
        metas: seed -> its run's ``metrics.json`` content (seeds missing here count as absent).
    """
    have = [s for s in seeds if s in metas]
    final = {m: _stat([metas[s]["final_eval"].get(m) for s in have]) for m in SUMMARY_METRICS}
    episodes = sorted({v["episode"] for s in have for v in metas[s].get("validation", [])})
    validation = []
    for ep in episodes:
        per = {s: next((v for v in metas[s]["validation"] if v["episode"] == ep), {}) for s in have}
        validation.append({"episode": ep, **{m: _stat([per[s].get(m) for s in have]) for m in SUMMARY_METRICS}})
    return {"seeds": have, "final_eval": final, "validation": validation}


def _finished(run_dir: Path, cfg: dict) -> dict | None:
    """The run's metrics if ``run_dir`` holds a finished run of ``cfg``; ConfigError if it holds another config."""
    saved = run_dir / "config.yaml"
    if not saved.is_file():
        return None
    if yaml.safe_load(saved.read_text()) != cfg:
        raise ConfigError(f"run directory {str(run_dir)!r} holds a run of a different config; "
                         "choose another --out or remove it")
    metrics = run_dir / "metrics.json"
    return json.loads(metrics.read_text()) if metrics.is_file() else None


def _train_one(cfg: dict, run_dir: str, quiet: bool = True) -> dict:
    """Train (or resume) one seed's run; returns its ``metrics.json`` content.

    The seed's folder holds nothing or an unfinished run of this very config
    (:func:`_finished` checked it), so the run resumes: from its
    ``train_state.pt`` if there is one, else from the start.
    """
    from .value_rl import ValueTrainer

    return ValueTrainer(cfg, Path(run_dir), quiet=quiet, resume=True).run()


def _defense_file(cfg: dict) -> Path | None:
    from ..defenses.registry import defense_weights_file

    return defense_weights_file(cfg["defense"]["name"], cfg["defense"]["checkpoint"])


def _seed_task(cfg: dict, run_dir: str, weights: dict) -> dict:
    """Body of one Ray task: make sure the defense weights are there, then :func:`_train_one`.

    The config is never changed (the run directory records the driver's): a
    recipe's own weight path must be readable on the node (a shared
    filesystem, like the run directories); the shipped default (``checkpoint:
    null``) is written into this node's copy of the package from the driver's
    bytes when it is missing there.
    """
    from ..ray_runtime import write_shipped
    from ..resources import file_sha256

    if weights:
        explicit = cfg["defense"]["checkpoint"]
        path = Path(explicit) if explicit else _defense_file(cfg)
        if not (path.is_file() and file_sha256(path) == weights["sha"]):
            if explicit:
                raise FileNotFoundError(
                    f"defense checkpoint {explicit!r} is missing on this node or differs from the driver's copy; "
                    "on a cluster put the recipe's weight files (like the run directories) on a filesystem every "
                    "node shares")
            write_shipped(path, weights["ref"])
    return _train_one(cfg, run_dir)


def _run_ray(jobs: dict, ray_address, workers, max_retries) -> tuple[dict, list]:
    """The seeds' runs as Ray tasks on the package's one task loop (:func:`~torchrl_daecrit.ray_runtime.run_tasks`)."""
    from ..ray_runtime import ensure_ray, run_tasks
    from ..resources import file_sha256

    ray = ensure_ray(ray_address, workers)
    shipped: dict = {}
    seeds, args = [], []
    for s, (cfg, run_dir) in jobs.items():
        f = _defense_file(cfg)
        weights = {}
        if f is not None and f.is_file():
            sha = file_sha256(f)
            if sha not in shipped:
                shipped[sha] = ray.put(f.read_bytes())
            weights = {"path": str(f), "sha": sha, "ref": shipped[sha]}
        seeds.append(s)
        args.append((cfg, str(run_dir), weights))
    metas: dict = {}

    def on_result(i: int, meta: dict) -> None:
        metas[seeds[i]] = meta

    failed = run_tasks(_seed_task, args, on_result, max_retries=max_retries, desc="seeds")
    failures = [{"seed": seeds[i], "error": line, "detail": detail} for i, line, detail in failed]
    return metas, failures


def train_seeds(recipe: str | Path, overrides: list[str], seeds: list[int], out: str | Path | None = None,
                executor: str = "local", workers: int | None = None, ray_address: str | None = None,
                max_retries: int = 1, quiet: bool = True, command: str = "") -> dict:
    """Train one run per seed and summarise them; returns the summary (also ``OUT/seeds.json``).

    Args:
        recipe: a value-training recipe (``recipes/*.yaml``).
        overrides: ``key=value`` overrides applied to every seed (``seed`` is set per run).
        seeds: from :func:`parse_seeds`.
        out: parent folder of the run directories (default ``runs/<recipe name>``).
        executor: ``local`` (one run after the other, in this process) or ``ray``.
        workers: CPUs of a local Ray runtime (default ``os.cpu_count()``).
        ray_address: a running Ray cluster's address (default: a local runtime).
        max_retries: retries of a failed Ray task (it resumes from the run's last checkpoint).
        quiet: no progress bars (local executor).
        command: the command line, recorded in the summary.

    Raises:
        SeedsFailed: some runs failed; the summary of the others is written first.
    """
    if executor not in ("local", "ray"):
        raise ConfigError(f"executor={executor!r} is not allowed for --seeds; valid: local, ray")
    if ray_address is not None and executor != "ray":
        raise ConfigError(f"ray_address={ray_address!r} needs executor 'ray', not {executor!r}")
    if isinstance(max_retries, bool) or not isinstance(max_retries, int) or max_retries < 0:
        raise ConfigError(f"max_retries={max_retries!r} must be an integer >= 0")
    if any(o.split("=", 1)[0].strip() == "seed" for o in overrides):
        raise ConfigError("a seed=... override cannot be combined with --seeds (each run sets its own seed)")
    seeds = parse_seeds(seeds)
    cfgs = {s: load_recipe(recipe, [*overrides, f"seed={s}"]) for s in seeds}  # every error before any run
    name = cfgs[seeds[0]]["name"]
    out = Path(out) if out is not None else Path("runs") / name
    run_dirs = {s: out / f"seed_{s}" for s in seeds}
    metas, reused = {}, []
    for s in seeds:
        done = _finished(run_dirs[s], cfgs[s])
        if done is not None:
            metas[s] = done
            reused.append(s)
    jobs = {s: (cfgs[s], run_dirs[s]) for s in seeds if s not in metas}
    t0 = time.perf_counter()
    failures: list[dict] = []
    if jobs and executor == "ray":
        from ..ray_runtime import require_ray

        require_ray()
        new, failures = _run_ray(jobs, ray_address, workers, max_retries)
        metas.update(new)
    else:
        for s, (cfg, run_dir) in jobs.items():
            metas[s] = _train_one(cfg, str(run_dir), quiet=quiet)
    summary = {
        "recipe": name, "recipe_file": str(recipe), "overrides": list(overrides), "command": command,
        "version": __version__, "seeds_requested": seeds, "runs": {str(s): str(run_dirs[s]) for s in seeds},
        "seeds_trained": sorted(jobs.keys() - {f["seed"] for f in failures}), "seeds_reused": reused,
        "wall_time_s": time.perf_counter() - t0, "failures": failures,
        **seed_statistics(seeds, metas),
    }
    out.mkdir(parents=True, exist_ok=True)
    path = out / "seeds.json"
    atomic_write_json(path, summary)
    if failures:
        raise SeedsFailed(failures, path)
    summary["path"] = str(path)
    return summary
