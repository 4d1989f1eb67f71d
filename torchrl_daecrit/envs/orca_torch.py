"""ORCA in torch: RVO2's agent step for all agents of many simulators at once.

A re-implementation of the reference RVO2 library's ``Agent::computeNeighbors``,
``Agent::computeNewVelocity`` (agent-agent ORCA half-planes; no static
obstacles) and its incremental 2-D linear programs ``linearProgram1/2/3``,
followed by ``Agent::update`` as in ``RVOSimulator::doStep`` (all new velocities
first, then every agent moves). The ORCA rules are the ones the env's obstacles
follow (paper Sec. V, the simulation setup; docs/env.md).

Layout: ``S`` simulators, ``A`` agent slots each (``mask`` marks the real ones,
the rest is padding); tensors ``[S, A, 2]``. Everything is vectorised over the
simulators and agents; Python loops run over the constraint index only: one
pass per line in ``linearProgram2`` (``linearProgram1`` on the violating agents
only, over all earlier lines at once), and ``linearProgram3`` solves all its
projected problems as one batch before one selecting pass. The arithmetic
follows RVO2's expression order (a vector divided by a scalar is multiplied by
the reciprocal, as RVO2's ``Vector2::operator/``), in the dtype of the inputs:
the env uses float64; RVO2 itself computes in float32. tests/test_orca_torch.py
checks the float64 results bit for bit against a scalar transcription of RVO2.

Neighbour order: RVO2 inserts the ``max_neighbors`` nearest agents within
``neighbor_dist`` (strictly closer) by distance, an equal distance keeping the
earlier-inserted agent first. Insertion follows RVO2's k-d tree, which for at
most 10 agents per simulator (one leaf) is the agent order; here ties are
always broken by agent index, i.e. exactly RVO2 up to 10 agents and beyond that
only for exactly equal distances ordered differently by the tree.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

__all__ = ["RVO_EPSILON", "OrcaInfo", "orca_new_velocity", "orca_step"]

#: RVO2's ``RVO_EPSILON`` (parallel-line test of the linear programs).
RVO_EPSILON = 0.00001


@dataclass
class OrcaInfo:
    """Diagnostics of one :func:`orca_new_velocity` call (``[S, Q]`` each)."""

    num_lines: torch.Tensor  # ORCA half-planes (= neighbours) per agent
    collision: torch.Tensor  # some neighbour overlaps (the invTimeStep branch)
    lp3: torch.Tensor  # linearProgram2 failed: linearProgram3 ran


def _det(ax, ay, bx, by):
    return ax * by - ay * bx


def _lp2(lines, radius, ox, oy, dir_opt: bool):
    """``linearProgram2`` for a batch of ``[P]`` problems.

    ``lines``: ``[4, P, L]`` (point x, y, direction x, y; inactive lines all
    zero: they are never violated and bound nothing). Returns ``(fail_line,
    result [2, P])``: ``fail_line`` is the index of the line it fails on, ``L``
    when it succeeds (the result is then the one before that line, as in RVO2).

    One Python iteration per line; ``linearProgram1`` runs only on the problems
    that violate the line (compacted), vectorised over the earlier lines ``j``
    (``tLeft`` the max, ``tRight`` the min over the bounding lines). Its
    per-line parts (the max-speed circle's chord, the optimum's parameter on
    the line) do not depend on the current result: computed up front.
    """
    _, P, L = lines.shape
    dev, dtype = lines.device, lines.dtype
    if dir_opt:
        r = torch.stack([ox * radius, oy * radius])
    else:
        norm_sq = ox * ox + oy * oy
        outside = norm_sq > radius * radius
        norm = torch.where(outside, torch.sqrt(norm_sq), torch.ones_like(norm_sq))
        inv = 1.0 / norm
        # normalize(optVelocity) * radius
        r = torch.stack([torch.where(outside, ox * inv * radius, ox), torch.where(outside, oy * inv * radius, oy)])
    fail = torch.full((P,), L, dtype=torch.long, device=dev)
    if L == 0 or P == 0:
        return fail, r
    px, py, dx, dy = lines
    inf = torch.tensor(float("inf"), dtype=dtype, device=dev)
    neg_inf = -inf
    # linearProgram1's chord [tLeft, tRight] of the max-speed circle (discriminant < 0: tLeft = inf, fails).
    rad, o_x, o_y = radius.unsqueeze(1), ox.unsqueeze(1), oy.unsqueeze(1)
    dot = px * dx + py * dy
    disc = dot * dot + rad * rad - (px * px + py * py)
    sq = torch.sqrt(disc.clamp_min(0.0))
    t_left0 = torch.where(disc >= 0.0, -dot - sq, inf)
    sel = (o_x * dx + o_y * dy > 0.0).to(dtype) if dir_opt else dx * (o_x - px) + dy * (o_y - py)
    local = torch.stack([t_left0, -dot + sq, sel]).permute(2, 0, 1).unsqueeze(3).contiguous().unbind(0)  # per line [3, P, 1]
    cols = [t.t().contiguous().unbind(0) for t in (px, py, dx, dy)]  # per line [P]
    rx, ry = r[0], r[1]  # views: r is updated in place
    running = None  # [P] bool, problems not yet failed (None: all)
    for i in range(L):
        viol = cols[2][i] * (cols[1][i] - ry) - cols[3][i] * (cols[0][i] - rx) > 0.0  # det(direction, point - result) > 0
        if running is not None:
            viol = viol & running
        g = viol.nonzero().squeeze(1)
        if g.numel() == 0:
            continue
        sub = lines.index_select(1, g)  # [4, g, L]
        line_n = sub[:, :, i : i + 1]  # [4, g, 1]
        _, _, dnx, dny = line_n
        t_left, t_right, sel_g = local[i].index_select(1, g)
        if i > 0:
            _, _, djx, djy = sub[:, :, :i]
            dpx, dpy = line_n[:2] - sub[:2, :, :i]  # lines[lineNo].point - lines[j].point
            denom = dnx * djy - dny * djx  # det(lines[lineNo].direction, lines[j].direction)
            numer = djx * dpy - djy * dpx  # det(lines[j].direction, lines[lineNo].point - lines[j].point)
            t = numer / denom
            # Bounds on the right where denominator > RVO_EPSILON, on the left where < -RVO_EPSILON;
            # |denominator| <= RVO_EPSILON is parallel: fails (tRight = -inf) on a negative numerator.
            t_r = torch.where(denom > RVO_EPSILON, t, inf)
            parallel = denom.abs() <= RVO_EPSILON
            if bool(parallel.any()):  # rare in practice (inactive lines are parallel but have numerator 0)
                t_r = torch.where(parallel & (numer < 0.0), neg_inf, t_r)
            t_right = torch.minimum(t_right, t_r.amin(1, keepdim=True))
            t_left = torch.maximum(t_left, torch.where(denom < -RVO_EPSILON, t, neg_inf).amax(1, keepdim=True))
        if dir_opt:
            t_sel = torch.where(sel_g > 0.0, t_right, t_left)
        else:  # t < tLeft: tLeft, t > tRight: tRight (where it succeeds, tLeft <= tRight)
            t_sel = torch.clamp(sel_g, t_left, t_right)
        new = (line_n[:2] + t_sel * line_n[2:]).view(2, -1)  # point + t * direction
        ok = (t_left <= t_right).squeeze(1)
        if running is None:
            if bool(ok.all()):
                r.index_copy_(1, g, new)
                continue
            running = torch.ones(P, dtype=torch.bool, device=dev)
        # Where linearProgram1 fails the result stays and the problem stops at line i.
        r.index_copy_(1, g, torch.where(ok, new, r.index_select(1, g)))
        fail.index_copy_(0, g, torch.where(ok, L, i))
        running.index_copy_(0, g, ok)
    return fail, r


#: problems per chunk of linearProgram3's speculative linearProgram2 batch
_LP3_CHUNK = 4096


def _lp3_problems(lines, active, pair, pg, pi, radius):
    """linearProgram3's ``linearProgram2`` on line ``i``'s projected lines for the problems ``(g, i)``.

    ``pair`` = ``g * L + i``; returns ``(fail_line, result [2, P])`` (``fail_line`` ``L - 1``: success).
    """
    _, G, L = lines.shape
    dev, dtype = lines.device, lines.dtype
    i_idx = torch.arange(L, device=dev)
    pix, piy, dix, diy = lines.reshape(4, G * L).index_select(1, pair).unsqueeze(2)  # line i, [P, 1]
    pjx, pjy, djx, djy = lines.index_select(1, pg)  # lines j, [P, L]
    determinant = dix * djy - diy * djx  # det(lines[i].direction, lines[j].direction)
    parallel = determinant.abs() <= RVO_EPSILON
    same_dir = parallel & (dix * djx + diy * djy > 0.0)
    safe_det = torch.where(parallel, torch.ones_like(determinant), determinant)
    s = (djx * (piy - pjy) - djy * (pix - pjx)) / safe_det  # det(lines[j].direction, lines[i].point - lines[j].point)
    qx = torch.where(parallel, 0.5 * (pix + pjx), pix + s * dix)
    qy = torch.where(parallel, 0.5 * (piy + pjy), piy + s * diy)
    ex, ey = djx - dix, djy - diy
    en = torch.sqrt(ex * ex + ey * ey)
    inv_en = 1.0 / torch.where(same_dir, torch.ones_like(en), en)
    qdx, qdy = ex * inv_en, ey * inv_en  # normalize(lines[j].direction - lines[i].direction)
    proj_active = active.index_select(0, pg) & ~same_dir & (i_idx < pi.unsqueeze(1))  # j < i, same direction skipped
    zero = torch.zeros((), dtype=dtype, device=dev)
    # Inactive: all zero. Line L - 1 is never a projected line (j < i <= L - 1).
    proj = torch.stack([torch.where(proj_active, q, zero)[:, : L - 1] for q in (qx, qy, qdx, qdy)])
    return _lp2(proj, radius.index_select(0, pg), -diy.squeeze(1), dix.squeeze(1), True)


def _lp3(lines, active, begin, radius, r):
    """``linearProgram3`` (no obstacle lines) for ``[G]`` agents: ``lines`` ``[4, G, L]``, result ``r`` ``[2, G]``.

    RVO2 loops over lines ``i >= beginLine``; where line ``i`` is violated by
    more than the current distance it solves ``linearProgram2`` on the lines
    ``j < i`` projected onto line ``i`` (direction optimisation towards line i's
    normal), a problem that does not depend on the current result. So every
    ``(agent, i)`` problem is solved at once, speculatively, and the sequential
    pass over ``i`` only selects. Returns the result ``[2, G]``.
    """
    _, G, L = lines.shape
    dev, dtype = lines.device, lines.dtype
    i_idx = torch.arange(L, device=dev)
    valid = active & (i_idx >= begin.unsqueeze(1))  # [G, L]: the lines RVO2's loop visits
    pair = valid.reshape(-1).nonzero().squeeze(1)  # problems (g, i), flat g * L + i
    pg, pi = pair // L, pair % L
    # In chunks of problems: the [P, L] temporaries stay in cache.
    fails, cands = [], []
    for c in range(0, pair.numel(), _LP3_CHUNK):
        f, cd = _lp3_problems(lines, active, pair[c : c + _LP3_CHUNK], pg[c : c + _LP3_CHUNK], pi[c : c + _LP3_CHUNK], radius)
        fails.append(f)
        cands.append(cd)
    fail, cand = (fails[0], cands[0]) if len(fails) == 1 else (torch.cat(fails), torch.cat(cands, 1))
    # Candidates [G, L]; LP2 failing on a projected line keeps the current result.
    take = torch.zeros(G * L, dtype=torch.bool, device=dev)
    take[pair] = fail == L - 1
    cand_full = torch.zeros(2, G * L, dtype=dtype, device=dev)
    cand_full[:, pair] = cand
    take, cand_full = take.view(G, L), cand_full.view(2, G, L)
    distance = torch.zeros(G, dtype=dtype, device=dev)
    b0 = int(begin.min())
    cols = [t[:, b0:].t().unbind(0) for t in (*lines, valid, take, *cand_full)]  # per line i >= b0: [G]
    for pnx, pny, dnx, dny, valid_i, take_i, cx, cy in zip(*cols):
        rx, ry = r
        cond = valid_i & (dnx * (pny - ry) - dny * (pnx - rx) > distance)  # det(direction, point - result)
        if not bool(cond.any()):
            continue
        upd = cond & take_i
        rx, ry = torch.where(upd, cx, rx), torch.where(upd, cy, ry)
        r = torch.stack([rx, ry])
        distance = torch.where(cond, dnx * (pny - ry) - dny * (pnx - rx), distance)
    return r


def orca_new_velocity(
    pos: torch.Tensor,
    vel: torch.Tensor,
    pref_vel: torch.Tensor,
    radius: torch.Tensor,
    max_speed: torch.Tensor,
    mask: torch.Tensor,
    *,
    neighbor_dist: float,
    max_neighbors: int,
    time_horizon: float,
    time_step: float,
    num_query: int | None = None,
    return_info: bool = False,
):
    """RVO2's new velocity (``computeNeighbors`` + ``computeNewVelocity``) of every agent.

    Args:
        pos, vel, pref_vel: ``[S, A, 2]`` positions, current and preferred velocities.
        radius, max_speed: ``[S, A]``.
        mask: ``[S, A]`` bool, True for real agents (padding is ignored).
        neighbor_dist, max_neighbors, time_horizon, time_step: RVO2's agent
            parameters (shared by all agents) and the simulator's time step.
        num_query: compute only agents ``0..num_query-1`` (all of them see
            every agent); default all.

    Returns ``[S, Q, 2]`` new velocities (padding rows: 0), and an
    :class:`OrcaInfo` with ``return_info``.
    """
    S, A, _ = pos.shape
    Q = A if num_query is None else int(num_query)
    dtype, dev = pos.dtype, pos.device
    L = max(0, min(int(max_neighbors), A - 1))
    x, y = pos[..., 0], pos[..., 1]
    qmask = mask[:, :Q]
    inf = torch.tensor(float("inf"), dtype=dtype, device=dev)

    # computeNeighbors: the max_neighbors nearest within neighbor_dist, by distance (stable: ties by index).
    ddx = x[:, :Q].unsqueeze(2) - x.unsqueeze(1)  # position_ - agent->position_
    ddy = y[:, :Q].unsqueeze(2) - y.unsqueeze(1)
    dist_sq = ddx * ddx + ddy * ddy  # [S, Q, A]
    eye = torch.eye(Q, A, dtype=torch.bool, device=dev)
    cand = qmask.unsqueeze(2) & mask.unsqueeze(1) & ~eye & (dist_sq < neighbor_dist * neighbor_dist)
    key_sorted, order = torch.sort(torch.where(cand, dist_sq, inf), dim=2, stable=True)
    # Neighbour slot l of agent (s, q): [S * Q, L].
    active = (key_sorted[:, :, :L] < inf).reshape(S * Q, L)
    nbr = (order[:, :, :L] + (torch.arange(S, device=dev) * A).view(S, 1, 1)).reshape(-1)
    feat = torch.stack([x, y, vel[..., 0], vel[..., 1], radius])  # [5, S, A]
    ox_, oy_, ovx, ovy, orad = (f.reshape(-1).index_select(0, nbr).view(S * Q, L) for f in feat)
    sx, sy, svx, svy, srad = feat[:, :, :Q].reshape(5, S * Q, 1)

    # computeNewVelocity: one ORCA half-plane per agent neighbour.
    rpx, rpy = ox_ - sx, oy_ - sy  # relativePosition
    rvx, rvy = svx - ovx, svy - ovy  # relativeVelocity
    d_sq = rpx * rpx + rpy * rpy
    comb = srad + orad
    comb_sq = comb * comb
    inv_th = 1.0 / time_horizon
    inv_ts = 1.0 / time_step
    collision = ~(d_sq > comb_sq)

    # No collision.
    wx, wy = rvx - inv_th * rpx, rvy - inv_th * rpy
    w_len_sq = wx * wx + wy * wy
    dot = wx * rpx + wy * rpy
    cutoff = (dot < 0.0) & (dot * dot > comb_sq * w_len_sq)
    w_len = torch.sqrt(w_len_sq)
    inv_w = 1.0 / w_len
    ux_c, uy_c = wx * inv_w, wy * inv_w  # unitW = w / wLength
    cut_dx, cut_dy = uy_c, -ux_c
    cut_len = comb * inv_th - w_len
    cut_ux, cut_uy = cut_len * ux_c, cut_len * uy_c
    leg = torch.sqrt((d_sq - comb_sq).clamp_min(0.0))
    # Left leg (det(relativePosition, w) > 0): ((rpx leg - rpy comb), (rpx comb + rpy leg)) / distSq;
    # right leg: -((rpx leg + rpy comb), (-rpx comb + rpy leg)) / distSq. With s = +-1 (exact, no select):
    s = (_det(rpx, rpy, wx, wy) > 0.0).to(dtype) * 2.0 - 1.0
    inv_d = 1.0 / d_sq
    leg_dx = (s * (rpx * leg) - rpy * comb) * inv_d
    leg_dy = (rpx * comb + s * (rpy * leg)) * inv_d
    proj = rvx * leg_dx + rvy * leg_dy
    leg_ux, leg_uy = proj * leg_dx - rvx, proj * leg_dy - rvy
    ldx = torch.where(cutoff, cut_dx, leg_dx)
    ldy = torch.where(cutoff, cut_dy, leg_dy)
    ux = torch.where(cutoff, cut_ux, leg_ux)
    uy = torch.where(cutoff, cut_uy, leg_uy)
    # Collision (rare): cut-off circle of time timeStep, computed only where it applies.
    col = (collision & active).view(-1).nonzero().squeeze(1)
    if col.numel():
        c_rvx, c_rvy, c_rpx, c_rpy, c_comb = (t.reshape(-1).index_select(0, col) for t in (rvx, rvy, rpx, rpy, comb))
        cwx, cwy = c_rvx - inv_ts * c_rpx, c_rvy - inv_ts * c_rpy
        cw_len = torch.sqrt(cwx * cwx + cwy * cwy)
        inv_cw = 1.0 / cw_len
        cux, cuy = cwx * inv_cw, cwy * inv_cw
        col_len = c_comb * inv_ts - cw_len
        for t, v in ((ldx, cuy), (ldy, -cux), (ux, col_len * cux), (uy, col_len * cuy)):
            t.view(-1).index_copy_(0, col, v)
    lpx, lpy = svx + 0.5 * ux, svy + 0.5 * uy
    lines = torch.stack([lpx, lpy, ldx, ldy])  # [4, S * Q, L]
    inactive = ~active
    if bool(inactive.any()):
        lines[:, inactive] = 0.0  # inactive lines: all zero

    # The linear programs, over the real agents only ([G]).
    rad = max_speed[:, :Q].reshape(-1)
    pvx, pvy = pref_vel[:, :Q, 0].reshape(-1), pref_vel[:, :Q, 1].reshape(-1)
    n_lines = active.sum(1)
    act_all, n_all = active, n_lines
    flat = None
    if not bool(qmask.all()):
        flat = qmask.reshape(-1).nonzero().squeeze(1)
        lines, active = lines.index_select(1, flat), active.index_select(0, flat)
        rad, pvx, pvy, n_lines = (t.index_select(0, flat) for t in (rad, pvx, pvy, n_lines))
    fail, res = _lp2(lines, rad, pvx, pvy, False)
    need3 = fail < n_lines
    if bool(need3.any()):
        g = need3.nonzero().squeeze(1)
        res.index_copy_(1, g, _lp3(lines.index_select(1, g), active.index_select(0, g), fail[g], rad[g], res.index_select(1, g)))

    if flat is None:
        out, lp3 = res.t().reshape(S, Q, 2), need3
    else:
        out = torch.zeros(S * Q, 2, dtype=dtype, device=dev)
        out[flat] = res.t()
        out = out.view(S, Q, 2)
        lp3 = torch.zeros(S * Q, dtype=torch.bool, device=dev)
        lp3[flat] = need3
    if not return_info:
        return out
    info = OrcaInfo(
        num_lines=n_all.view(S, Q),
        collision=(collision & act_all).any(1).view(S, Q),
        lp3=lp3.view(S, Q),
    )
    return out, info


def orca_step(pos, vel, pref_vel, radius, max_speed, mask, *, neighbor_dist, max_neighbors, time_horizon, time_step):
    """``RVOSimulator::doStep``: new velocities of all agents, then ``Agent::update``.

    Returns ``(new_pos, new_vel)`` ``[S, A, 2]``; padding slots are returned unchanged.
    """
    new_vel = orca_new_velocity(
        pos, vel, pref_vel, radius, max_speed, mask,
        neighbor_dist=neighbor_dist, max_neighbors=max_neighbors, time_horizon=time_horizon, time_step=time_step,
    )
    m = mask.unsqueeze(-1)
    new_vel = torch.where(m, new_vel, vel)
    new_pos = torch.where(m, pos + new_vel * time_step, pos)
    return new_pos, new_vel
