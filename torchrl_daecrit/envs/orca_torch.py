"""ORCA in torch: RVO2's agent step for all agents of many simulators at once.

A re-implementation of the reference RVO2 library's ``Agent::computeNeighbors``,
``Agent::computeNewVelocity`` (agent-agent ORCA half-planes; no static
obstacles) and its incremental 2-D linear programs ``linearProgram1/2/3``,
followed by ``Agent::update`` as in ``RVOSimulator::doStep`` (all new velocities
first, then every agent moves). The ORCA rules are the ones the env's obstacles
follow (paper Sec. V, the simulation setup; docs/env.md).

Layout: ``S`` simulators, ``A`` agent slots each (``mask`` marks the real ones,
the rest is padding); tensors ``[S, A, 2]``. Everything is vectorised over the
simulators and agents; Python loops run over the constraint index only. The
arithmetic follows RVO2's expression order (a vector divided by a scalar is
multiplied by the reciprocal, as RVO2's ``Vector2::operator/``), in the dtype
of the inputs: the env uses float64; RVO2 itself computes in float32.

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


def _lp1(px, py, dx, dy, active, n, radius, ox, oy, dir_opt: bool):
    """``linearProgram1`` on line ``n`` for a batch ``[G]`` of agents.

    ``px..dy``/``active``: ``[G, L]`` lines (only ``j < n`` with ``active`` bound
    line n); ``radius``, ``ox``, ``oy``: ``[G]``. Returns ``(ok, rx, ry)``.
    """
    pnx, pny, dnx, dny = px[:, n], py[:, n], dx[:, n], dy[:, n]
    dot = pnx * dnx + pny * dny
    disc = dot * dot + radius * radius - (pnx * pnx + pny * pny)
    ok = disc >= 0.0
    sq = torch.sqrt(disc.clamp_min(0.0))
    t_left = -dot - sq
    t_right = -dot + sq
    if n > 0:
        pjx, pjy, djx, djy, act = px[:, :n], py[:, :n], dx[:, :n], dy[:, :n], active[:, :n]
        denom = _det(dnx.unsqueeze(1), dny.unsqueeze(1), djx, djy)
        numer = _det(djx, djy, pnx.unsqueeze(1) - pjx, pny.unsqueeze(1) - pjy)
        parallel = denom.abs() <= RVO_EPSILON
        ok = ok & ~(act & parallel & (numer < 0.0)).any(1)
        bound = act & ~parallel
        t = numer / torch.where(parallel, torch.ones_like(denom), denom)
        inf = torch.full_like(t, float("inf"))
        right = bound & (denom >= 0.0)
        left = bound & (denom < 0.0)
        t_right = torch.minimum(t_right, torch.where(right, t, inf).amin(1))
        t_left = torch.maximum(t_left, torch.where(left, t, -inf).amax(1))
        ok = ok & ~(t_left > t_right)
    if dir_opt:
        t_sel = torch.where(ox * dnx + oy * dny > 0.0, t_right, t_left)
    else:
        t = dnx * (ox - pnx) + dny * (oy - pny)
        t_sel = torch.where(t < t_left, t_left, torch.where(t > t_right, t_right, t))
    return ok, pnx + t_sel * dnx, pny + t_sel * dny


def _lp2(px, py, dx, dy, active, radius, ox, oy, dir_opt: bool, rx=None, ry=None):
    """``linearProgram2`` for ``[G]`` agents; returns ``(fail_line, rx, ry)``.

    ``fail_line`` is the index of the line it fails on, ``L`` when it succeeds
    (the result is then the one before that line, as in RVO2).
    """
    G, L = px.shape
    if dir_opt:
        rx, ry = ox * radius, oy * radius
    else:
        norm_sq = ox * ox + oy * oy
        outside = norm_sq > radius * radius
        norm = torch.where(outside, torch.sqrt(norm_sq), torch.ones_like(norm_sq))
        inv = 1.0 / norm
        rx = torch.where(outside, ox * inv * radius, ox)  # normalize(optVelocity) * radius
        ry = torch.where(outside, oy * inv * radius, oy)
    fail = torch.full((G,), L, dtype=torch.long, device=px.device)
    running = torch.ones(G, dtype=torch.bool, device=px.device)
    for i in range(L):
        viol = running & active[:, i] & (_det(dx[:, i], dy[:, i], px[:, i] - rx, py[:, i] - ry) > 0.0)
        if not bool(viol.any()):
            continue
        g = viol.nonzero().squeeze(1)
        ok, nx, ny = _lp1(px[g], py[g], dx[g], dy[g], active[g], i, radius[g], ox[g], oy[g], dir_opt)
        gok, gbad = g[ok], g[~ok]
        rx, ry = rx.clone(), ry.clone()
        rx[gok], ry[gok] = nx[ok], ny[ok]
        fail[gbad] = i
        running[gbad] = False
    return fail, rx, ry


def _lp3(px, py, dx, dy, active, begin, radius, rx, ry):
    """``linearProgram3`` (no obstacle lines) for ``[G]`` agents; returns the result."""
    G, L = px.shape
    distance = torch.zeros_like(rx)
    for i in range(int(begin.min()), L):
        cond = active[:, i] & (i >= begin) & (_det(dx[:, i], dy[:, i], px[:, i] - rx, py[:, i] - ry) > distance)
        if not bool(cond.any()):
            continue
        g = cond.nonzero().squeeze(1)
        dix, diy, pix, piy = dx[g, i : i + 1], dy[g, i : i + 1], px[g, i : i + 1], py[g, i : i + 1]
        djx, djy, pjx, pjy = dx[g, :i], dy[g, :i], px[g, :i], py[g, :i]
        determinant = _det(dix, diy, djx, djy)
        parallel = determinant.abs() <= RVO_EPSILON
        same_dir = parallel & (dix * djx + diy * djy > 0.0)
        safe_det = torch.where(parallel, torch.ones_like(determinant), determinant)
        s = _det(djx, djy, pix - pjx, piy - pjy) / safe_det
        qx = torch.where(parallel, 0.5 * (pix + pjx), pix + s * dix)
        qy = torch.where(parallel, 0.5 * (piy + pjy), piy + s * diy)
        ex, ey = djx - dix, djy - diy
        en = torch.sqrt(ex * ex + ey * ey)
        inv_en = 1.0 / torch.where(same_dir, torch.ones_like(en), en)
        qdx, qdy = ex * inv_en, ey * inv_en  # normalize(lines[j].direction - lines[i].direction)
        proj_active = active[g, :i] & ~same_dir
        fail, nx, ny = _lp2(qx, qy, qdx, qdy, proj_active, radius[g], -diy.squeeze(1), dix.squeeze(1), True)
        keep = fail < i  # LP2 failed on a projected line: keep the current result
        nx = torch.where(keep, rx[g], nx)
        ny = torch.where(keep, ry[g], ny)
        rx, ry = rx.clone(), ry.clone()
        rx[g], ry[g] = nx, ny
        distance = distance.clone()
        distance[g] = _det(dix.squeeze(1), diy.squeeze(1), pix.squeeze(1) - nx, piy.squeeze(1) - ny)
    return rx, ry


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
    x, y = pos[..., 0], pos[..., 1]
    vx, vy = vel[..., 0], vel[..., 1]
    qmask = mask[:, :Q]

    # computeNeighbors: the max_neighbors nearest within neighbor_dist, by distance (stable: ties by index).
    ddx = x[:, :Q].unsqueeze(2) - x.unsqueeze(1)  # position_ - agent->position_
    ddy = y[:, :Q].unsqueeze(2) - y.unsqueeze(1)
    dist_sq = ddx * ddx + ddy * ddy  # [S, Q, A]
    eye = torch.eye(Q, A, dtype=torch.bool, device=dev)
    cand = qmask.unsqueeze(2) & mask.unsqueeze(1) & ~eye & (dist_sq < neighbor_dist * neighbor_dist)
    L = max(0, min(int(max_neighbors), A - 1))
    key = torch.where(cand, dist_sq, torch.full_like(dist_sq, float("inf")))
    key_sorted, order = torch.sort(key, dim=2, stable=True)
    nbr = order[:, :, :L]  # [S, Q, L]
    active = torch.isfinite(key_sorted[:, :, :L]) & torch.gather(cand, 2, nbr)

    def take(t):  # [S, A] -> neighbours' values [S, Q, L]
        return torch.gather(t.unsqueeze(1).expand(S, Q, A), 2, nbr)

    # computeNewVelocity: one ORCA half-plane per agent neighbour.
    sx, sy = x[:, :Q].unsqueeze(2), y[:, :Q].unsqueeze(2)
    svx, svy = vx[:, :Q].unsqueeze(2), vy[:, :Q].unsqueeze(2)
    rpx, rpy = take(x) - sx, take(y) - sy  # relativePosition
    rvx, rvy = svx - take(vx), svy - take(vy)  # relativeVelocity
    d_sq = rpx * rpx + rpy * rpy
    comb = radius[:, :Q].unsqueeze(2) + take(radius)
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
    cut_ux, cut_uy = (comb * inv_th - w_len) * ux_c, (comb * inv_th - w_len) * uy_c
    leg = torch.sqrt((d_sq - comb_sq).clamp_min(0.0))
    left = _det(rpx, rpy, wx, wy) > 0.0
    inv_d = 1.0 / d_sq
    l_dx = (rpx * leg - rpy * comb) * inv_d
    l_dy = (rpx * comb + rpy * leg) * inv_d
    r_dx = -(rpx * leg + rpy * comb) * inv_d
    r_dy = -(-rpx * comb + rpy * leg) * inv_d
    leg_dx = torch.where(left, l_dx, r_dx)
    leg_dy = torch.where(left, l_dy, r_dy)
    proj = rvx * leg_dx + rvy * leg_dy
    leg_ux, leg_uy = proj * leg_dx - rvx, proj * leg_dy - rvy
    # Collision: cut-off circle of time timeStep.
    cwx, cwy = rvx - inv_ts * rpx, rvy - inv_ts * rpy
    cw_len = torch.sqrt(cwx * cwx + cwy * cwy)
    inv_cw = 1.0 / cw_len
    cux, cuy = cwx * inv_cw, cwy * inv_cw
    col_dx, col_dy = cuy, -cux
    col_ux, col_uy = (comb * inv_ts - cw_len) * cux, (comb * inv_ts - cw_len) * cuy

    ldx = torch.where(collision, col_dx, torch.where(cutoff, cut_dx, leg_dx))
    ldy = torch.where(collision, col_dy, torch.where(cutoff, cut_dy, leg_dy))
    ux = torch.where(collision, col_ux, torch.where(cutoff, cut_ux, leg_ux))
    uy = torch.where(collision, col_uy, torch.where(cutoff, cut_uy, leg_uy))
    lpx, lpy = svx + 0.5 * ux, svy + 0.5 * uy
    zero = torch.zeros((), dtype=dtype, device=dev)
    ldx, ldy = torch.where(active, ldx, zero), torch.where(active, ldy, zero)
    lpx, lpy = torch.where(active, lpx, zero), torch.where(active, lpy, zero)

    # The linear programs, over the real agents only, flattened to [G].
    flat = qmask.reshape(-1).nonzero().squeeze(1)
    G = flat.numel()
    fl = lambda t: t.reshape(S * Q, *t.shape[2:])[flat]  # noqa: E731
    px_, py_, dx_, dy_, act_ = fl(lpx), fl(lpy), fl(ldx), fl(ldy), fl(active)
    rad = max_speed[:, :Q].reshape(-1)[flat]
    ox, oy = pref_vel[:, :Q, 0].reshape(-1)[flat], pref_vel[:, :Q, 1].reshape(-1)[flat]
    fail, rx, ry = _lp2(px_, py_, dx_, dy_, act_, rad, ox, oy, False)
    n_lines = act_.sum(1)
    need3 = fail < n_lines
    if bool(need3.any()):
        g = need3.nonzero().squeeze(1)
        nx, ny = _lp3(px_[g], py_[g], dx_[g], dy_[g], act_[g], fail[g], rad[g], rx[g], ry[g])
        rx, ry = rx.clone(), ry.clone()
        rx[g], ry[g] = nx, ny

    out = torch.zeros(S * Q, 2, dtype=dtype, device=dev)
    out[flat, 0], out[flat, 1] = rx, ry
    out = out.reshape(S, Q, 2)
    if not return_info:
        return out
    lp3 = torch.zeros(S * Q, dtype=torch.bool, device=dev)
    lp3[flat] = need3
    info = OrcaInfo(
        num_lines=active.sum(-1),
        collision=(collision & active).any(-1),
        lp3=lp3.reshape(S, Q),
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
