"""Training cost: seconds per RL episode against a fixed yardstick, this code and an older commit.

    python scripts/bench_train.py --json out/bench_train.json [--episodes 64] [--baseline-commit SHA]
    python scripts/bench_train.py --json out/bench_train.json --from-run runs/crit_lstm_fast
    python scripts/bench_train.py --json out/bench_train_sarl.json --recipe sarl_fast --no-async
    python scripts/bench_train.py --json out/update_t2.json --recipe sarl_fast --update-only --threads 2

``--recipe`` picks the fast recipe whose net, env and settings the RL stages and the update use
(default ``crit_lstm_fast``; e.g. ``sarl_fast`` for SARL).

One run measures, each in a fresh subprocess (one torch thread; ``--threads N`` gives the package's
cases N, e.g. both cores on the updates, while the yardstick stays on one):

* the **reference** batch: forward + backward + SGD of a plain ``nn.LSTM(13, 50)`` +
  MLP(56 -> 150 -> 100 -> 100 -> 1) on a pre-built batch of 100 states x 10 obstacles. It
  does not depend on the package, so it stays the same yardstick when our network or
  loop changes; it is timed before and after every case (a case's ratio uses the mean);
* one SGD update of the package's ``Learner`` (batch 100, 10 obstacle slots with 1..10 real,
  a 5,000-transition buffer) in blocks alternating with reference blocks;
* short value-RL stages (after a small imitation warm-up) at the paper's update ratio (100
  batches of 100 per episode), at the fast recipes' (10) and, for this code, at the paper's
  ratio with ``rl.async=true``: s/episode with everything included (sampling, updates,
  logging) and the ratio s/episode / reference batch;
* with ``--baseline-commit SHA``: the same cases on a ``git worktree`` of that commit (its
  package on ``PYTHONPATH``), e.g. the commit before a speed change.

The machine is shared: ``os.getloadavg()`` is recorded before and after every subprocess;
compare ratios measured in the same run. ``--from-run`` adds a finished run's wall times
(its ``metrics.json``).
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def reference_batch_s(blocks: int = 5, per_block: int = 50) -> dict:
    """Median seconds per forward + backward + SGD batch of the plain LSTM + MLP yardstick (one torch
    thread, whatever ``--threads`` says: the yardstick does not change)."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return _reference_batch_s(blocks, per_block)
    finally:
        torch.set_num_threads(threads)


def _reference_batch_s(blocks: int, per_block: int) -> dict:
    import torch
    from torch import nn

    torch.manual_seed(0)
    lstm = nn.LSTM(13, 50)
    mlp = nn.Sequential(nn.Linear(56, 150), nn.ReLU(), nn.Linear(150, 100), nn.ReLU(), nn.Linear(100, 100),
                        nn.ReLU(), nn.Linear(100, 1))
    opt = torch.optim.SGD([*lstm.parameters(), *mlp.parameters()], lr=1e-3, momentum=0.9)
    seq, self_state, target = torch.randn(10, 100, 13), torch.randn(100, 6), torch.randn(100, 1)

    def batch():
        out, _ = lstm(seq)
        loss = nn.functional.mse_loss(mlp(torch.cat([self_state, out[-1]], -1)), target)
        opt.zero_grad()
        loss.backward()
        opt.step()

    for _ in range(20):
        batch()
    times = []
    for _ in range(blocks):
        t0 = time.perf_counter()
        for _ in range(per_block):
            batch()
        times.append((time.perf_counter() - t0) / per_block)
    return {"median_s": statistics.median(times), "blocks_s": times}


def measure(batches: int, episodes: int, batch: int, extra: list[str], recipe: str = "crit_lstm_fast",
            threads: int = 1) -> dict:
    import torch
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from torchrl_daecrit.resources import recipe_path
    from torchrl_daecrit.training.config import load_recipe
    from torchrl_daecrit.training.value_rl import ValueTrainer

    cfg = load_recipe(recipe_path(recipe), [
        "imitation.episodes=64", "imitation.epochs=1", f"rl.episodes={episodes}", f"rl.batches_per_episode={batches}",
        f"env.batch={batch}", "validation.every=0", "final_eval.cases=0", f"checkpoint.every={10 * episodes}", *extra,
    ])
    with tempfile.TemporaryDirectory() as tmp:
        tr = ValueTrainer(cfg, tmp, quiet=True)
        torch.set_num_threads(threads)  # the trainer sets one thread; --threads overrides it here
        tr._imitation()
        t0 = time.perf_counter()
        tr._rl()
        wall = time.perf_counter() - t0
        tr.logger.experiment.flush()
        ea = EventAccumulator(str(Path(tmp) / "tb"))
        ea.Reload()
        tags = set(ea.Tags()["scalars"])
        mean = lambda tag: (sum(e.value for e in ea.Scalars(tag)) / len(ea.Scalars(tag))  # noqa: E731
                            if tag in tags else None)
        return {
            "batches_per_episode": batches,
            "overrides": extra,
            "env_batch": batch,
            "episodes": tr.state["episodes"],
            "updates": tr.state["updates"],
            "wall_s": wall,
            "s_per_episode": wall / tr.state["episodes"],
            "sample_s_per_episode": mean("train/sample_s_per_episode"),
            "update_s_per_episode": mean("train/update_s_per_episode"),
            "policy_lag_updates_mean": mean("train/policy_lag_updates"),
            "il_total_s_for_64_episodes": tr.state.get("il_total_s"),
        }


def _observations(batch: int, n: int, g):
    import torch

    from torchrl_daecrit import keys as K

    robot = torch.cat([torch.randn(batch, 4, generator=g), torch.full((batch, 1), 0.3),
                       torch.randn(batch, 2, generator=g) * 4, torch.ones(batch, 1),
                       torch.rand(batch, 1, generator=g) * 6], -1)
    count = torch.randint(1, n + 1, (batch, 1), generator=g)  # 1..n real obstacles, as env.obstacles [1, 10]
    return {K.ROBOT_STATE: robot, K.OBS_POS: torch.randn(batch, n, 2, generator=g) * 3,
            K.OBS_VEL: torch.randn(batch, n, 2, generator=g), K.OBS_RADIUS: torch.full((batch, n), 0.3),
            K.OBS_MASK: torch.arange(n) < count}


def update_batch_s(blocks: int = 5, per_block: int = 40, recipe: str = "crit_lstm_fast") -> dict:
    """One SGD update of the package's ``Learner`` (batch 100, 10 obstacle slots, 1..10 real) on a
    5,000-transition buffer, timed in blocks alternating with reference blocks (same load)."""
    import torch
    from tensordict import TensorDict

    from torchrl_daecrit import keys as K
    from torchrl_daecrit.resources import recipe_path
    from torchrl_daecrit.training.config import load_recipe
    from torchrl_daecrit.training.learner import Learner

    torch.manual_seed(0)
    lr = Learner(load_recipe(recipe_path(recipe), ["rl.capacity=5000"]))
    g = torch.Generator().manual_seed(0)
    nxt = _observations(5000, 10, g)
    nxt[K.REWARD] = torch.randn(5000, 1, generator=g) * 0.1
    nxt[K.TERMINATED] = torch.rand(5000, 1, generator=g) < 0.05
    data = TensorDict({**_observations(5000, 10, g), "next": nxt}, batch_size=[5000])
    (lr.extend if hasattr(lr, "extend") else lr.rb.extend)(data)
    lr.copy_to_target()
    lr.sgd_steps(10)
    ours, ref = [], []
    for _ in range(blocks):
        t0 = time.perf_counter()
        lr.sgd_steps(per_block)
        ours.append((time.perf_counter() - t0) / per_block)
        ref.append(reference_batch_s(blocks=1, per_block=per_block)["median_s"])
    return {"median_s": statistics.median(ours), "blocks_s": ours, "reference_blocks_s": ref,
            "reference_batches_per_update": statistics.median(a / b for a, b in zip(ours, ref))}


def worker(cases: list[dict], episodes: int, batch: int, recipe: str = "crit_lstm_fast", threads: int = 1) -> dict:
    """One code version's measurements (runs in its own process; ``threads`` torch threads for the
    package's cases, one for the yardstick)."""
    import torch

    torch.set_num_threads(threads)
    import torchrl_daecrit

    out = []
    ref_before = reference_batch_s()
    for c in cases:
        m = measure(c["batches"], episodes, batch, c["extra"], recipe, threads)
        ref_after = reference_batch_s()
        m["name"] = c["name"]
        # the yardstick timed just before and just after the case (the load changes over minutes)
        m["reference_batch_s"] = (ref_before["median_s"] + ref_after["median_s"]) / 2
        m["reference_batches_per_episode"] = m["s_per_episode"] / m["reference_batch_s"]
        out.append(m)
        ref_before = ref_after
    return {"package": str(Path(torchrl_daecrit.__file__).parent), "recipe": recipe, "torch_threads": threads,
            "update_batch": update_batch_s(recipe=recipe), "cases": out}


CASES = [
    {"name": "fast", "batches": 10, "extra": []},
    {"name": "paper", "batches": 100, "extra": []},
]
ASYNC_CASE = {"name": "paper_async", "batches": 100, "extra": ["rl.async=true"]}


def run_worker(root: Path, cases: list[dict], args) -> dict:
    env = dict(os.environ, PYTHONPATH=str(root), OMP_NUM_THREADS=str(args.threads))
    load_before = os.getloadavg()
    proc = subprocess.run(
        [sys.executable, str(Path(__file__).resolve()), "--worker", json.dumps(cases), "--episodes", str(args.episodes),
         "--batch", str(args.batch), "--recipe", args.recipe, "--threads", str(args.threads)],
        cwd=root, env=env, capture_output=True, text=True,
    )
    if proc.returncode != 0:
        raise RuntimeError(f"benchmark worker in {root} failed:\n{proc.stderr[-3000:]}")
    res = json.loads(proc.stdout.strip().splitlines()[-1])
    res["load_avg_before"], res["load_avg_after"] = load_before, os.getloadavg()
    return res


def git_head(root: Path) -> str | None:
    p = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True)
    return p.stdout.strip() or None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--json", default="out/bench_train.json")
    ap.add_argument("--episodes", type=int, default=64)
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--recipe", default="crit_lstm_fast", help="the fast recipe measured (default: crit_lstm_fast)")
    ap.add_argument("--baseline-commit", default=None, help="also measure this commit (a git worktree of it)")
    ap.add_argument("--no-async", action="store_true", help="skip the rl.async=true case")
    ap.add_argument("--from-run", default=None, help="a finished run directory to report")
    ap.add_argument("--update-only", action="store_true",
                    help="only the update batch against the yardstick (no RL stages, no baseline)")
    ap.add_argument("--threads", type=int, default=1,
                    help="torch threads for the package's cases (the yardstick always runs on one); default 1")
    ap.add_argument("--worker", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.threads < 1:
        ap.error(f"--threads must be >= 1, got {args.threads}")
    if args.worker is not None:
        print(json.dumps(worker(json.loads(args.worker), args.episodes, args.batch, args.recipe, args.threads)))
        return
    out: dict = {"machine": {"cpus": os.cpu_count(), "platform": platform.platform(), "load_avg_start": os.getloadavg()},
                 "episodes": args.episodes, "env_batch": args.batch, "recipe": args.recipe, "torch_threads": args.threads,
                 "commit": git_head(ROOT)}
    cases = [] if args.update_only else CASES + ([] if args.no_async else [ASYNC_CASE])
    out["current"] = run_worker(ROOT, cases, args)
    if args.baseline_commit and not args.update_only:
        with tempfile.TemporaryDirectory() as tmp:
            wt = Path(tmp) / "baseline"
            subprocess.run(["git", "worktree", "add", "--detach", str(wt), args.baseline_commit], cwd=ROOT, check=True,
                           capture_output=True)
            try:
                out["baseline"] = run_worker(wt, CASES, args)
                out["baseline"]["commit"] = git_head(wt)
            finally:
                subprocess.run(["git", "worktree", "remove", "--force", str(wt)], cwd=ROOT, capture_output=True)
    out["machine"]["load_avg_end"] = os.getloadavg()
    summary = {}
    for version in ("current", "baseline"):
        if version in out:
            for c in out[version]["cases"]:
                summary[f"{version}/{c['name']}"] = {
                    "s_per_episode": round(c["s_per_episode"], 4),
                    "reference_batches_per_episode": round(c["reference_batches_per_episode"], 1),
                }
            ub = out[version]["update_batch"]
            summary[f"{version}/update_batch"] = {"ms": round(ub["median_s"] * 1e3, 3),
                                                  "reference_batches": round(ub["reference_batches_per_update"], 2)}
    if "baseline" in out:
        cur = {c["name"]: c for c in out["current"]["cases"]}
        for c in out["baseline"]["cases"]:
            summary[f"speedup/{c['name']}"] = round(c["s_per_episode"] / cur[c["name"]]["s_per_episode"], 2)
    paper = next((c for c in out["current"]["cases"] if c["name"] == "paper"), None)
    if paper is not None:
        out["paper_scale_rl_30k_episodes_s_estimate"] = 30000 * paper["s_per_episode"]
    out["summary"] = summary
    if args.from_run:
        meta = json.loads((Path(args.from_run) / "metrics.json").read_text())
        out["run"] = {"dir": args.from_run, "recipe": meta["recipe"], "il_total_s": meta["il_total_s"],
                      "rl_wall_s": meta["wall_s_rl"], "episodes": meta["episodes"], "final_eval": meta["final_eval"]}
    print(json.dumps(summary, indent=1))
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
