"""Decision time of the one-step-lookahead planner per robot step (docs/benchmarks.md).

Times ``LookaheadPolicy`` (81 actions, one batched value-net forward) on seeded
synthetic circle-crossing-like scenes for each value net, batch size B and
obstacle count, with ``torch.set_num_threads(1)``. ``ms_per_decision`` is the
median wall time of one batched call divided by B (ms per robot per decision);
``cpu_ms_per_decision`` the same from the process CPU time (less sensitive to a
shared machine descheduling the run). ``pyrvo_reference`` is the bare pyrvo call loop
of one simulator with 6 and 11 agents (``scripts/bench_env.py``), measured in the same
run; ``ratios`` gives, per net and obstacle count, the largest B's time per decision
over B = 1's (docs/benchmarks.md: SARL at B = 256 <= 0.5).

Usage:
    python scripts/bench_planner.py --json out/bench_planner.json
    python scripts/bench_planner.py --quick --json /tmp/quick.json
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time

import torch
from tensordict import TensorDict

from torchrl_daecrit import keys as K
from torchrl_daecrit.models import VALUE_NETS, make_value_net
from torchrl_daecrit.planning import LookaheadPolicy

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_env import bench_pyrvo_loop  # noqa: E402


def make_scene(batch: int, obstacles: int, n_max: int, seed: int) -> TensorDict:
    """Robot and ``obstacles`` real obstacles (padded to ``n_max``) around a radius-4 circle."""
    g = torch.Generator().manual_seed(seed)
    rs = torch.zeros(batch, 9)
    rs[:, :2] = torch.rand(batch, 2, generator=g) * 6 - 3
    rs[:, 2:4] = torch.rand(batch, 2, generator=g) * 2 - 1
    rs[:, 4] = 0.3
    rs[:, 5:7] = torch.rand(batch, 2, generator=g) * 8 - 4
    rs[:, 7] = 1.0
    angle = torch.rand(batch, n_max, generator=g) * 2 * torch.pi
    radius = 4 * torch.rand(batch, n_max, generator=g).sqrt()
    pos = torch.stack([radius * angle.cos(), radius * angle.sin()], -1)
    vel = torch.rand(batch, n_max, 2, generator=g) * 2 - 1
    mask = (torch.arange(n_max) < obstacles).expand(batch, n_max).clone()
    return TensorDict(
        {
            K.ROBOT_STATE: rs,
            K.OBS_POS: pos,
            K.OBS_VEL: vel,
            K.OBS_RADIUS: torch.full((batch, n_max), 0.3),
            K.OBS_MASK: mask,
        },
        batch_size=[batch],
    )


def time_case(policy: LookaheadPolicy, td: TensorDict, repeats: int) -> tuple[list[float], float, list[float]]:
    """Wall times of ``repeats`` calls, process CPU time / wall time over them (< 1: descheduled)
    and the CPU time of each call."""
    policy(td.clone())  # warm-up
    times, cpus = [], []
    for _ in range(repeats):
        x = td.clone()
        start, cpu_start = time.perf_counter(), time.process_time()
        policy(x)
        times.append(time.perf_counter() - start)
        cpus.append(time.process_time() - cpu_start)
    return times, sum(cpus) / sum(times), cpus


def machine_info() -> dict:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(), "torch": torch.__version__}


def markdown_table(cases: list[dict]) -> str:
    """ms per decision, one row per (net, obstacles), one column per B."""
    batches = sorted({c["B"] for c in cases})
    lines = ["| net | obstacles | " + " | ".join(f"B = {b}" for b in batches) + " |"]
    lines.append("|---|---|" + "---|" * len(batches))
    rows: dict[tuple[str, int], dict[int, float]] = {}
    for c in cases:
        rows.setdefault((c["net"], c["obstacles"]), {})[c["B"]] = c["ms_per_decision"]
    for (net, n), by_b in rows.items():
        cells = [f"{by_b[b]:.2f}" if b in by_b else "" for b in batches]
        lines.append(f"| {net} | {n} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--json", required=True, help="output JSON path")
    parser.add_argument("--quick", action="store_true", help="tiny run: B in {1, 16}, 5 obstacles, 3 repeats")
    parser.add_argument("--nets", default=",".join(VALUE_NETS), help="comma-separated value nets")
    parser.add_argument("--batch", default="1,16,256", help="comma-separated batch sizes B")
    parser.add_argument("--obstacles", default="5,10,15", help="comma-separated obstacle counts")
    parser.add_argument("--n-max", type=int, default=None, help="padded slots (default: the obstacle count)")
    parser.add_argument("--robot-steps", type=int, default=512, help="robot decisions timed per case (>= 3 calls)")
    parser.add_argument("--max-batch", type=int, default=None, help="LookaheadPolicy max_batch (default: one forward)")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--markdown", action="store_true", help="also print a markdown table to stdout")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    torch.set_num_threads(args.threads)
    nets = [n for n in args.nets.split(",") if n]
    batches = [1, 16] if args.quick else [int(b) for b in args.batch.split(",")]
    counts = [5] if args.quick else [int(n) for n in args.obstacles.split(",")]
    for n in nets:
        if n not in VALUE_NETS:
            raise ValueError(f"unknown net {n!r}; valid: {sorted(VALUE_NETS)}")

    load_before = os.getloadavg()
    cases = []
    for net in nets:
        torch.manual_seed(args.seed)
        policy = LookaheadPolicy(make_value_net(net), max_batch=args.max_batch)
        for b in batches:
            for n in counts:
                n_max = max(n, args.n_max or n)
                td = make_scene(b, n, n_max, args.seed)
                repeats = 3 if args.quick else max(3, -(-args.robot_steps // b))
                times, cpu_over_wall, cpus = time_case(policy, td, repeats)
                med = statistics.median(times)
                case = {
                    "net": net,
                    "B": b,
                    "obstacles": n,
                    "n_max": n_max,
                    "ms_per_decision": 1e3 * med / b,
                    "min_ms_per_decision": 1e3 * min(times) / b,
                    "cpu_ms_per_decision": 1e3 * statistics.median(cpus) / b,
                    "ms_per_call": 1e3 * med,
                    "calls": repeats,
                    "cpu_over_wall": cpu_over_wall,
                    "max_batch": args.max_batch,
                }
                cases.append(case)
                sys.stderr.write(
                    f"{net:>9} B={b:<4} obstacles={n:<3} {case['ms_per_decision']:.3f} ms/decision"
                    f" (cpu/wall {cpu_over_wall:.2f})\n"
                )
    reference = [bench_pyrvo_loop(agents, 2000, 3) for agents in (6, 11)]
    for r in reference:
        sys.stderr.write(f"bare pyrvo loop, one simulator, {r['agents']:2d} agents: {r['steps_per_s']:.0f} steps/s\n")
    ratios = {}
    for net in nets:
        for n in counts:
            by_b = {c["B"]: c for c in cases if c["net"] == net and c["obstacles"] == n}
            if 1 in by_b and len(by_b) > 1:
                top = max(by_b)
                for key in ("ms_per_decision", "cpu_ms_per_decision"):
                    name = f"{net}_{n}_obstacles_B{top}_over_B1_{key}"
                    ratios[name] = by_b[top][key] / by_b[1][key]
                    sys.stderr.write(f"{name}: {ratios[name]:.3f}\n")
    machine = machine_info()
    machine.update(load_before=list(load_before), load_after=list(os.getloadavg()))
    out = {
        "cases": cases,
        "ratios": ratios,
        "pyrvo_reference": reference,
        "torch_threads": torch.get_num_threads(),
        "machine": machine,
        "argv": sys.argv[1:],
    }
    os.makedirs(os.path.dirname(os.path.abspath(args.json)), exist_ok=True)
    with open(args.json, "w") as f:
        json.dump(out, f, indent=2)
    if args.markdown:
        sys.stdout.write(markdown_table(cases) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
