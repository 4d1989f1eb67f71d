"""Pure tensor geometry shared by the env, the planner and the models.

All functions broadcast over arbitrary leading dimensions and never branch on
data (no Python control flow over tensor values), so they run batched over
envs, robots, obstacles and candidate actions at once.
"""
from __future__ import annotations

import math

import torch

from . import keys as K

__all__ = [
    "min_distance_over_step",
    "rotate_joint_state",
    "rotate_relative_joint_state",
    "time_to_collision",
    "SELF_STATE_DIM",
    "OBSTACLE_STATE_DIM",
    "JOINT_STATE_DIM",
]

SELF_STATE_DIM = 6
OBSTACLE_STATE_DIM = 7
JOINT_STATE_DIM = SELF_STATE_DIM + OBSTACLE_STATE_DIM


def min_distance_over_step(rel_pos: torch.Tensor, rel_vel: torch.Tensor, dt: float) -> torch.Tensor:
    """Closest centre distance between two agents over one step of linear motion.

    ``rel_pos = p_other - p_self`` at the start of the step and ``rel_vel =
    v_other - v_self``; the relative position sweeps the segment ``rel_pos ->
    rel_pos + rel_vel * dt`` and this returns the distance from the origin to that
    segment (CrowdNav's ``point_to_segment_dist``), shape ``rel_pos.shape[:-1]``.
    Subtract the radii to get the boundary distance ``d_min`` of the paper's
    reward (Sec. VI-A).
    """
    seg = rel_vel * dt
    seg_len2 = (seg * seg).sum(-1)
    # u = projection of the origin onto the segment, clamped to [0, 1].
    u = -(rel_pos * seg).sum(-1) / seg_len2.clamp_min(1e-12)
    u = torch.where(seg_len2 > 0, u.clamp(0.0, 1.0), torch.zeros_like(u))
    closest = rel_pos + u.unsqueeze(-1) * seg
    return torch.linalg.vector_norm(closest, dim=-1)


def rotate_joint_state(
    robot_state: torch.Tensor,
    obs_pos: torch.Tensor,
    obs_vel: torch.Tensor,
    obs_radius: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Robot-centric rotation of CrowdNav (``CADRL.rotate``), batched and padded.

    ``rotate_relative_joint_state(robot_state, obs_pos - p, obs_vel, obs_radius)``
    with ``p`` the robot's position: see there for the frame and the outputs.

    Args:
        robot_state: ``[*b, 9]`` (px, py, vx, vy, radius, gx, gy, v_pref, theta).
        obs_pos, obs_vel: ``[*b, N, 2]`` world-frame obstacle positions/velocities.
        obs_radius: ``[*b, N]``.
    """
    rel_pos = obs_pos - robot_state[..., K.RS_PX : K.RS_PY + 1].unsqueeze(-2)
    return rotate_relative_joint_state(robot_state, rel_pos, obs_vel, obs_radius)


def rotate_relative_joint_state(
    robot_state: torch.Tensor,
    rel_pos: torch.Tensor,
    obs_vel: torch.Tensor,
    obs_radius: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor]:
    """CrowdNav's robot-centric rotation from obstacle positions *relative to the robot*.

    The frame has its x axis pointing from the robot to its goal
    (``rot = atan2(gy - py, gx - px)``). Taking ``rel_pos = p_i - p`` directly
    lets a caller that already works in a robot-centred frame (the lookahead, the
    feature module's clamp) skip a world-frame round trip.

    Args:
        robot_state: ``[*b, 9]`` (px, py, vx, vy, radius, gx, gy, v_pref, theta).
        rel_pos: ``[*b, N, 2]`` obstacle positions minus the robot's (world axes).
        obs_vel: ``[*b, N, 2]`` world-frame obstacle velocities.
        obs_radius: ``[*b, N]``.

    Returns:
        ``self_state [*b, 6]`` = (dg, v_pref, theta'=0, radius, vx', vy') and
        ``rows [*b, N, 13]`` = self_state ++ (px1', py1', vx1', vy1', radius1, da,
        radius_sum), the joint state fed to every value network.
    """
    p = robot_state[..., K.RS_PX : K.RS_PY + 1]
    v = robot_state[..., K.RS_VX : K.RS_VY + 1]
    g = robot_state[..., K.RS_GX : K.RS_GY + 1]
    radius = robot_state[..., K.RS_RADIUS]
    v_pref = robot_state[..., K.RS_VPREF]
    to_goal = g - p
    rot = torch.atan2(to_goal[..., 1], to_goal[..., 0])
    cos, sin = torch.cos(rot), torch.sin(rot)
    dg = torch.linalg.vector_norm(to_goal, dim=-1)
    vx = v[..., 0] * cos + v[..., 1] * sin
    vy = v[..., 1] * cos - v[..., 0] * sin
    self_state = torch.stack([dg, v_pref, torch.zeros_like(dg), radius, vx, vy], dim=-1)

    c, s = cos.unsqueeze(-1), sin.unsqueeze(-1)
    rel = rel_pos
    px1 = rel[..., 0] * c + rel[..., 1] * s
    py1 = rel[..., 1] * c - rel[..., 0] * s
    vx1 = obs_vel[..., 0] * c + obs_vel[..., 1] * s
    vy1 = obs_vel[..., 1] * c - obs_vel[..., 0] * s
    da = torch.linalg.vector_norm(rel, dim=-1)
    radius_sum = radius.unsqueeze(-1) + obs_radius
    obstacle_part = torch.stack([px1, py1, vx1, vy1, obs_radius, da, radius_sum], dim=-1)
    rows = torch.cat([self_state.unsqueeze(-2).expand(*obstacle_part.shape[:-1], SELF_STATE_DIM), obstacle_part], -1)
    return self_state, rows


def time_to_collision(
    rel_pos: torch.Tensor, rel_vel: torch.Tensor, radius_sum: torch.Tensor
) -> torch.Tensor:
    """Constant-velocity time to first contact (s), ``+inf`` if never, 0 if overlapping.

    ``rel_pos = p_obstacle - p_robot`` and ``rel_vel = v_obstacle - v_robot``
    (``[..., 2]``), ``radius_sum`` ``[...]``. Solves ``|rel_pos + t rel_vel| =
    radius_sum`` for the earliest ``t >= 0``; the criticality of Crit-LSTM
    (Sec. VI-B) is ``1 / tau``.
    """
    a2 = (rel_vel * rel_vel).sum(-1)
    b = (rel_pos * rel_vel).sum(-1)
    c = (rel_pos * rel_pos).sum(-1) - radius_sum * radius_sum
    disc = b * b - a2 * c
    approaching = (a2 > 0) & (b < 0) & (disc >= 0)
    tau = (-b - torch.sqrt(disc.clamp_min(0.0))) / a2.clamp_min(1e-12)
    inf = torch.full_like(tau, math.inf)
    tau = torch.where(approaching, tau.clamp_min(0.0), inf)
    return torch.where(c <= 0, torch.zeros_like(tau), tau)
