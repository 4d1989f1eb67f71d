"""One-step-lookahead value policy (Sec. VI, Eq. 10-11; Alg. 1 l. 19-28).

For every robot row of the batch and every candidate action ``a`` at once:

1. propagate the robot holonomically, ``p' = p + a dt``, ``v' = a``, and the
   obstacles linearly from the *received* observation, ``p_i' = p_i + v_i dt``;
2. reward ``R(a)`` of the step (``reward.step_reward``): collision from the
   closest approach over the step (``geometry.min_distance_over_step`` with the
   robot's candidate velocity and the obstacle's current velocity, minus the
   radii), goal if ``|p + a dt - g| < radius``, discomfort otherwise;
3. build ONE TensorDict of the propagated candidate observations ``[*b, A]``
   (robot-centred: positions relative to the robot's current ``p``) and evaluate
   the value model on it, ``TensorDictSequential(JointStateFeatures(), value_net)``
   (``models.make_value_model``): the same features the value loss trains on;
4. act ``argmax_a R(a) + gamma^(dt v_pref) V(s'_a)``; a candidate that collides
   during the step is terminal, so its value is its reward alone (``V* = 0`` after
   a terminal step, Eq. 12, and exactly the target it is trained on).
   ``mask_collisions=False`` restores CrowdNav's rule, which adds the net's
   extrapolated value of the overlapping state (the mask raises the shipped
   Crit-LSTM's success rate: docs/benchmarks.md). The goal step is not masked:
   states past the goal are never trained on and the net's values there hover
   around 1, so masking the goal makes the robot dither.

The policy reads only ``ROBOT_STATE`` and the received ``OBS_*`` keys, never the
``TRUE_*`` keys (CrowdNav's ``query_env=true`` would leak the clean state).
If the robot is already within its radius of its goal it returns stop (index 0).

Lookahead modes (``lookahead=``; docs/planner.md "Lookahead modes"). ``"received"`` is
the above, the default and the only deployable mode. The others are PRIVILEGED: they
read ground truth by design, to reproduce protocols that did (CrowdNav's
``query_env=true``, whose ``env.onestep_lookahead(action)`` gives the simulator's reward
and next observable states):

* ``"true_reward"``: the reward of step 2 from the true states ``TRUE_POS``/``TRUE_VEL``
  (exactly the simulator's rule: current positions and velocities, linear over the
  step); the value net of step 3 still sees the received states propagated linearly.
* ``"simulator"``: the reward as ``true_reward``; the value net sees the obstacles'
  true next states, the simulator's own next ORCA step (``TRUE_NEXT_POS``/``TRUE_NEXT_VEL``,
  ``CrowdNavEnv(expose_next_state=True)``), carrying the received error of the
  observation: ``next + (OBS_* - TRUE_*)``, positions and velocities. So the attack
  (and the defense after it) reaches the lookahead states exactly as it reaches the
  observation: an unattacked (or perfectly corrected) row sees the exact next state.
* ``"simulator_clean"``: as ``simulator`` without the received error (the attack reaches
  the observation only, which this mode then never uses: an upper bound).

Robustness of the received obstacle rows (``models.features.sanitize_obstacles``,
also used for the reward): a row with a NaN/inf position, velocity or radius is
treated as absent (masked out). Finite but huge values are clamped: positions
relative to the robot to ``+/-MAX_REL_POS`` m per axis, velocities to
``+/-MAX_SPEED`` m/s per axis, radii to ``[0, MAX_RADIUS]`` m; all outputs then
stay finite.
"""
from __future__ import annotations

import time

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn

from .. import keys as K
from ..actions import holonomic_action_set
from ..errors import ConfigError
from ..geometry import min_distance_over_step
from ..models.features import sanitize_obstacles
from ..models.registry import make_value_model
from ..reward import RewardConfig, step_reward

__all__ = ["LookaheadPolicy", "LOOKAHEAD_MODES", "PRIVILEGED_MODES", "NEXT_STATE_MODES", "lookahead_truth_keys",
           "check_lookahead"]

#: Every lookahead mode; the first is the default (and the only deployable one).
LOOKAHEAD_MODES = ("received", "true_reward", "simulator", "simulator_clean")
#: The modes that read ground truth (PRIVILEGED: never deployable).
PRIVILEGED_MODES = LOOKAHEAD_MODES[1:]
#: The modes that need ``CrowdNavEnv(expose_next_state=True)``.
NEXT_STATE_MODES = ("simulator", "simulator_clean")


def check_lookahead(mode) -> str:
    """``mode`` if it is one of :data:`LOOKAHEAD_MODES`, else ConfigError naming it."""
    if not isinstance(mode, str) or mode not in LOOKAHEAD_MODES:
        raise ConfigError(f"lookahead={mode!r} is not allowed; valid: {', '.join(LOOKAHEAD_MODES)} "
                          "(all but 'received' are PRIVILEGED: they read ground truth)")
    return mode


def lookahead_truth_keys(mode: str) -> tuple[str, ...]:
    """The ground-truth keys lookahead ``mode`` reads (none for ``"received"``)."""
    check_lookahead(mode)
    if mode == "received":
        return ()
    if mode == "true_reward":
        return (K.TRUE_POS, K.TRUE_VEL)
    return (K.TRUE_POS, K.TRUE_VEL, K.TRUE_NEXT_POS, K.TRUE_NEXT_VEL)


class LookaheadPolicy(TensorDictModuleBase):
    """Greedy one-step lookahead over the discrete holonomic action set.

    Writes ``ACTION`` (int64 ``[*b]``), ``ACTION_VALUE`` (``[*b, 1]``, the
    lookahead value ``R + gamma^(dt v_pref) V`` of the chosen action) and
    ``DECISION_TIME`` (``[*b, 1]``, wall seconds of this call per robot row).
    The value net is evaluated under ``torch.no_grad()``; none of the nets has
    dropout or batch norm, so its train/eval mode does not change the action.

    Args:
        value_net: a ``TensorDictModule`` from ``models.make_value_net``, the
            model ``models.make_value_model`` built from one, or any ``nn.Module``
            with ``forward(self_state [..., 6], rows [..., N, 13], mask [..., N]) -> [..., 1]``;
            the policy evaluates ``make_value_model(value_net)`` (``self.value_model``).
        gamma: discount per second of ``v_pref``-normalised time (0.9).
        dt: step length in seconds (0.25).
        include_stop: 81 actions (True) or the 80-action variant (False; then
            there is no stop and the at-goal rule is skipped).
        reward_config: the step reward (``reward.RewardConfig``).
        mask_collisions: value a colliding candidate by its reward alone (default).
        max_batch: ``None`` (default) evaluates all robot rows and actions in ONE
            value-net forward; an int splits the robot rows into groups of at most
            this many (one forward per group, all actions at once). Same actions;
            a smaller working set, which helps the memory-bound SARL and CADRL at
            large B (docs/benchmarks.md).
        lookahead: ``"received"`` (default, deployable) or a PRIVILEGED mode that reads
            ground truth (module docstring; :data:`LOOKAHEAD_MODES`); the truth keys it
            reads are added to ``in_keys``.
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
        lookahead: str = "received",
    ):
        super().__init__()
        self.lookahead_mode = check_lookahead(lookahead)
        if max_batch is not None and max_batch < 1:
            raise ValueError(f"max_batch must be None or >= 1 robot rows, got {max_batch}")
        self.max_batch = max_batch
        if not 0.0 < gamma <= 1.0:
            raise ValueError(f"gamma must be in (0, 1], got {gamma}")
        if not dt > 0.0:
            raise ValueError(f"dt must be > 0 seconds, got {dt}")
        if not isinstance(value_net, nn.Module):
            raise ValueError(f"value_net must be an nn.Module or TensorDictModule, got {type(value_net).__name__}")
        self.value_model = make_value_model(value_net)
        self.gamma = float(gamma)
        self.dt = float(dt)
        self.include_stop = bool(include_stop)
        self.reward_config = reward_config
        self.mask_collisions = bool(mask_collisions)
        self.register_buffer("unit_actions", holonomic_action_set(1.0, include_stop), persistent=False)
        self.in_keys = [K.ROBOT_STATE, K.OBS_POS, K.OBS_VEL, K.OBS_RADIUS, K.OBS_MASK,
                        *lookahead_truth_keys(self.lookahead_mode)]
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
        *truth: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Reward ``R``, next-state value ``V`` and ``Q = R + gamma^(dt v_pref) V``, each ``[*b, A]``.

        Args:
            robot_state: ``[*b, 9]``.
            obs_pos, obs_vel: ``[*b, N, 2]`` received world-frame obstacle states.
            obs_radius, obs_mask: ``[*b, N]``.
            *truth: the PRIVILEGED modes' ground truth, :func:`lookahead_truth_keys` order
                (``TRUE_POS``, ``TRUE_VEL``, then ``TRUE_NEXT_POS``, ``TRUE_NEXT_VEL``), ``[*b, N, 2]``.
        """
        self._check(robot_state, obs_pos, obs_vel, obs_radius, obs_mask)
        if len(truth) != len(lookahead_truth_keys(self.lookahead_mode)):
            raise ValueError(f"lookahead {self.lookahead_mode!r} takes {lookahead_truth_keys(self.lookahead_mode)}, "
                             f"got {len(truth)} truth tensors")
        if truth:
            return self._privileged(robot_state, obs_pos, obs_vel, obs_radius, obs_mask, *truth)
        dt = self.dt
        dtype = robot_state.dtype
        p = robot_state[..., K.RS_PX : K.RS_PY + 1]
        radius = robot_state[..., K.RS_RADIUS]

        # Received rows: drop the non-finite ones, clamp the huge ones (module docstring).
        rel, vel, rad, mask = sanitize_obstacles(p, obs_pos, obs_vel, obs_radius, obs_mask)

        # Robot-centred frame (the rotation only sees differences): robot at the origin.
        a = self.action_velocities(robot_state)  # [*b, A, 2]
        step = a * dt
        goal = robot_state[..., K.RS_GX : K.RS_GY + 1] - p  # [*b, 2]
        reward, d_min = self._step_reward(rel, vel, rad, mask, a, step, goal, radius, dtype)
        return self._q(robot_state, a, step, goal, reward, d_min, rel + vel * dt, vel, rad, mask)

    def _step_reward(self, rel, vel, rad, mask, a, step, goal, radius, dtype) -> tuple[torch.Tensor, torch.Tensor]:
        """Reward ``R`` ``[*b, A]`` of the step and its closest gap ``d_min``, from robot-centred rows."""
        dt = self.dt
        rel_vel = vel.unsqueeze(-3) - a.unsqueeze(-2)  # [*b, A, N, 2]
        gap = min_distance_over_step(rel.unsqueeze(-3), rel_vel, dt) - (radius[..., None, None] + rad.unsqueeze(-2))
        gap = gap.masked_fill(~mask.unsqueeze(-2), float("inf"))
        if gap.shape[-1] == 0:
            d_min = gap.new_full(gap.shape[:-1], float("inf"))
        else:
            d_min = gap.amin(-1)  # [*b, A]
        reached = torch.linalg.vector_norm(goal.unsqueeze(-2) - step, dim=-1) < radius.unsqueeze(-1)
        reward = step_reward(reached, d_min < 0, d_min, dt, self.reward_config).to(dtype)
        return reward, d_min

    def _q(self, robot_state, a, step, goal, reward, d_min, rel_next, vel_next, rad, mask):
        """``(R, V, Q)`` with ``V`` the value of the candidates' next states (obstacle rows
        ``rel_next``/``vel_next``, robot-centred, the same for every action)."""
        dt = self.dt
        dtype = robot_state.dtype
        v_pref = robot_state[..., K.RS_VPREF]
        # Propagated observation of every candidate, robot-centred, valued by the shared model.
        lead = (*a.shape[:-1],)
        rs = robot_state.unsqueeze(-2).expand(*lead, 9)
        # (p', v', radius, g, v_pref, theta) with p' = a dt and v' = a, relative to p.
        robot_next = torch.cat(
            [step, a, rs[..., K.RS_RADIUS, None], goal.unsqueeze(-2).expand(*lead, 2), rs[..., K.RS_VPREF :]], -1
        )
        n = rel_next.shape[-2]
        cand = (*lead, n)
        candidates = TensorDict(
            {
                K.ROBOT_STATE: robot_next,
                K.OBS_POS: rel_next.unsqueeze(-3).expand(*cand, 2),
                K.OBS_VEL: vel_next.unsqueeze(-3).expand(*cand, 2),
                K.OBS_RADIUS: rad.unsqueeze(-2).expand(*cand),
                K.OBS_MASK: mask.unsqueeze(-2).expand(*cand),
            },
            batch_size=lead,
        )
        value = self.value_model(candidates).get(K.STATE_VALUE).squeeze(-1)
        discount = torch.pow(torch.as_tensor(self.gamma, dtype=dtype), dt * v_pref).unsqueeze(-1)
        q = reward + discount * value
        if self.mask_collisions:
            q = torch.where(d_min < 0, reward, q)
        return reward, value, q

    def _privileged(self, robot_state, obs_pos, obs_vel, obs_radius, obs_mask, true_pos, true_vel,
                    true_next_pos=None, true_next_vel=None):
        """The PRIVILEGED modes (module docstring): reward from the truth, value per mode."""
        dt = self.dt
        dtype = robot_state.dtype
        p = robot_state[..., K.RS_PX : K.RS_PY + 1]
        radius = robot_state[..., K.RS_RADIUS]
        a = self.action_velocities(robot_state)
        step = a * dt
        goal = robot_state[..., K.RS_GX : K.RS_GY + 1] - p
        # The simulator's reward: true current positions and velocities of the real rows.
        t_rel, t_vel, t_rad, t_mask = sanitize_obstacles(p, true_pos, true_vel, obs_radius, obs_mask)
        reward, d_min = self._step_reward(t_rel, t_vel, t_rad, t_mask, a, step, goal, radius, dtype)
        mode = self.lookahead_mode
        if mode == "true_reward":  # the value of the received states propagated linearly
            rel, vel, rad, mask = sanitize_obstacles(p, obs_pos, obs_vel, obs_radius, obs_mask)
            return self._q(robot_state, a, step, goal, reward, d_min, rel + vel * dt, vel, rad, mask)
        if mode == "simulator":  # the received error carried to the simulator's next state
            next_pos = true_next_pos + (obs_pos - true_pos)
            next_vel = true_next_vel + (obs_vel - true_vel)
        else:  # simulator_clean
            next_pos, next_vel = true_next_pos, true_next_vel
        rel, vel, rad, mask = sanitize_obstacles(p, next_pos, next_vel, obs_radius, obs_mask)
        return self._q(robot_state, a, step, goal, reward, d_min, rel, vel, rad, mask)

    def greedy_action(self, q: torch.Tensor, robot_state: torch.Tensor) -> torch.Tensor:
        """``argmax_a Q`` ``[*b]``, or stop (index 0) for a robot already within its radius of its goal."""
        action = q.argmax(-1)
        if self.include_stop:
            to_goal = robot_state[..., K.RS_GX : K.RS_GY + 1] - robot_state[..., K.RS_PX : K.RS_PY + 1]
            at_goal = torch.linalg.vector_norm(to_goal, dim=-1) < robot_state[..., K.RS_RADIUS]
            action = torch.where(at_goal, torch.zeros_like(action), action)
        return action

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        start = time.perf_counter()
        robot_state = tensordict.get(K.ROBOT_STATE)
        batch = robot_state.shape[:-1]
        missing = [k for k in lookahead_truth_keys(self.lookahead_mode) if k not in tensordict.keys()]
        if missing:
            hint = " (build the env with CrowdNavEnv(expose_next_state=True))" if K.TRUE_NEXT_POS in missing else ""
            raise ConfigError(f"lookahead={self.lookahead_mode!r} (PRIVILEGED) reads {', '.join(missing)}, which the "
                              f"tensordict lacks{hint}")
        inputs = [robot_state, *(tensordict.get(k) for k in self.in_keys[1:])]
        with torch.no_grad():
            if self.max_batch is None or batch.numel() <= self.max_batch:
                _, _, q = self.lookahead(*inputs)
            else:
                self._check(*inputs[:5])
                flat = [x.reshape(batch.numel(), *x.shape[len(batch):]) for x in inputs]
                parts = zip(*(x.split(self.max_batch) for x in flat))
                q = torch.cat([self.lookahead(*part)[2] for part in parts]).reshape(*batch, -1)
            action = self.greedy_action(q, robot_state)
            chosen = q.gather(-1, action.unsqueeze(-1))
        elapsed = (time.perf_counter() - start) / max(batch.numel(), 1)
        tensordict.set(K.ACTION, action)
        tensordict.set(K.ACTION_VALUE, chosen)
        tensordict.set(K.DECISION_TIME, torch.full((*batch, 1), elapsed, dtype=torch.float32, device=q.device))
        return tensordict
