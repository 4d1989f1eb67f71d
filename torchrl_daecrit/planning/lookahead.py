"""One-step-lookahead value policy (Sec. VI, Eq. 10-11; Alg. 1 l. 19-28).

For every robot row of the batch and every candidate action ``a`` at once:

1. propagate the robot holonomically, ``p' = p + a dt``, ``v' = a``, and the
   obstacles linearly from the *received* observation, ``p_i' = p_i + v_i dt``;
2. reward ``R(a)`` of the step (``reward.step_reward``): collision from the
   closest approach over the step (``geometry.min_distance_over_step`` with the
   robot's candidate velocity and the obstacle's current velocity, minus the
   radii), goal if ``|p + a dt - g| < radius``, discomfort otherwise;
3. rotate the propagated state to CrowdNav's 13-D rows
   (``geometry.rotate_joint_state``) and evaluate the value net ONCE on
   ``[*b, A]`` candidates;
4. act ``argmax_a R(a) + gamma^(dt v_pref) V(s'_a)``; a candidate that collides
   during the step is terminal, so its value is its reward alone (``V* = 0`` after
   a terminal step, Eq. 12, and exactly the target it is trained on).
   ``mask_collisions=False`` restores CrowdNav's rule, which adds the net's
   extrapolated value of the overlapping state (measured with the shipped
   Crit-LSTM on 500 cases: success 0.948 without the mask, 0.968 with it). The
   goal step is not masked: states past the goal are never trained on and the
   net's values there hover around 1, so masking the goal makes the robot dither.

The policy reads only ``ROBOT_STATE`` and the received ``OBS_*`` keys, never the
``TRUE_*`` keys (CrowdNav's ``query_env=true`` would leak the clean state).
If the robot is already within its radius of its goal it returns stop (index 0).

Robustness of the received obstacle rows: a row with a NaN/inf position,
velocity or radius is treated as absent (masked out). Finite but huge values are
clamped: positions relative to the robot to ``+/-MAX_REL_POS`` m per axis,
velocities to ``+/-MAX_SPEED`` m/s per axis, radii to ``[0, MAX_RADIUS]`` m; all
outputs then stay finite.
"""
from __future__ import annotations

import time

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase
from torch import nn

from .. import keys as K
from ..geometry import min_distance_over_step, rotate_joint_state
from ..reward import RewardConfig, step_reward
from ..actions import holonomic_action_set

__all__ = ["LookaheadPolicy", "MAX_REL_POS", "MAX_SPEED", "MAX_RADIUS"]

MAX_REL_POS = 1e3
MAX_SPEED = 1e2
MAX_RADIUS = 1e2


class LookaheadPolicy(TensorDictModuleBase):
    """Greedy one-step lookahead over the discrete holonomic action set.

    Writes ``ACTION`` (int64 ``[*b]``), ``ACTION_VALUE`` (``[*b, 1]``, the
    lookahead value ``R + gamma^(dt v_pref) V`` of the chosen action) and
    ``DECISION_TIME`` (``[*b, 1]``, wall seconds of this call per robot row).
    The value net is evaluated under ``torch.no_grad()``; none of the nets has
    dropout or batch norm, so its train/eval mode does not change the action.

    Args:
        value_net: a ``TensorDictModule`` from ``models.make_value_net`` (its
            ``.module`` is called directly) or any ``nn.Module`` with
            ``forward(self_state [..., 6], rows [..., N, 13], mask [..., N]) -> [..., 1]``.
        gamma: discount per second of ``v_pref``-normalised time (0.9).
        dt: step length in seconds (0.25).
        include_stop: 81 actions (True) or the 80-action variant (False; then
            there is no stop and the at-goal rule is skipped).
        reward_config: the step reward (``reward.RewardConfig``).
        mask_collisions: value a colliding candidate by its reward alone (default).
        max_batch: ``None`` (default) evaluates all robot rows and actions in ONE
            value-net forward; an int splits the robot rows into groups of at most
            this many (one forward per group, all actions at once). Same actions;
            on CPU ``max_batch=16`` made SARL and CADRL 1.1-1.7x faster at B = 256
            with 15 obstacles (smaller working set) and made no difference for the
            LSTM nets (``docs/planner.md``).
    """

    def __init__(
        self,
        value_net: nn.Module,
        *,
        gamma: float = 0.9,
        dt: float = 0.25,
        include_stop: bool = True,
        reward_config: RewardConfig = RewardConfig(),
        max_batch: int | None = None,
        mask_collisions: bool = True,
    ):
        super().__init__()
        if max_batch is not None and max_batch < 1:
            raise ValueError(f"max_batch must be None or >= 1 robot rows, got {max_batch}")
        self.max_batch = max_batch
        if not 0.0 < gamma <= 1.0:
            raise ValueError(f"gamma must be in (0, 1], got {gamma}")
        if not dt > 0.0:
            raise ValueError(f"dt must be > 0 seconds, got {dt}")
        if not isinstance(value_net, nn.Module):
            raise ValueError(f"value_net must be an nn.Module or TensorDictModule, got {type(value_net).__name__}")
        self.value_net = value_net
        self._value_fn = value_net.module if isinstance(value_net, TensorDictModule) else value_net
        self.gamma = float(gamma)
        self.dt = float(dt)
        self.include_stop = bool(include_stop)
        self.reward_config = reward_config
        self.mask_collisions = bool(mask_collisions)
        self.register_buffer("unit_actions", holonomic_action_set(1.0, include_stop), persistent=False)
        self.in_keys = [K.ROBOT_STATE, K.OBS_POS, K.OBS_VEL, K.OBS_RADIUS, K.OBS_MASK]
        self.out_keys = [K.ACTION, K.ACTION_VALUE, K.DECISION_TIME]

    @property
    def num_actions(self) -> int:
        return self.unit_actions.shape[0]

    def action_velocities(self, robot_state: torch.Tensor) -> torch.Tensor:
        """World-frame velocities ``[*b, A, 2]`` of the actions (the unit set times ``v_pref``)."""
        return self.unit_actions * robot_state[..., K.RS_VPREF, None, None]

    @staticmethod
    def _check(robot_state, obs_pos, obs_vel, obs_radius, obs_mask) -> None:
        b = robot_state.shape[:-1]
        if robot_state.shape[-1] != 9:
            raise ValueError(f"ROBOT_STATE must be [*b, 9], got {tuple(robot_state.shape)}")
        n = obs_pos.shape[-2] if obs_pos.dim() >= 2 else -1
        expected = {"OBS_POS": (*b, n, 2), "OBS_VEL": (*b, n, 2), "OBS_RADIUS": (*b, n), "OBS_MASK": (*b, n)}
        for name, t in zip(expected, (obs_pos, obs_vel, obs_radius, obs_mask)):
            if tuple(t.shape) != expected[name]:
                raise ValueError(
                    f"{name} must have shape {expected[name]} for ROBOT_STATE {tuple(robot_state.shape)}, "
                    f"got {tuple(t.shape)}"
                )
        if not bool(torch.isfinite(robot_state).all()):
            raise ValueError("ROBOT_STATE has non-finite entries; the robot's own state must be exact and finite")

    def lookahead(
        self,
        robot_state: torch.Tensor,
        obs_pos: torch.Tensor,
        obs_vel: torch.Tensor,
        obs_radius: torch.Tensor,
        obs_mask: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Reward ``R``, next-state value ``V`` and ``Q = R + gamma^(dt v_pref) V``, each ``[*b, A]``.

        Args:
            robot_state: ``[*b, 9]``.
            obs_pos, obs_vel: ``[*b, N, 2]`` received world-frame obstacle states.
            obs_radius, obs_mask: ``[*b, N]``.
        """
        self._check(robot_state, obs_pos, obs_vel, obs_radius, obs_mask)
        dt = self.dt
        dtype = robot_state.dtype
        zero = torch.zeros((), dtype=dtype, device=robot_state.device)
        p = robot_state[..., K.RS_PX : K.RS_PY + 1]
        radius = robot_state[..., K.RS_RADIUS]
        v_pref = robot_state[..., K.RS_VPREF]

        # Received rows: drop the non-finite ones, clamp the huge ones (module docstring).
        finite = torch.isfinite(obs_pos).all(-1) & torch.isfinite(obs_vel).all(-1) & torch.isfinite(obs_radius)
        mask = obs_mask.bool() & finite
        m2 = mask.unsqueeze(-1)
        rel = torch.where(m2, obs_pos.to(dtype) - p.unsqueeze(-2), zero).clamp(-MAX_REL_POS, MAX_REL_POS)
        vel = torch.where(m2, obs_vel.to(dtype), zero).clamp(-MAX_SPEED, MAX_SPEED)
        rad = torch.where(mask, obs_radius.to(dtype), zero).clamp(0.0, MAX_RADIUS)

        # Robot-centred frame (the rotation only sees differences): robot at the origin.
        a = self.action_velocities(robot_state)  # [*b, A, 2]
        step = a * dt
        goal = robot_state[..., K.RS_GX : K.RS_GY + 1] - p  # [*b, 2]

        # Reward of the step.
        rel_vel = vel.unsqueeze(-3) - a.unsqueeze(-2)  # [*b, A, N, 2]
        gap = min_distance_over_step(rel.unsqueeze(-3), rel_vel, dt) - (radius[..., None, None] + rad.unsqueeze(-2))
        gap = gap.masked_fill(~mask.unsqueeze(-2), float("inf"))
        if gap.shape[-1] == 0:
            d_min = gap.new_full(gap.shape[:-1], float("inf"))
        else:
            d_min = gap.amin(-1)  # [*b, A]
        reached = torch.linalg.vector_norm(goal.unsqueeze(-2) - step, dim=-1) < radius.unsqueeze(-1)
        reward = step_reward(reached, d_min < 0, d_min, dt, self.reward_config).to(dtype)

        # Propagated joint state of every candidate, rotated to the robot frame.
        lead = (*a.shape[:-1],)
        rs = robot_state.unsqueeze(-2).expand(*lead, 9)
        # (p', v', radius, g, v_pref, theta) with p' = a dt and v' = a, relative to p.
        robot_next = torch.cat(
            [step, a, rs[..., K.RS_RADIUS, None], goal.unsqueeze(-2).expand(*lead, 2), rs[..., K.RS_VPREF :]], -1
        )
        n = rel.shape[-2]
        cand = (*lead, n)
        obs_next = (rel + vel * dt).unsqueeze(-3).expand(*cand, 2)
        self_state, rows = rotate_joint_state(
            robot_next, obs_next, vel.unsqueeze(-3).expand(*cand, 2), rad.unsqueeze(-2).expand(*cand)
        )
        value = self._value_fn(self_state, rows, mask.unsqueeze(-2).expand(*cand)).squeeze(-1)
        discount = torch.pow(torch.as_tensor(self.gamma, dtype=dtype), dt * v_pref).unsqueeze(-1)
        q = reward + discount * value
        if self.mask_collisions:
            q = torch.where(d_min < 0, reward, q)
        return reward, value, q

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        start = time.perf_counter()
        robot_state = tensordict.get(K.ROBOT_STATE)
        batch = robot_state.shape[:-1]
        inputs = [robot_state, *(tensordict.get(k) for k in self.in_keys[1:])]
        with torch.no_grad():
            if self.max_batch is None or batch.numel() <= self.max_batch:
                _, _, q = self.lookahead(*inputs)
            else:
                self._check(*inputs)
                flat = [x.reshape(batch.numel(), *x.shape[len(batch):]) for x in inputs]
                parts = zip(*(x.split(self.max_batch) for x in flat))
                q = torch.cat([self.lookahead(*part)[2] for part in parts]).reshape(*batch, -1)
            action = q.argmax(-1)
            if self.include_stop:
                to_goal = robot_state[..., K.RS_GX : K.RS_GY + 1] - robot_state[..., K.RS_PX : K.RS_PY + 1]
                at_goal = torch.linalg.vector_norm(to_goal, dim=-1) < robot_state[..., K.RS_RADIUS]
                action = torch.where(at_goal, torch.zeros_like(action), action)
            chosen = q.gather(-1, action.unsqueeze(-1))
        elapsed = (time.perf_counter() - start) / max(batch.numel(), 1)
        tensordict.set(K.ACTION, action)
        tensordict.set(K.ACTION_VALUE, chosen)
        tensordict.set(K.DECISION_TIME, torch.full((*batch, 1), elapsed, dtype=torch.float32, device=q.device))
        return tensordict
