"""TensorDict key names shared by every component: the one data contract.

Shapes use ``*b`` for the leading batch dims of one robot's view: ``[B]`` for
single-robot envs (``num_robots=1``, the paper's setup) and ``[B, K]`` for
multi-robot envs (one view per learned robot). ``N`` is the padded number of
*other agents* a robot sees (``n_max`` obstacles, plus ``K - 1`` robots).

Received (possibly attacked) observation -- what a robot and its planner see:

=====================  ===============  ==========================================
key                    shape / dtype    meaning
=====================  ===============  ==========================================
``ROBOT_STATE``        ``[*b, 9]`` f32  own state (px, py, vx, vy, radius, gx, gy,
                                        v_pref, theta), CrowdNav's FullState order;
                                        always exact (never attacked)
``OBS_POS``            ``[*b, N, 2]``   received positions of the other agents
                                        (world frame); attacks corrupt it, defenses
                                        rewrite it
``OBS_VEL``            ``[*b, N, 2]``   received velocities (trusted by default)
``OBS_RADIUS``         ``[*b, N]``      radii
``OBS_MASK``           ``[*b, N]`` bool True for real agents, False for padding rows
``STEP_COUNT``         ``[*b, 1]`` i64  index t of this observation (0 at reset)
``OBS_DETECTED``       ``[*b, N]`` bool True where a measurement exists at this step;
                                        written only by the sensing transforms that
                                        drop entries (dropout, range; a missing
                                        entry is NaN in OBS_POS/OBS_VEL, not zero);
                                        absent: every real row is measured
=====================  ===============  ==========================================

Ground truth -- written by the env for attacks, oracle defenses and metrics.
**Planners must never read these keys** (a test corrupts them and checks that
the action does not change):

``TRUE_POS`` / ``TRUE_VEL``            true positions / velocities, ``[*b, N, 2]``
``TRUE_PREV_POS`` / ``TRUE_PREV_VEL``  true state at t-1 (equal to t at reset)
``TRUE_NEXT_POS`` / ``TRUE_NEXT_VEL``  the obstacles' true state at t+1, the simulator's own
                                       next ORCA step (``CrowdNavEnv(expose_next_state=True)``
                                       only; read by the PRIVILEGED lookahead modes,
                                       docs/planner.md "Lookahead modes")

Attack and defense bookkeeping (written by transforms, read by evaluation):

``ATTACK_MASK``        ``[*b, N]`` bool  entries an attack was *applied* to at this step
                                         (a delayed obstacle standing still counts);
                                         composed attacks OR their masks
``RECEIVED_POS``       ``[*b, N, 2]``    positions as received, before any defense
``DEFENSE_ACTIVE``     ``[*b, N]`` bool  entries a defense replaced (recovery mode)

Attacks and defenses keep per-episode state under their own keys (declared in
their specs), e.g. ``attack_delay_true_pos_history`` -- which also holds ground
truth and is equally off limits to planners.

Value-net features (``models.features.JointStateFeatures``, robot frame):
``SELF_STATE`` ``[*b, 6]``, ``JOINT_STATE`` ``[*b, N, 13]`` and ``JOINT_MASK``
``[*b, N]`` bool -- the rows that are real (``OBS_MASK``) *and* finite (a row with a
NaN/inf position, velocity or radius is dropped); the value nets read only these.

Per-step outcome flags (``[*b, 1]``), written in ``next``:
``SUCCESS``, ``COLLISION``, ``TIMEOUT``, ``D_MIN`` (f32, closest boundary
distance over the step, +inf without obstacles) and ``EPISODE_TIME`` (s).
"""
from __future__ import annotations

ROBOT_STATE = "robot_state"
OBS_POS = "obstacle_pos"
OBS_VEL = "obstacle_vel"
OBS_RADIUS = "obstacle_radius"
OBS_MASK = "obstacle_mask"
STEP_COUNT = "step_count"
OBS_DETECTED = "obstacle_detected"

TRUE_POS = "true_obstacle_pos"
TRUE_VEL = "true_obstacle_vel"
TRUE_PREV_POS = "true_obstacle_prev_pos"
TRUE_PREV_VEL = "true_obstacle_prev_vel"
TRUE_NEXT_POS = "true_obstacle_next_pos"
TRUE_NEXT_VEL = "true_obstacle_next_vel"

ATTACK_MASK = "attack_mask"
RECEIVED_POS = "received_obstacle_pos"
DEFENSE_ACTIVE = "defense_active"

ACTION = "action"
REWARD = "reward"
DONE = "done"
TERMINATED = "terminated"
TRUNCATED = "truncated"

SUCCESS = "success"
COLLISION = "collision"
TIMEOUT = "timeout"
D_MIN = "d_min"
EPISODE_TIME = "episode_time"

# Filled by the lookahead policy.
STATE_VALUE = "state_value"
ACTION_VALUE = "action_value"
DECISION_TIME = "decision_time"

#: Keys that hold the ground truth; planners must not read them.
TRUTH_KEYS = (TRUE_POS, TRUE_VEL, TRUE_PREV_POS, TRUE_PREV_VEL)
#: The true next state, written only by ``CrowdNavEnv(expose_next_state=True)``; planners must not
#: read it either, except in the PRIVILEGED lookahead modes (``planning.lookahead.PRIVILEGED_MODES``).
NEXT_TRUTH_KEYS = (TRUE_NEXT_POS, TRUE_NEXT_VEL)

#: Indices into ``ROBOT_STATE``.
RS_PX, RS_PY, RS_VX, RS_VY, RS_RADIUS, RS_GX, RS_GY, RS_VPREF, RS_THETA = range(9)

# Robot-frame value-net features, written by models.features.JointStateFeatures (the one
# pipeline shared by the planner and the loss; geometry.rotate_relative_joint_state).
SELF_STATE = "self_state"  # [*b, 6] f32: (dg, v_pref, 0, radius, vx', vy')
JOINT_STATE = "joint_state"  # [*b, N, 13] f32: self_state ++ the rotated obstacle row
JOINT_MASK = "joint_mask"  # [*b, N] bool: rows that are real (OBS_MASK) AND finite
