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
every feature stays finite. Absent and padding rows are zero before the rotation.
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

    ``mask = obs_mask & finite(row)``; the rows outside ``mask`` are zeroed, then
    ``rel_pos = obs_pos - robot_pos`` is clamped to ``+/-MAX_REL_POS``, ``vel`` to
    ``+/-MAX_SPEED`` and ``radius`` to ``[0, MAX_RADIUS]``. Everything is cast to
    ``robot_pos``'s dtype.

    Args:
        robot_pos: ``[*b, 2]`` the robot's position.
        obs_pos, obs_vel: ``[*b, N, 2]`` world-frame obstacle positions/velocities.
        obs_radius, obs_mask: ``[*b, N]``.
    """
    dtype = robot_pos.dtype
    zero = torch.zeros((), dtype=dtype, device=robot_pos.device)
    finite = torch.isfinite(obs_pos).all(-1) & torch.isfinite(obs_vel).all(-1) & torch.isfinite(obs_radius)
    mask = obs_mask.bool() & finite
    m2 = mask.unsqueeze(-1)
    rel = torch.where(m2, obs_pos.to(dtype) - robot_pos.unsqueeze(-2), zero).clamp(-MAX_REL_POS, MAX_REL_POS)
    vel = torch.where(m2, obs_vel.to(dtype), zero).clamp(-MAX_SPEED, MAX_SPEED)
    rad = torch.where(mask, obs_radius.to(dtype), zero).clamp(0.0, MAX_RADIUS)
    return rel, vel, rad, mask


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
