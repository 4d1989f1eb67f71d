"""The value nets' input pipeline, shared by acting and training (Sec. VI, Eq. 10-12).

``JointStateFeatures`` turns a (received) observation into the robot-frame
features every value net reads: it sanitises the obstacle rows
(:func:`sanitize_obstacles`) and rotates them to CrowdNav's 13-D joint-state rows
(``geometry.rotate_relative_joint_state``). The lookahead planner evaluates it on
the propagated candidate states ``[*b, A]`` and the value loss on the stored
states, through the same ``TensorDictSequential(JointStateFeatures(), value_net)``
(``models.make_value_model``), so acting and training see the same features.

Robustness of the obstacle rows: a row with a NaN/inf position, velocity or
radius is treated as absent (``JOINT_MASK`` False). Finite but huge values are
clamped: positions relative to the robot to ``+/-MAX_REL_POS`` m per axis,
velocities to ``+/-MAX_SPEED`` m/s per axis, radii to ``[0, MAX_RADIUS]`` m, so
every feature stays finite. Absent and padding rows are zeroed (``JOINT_MASK``
marks them; the value nets ignore their contents).
"""
from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from .. import keys as K
from ..geometry import rotate_relative_joint_state

__all__ = ["JointStateFeatures", "sanitize_obstacles", "MAX_REL_POS", "MAX_SPEED", "MAX_RADIUS"]

#: Clamp (m, per axis) of an obstacle position relative to the robot.
MAX_REL_POS = 1e3
#: Clamp (m/s, per axis) of an obstacle velocity.
MAX_SPEED = 1e2
#: Upper clamp (m) of an obstacle radius (the lower one is 0).
MAX_RADIUS = 1e2


def sanitize_obstacles(
    robot_pos: torch.Tensor,
    obs_pos: torch.Tensor,
    obs_vel: torch.Tensor,
    obs_radius: torch.Tensor,
    obs_mask: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Robot-relative, finite obstacle rows: ``(rel_pos, vel, radius, mask)``.

    ``mask = obs_mask & finite(row)``; the rows outside ``mask`` are zeroed (world
    position, velocity, radius), then ``rel_pos = obs_pos - robot_pos`` is clamped to
    ``+/-MAX_REL_POS``, ``vel`` to ``+/-MAX_SPEED`` and ``radius`` to ``[0, MAX_RADIUS]``.
    A dropped row thus holds ``rel_pos = -robot_pos`` (clamped), zero velocity and
    radius: finite, and ignored by every consumer (``mask``). Everything is cast to
    ``robot_pos``'s dtype. Leading dims along which all inputs are ``expand``-ed
    views (the planner's candidates) are computed once; the values are the same.

    Args:
        robot_pos: ``[*b, 2]`` the robot's position.
        obs_pos, obs_vel: ``[*b, N, 2]`` world-frame obstacle positions/velocities.
        obs_radius, obs_mask: ``[*b, N]``.
    """
    dtype = robot_pos.dtype
    zero = torch.zeros((), dtype=dtype, device=robot_pos.device)
    lead = obs_mask.shape
    # Leading dims that the inputs only broadcast (``expand``-ed, e.g. the planner's candidates) are
    # computed once and broadcast back: the same values, without A copies of the same rows.
    keep = _unexpanded_dims(lead, obs_pos, obs_vel, obs_radius, obs_mask)
    pos, vel, rad, mask = (_narrow(t, keep) for t in (obs_pos, obs_vel, obs_radius, obs_mask))
    # x * 0 is (+-)0 for a finite x and NaN for NaN/inf, so a row is finite iff its probe is 0 (exact:
    # no overflow for huge finite values, and fewer kernels than isfinite per tensor).
    probe = (pos * 0).sum(-1) + (vel * 0).sum(-1) + rad * 0
    mask = mask.bool() & (probe == 0)
    m2 = mask.unsqueeze(-1)
    # Zero the dropped rows' world positions, then subtract the robot's (the only full-size step).
    pos = torch.where(m2, pos.to(dtype), zero)
    rel = (pos - robot_pos.unsqueeze(-2)).clamp(-MAX_REL_POS, MAX_REL_POS)
    vel = torch.where(m2, vel.to(dtype), zero).clamp(-MAX_SPEED, MAX_SPEED)
    rad = torch.where(mask, rad.to(dtype), zero).clamp(0.0, MAX_RADIUS)
    return rel, vel.expand(*lead, 2), rad.expand(lead), mask.expand(lead)


def _unexpanded_dims(lead: torch.Size, *tensors: torch.Tensor) -> list[bool]:
    """Per leading dim of ``lead`` (the ``[*b, N]`` of the rows): False where every tensor has stride 0."""
    n = len(lead) - 1  # the batch dims ``*b`` (the row dim N is always kept)
    if 0 not in tensors[0].stride()[:n]:
        return [True] * (n + 1)  # not expanded: nothing to share
    return [
        not (lead[i] > 1 and all(t.dim() > i and t.shape[i] == lead[i] and t.stride(i) == 0 for t in tensors))
        for i in range(n)
    ] + [True]


def _narrow(t: torch.Tensor, keep: list[bool]) -> torch.Tensor:
    """``t`` with the dims not in ``keep`` reduced to size 1 (they broadcast back)."""
    if all(keep):
        return t
    return t[tuple(slice(None) if k else slice(0, 1) for k in keep)]


class JointStateFeatures(TensorDictModuleBase):
    """Observation -> the value nets' robot-frame features (no parameters).

    Reads ``[ROBOT_STATE, OBS_POS, OBS_VEL, OBS_RADIUS, OBS_MASK]`` and writes
    ``SELF_STATE [*b, 6]``, ``JOINT_STATE [*b, N, 13]`` and ``JOINT_MASK [*b, N]``
    (real and finite rows) for any leading dims ``*b`` (``[B]``, ``[B, K]``, the
    planner's ``[*b, A]`` candidates). The relative positions are computed once,
    ``obs_pos - robot_pos``, clamped and rotated; nothing is added back.

    Examples:
        >>> from tensordict.nn import TensorDictSequential
        >>> from torchrl_daecrit.models import make_value_net
        >>> model = TensorDictSequential(JointStateFeatures(), make_value_net("crit_lstm"))
    """

    def __init__(self):
        super().__init__()
        self.in_keys = [K.ROBOT_STATE, K.OBS_POS, K.OBS_VEL, K.OBS_RADIUS, K.OBS_MASK]
        self.out_keys = [K.SELF_STATE, K.JOINT_STATE, K.JOINT_MASK]

    @staticmethod
    def features(
        robot_state: torch.Tensor,
        obs_pos: torch.Tensor,
        obs_vel: torch.Tensor,
        obs_radius: torch.Tensor,
        obs_mask: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(self_state [*b, 6], rows [*b, N, 13], mask [*b, N])`` of one observation."""
        rel, vel, rad, mask = sanitize_obstacles(
            robot_state[..., K.RS_PX : K.RS_PY + 1], obs_pos, obs_vel, obs_radius, obs_mask
        )
        self_state, rows = rotate_relative_joint_state(robot_state, rel, vel, rad)
        return self_state, rows, mask

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        self_state, rows, mask = self.features(*(tensordict.get(k) for k in self.in_keys))
        tensordict.set(K.SELF_STATE, self_state)
        tensordict.set(K.JOINT_STATE, rows)
        tensordict.set(K.JOINT_MASK, mask)
        return tensordict
