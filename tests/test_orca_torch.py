"""The torch ORCA backend (envs/orca_torch.py) against pyrvo (the RVO2 C++ library)."""
from __future__ import annotations

import json

import numpy as np
import pyrvo
import pytest
import torch

from test_env import CROWDNAV_REFERENCE, outcomes, run_orca
from torchrl_daecrit.envs import CrowdNavEnv, OrcaPolicy, crowdnav_case
from torchrl_daecrit.envs.orca import ObstacleOrca
from torchrl_daecrit.envs.orca_torch import orca_new_velocity, orca_step
from torchrl_daecrit.errors import ConfigError

KW = dict(neighbor_dist=10.0, max_neighbors=10, time_horizon=5.0, time_step=0.25)


def _f32(a) -> np.ndarray:
    """Float32-representable float64 values: pyrvo stores float32, so both see the same input."""
    return np.asarray(a, dtype=np.float32).astype(np.float64)


def random_scenes(seed: int, S: int = 600, A: int = 16):
    """Seeded scenes of 2..16 agents, from spread out to overlapping (box half-width 0.5..8 m)."""
    rng = np.random.default_rng(seed)
    P, V, PR = (np.zeros((S, A, 2)) for _ in range(3))
    R, MS = np.ones((S, A)), np.ones((S, A))
    M = np.zeros((S, A), dtype=bool)
    for s in range(S):
        n = int(rng.integers(2, A + 1))
        box = rng.choice([0.5, 1.0, 2.0, 4.0, 8.0])
        P[s, :n] = _f32(rng.uniform(-box, box, (n, 2)))
        V[s, :n] = _f32(rng.uniform(-1, 1, (n, 2)))
        PR[s, :n] = _f32(rng.uniform(-1.3, 1.3, (n, 2)))
        R[s, :n] = _f32(rng.choice([0.31, 0.5], n) if rng.random() < 0.3 else np.full(n, 0.31))
        MS[s, :n] = _f32(np.where(rng.random(n) < 0.2, 1.5, 1.0))
        M[s, :n] = True
    return P, V, PR, R, MS, M


def pyrvo_step(P, V, PR, R, MS, M):
    """One ``do_step`` of one pyrvo simulator per scene: new velocities and positions."""
    vel, pos = np.zeros_like(P), np.zeros_like(P)
    for s in range(P.shape[0]):
        n = int(M[s].sum())
        sim = pyrvo.RVOSimulator(0.25, 10.0, 10, 5.0, 5.0, 0.31, 1.0)
        for i in range(n):
            sim.add_agent(tuple(P[s, i]), 10.0, 10, 5.0, 5.0, float(R[s, i]), float(MS[s, i]), tuple(V[s, i]))
            sim.set_agent_pref_velocity(i, tuple(PR[s, i]))
        sim.do_step()
        for i in range(n):
            v, p = sim.get_agent_velocity(i), sim.get_agent_position(i)
            vel[s, i], pos[s, i] = (v.x, v.y), (p.x, p.y)
    return vel, pos


@pytest.fixture(scope="module")
def scenes():
    sc = random_scenes(0)
    return sc, pyrvo_step(*sc)


def test_scenes_cover_collision_and_linear_program_3(scenes):
    (P, V, PR, R, MS, M), _ = scenes
    t = [torch.from_numpy(a) for a in (P, V, PR, R, MS, M)]
    _, info = orca_new_velocity(*t, **KW, return_info=True)
    m = torch.from_numpy(M)
    assert int(info.collision[m].sum()) > 1000  # overlapping neighbours: the invTimeStep branch
    assert int(info.lp3[m].sum()) > 1000  # linearProgram2 infeasible: linearProgram3
    assert int((~info.lp3 & ~info.collision & m).sum()) > 1000  # plain ORCA
    assert int((info.num_lines[m] == 10).sum()) > 100  # max_neighbors truncation


def test_float32_reproduces_rvo2_within_float32_rounding(scenes):
    """In RVO2's own precision (float32) the same expression order gives pyrvo's numbers.

    This pins the algorithm (neighbour order, every half-plane branch, linearProgram1/2/3): 98% of
    agent-steps agree within 1e-6 m/s, 99% within 1e-4. How many are bit-identical depends on the
    CPU's float32 kernels: all but float32 rounding on the machine where this was first measured,
    73% on an AVX-512 one, where a few knife-edge comparisons of RVO2's float32 arithmetic also
    take the other branch (0.2% of agent-steps off by more than 1e-4). The env's backend is
    float64 (the next test).
    """
    (P, V, PR, R, MS, M), (ref, _) = scenes
    t = [torch.from_numpy(a).float() for a in (P, V, PR, R, MS)]
    got = orca_new_velocity(*t, torch.from_numpy(M), **KW).double().numpy()
    err = np.abs(got - ref).max(-1)[M]
    assert (err <= 1e-6).mean() > 0.98, (err <= 1e-6).mean()
    assert (err < 1e-4).mean() > 0.99, (err < 1e-4).mean()


def test_float64_agrees_with_rvo2(scenes):
    """float64 (the env's backend) vs RVO2's float32: within 1e-6 m/s except where RVO2's own
    float32 rounding is amplified (nearly parallel half-planes in linearProgram3)."""
    (P, V, PR, R, MS, M), (ref, ref_pos) = scenes
    t = [torch.from_numpy(a) for a in (P, V, PR, R, MS, M)]
    new_vel, info = orca_new_velocity(*t, **KW, return_info=True)
    err = np.abs(new_vel.numpy() - ref).max(-1)[M]
    lp3 = info.lp3.numpy()[M]
    assert (err <= 1e-6).mean() > 0.94, (err <= 1e-6).mean()
    assert (err[~lp3] <= 1e-6).mean() > 0.998 and err[~lp3].max() < 1e-4
    # doStep: all new velocities first, then position += velocity * timeStep.
    pos, vel = orca_step(*t, **KW)
    assert torch.equal(vel[t[5]], new_vel[t[5]])
    ok = err <= 1e-6
    np.testing.assert_allclose(pos.numpy()[M][ok], ref_pos[M][ok], atol=1e-6)


def _tie_scene(order):
    """Agent 0 at the origin, 8 agents at exactly 5 m (integer coordinates: exact ties), in ``order``."""
    ring = np.array([[5, 0], [3, 4], [0, 5], [-4, 3], [-5, 0], [-3, -4], [0, -5], [4, -3]], dtype=np.float64)[order]
    vel = np.array([[-0.5, 0.1], [-0.3, -0.6], [0.2, -0.9], [0.8, -0.3], [0.7, 0.2], [0.3, 0.7], [0.0, 0.9], [-0.6, 0.4]])[order]
    P = np.concatenate([[[0.0, 0.0]], ring])[None]
    V = np.concatenate([[[0.4, 0.3]], vel])[None]
    PR = np.zeros_like(P)
    PR[0, 0] = (1.0, 0.0)
    return P, V, PR


def test_neighbours_ties_keep_insertion_order():
    """max_neighbors 3 among 8 equidistant agents: RVO2 keeps the first 3 in agent order."""
    P, V, PR = _tie_scene(np.arange(8))
    kw = dict(KW, max_neighbors=3)
    R, MS, M = np.full((1, 9), 0.31), np.ones((1, 9)), np.ones((1, 9), dtype=bool)
    sim = pyrvo.RVOSimulator(0.25, 10.0, 3, 5.0, 5.0, 0.31, 1.0)
    for i in range(9):
        sim.add_agent(tuple(P[0, i]), 10.0, 3, 5.0, 5.0, 0.31, 1.0, tuple(V[0, i]))
    sim.set_agent_pref_velocity(0, (1.0, 0.0))
    sim.do_step()
    assert [sim.get_agent_agent_neighbor(0, j) for j in range(3)] == [1, 2, 3]
    v = sim.get_agent_velocity(0)
    t = lambda *a: [torch.from_numpy(x) for x in a]  # noqa: E731
    got = orca_new_velocity(*t(P, V, PR, R, MS, M), **kw)[0, 0].numpy()
    np.testing.assert_allclose(got, (v.x, v.y), atol=1e-6)
    # The same agents listed in reverse keep the other 3: a different velocity.
    rev = orca_new_velocity(*t(*_tie_scene(np.arange(8)[::-1].copy()), R, MS, M), **kw)[0, 0].numpy()
    assert np.abs(rev - got).max() > 1e-3


def test_padding_slots_are_ignored():
    P, V, PR = _tie_scene(np.arange(8))
    R, MS, M = np.full((1, 9), 0.31), np.ones((1, 9)), np.ones((1, 9), dtype=bool)
    t = lambda *a: [torch.from_numpy(x) for x in a]  # noqa: E731
    ref = orca_new_velocity(*t(P, V, PR, R, MS, M), **KW)
    # A padding slot (garbage state) inserted after agent 2 changes nothing.
    ins = lambda a, val: np.insert(a, 3, val, axis=1)  # noqa: E731
    M2 = ins(M, False)
    out = orca_new_velocity(*t(ins(P, [0.1, 0.0]), ins(V, [9.0, 9.0]), ins(PR, 0.0), ins(R, 3.0), ins(MS, 1.0), M2), **KW)
    assert torch.equal(out[:, M2[0]], ref) and torch.equal(out[0, 3], torch.zeros(2, dtype=torch.float64))


def test_env_rollout_matches_pyrvo_then_diverges_only_by_rounding():
    """The torch backend's env trajectory stays within float32 rounding of pyrvo's early on."""
    envs = {b: CrowdNavEnv(batch_size=8, obstacles=5, seed=3, orca_backend=b) for b in ("pyrvo", "torch")}
    actions = torch.randint(0, 81, (10, 8), generator=torch.Generator().manual_seed(0))
    tds = {}
    for b, env in envs.items():
        td = env.reset()
        for k in range(10):
            td = env.step(td.set("action", actions[k]))["next"]
        tds[b] = env.true_state()["obstacle_pos"]
    assert (tds["torch"] - tds["pyrvo"]).abs().max() < 1e-4


def test_crowdnav_equivalence_all_500_cases_torch_backend():
    """CrowdNav's 500 five-obstacle test cases: identical outcomes with torch ORCA for the
    obstacles and for the ORCA robot (docs/env.md)."""
    ref = json.loads(CROWDNAV_REFERENCE.read_text())
    n = ref["cases"]
    env = CrowdNavEnv(batch_size=n, obstacles=5, action_mode="velocity", case_mode="crowdnav", orca_backend="torch")
    env.queue_cases([crowdnav_case(i, 5) for i in range(n)])
    got = outcomes(run_orca(env, OrcaPolicy(orca_backend="torch")))
    assert sum(a == b for a, b in zip(got, ref["outcomes"])) == n == 500


def test_orca_policy_torch_matches_pyrvo():
    env = CrowdNavEnv(batch_size=64, obstacles=(0, 10), action_mode="velocity", seed=1)
    td = env.reset()
    a = OrcaPolicy(safety_space=0.05)(td.clone())["action"]
    b = OrcaPolicy(safety_space=0.05, orca_backend="torch")(td.clone())["action"]
    assert (a - b).abs().max() < 1e-5


def test_visible_robots_torch_backend():
    env = CrowdNavEnv(batch_size=4, obstacles=5, num_robots=2, robot_visible=True, seed=0, orca_backend="torch")
    ref = CrowdNavEnv(batch_size=4, obstacles=5, num_robots=2, robot_visible=True, seed=0)
    act = torch.randint(0, 81, (4, 2), generator=torch.Generator().manual_seed(0))
    for e in (env, ref):
        e.step(e.reset().set("action", act))
    assert (env.true_state()["obstacle_pos"] - ref.true_state()["obstacle_pos"]).abs().max() < 1e-5


@pytest.mark.parametrize("bad", ["rvo2", "", None, 1])
def test_bad_orca_backend(bad):
    with pytest.raises(ConfigError, match="orca_backend"):
        CrowdNavEnv(orca_backend=bad)
    with pytest.raises(ConfigError, match="orca_backend"):
        OrcaPolicy(orca_backend=bad)
    with pytest.raises(ConfigError, match="orca_backend"):
        ObstacleOrca(1, 0.25, backend=bad)


# --- A scalar float64 transcription of RVO2 (Agent::computeNeighbors, computeNewVelocity,
# linearProgram1/2/3), one agent at a time, in RVO2's expression order: the vectorised torch
# code must give the same bits (up to the sign of zero). ``stats`` counts the branches taken.
# Square roots are torch's: its CPU float64 sqrt is not always math.sqrt's correctly rounded one.

def _sqrt(v: float) -> float:
    return float(torch.sqrt(torch.tensor(v, dtype=torch.float64)))


def _rvo2_lp1(lines, n, radius, opt, dir_opt, stats):
    (pnx, pny), (dnx, dny) = lines[n]
    dot = pnx * dnx + pny * dny
    disc = dot * dot + radius * radius - (pnx * pnx + pny * pny)
    if disc < 0.0:
        return None
    sq = _sqrt(disc)
    t_left, t_right = -dot - sq, -dot + sq
    for (pjx, pjy), (djx, djy) in lines[:n]:
        denom = dnx * djy - dny * djx
        numer = djx * (pny - pjy) - djy * (pnx - pjx)
        if abs(denom) <= 0.00001:
            stats["lp1_parallel"] += 1
            if numer < 0.0:
                return None
            continue
        t = numer / denom
        if denom >= 0.0:
            t_right = min(t_right, t)
        else:
            t_left = max(t_left, t)
        if t_left > t_right:
            return None
    if dir_opt:
        t = t_right if opt[0] * dnx + opt[1] * dny > 0.0 else t_left
    else:
        t = dnx * (opt[0] - pnx) + dny * (opt[1] - pny)
        t = t_left if t < t_left else (t_right if t > t_right else t)
    return (pnx + t * dnx, pny + t * dny)


def _rvo2_lp2(lines, radius, opt, dir_opt, stats):
    ox, oy = opt
    if dir_opt:
        result = (ox * radius, oy * radius)
    elif ox * ox + oy * oy > radius * radius:
        inv = 1.0 / _sqrt(ox * ox + oy * oy)
        result = (ox * inv * radius, oy * inv * radius)
    else:
        result = (ox, oy)
    for i, ((px, py), (dx, dy)) in enumerate(lines):
        if dx * (py - result[1]) - dy * (px - result[0]) > 0.0:
            new = _rvo2_lp1(lines, i, radius, opt, dir_opt, stats)
            if new is None:
                return i, result
            result = new
    return len(lines), result


def _rvo2_lp3(lines, begin, radius, result, stats):
    distance = 0.0
    for i in range(begin, len(lines)):
        (pix, piy), (dix, diy) = lines[i]
        if dix * (piy - result[1]) - diy * (pix - result[0]) > distance:
            proj = []
            for (pjx, pjy), (djx, djy) in lines[:i]:
                determinant = dix * djy - diy * djx
                if abs(determinant) <= 0.00001:
                    stats["lp3_parallel"] += 1
                    if dix * djx + diy * djy > 0.0:
                        continue
                    point = (0.5 * (pix + pjx), 0.5 * (piy + pjy))
                else:
                    s = (djx * (piy - pjy) - djy * (pix - pjx)) / determinant
                    point = (pix + s * dix, piy + s * diy)
                ex, ey = djx - dix, djy - diy
                inv = 1.0 / _sqrt(ex * ex + ey * ey)
                proj.append((point, (ex * inv, ey * inv)))
            fail, new = _rvo2_lp2(proj, radius, (-diy, dix), True, stats)
            if fail < len(proj):
                stats["lp3_lp2_failed"] += 1
            else:
                result = new
            distance = dix * (piy - result[1]) - diy * (pix - result[0])
    return result


def rvo2_float64_velocities(P, V, PR, R, MS, M, neighbor_dist=10.0, max_neighbors=10, time_horizon=5.0, time_step=0.25):
    """Every real agent's new velocity by the scalar transcription, and branch counts."""
    stats = dict(lp1_parallel=0, lp3_parallel=0, lp3_lp2_failed=0, lp3=0, collision=0)
    out = np.zeros_like(P)
    inv_th, inv_ts = 1.0 / time_horizon, 1.0 / time_step
    for s in range(P.shape[0]):
        idx = [a for a in range(P.shape[1]) if M[s, a]]
        for a in idx:
            (x, y), (vx, vy) = P[s, a].tolist(), V[s, a].tolist()
            nbrs = []  # insertAgentNeighbor: sorted by distance, an equal distance after the earlier one
            range_sq = neighbor_dist * neighbor_dist
            for b in idx:
                ddx, ddy = x - P[s, b, 0], y - P[s, b, 1]
                dist_sq = float(ddx * ddx + ddy * ddy)
                if b != a and dist_sq < range_sq:
                    k = len(nbrs) if len(nbrs) < max_neighbors else len(nbrs) - 1
                    nbrs = nbrs[:k]
                    while k > 0 and dist_sq < nbrs[k - 1][0]:
                        k -= 1
                    nbrs.insert(k, (dist_sq, b))
                    if len(nbrs) == max_neighbors:
                        range_sq = nbrs[-1][0]
            lines = []
            for _, b in nbrs:
                rpx, rpy = float(P[s, b, 0] - x), float(P[s, b, 1] - y)
                rvx, rvy = float(vx - V[s, b, 0]), float(vy - V[s, b, 1])
                d_sq = rpx * rpx + rpy * rpy
                comb = float(R[s, a] + R[s, b])
                comb_sq = comb * comb
                if d_sq > comb_sq:
                    wx, wy = rvx - inv_th * rpx, rvy - inv_th * rpy
                    w_len_sq = wx * wx + wy * wy
                    dot = wx * rpx + wy * rpy
                    if dot < 0.0 and dot * dot > comb_sq * w_len_sq:
                        w_len = _sqrt(w_len_sq)
                        inv = 1.0 / w_len
                        ux, uy = wx * inv, wy * inv
                        d = (uy, -ux)
                        u = ((comb * inv_th - w_len) * ux, (comb * inv_th - w_len) * uy)
                    else:
                        leg = _sqrt(d_sq - comb_sq)
                        inv = 1.0 / d_sq
                        if rpx * wy - rpy * wx > 0.0:
                            d = ((rpx * leg - rpy * comb) * inv, (rpx * comb + rpy * leg) * inv)
                        else:
                            d = (-(rpx * leg + rpy * comb) * inv, -(-rpx * comb + rpy * leg) * inv)
                        dot2 = rvx * d[0] + rvy * d[1]
                        u = (dot2 * d[0] - rvx, dot2 * d[1] - rvy)
                else:
                    stats["collision"] += 1
                    wx, wy = rvx - inv_ts * rpx, rvy - inv_ts * rpy
                    w_len = _sqrt(wx * wx + wy * wy)
                    inv = 1.0 / w_len
                    ux, uy = wx * inv, wy * inv
                    d = (uy, -ux)
                    u = ((comb * inv_ts - w_len) * ux, (comb * inv_ts - w_len) * uy)
                lines.append(((vx + 0.5 * u[0], vy + 0.5 * u[1]), d))
            radius = float(MS[s, a])
            fail, result = _rvo2_lp2(lines, radius, tuple(PR[s, a].tolist()), False, stats)
            if fail < len(lines):
                stats["lp3"] += 1
                result = _rvo2_lp3(lines, fail, radius, result, stats)
            out[s, a] = result
    return out, stats


def stress_scenes(seed: int, S: int = 300, A: int = 12):
    """Degenerate scenes: crowds packed into 0.3-1 m (infeasible linearProgram2, linearProgram3),
    agents on a grid line or a lattice at rest or in lockstep (exactly parallel half-planes,
    exactly equal distances), some with max speed 0.2 (linearProgram1's circle test)."""
    rng = np.random.default_rng(seed)
    P, V, PR = (np.zeros((S, A, 2)) for _ in range(3))
    R, MS = np.full((S, A), 0.31), np.ones((S, A))
    M = np.zeros((S, A), dtype=bool)
    for s in range(S):
        n = int(rng.integers(2, A + 1))
        kind = s % 3
        if kind == 0:  # packed crowd
            P[s, :n] = _f32(rng.uniform(-1, 1, (n, 2)) * rng.choice([0.3, 0.6, 1.0]))
            V[s, :n] = _f32(rng.uniform(-1, 1, (n, 2)))
        elif kind == 1:  # on a line, spacing 0.25-1 m, all at rest or all with one velocity
            k = np.arange(n) - n // 2
            axis = rng.choice([[1.0, 0.0], [0.0, 1.0], [0.6, 0.8]])
            P[s, :n] = _f32(k[:, None] * rng.choice([0.25, 0.5, 1.0]) * axis)
            V[s, :n] = _f32(rng.uniform(-1, 1, 2)) if rng.random() < 0.5 else 0.0
        else:  # lattice with integer coordinates
            P[s, :n] = rng.choice(np.array([[i, j] for i in range(-2, 3) for j in range(-2, 3)], dtype=np.float64) * 0.5, n, replace=False)
            V[s, :n] = _f32(rng.choice([-0.5, 0.0, 0.5], (n, 2)))
        PR[s, :n] = _f32(rng.uniform(-1.3, 1.3, (n, 2)))
        MS[s, :n] = _f32(np.where(rng.random(n) < 0.2, 0.2, 1.0))
        M[s, :n] = True
    return P, V, PR, R, MS, M


@pytest.mark.parametrize("which", ["random", "stress"])
def test_float64_is_rvo2_transcription_bit_for_bit(which, scenes):
    """Per agent, the batched float64 result is the scalar float64 RVO2 transcription's, to the bit:
    every vectorised shortcut (linearProgram1 over all earlier lines at once, compacted
    linearProgram2 passes, linearProgram3's speculative projected problems, the sparse collision
    branch) must reproduce RVO2's sequential order. The scenes cover the branches it vectorises."""
    sc = scenes[0] if which == "random" else stress_scenes(1)
    ref, stats = rvo2_float64_velocities(*sc)
    t = [torch.from_numpy(a) for a in sc]
    got = orca_new_velocity(*t, **KW).numpy()
    M = sc[5]
    bad = np.argwhere(M & ~(got == ref).all(-1))
    assert len(bad) == 0, (len(bad), bad[:5], got[tuple(bad[0])], ref[tuple(bad[0])])
    assert stats["lp3"] > 1000 and stats["collision"] > 1000
    if which == "stress":
        assert stats["lp1_parallel"] > 200 and stats["lp3_parallel"] > 200, stats


def test_stress_scenes_agree_with_pyrvo():
    """The degenerate scenes in RVO2's float32, per agent against pyrvo."""
    sc = stress_scenes(2)
    ref, _ = pyrvo_step(*sc)
    t = [torch.from_numpy(a).float() for a in sc[:5]]
    got = orca_new_velocity(*t, torch.from_numpy(sc[5]), **KW).double().numpy()
    err = np.abs(got - ref).max(-1)[sc[5]]
    # within float32 rounding (bit-identical where the CPU's float32 kernels match RVO2's build:
    # see test_float32_reproduces_rvo2_within_float32_rounding)
    assert (err <= 1e-6).mean() > 0.95, (err <= 1e-6).mean()
    assert (err < 1e-4).mean() > 0.99, (err < 1e-4).mean()


# --------------------------------------------------------------- the backend in evaluation (--orca-backend)
def test_evaluation_runs_either_backend_and_records_a_non_default_one():
    from pathlib import Path

    from torchrl_daecrit import cli
    from torchrl_daecrit.envs.orca import ORCA_BACKENDS
    from torchrl_daecrit.evaluation import reproduce as R
    from torchrl_daecrit.evaluation.config import EvalConfig
    from torchrl_daecrit.evaluation.protocol import evaluate_set, make_eval_env

    assert cli.ORCA_BACKENDS == ORCA_BACKENDS
    assert cli.main(["evaluate", "--planner", "orca", "--orca-backend", "bogus", "--cases", "1"]) == 2
    with pytest.raises(ConfigError, match="'bogus'"):
        EvalConfig(planner="orca", orca_backend="bogus")
    kw = dict(planner="crit_lstm", obstacles=(5, 5), sets=1, cases=6, seed=4)
    ref, vec = EvalConfig(**kw), EvalConfig(**kw, orca_backend="torch")
    assert "orca_backend" not in ref.to_dict() and vec.to_dict()["orca_backend"] == "torch"
    assert make_eval_env(vec, 2, "discrete").orca_backend == "torch"
    a, b = evaluate_set(ref, 0), evaluate_set(vec, 0)
    assert a["outcomes"] == b["outcomes"]  # float64 vs RVO2's float32: the same cases end the same way
    orca = evaluate_set(EvalConfig(planner="orca", obstacles=(5, 5), sets=1, cases=4, seed=4, orca_backend="torch"), 0)
    assert orca["outcomes"] == evaluate_set(EvalConfig(planner="orca", obstacles=(5, 5), sets=1, cases=4, seed=4), 0)["outcomes"]
    rows = R.experiment_rows("table2", R.ReproduceOptions(out=Path("/nonexistent"), orca_backend="torch"))
    assert rows and all(r["config"]["orca_backend"] == "torch" for r in rows)
    with pytest.raises(ConfigError, match="'bogus'"):
        R.ReproduceOptions(out=Path("/nonexistent"), orca_backend="bogus")
