"""ORCA through ``pyrvo`` (the RVO2 C++ library): obstacle controller and robot policy.

Parameters and rules follow CrowdNav (DESIGN.md Sec. 3, notes/crowdnav-equivalence.md):
neighbor_dist 10, max_neighbors 10, time_horizon 5, time_horizon_obst 5, max
speed 1, every agent's radius padded by +0.01 (+ a safety space for the robot
policy); preferred velocity = goal - position, normalised only when longer than
1 m. The obstacles of one episode share ONE simulator (outcome-equivalent to
CrowdNav's private simulator per human, and faster).
"""
from __future__ import annotations

import numpy as np
import pyrvo
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from .. import keys as K

__all__ = ["ORCA_PARAMS", "ObstacleOrca", "OrcaPolicy", "preferred_velocity"]

#: neighbor_dist, max_neighbors, time_horizon, time_horizon_obst (CrowdNav's orca.py).
ORCA_PARAMS = (10.0, 10, 5.0, 5.0)
RADIUS_PADDING = 0.01


def preferred_velocity(pos: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
    """``goal - pos``, normalised to unit length only when it is longer than 1 m."""
    d = goal - pos
    n = torch.linalg.vector_norm(d, dim=-1, keepdim=True)
    return torch.where(n > 1.0, d / n.clamp_min(1e-12), d)


class ObstacleOrca:
    """One RVO2 simulator per env row holding that row's ORCA obstacles.

    Obstacles are agents ``0..m-1``; with ``robot_visible`` the robots are
    appended as agents whose position and velocity are overwritten from the
    true robot state before every step, so obstacles react to them.
    """

    def __init__(self, batch_size: int, dt: float, radius: float = 0.3, max_speed: float = 1.0):
        self.dt = dt
        self.radius = radius
        self.max_speed = max_speed
        self.sims: list[pyrvo.RVOSimulator | None] = [None] * batch_size
        self.counts = [0] * batch_size
        self.robot_agents = [0] * batch_size

    def reset_row(self, b: int, obstacle_pos: np.ndarray, robot_pos: np.ndarray | None) -> None:
        sim = pyrvo.RVOSimulator(self.dt, *ORCA_PARAMS, self.radius + RADIUS_PADDING, self.max_speed)
        for x, y in obstacle_pos.tolist():
            sim.add_agent((x, y))
        n_rob = 0
        if robot_pos is not None:
            for x, y in robot_pos.tolist():
                sim.add_agent((x, y))
                n_rob += 1
        self.sims[b] = sim
        self.counts[b] = int(obstacle_pos.shape[0])
        self.robot_agents[b] = n_rob

    def step(
        self,
        rows: list[int],
        pref_vel: list,
        robot_pos: list | None,
        robot_vel: list | None,
        out_pos: np.ndarray,
        out_vel: np.ndarray,
    ) -> None:
        """Advance the simulators of ``rows``; write new positions/velocities in place.

        ``pref_vel[b][j]`` is obstacle j's preferred velocity in row b (nested
        lists, as from ``Tensor.tolist()``); ``out_pos``/``out_vel`` are
        ``[B, M, 2]`` float64 arrays.
        """
        vals: list[float] = []
        flat_idx: list[int] = []
        M = out_pos.shape[1]
        for b in rows:
            sim = self.sims[b]
            m = self.counts[b]
            pv = pref_vel[b]
            for j in range(m):
                sim.set_agent_pref_velocity(j, (pv[j][0], pv[j][1]))
            if self.robot_agents[b]:
                rp, rv = robot_pos[b], robot_vel[b]
                for k in range(self.robot_agents[b]):
                    sim.set_agent_position(m + k, (rp[k][0], rp[k][1]))
                    sim.set_agent_velocity(m + k, (rv[k][0], rv[k][1]))
                    sim.set_agent_pref_velocity(m + k, (0.0, 0.0))
            sim.do_step()
            for j in range(m):
                p = sim.get_agent_position(j)
                v = sim.get_agent_velocity(j)
                vals += (p.x, p.y, v.x, v.y)
            flat_idx.extend(range(b * M, b * M + m))
        if flat_idx:
            arr = np.asarray(vals, dtype=np.float64).reshape(-1, 4)
            out_pos.reshape(-1, 2)[flat_idx] = arr[:, :2]
            out_vel.reshape(-1, 2)[flat_idx] = arr[:, 2:]


class OrcaPolicy(TensorDictModuleBase):
    """ORCA robot policy (CrowdNav's ``ORCA``), a baseline and the imitation demonstrator.

    Works on what the robot *receives*: for each robot row it builds an RVO2
    simulator with the robot and every real obstacle of the observation
    (positions, velocities), obstacles with preferred velocity 0, the robot with
    the goal rule, all radii padded by ``0.01 + safety_space``, and returns the
    robot's new velocity as the action (use the env with ``action_mode="velocity"``).
    Non-finite obstacle rows are ignored; positions are clamped to +/-1e4 m; the returned
    velocity is rescaled to at most ``v_pref`` (RVO2 can exceed it when agents overlap).
    """

    in_keys = [K.ROBOT_STATE, K.OBS_POS, K.OBS_VEL, K.OBS_RADIUS, K.OBS_MASK]
    out_keys = [K.ACTION]

    def __init__(self, dt: float = 0.25, safety_space: float = 0.0, max_speed: float = 1.0):
        super().__init__()
        self.dt = dt
        self.safety_space = safety_space
        self.max_speed = max_speed

    def velocities(self, robot_state: torch.Tensor, pos, vel, radius, mask) -> torch.Tensor:
        batch_shape = robot_state.shape[:-1]
        rs = robot_state.reshape(-1, robot_state.shape[-1]).double()
        rows, n = rs.shape[0], pos.shape[-2]  # explicit row count: n may be 0 (no obstacles)
        pos = pos.reshape(rows, n, 2).double()
        vel = vel.reshape(rows, n, 2).double()
        radius = radius.reshape(rows, n).double()
        ok = mask.reshape(rows, n) & torch.isfinite(pos).all(-1) & torch.isfinite(vel).all(-1) & torch.isfinite(radius)
        pos = pos.nan_to_num(0.0).clamp(-1e4, 1e4)
        vel = vel.nan_to_num(0.0).clamp(-1e2, 1e2)
        pref = preferred_velocity(rs[:, K.RS_PX : K.RS_PY + 1], rs[:, K.RS_GX : K.RS_GY + 1])
        pad = RADIUS_PADDING + self.safety_space
        rs_l, pos_l, vel_l, rad_l, ok_l, pref_l = (
            rs.tolist(), pos.tolist(), vel.tolist(), radius.tolist(), ok.tolist(), pref.tolist()
        )
        out = []
        for i in range(rs.shape[0]):
            r = rs_l[i]
            sim = pyrvo.RVOSimulator(self.dt, *ORCA_PARAMS, r[K.RS_RADIUS] + pad, r[K.RS_VPREF])
            sim.add_agent(
                (r[K.RS_PX], r[K.RS_PY]), *ORCA_PARAMS, r[K.RS_RADIUS] + pad, r[K.RS_VPREF], (r[K.RS_VX], r[K.RS_VY])
            )
            for j in range(n):
                if ok_l[i][j]:
                    p, v = pos_l[i][j], vel_l[i][j]
                    sim.add_agent((p[0], p[1]), *ORCA_PARAMS, rad_l[i][j] + pad, self.max_speed, (v[0], v[1]))
            sim.set_agent_pref_velocity(0, (pref_l[i][0], pref_l[i][1]))
            sim.do_step()
            v0 = sim.get_agent_velocity(0)
            out.append((v0.x, v0.y))
        vel = torch.tensor(out, dtype=torch.float64).reshape(rows, 2)
        # RVO2 can return more than max speed when received agents overlap the robot (infeasible
        # half-planes); rescale to v_pref as the env does, so the action stays inside its spec.
        speed = torch.linalg.vector_norm(vel, dim=-1, keepdim=True)
        v_pref = rs[:, K.RS_VPREF : K.RS_VPREF + 1]
        vel = torch.where(speed > v_pref, vel * (v_pref / speed.clamp_min(1e-12)), vel)
        return vel.to(torch.float32).reshape(*batch_shape, 2)

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        td.set(
            K.ACTION,
            self.velocities(td[K.ROBOT_STATE], td[K.OBS_POS], td[K.OBS_VEL], td[K.OBS_RADIUS], td[K.OBS_MASK]),
        )
        return td
