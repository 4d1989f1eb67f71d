"""Compare two evaluation runs that differ only in ``--orca-backend``, case by case, and trace why.

Reads the cell caches of two runs (``daecrit reproduce TABLE --out A`` and the same with
``--orca-backend torch --out B``, docs/evaluation.md), pairs the cells whose configuration is the
same apart from the backend, and lists every case whose outcome differs. With ``--trace`` it
re-runs each such case's test set under both backends and follows the differing case step by
step. At every decision it records the true world state (robot and obstacle positions) and the
action the robot picks (one of the 81), and reports:

* ``first_state_diff_step`` and the state gap there: the first decision at which the worlds
  differ at all. RVO2 computes in float32 and the torch backend in float64, so this is usually
  step 1, at the 1e-7 m level;
* ``max_gap_before_action_flip_m``: the largest world gap before the robot's command first
  differs (the rounding-level difference the planner sees);
* ``first_action_diff_step`` and the two action indices there: where the planner's
  argmax over the 81 actions (Sec. IV-C, Eq. 4) first picks a different action;
* ``value_margin_at_flip``: the gap between the best and the second-best action value at that
  decision under the pyrvo run (a near tie shows that a rounding-level input difference was
  enough to flip the choice);
* ``jump``: the first decision at which the worlds are more than 1e-4 m apart, the gap before
  and there, the agent responsible and, for an obstacle, its ORCA velocity recomputed on the
  first run's state by a fresh pyrvo simulator and by the torch backend in float64 and float32
  (with its linearProgram3 and collision-branch flags);
* the two outcomes and the number of decisions of each episode.

The traced action is the first robot's (teams are traced through robot 0).

Usage::

    python scripts/compare_orca_backends.py OUT_PYRVO OUT_TORCH [--trace] [--json OUT.json]
"""
from __future__ import annotations

import argparse
import glob
import json
import sys
from pathlib import Path

import numpy as np
import torch
from torchrl.envs import TransformedEnv

from torchrl_daecrit import keys as K
from torchrl_daecrit.evaluation import executors, protocol
from torchrl_daecrit.evaluation.planners import make_planner

#: Left out when pairing cells: the backend, and the paths the cell key also leaves out (SHA-256 fields stay).
_IGNORED = ("orca_backend", *executors.PATH_FIELDS)


def _load(run_dir: str) -> dict[str, dict]:
    cells = {}
    files = sorted(glob.glob(str(Path(run_dir) / "cells" / "*.json")))
    if not files:
        raise SystemExit(f"no cells under {run_dir!r}/cells: pass the --out directory of a reproduce/sweep run")
    for f in files:
        data = json.loads(Path(f).read_text())
        cell = {k: v for k, v in data["cell"].items() if k not in _IGNORED}
        cells[json.dumps(cell, sort_keys=True)] = data
    return cells


def compare(dir_a: str, dir_b: str) -> dict:
    """Cells of ``dir_a`` and ``dir_b`` paired by configuration (backend and paths ignored)."""
    a, b = _load(dir_a), _load(dir_b)
    common = sorted(set(a) & set(b))
    differing = []
    for k in common:
        oa, ob = a[k]["outcomes"], b[k]["outcomes"]
        if oa == ob:
            continue
        cases = [i for i, (x, y) in enumerate(zip(oa, ob)) if x != y]
        differing.append({
            "cell": a[k]["cell"],
            "cases": cases,
            "outcomes_a": [oa[i] for i in cases],
            "outcomes_b": [ob[i] for i in cases],
            "success_a": a[k]["metrics"]["success"],
            "success_b": b[k]["metrics"]["success"],
        })
    return {"compared": len(common), "identical": len(common) - len(differing), "differing": differing,
            "only_a": len(set(a) - set(b)), "only_b": len(set(b) - set(a))}


class _Tracer:
    """A policy wrapper that records row ``row``'s world and the robot's action at every decision."""

    def __init__(self, policy, base_env, row: int):
        self.policy, self.base, self.row = policy, base_env, row
        self.states, self.obstacles, self.actions, self.margins = [], [], [], []

    def __call__(self, td):
        w, r = self.base._w, self.row
        if w.robot_done[r].all():
            return self.policy(td)
        m = int(self.base._orca.counts[r])
        self.states.append(np.concatenate([w.robot_pos[r].reshape(-1), w.obs_pos[r, :m].reshape(-1)]))
        self.obstacles.append((w.obs_pos[r, :m].copy(), w.obs_vel[r, :m].copy(), w.obs_goal[r, :m].copy()))
        out = self.policy(td)
        # _act hands the policy only the rows still running: find this row among them.
        running = np.flatnonzero(~w.robot_done.all(-1))
        j = int(np.searchsorted(running, r)) if out.batch_size[0] != self.base.B else r
        self.actions.append(int(out.get(K.ACTION)[j].reshape(-1)[0]))
        look = getattr(self.policy, "lookahead", None)
        if look is not None:  # the best and second-best action values of this row (Eq. 4)
            with torch.no_grad():
                q = look(*(out.get(k)[j : j + 1] for k in self.policy.in_keys))[2].reshape(-1).double()
            top = torch.topk(q, 2).values
            self.margins.append(float(top[0] - top[1]))
        else:
            self.margins.append(None)
        return out


def _orca_on_state(pos, vel, goal, agent: int, radius: float, max_speed: float, dt: float) -> dict:
    """Agent ``agent``'s ORCA velocity from one recorded state: a fresh pyrvo simulator, and the
    torch backend in float64 and float32 (with its linearProgram3 flag)."""
    import pyrvo

    from torchrl_daecrit.envs import orca as O, orca_torch as OT

    pos_t, vel_t = torch.from_numpy(pos)[None], torch.from_numpy(vel)[None]
    pref = O.preferred_velocity(pos_t, torch.from_numpy(goal)[None]).double()
    m = pos.shape[0]
    rad = torch.full((1, m), radius + O.RADIUS_PADDING, dtype=torch.float64)
    ms = torch.full((1, m), max_speed, dtype=torch.float64)
    mask = torch.ones(1, m, dtype=torch.bool)
    kw = O._torch_orca_kwargs(dt)
    v64, info = OT.orca_new_velocity(pos_t, vel_t, pref, rad, ms, mask, return_info=True, **kw)
    v32 = OT.orca_new_velocity(pos_t.float(), vel_t.float(), pref.float(), rad.float(), ms.float(), mask, **kw)
    sim = pyrvo.RVOSimulator(dt, *O.ORCA_PARAMS, radius + O.RADIUS_PADDING, max_speed)
    for x, y in pos.tolist():
        sim.add_agent((x, y))
    for i in range(m):
        sim.set_agent_velocity(i, tuple(vel[i].tolist()))
        sim.set_agent_pref_velocity(i, tuple(pref[0, i].tolist()))
    sim.do_step()
    pv = sim.get_agent_velocity(agent)
    out = {"pyrvo": [pv.x, pv.y], "torch_float64": v64[0, agent].tolist(), "torch_float32": v32[0, agent].double().tolist()}
    speeds = {k: float(np.hypot(*v)) for k, v in out.items()}
    return {"velocity": out, "speed": speeds, "linear_program_3": bool(info.lp3[0, agent]),
            "collision_branch": bool(info.collision[0, agent]), "half_planes": int(info.num_lines[0, agent])}


def trace_case(cell: dict, case: int, backends=("pyrvo", "torch"), jump_m: float = 1e-4) -> dict:
    """Re-run ``cell``'s test set under both backends and follow case ``case`` step by step.

    ``jump_m``: the world gap that marks where rounding-level differences (~1e-7 m) stop being
    rounding: the agent responsible and its ORCA velocity under each backend are reported there.
    """
    runs = {}
    for backend in backends:
        cfg = executors.cell_config({**cell, "orca_backend": backend})
        policy, mode = make_planner(cfg)
        env = protocol.make_eval_env(cfg, cfg.cases, mode, int(cell["set"]))
        base = env.base_env if isinstance(env, TransformedEnv) else env
        tracer = _Tracer(policy, base, case)
        res = protocol.run_cases(env, tracer, protocol.make_cases(cfg, int(cell["set"])), cfg.max_steps)
        runs[backend] = (tracer, res.outcomes[case], base)
    (ta, oa, env_a), (tb, ob, _) = runs[backends[0]], runs[backends[1]]
    n = min(len(ta.states), len(tb.states))
    gaps = [np.abs(ta.states[t] - tb.states[t]).reshape(-1, 2).max(-1) for t in range(n)]  # per agent, robot first
    gap = [float(g.max()) for g in gaps]
    first_state = next((t for t in range(n) if gap[t] > 0), None)
    flip = next((t for t in range(n) if ta.actions[t] != tb.actions[t]), None)
    jump = next((t for t in range(n) if gap[t] > jump_m), None)
    at_jump = None
    if jump is not None:
        agent = int(gaps[jump].argmax()) - env_a.K  # obstacle index (negative: one of the K robots, recorded first)
        at_jump = {"step": jump, "gap_m": gap[jump], "gap_before_m": gap[jump - 1], "agent": agent}
        if agent >= 0 and not cell.get("robot_visible"):
            pos, vel, goal = ta.obstacles[jump - 1]
            orca = env_a._orca
            at_jump["velocity_in_runs"] = {backends[0]: ta.obstacles[jump][1][agent].tolist(),
                                           backends[1]: tb.obstacles[jump][1][agent].tolist()}
            at_jump[f"{backends[0]}_state_before"] = {"pos": pos.tolist(), "vel": vel.tolist(), "goal": goal.tolist()}
            at_jump[f"recomputed_on_{backends[0]}_state"] = _orca_on_state(
                pos, vel, goal, agent, float(orca.radius), float(orca.max_speed), float(orca.dt))
    return {
        "case": case,
        "outcomes": {backends[0]: oa, backends[1]: ob},
        "decisions": {backends[0]: len(ta.states), backends[1]: len(tb.states)},
        "first_state_diff_step": first_state,
        "state_gap_there_m": None if first_state is None else gap[first_state],
        "jump": at_jump,
        "max_gap_before_action_flip_m": max(gap[: flip + 1]) if flip is not None else max(gap, default=0.0),
        "first_action_diff_step": flip,
        "actions_at_flip": None if flip is None else {backends[0]: ta.actions[flip], backends[1]: tb.actions[flip]},
        "value_margin_at_flip": None if flip is None else ta.margins[flip],
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run_a", help="--out directory of the pyrvo run")
    ap.add_argument("run_b", help="--out directory of the torch-backend run")
    ap.add_argument("--trace", action="store_true", help="re-run every differing case under both backends, step by step")
    ap.add_argument("--json", help="write the comparison (and traces) here")
    args = ap.parse_args(argv)
    report = compare(args.run_a, args.run_b)
    print(f"{report['identical']} of {report['compared']} cells identical case for case "
          f"({report['only_a']} cells only in {args.run_a}, {report['only_b']} only in {args.run_b})")
    for d in report["differing"]:
        c = d["cell"]
        print(f"  differs: {c['planner']} defense={c['defense']} attack={c['attack']} set {c['set']}: "
              f"cases {d['cases']} {d['outcomes_a']} -> {d['outcomes_b']}; success {d['success_a']:.3f} -> {d['success_b']:.3f}")
        if args.trace:
            d["traces"] = [trace_case(c, i) for i in d["cases"]]
            for t in d["traces"]:
                print(f"    case {t['case']}: {t['outcomes']}; worlds differ from step {t['first_state_diff_step']} "
                      f"({t['state_gap_there_m']:.1e} m); robot's action first differs at step {t['first_action_diff_step']} "
                      f"(pyrvo value margin {t['value_margin_at_flip']}), world gap up to then {t['max_gap_before_action_flip_m']:.1e} m")
                j = t["jump"]
                if j:
                    print(f"      gap > 1e-4 m first at step {j['step']} ({j['gap_before_m']:.1e} -> {j['gap_m']:.1e} m), "
                          f"agent {j['agent']} (negative = a robot)")
                    rec = j.get("recomputed_on_pyrvo_state")
                    if rec:
                        sp = ", ".join(f"{k} {v:.4f}" for k, v in rec["speed"].items())
                        print(f"      its ORCA velocity on the pyrvo run's state: speeds {sp} m/s; "
                              f"linearProgram3 {rec['linear_program_3']}, collision branch {rec['collision_branch']}, "
                              f"{rec['half_planes']} half-planes")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
