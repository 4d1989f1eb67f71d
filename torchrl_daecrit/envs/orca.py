"""ORCA obstacle controller and ORCA robot policy, on one of two backends.

``orca_backend="pyrvo"`` (default) drives ``pyrvo`` (the RVO2 C++ library);
``"torch"`` runs the same algorithm in float64 for all simulators at once
(:mod:`.orca_torch`). Parameters and rules follow CrowdNav, the simulator of
the paper's Sec. VII-A (docs/env.md): neighbor_dist 10, max_neighbors 10,
time_horizon 5, time_horizon_obst 5, max speed 1, every agent's radius padded
by +0.01 (+ a safety space for the robot policy); preferred velocity = goal -
position, normalised only when longer than 1 m. The obstacles of one episode
share ONE simulator (outcome-equivalent to CrowdNav's private simulator per
human, and faster).
"""
from __future__ import annotations

import numpy as np
import pyrvo
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from .. import keys as K
from ..errors import ConfigError
from .orca_torch import orca_new_velocity, orca_step

__all__ = ["ORCA_BACKENDS", "ORCA_PARAMS", "ObstacleOrca", "OrcaPolicy", "check_orca_backend", "preferred_velocity"]

#: neighbor_dist, max_neighbors, time_horizon, time_horizon_obst (CrowdNav's orca.py).
ORCA_PARAMS = (10.0, 10, 5.0, 5.0)
RADIUS_PADDING = 0.01
#: ``"pyrvo"``: the RVO2 C++ library, one simulator per row; ``"torch"``: :mod:`.orca_torch`, all rows at once.
ORCA_BACKENDS = ("pyrvo", "torch")


def check_orca_backend(backend) -> str:
    """``backend`` if it is one of :data:`ORCA_BACKENDS`, else ConfigError naming it."""
    if not isinstance(backend, str) or backend not in ORCA_BACKENDS:
        raise ConfigError(f"unknown orca_backend {backend!r}; valid: {', '.join(ORCA_BACKENDS)}")
    return backend


def _torch_orca_kwargs(dt: float) -> dict:
    nd, mn, th, _ = ORCA_PARAMS  # no static obstacles: time_horizon_obst is unused
    return dict(neighbor_dist=nd, max_neighbors=mn, time_horizon=th, time_step=dt)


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

    ``backend="torch"`` keeps every row's agents in ``[B, n_max + num_robots]``
    float64 slots (obstacle j in slot j, robot k in slot ``n_max + k``, a mask
    for the real ones) and steps all rows at once with :func:`.orca_torch.orca_step`.
    """

    def __init__(
        self,
        batch_size: int,
        dt: float,
        radius: float = 0.3,
        max_speed: float = 1.0,
        backend: str = "pyrvo",
        n_max: int = 0,
        num_robots: int = 0,
    ):
        self.dt = dt
        self.radius = radius
        self.max_speed = max_speed
        self.backend = check_orca_backend(backend)
        self.sims: list[pyrvo.RVOSimulator | None] = [None] * batch_size
        self.counts = [0] * batch_size
        self.robot_agents = [0] * batch_size
        if self.backend == "torch":
            A = n_max + num_robots
            self.n_max = n_max
            self._pos = torch.zeros(batch_size, A, 2, dtype=torch.float64)
            self._vel = torch.zeros(batch_size, A, 2, dtype=torch.float64)
            self._mask = torch.zeros(batch_size, A, dtype=torch.bool)
            self._radius = torch.full((batch_size, A), radius + RADIUS_PADDING, dtype=torch.float64)
            self._max_speed = torch.full((batch_size, A), float(max_speed), dtype=torch.float64)

    def reset_row(self, b: int, obstacle_pos: np.ndarray, robot_pos: np.ndarray | None) -> None:
        if self.backend == "torch":
            m, M = int(obstacle_pos.shape[0]), self.n_max
            k = 0 if robot_pos is None else int(robot_pos.shape[0])
            if m > M or M + k > self._pos.shape[1]:
                raise ValueError(f"row {b}: {m} obstacles and {k} robots exceed the {M} + robot slots")
            self._pos[b] = 0.0
            self._vel[b] = 0.0
            self._mask[b] = False
            self._pos[b, :m] = torch.from_numpy(np.asarray(obstacle_pos, dtype=np.float64))
            self._mask[b, :m] = True
            if k:
                self._pos[b, M : M + k] = torch.from_numpy(np.asarray(robot_pos, dtype=np.float64))
                self._mask[b, M : M + k] = True
            self.counts[b] = m
            self.robot_agents[b] = k
            return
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
        pref_vel: torch.Tensor,
        robot_pos: torch.Tensor | None,
        robot_vel: torch.Tensor | None,
        out_pos: np.ndarray,
        out_vel: np.ndarray,
    ) -> None:
        """Advance the simulators of ``rows``; write new positions/velocities in place.

        ``pref_vel`` ``[B, M, 2]``: the obstacles' preferred velocities;
        ``robot_pos``/``robot_vel`` ``[B, K, 2]`` (with visible robots, else
        None); ``out_pos``/``out_vel`` are ``[B, M, 2]`` float64 arrays.
        """
        if self.backend == "torch":
            self._step_torch(rows, pref_vel, robot_pos, robot_vel, out_pos, out_vel)
            return
        pref_vel = pref_vel.tolist()
        if robot_pos is not None:
            robot_pos, robot_vel = robot_pos.tolist(), robot_vel.tolist()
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

    def _step_torch(self, rows, pref_vel, robot_pos, robot_vel, out_pos, out_vel) -> None:
        if not rows:
            return
        idx = torch.tensor(rows, dtype=torch.long)
        M = self.n_max
        pos, vel = self._pos[idx], self._vel[idx]
        pref = torch.zeros_like(pos)
        pref[:, :M] = pref_vel[idx].to(torch.float64)
        R = pos.shape[1] - M
        if R:  # visible robots: true position and commanded velocity, preferred velocity 0
            pos[:, M:] = robot_pos[idx].to(torch.float64)
            vel[:, M:] = robot_vel[idx].to(torch.float64)
        mask = self._mask[idx]
        new_pos, new_vel = orca_step(
            pos, vel, pref, self._radius[idx], self._max_speed[idx], mask, **_torch_orca_kwargs(self.dt)
        )
        self._pos[idx], self._vel[idx] = new_pos, new_vel
        obs = mask[:, :M].unsqueeze(-1).numpy()
        out_pos[rows] = np.where(obs, new_pos[:, :M].numpy(), out_pos[rows])
        out_vel[rows] = np.where(obs, new_vel[:, :M].numpy(), out_vel[rows])


class OrcaPolicy(TensorDictModuleBase):
    """ORCA robot policy (CrowdNav's ``ORCA``), a baseline and the imitation demonstrator.

    Works on what the robot *receives*: for each robot row it builds an RVO2
    simulator with the robot and every real obstacle of the observation
    (positions, velocities), obstacles with preferred velocity 0, the robot with
    the goal rule, all radii padded by ``0.01 + safety_space``, and returns the
    robot's new velocity as the action (use the env with ``action_mode="velocity"``).
    Non-finite obstacle rows are ignored; positions are clamped to +/-1e4 m; the returned
    velocity is rescaled to at most ``v_pref`` (RVO2 can exceed it when agents overlap).
    ``orca_backend="torch"`` solves all rows at once with :mod:`.orca_torch` (float64)
    instead of one pyrvo simulator per row.
    """

    in_keys = [K.ROBOT_STATE, K.OBS_POS, K.OBS_VEL, K.OBS_RADIUS, K.OBS_MASK]
    out_keys = [K.ACTION]

    def __init__(self, dt: float = 0.25, safety_space: float = 0.0, max_speed: float = 1.0, orca_backend: str = "pyrvo"):
        super().__init__()
        self.dt = dt
        self.safety_space = safety_space
        self.max_speed = max_speed
        self.orca_backend = check_orca_backend(orca_backend)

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
        if self.orca_backend == "torch":
            vel = self._velocities_torch(rs, pos, vel, radius, ok, pref, pad)
        else:
            vel = self._velocities_pyrvo(rs, pos, vel, radius, ok, pref, pad, n)
        # RVO2 can return more than max speed when received agents overlap the robot (infeasible
        # half-planes); rescale to v_pref as the env does, so the action stays inside its spec.
        speed = torch.linalg.vector_norm(vel, dim=-1, keepdim=True)
        v_pref = rs[:, K.RS_VPREF : K.RS_VPREF + 1]
        vel = torch.where(speed > v_pref, vel * (v_pref / speed.clamp_min(1e-12)), vel)
        return vel.to(torch.float32).reshape(*batch_shape, 2)

    def _velocities_torch(self, rs, pos, vel, radius, ok, pref, pad) -> torch.Tensor:
        """Agent 0 = the robot, then the obstacles (mask ``ok``), all rows in one call."""
        rows = rs.shape[0]
        f64 = torch.float64
        a_pos = torch.cat([rs[:, None, K.RS_PX : K.RS_PY + 1], pos], dim=1)
        a_vel = torch.cat([rs[:, None, K.RS_VX : K.RS_VY + 1], vel], dim=1)
        a_pref = torch.cat([pref.unsqueeze(1), torch.zeros_like(pos)], dim=1)
        a_rad = torch.cat([rs[:, K.RS_RADIUS : K.RS_RADIUS + 1], radius.nan_to_num(0.0)], dim=1) + pad
        a_speed = torch.cat([rs[:, K.RS_VPREF : K.RS_VPREF + 1], torch.full_like(radius, self.max_speed, dtype=f64)], dim=1)
        a_mask = torch.cat([torch.ones(rows, 1, dtype=torch.bool), ok], dim=1)
        new = orca_new_velocity(a_pos, a_vel, a_pref, a_rad, a_speed, a_mask, num_query=1, **_torch_orca_kwargs(self.dt))
        return new[:, 0]

    def _velocities_pyrvo(self, rs, pos, vel, radius, ok, pref, pad, n) -> torch.Tensor:
        rows = rs.shape[0]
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
        return torch.tensor(out, dtype=torch.float64).reshape(rows, 2)

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        td.set(
            K.ACTION,
            self.velocities(td[K.ROBOT_STATE], td[K.OBS_POS], td[K.OBS_VEL], td[K.OBS_RADIUS], td[K.OBS_MASK]),
        )
        return td
