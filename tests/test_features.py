"""The value nets' one input pipeline (models/features.py): acting and training see the same features.

Sec. VI, Eq. 10-12; docs/planner.md (Value-net features). The frozen copies below are
the planner's and the loss's feature computations before they were merged; the
planner must reproduce its old floats bit for bit (the evaluation tables depend on
them), the loss to float rounding.
"""
from __future__ import annotations

import math
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn

from torchrl_daecrit import keys as K
from torchrl_daecrit.geometry import min_distance_over_step
from torchrl_daecrit.models import (
    MAX_RADIUS,
    MAX_REL_POS,
    MAX_SPEED,
    VALUE_NETS,
    JointStateFeatures,
    make_value_model,
    make_value_net,
    sanitize_obstacles,
)
from torchrl_daecrit.models.registry import VALUE_IN_KEYS, VALUE_OUT_KEYS
from torchrl_daecrit.planning import LookaheadPolicy
from torchrl_daecrit.reward import step_reward
from torchrl_daecrit.training.loss import OBS_KEYS, ValueLoss

CKPT = Path(__file__).resolve().parents[1] / "checkpoints"
SHIPPED = {"crit_lstm": "crit_lstm.pt", "lstm_rl": "lstm_rl.pt", "sarl": "sarl.pt", "cadrl": "cadrl.pt"}


def _shipped(name: str) -> TensorDictModule:
    """The shipped weights in ``make_value_net``'s module (strict: the checkpoint format is unchanged)."""
    return _shipped_pair(name)[0]


def _shipped_pair(name: str) -> tuple[TensorDictModule, nn.Module]:
    """``(make_value_net's module, the bare net)``, both holding the shipped weights."""
    payload = torch.load(CKPT / SHIPPED[name], map_location="cpu", weights_only=True)
    cfg = payload["config"]
    assert cfg["net"] == name
    net = make_value_net(name, **cfg.get("net_kwargs", {}))
    net.load_state_dict(payload["state_dict"], strict=True)
    plain = VALUE_NETS[name](**cfg.get("net_kwargs", {}))
    plain.load_state_dict({k.removeprefix("module."): v for k, v in payload["state_dict"].items()}, strict=True)
    return net.eval(), plain.eval()


def _obs(lead=(6,), n=5, seed=0, masked=True) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    rs = torch.zeros(*lead, 9)
    rs[..., :2] = torch.rand(*lead, 2, generator=g) * 8 - 4
    rs[..., 2:4] = torch.rand(*lead, 2, generator=g) * 2 - 1
    rs[..., 4] = 0.3
    rs[..., 5:7] = torch.rand(*lead, 2, generator=g) * 8 - 4
    rs[..., 7] = 1.0
    rs[..., 8] = torch.rand(*lead, generator=g) * 6
    mask = torch.rand(*lead, n, generator=g) < 0.75 if masked else torch.ones(*lead, n, dtype=torch.bool)
    return TensorDict(
        {
            K.ROBOT_STATE: rs,
            K.OBS_POS: torch.rand(*lead, n, 2, generator=g) * 8 - 4,
            K.OBS_VEL: torch.rand(*lead, n, 2, generator=g) * 2 - 1,
            K.OBS_RADIUS: 0.2 + 0.2 * torch.rand(*lead, n, generator=g),
            K.OBS_MASK: mask,
        },
        batch_size=list(lead),
    )


def _inputs(td):
    return [td[k] for k in OBS_KEYS]


# --------------------------------------------------------------------------- frozen copies (before the merge)


def _old_rotate(robot_state, obs_pos, obs_vel, obs_radius):
    p, v, g = robot_state[..., 0:2], robot_state[..., 2:4], robot_state[..., 5:7]
    radius, v_pref = robot_state[..., 4], robot_state[..., 7]
    to_goal = g - p
    rot = torch.atan2(to_goal[..., 1], to_goal[..., 0])
    cos, sin = torch.cos(rot), torch.sin(rot)
    dg = torch.linalg.vector_norm(to_goal, dim=-1)
    vx = v[..., 0] * cos + v[..., 1] * sin
    vy = v[..., 1] * cos - v[..., 0] * sin
    self_state = torch.stack([dg, v_pref, torch.zeros_like(dg), radius, vx, vy], dim=-1)
    c, s = cos.unsqueeze(-1), sin.unsqueeze(-1)
    rel = obs_pos - p.unsqueeze(-2)
    px1 = rel[..., 0] * c + rel[..., 1] * s
    py1 = rel[..., 1] * c - rel[..., 0] * s
    vx1 = obs_vel[..., 0] * c + obs_vel[..., 1] * s
    vy1 = obs_vel[..., 1] * c - obs_vel[..., 0] * s
    da = torch.linalg.vector_norm(rel, dim=-1)
    radius_sum = radius.unsqueeze(-1) + obs_radius
    part = torch.stack([px1, py1, vx1, vy1, obs_radius, da, radius_sum], dim=-1)
    return self_state, torch.cat([self_state.unsqueeze(-2).expand(*part.shape[:-1], 6), part], -1)


def _old_lookahead(policy, net, robot_state, obs_pos, obs_vel, obs_radius, obs_mask):
    """``(R, V, Q)`` exactly as the planner computed them before the shared pipeline."""
    dt, dtype = policy.dt, robot_state.dtype
    zero = torch.zeros((), dtype=dtype)
    p, radius, v_pref = robot_state[..., 0:2], robot_state[..., 4], robot_state[..., 7]
    finite = torch.isfinite(obs_pos).all(-1) & torch.isfinite(obs_vel).all(-1) & torch.isfinite(obs_radius)
    mask = obs_mask.bool() & finite
    m2 = mask.unsqueeze(-1)
    rel = torch.where(m2, obs_pos.to(dtype) - p.unsqueeze(-2), zero).clamp(-1e3, 1e3)
    vel = torch.where(m2, obs_vel.to(dtype), zero).clamp(-1e2, 1e2)
    rad = torch.where(mask, obs_radius.to(dtype), zero).clamp(0.0, 1e2)
    a = policy.action_velocities(robot_state)
    step = a * dt
    goal = robot_state[..., 5:7] - p
    rel_vel = vel.unsqueeze(-3) - a.unsqueeze(-2)
    gap = min_distance_over_step(rel.unsqueeze(-3), rel_vel, dt) - (radius[..., None, None] + rad.unsqueeze(-2))
    gap = gap.masked_fill(~mask.unsqueeze(-2), float("inf"))
    d_min = gap.new_full(gap.shape[:-1], float("inf")) if gap.shape[-1] == 0 else gap.amin(-1)
    reached = torch.linalg.vector_norm(goal.unsqueeze(-2) - step, dim=-1) < radius.unsqueeze(-1)
    reward = step_reward(reached, d_min < 0, d_min, dt, policy.reward_config).to(dtype)
    lead = (*a.shape[:-1],)
    rs = robot_state.unsqueeze(-2).expand(*lead, 9)
    robot_next = torch.cat([step, a, rs[..., 4, None], goal.unsqueeze(-2).expand(*lead, 2), rs[..., 7:]], -1)
    cand = (*lead, rel.shape[-2])
    obs_next = (rel + vel * dt).unsqueeze(-3).expand(*cand, 2)
    self_state, rows = _old_rotate(robot_next, obs_next, vel.unsqueeze(-3).expand(*cand, 2),
                                   rad.unsqueeze(-2).expand(*cand))
    value = net(self_state, rows, mask.unsqueeze(-2).expand(*cand)).squeeze(-1)
    discount = torch.pow(torch.as_tensor(policy.gamma, dtype=dtype), dt * v_pref).unsqueeze(-1)
    q = reward + discount * value
    q = torch.where(d_min < 0, reward, q) if policy.mask_collisions else q
    return reward, value, q


def _old_loss_features(td):
    pos, vel, rad, mask = td[K.OBS_POS], td[K.OBS_VEL], td[K.OBS_RADIUS], td[K.OBS_MASK]
    ok = mask & torch.isfinite(pos).all(-1) & torch.isfinite(vel).all(-1) & torch.isfinite(rad)
    rs = td[K.ROBOT_STATE]
    keep = lambda x: torch.where(ok.unsqueeze(-1), x, torch.zeros_like(x))  # noqa: E731
    p = rs[..., None, :2]
    pos = keep((pos - p).clamp(-1e3, 1e3)) + p
    vel = keep(vel.clamp(-1e2, 1e2))
    rad = torch.where(ok, rad.clamp(0.0, 1e2), torch.zeros_like(rad))
    self_state, rows = _old_rotate(rs, pos, vel, rad)
    return self_state, rows, ok


class Spy(nn.Module):
    """Records the features the value net is called with, then evaluates ``net``."""

    def __init__(self, net: nn.Module):
        super().__init__()
        self.net = net
        self.calls = []

    def forward(self, self_state, rows, mask):
        self.calls.append((self_state.clone(), rows.clone(), mask.clone()))
        return self.net(self_state, rows, mask)


# --------------------------------------------------------------------------- acting: bit-identical to before


@pytest.mark.parametrize("name", sorted(SHIPPED))
def test_lookahead_bitwise_equal_to_frozen_copy_with_shipped_weights(name):
    net, plain = _shipped_pair(name)
    policy = LookaheadPolicy(net)
    for seed, lead, n in ((0, (16,), 6), (1, (4, 3), 9), (2, (5,), 1)):
        td = _obs(lead, n, seed=seed)
        td[K.OBS_MASK][0] = False  # a scene without real obstacles
        bad = td.clone()  # non-finite rows are dropped by both
        bad[K.OBS_POS][1, 0, 0] = math.nan
        bad[K.OBS_VEL][2, -1, 1] = math.inf
        bad[K.OBS_RADIUS][3, 0] = -math.inf
        for case in (td, bad):
            with torch.no_grad():
                new = policy.lookahead(*_inputs(case))
                old = _old_lookahead(policy, plain, *_inputs(case))
            for got, want in zip(new, old):
                assert torch.equal(got, want), f"{name}: the planner's floats moved"
            rs = case[K.ROBOT_STATE]
            at_goal = torch.linalg.vector_norm(rs[..., 5:7] - rs[..., 0:2], dim=-1) < rs[..., 4]
            old_action = torch.where(at_goal, 0, old[2].argmax(-1))
            out = policy(case.clone())
            assert torch.equal(out[K.ACTION], old_action)
            assert torch.equal(out[K.ACTION_VALUE], old[2].gather(-1, old_action.unsqueeze(-1)))


def test_huge_rows_still_clamped_and_finite():
    policy = LookaheadPolicy(_shipped("crit_lstm"))
    td = _obs((4,), 5, seed=3, masked=False)
    td[K.OBS_POS][:, 0] = 1e30
    td[K.OBS_VEL][:, 1] = -1e30
    td[K.OBS_RADIUS][:, 2] = 1e30
    r, v, q = policy.lookahead(*_inputs(td))
    assert torch.isfinite(r).all() and torch.isfinite(v).all() and torch.isfinite(q).all()


# --------------------------------------------------------------------------- training: within rounding of before


@pytest.mark.parametrize("name", ["crit_lstm", "sarl"])
def test_loss_values_within_rounding_of_frozen_copy(name):
    net, plain = _shipped_pair(name)
    loss = ValueLoss(net)
    td = _obs((64,), 7, seed=4)
    td[K.OBS_POS][0, 1] = math.nan
    td[K.OBS_POS][1, 2] = 1e6
    td["value_target"] = torch.rand(64, 1, generator=torch.Generator().manual_seed(5))
    with torch.no_grad():
        old_pred = plain(*_old_loss_features(td))
        new_pred = loss._value(td, loss.value_network_params)
        old_loss = torch.nn.functional.mse_loss(old_pred, td["value_target"])
        new_loss = loss(td)["loss_value"]
    torch.testing.assert_close(new_pred, old_pred, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(new_loss, old_loss, atol=1e-6, rtol=1e-5)
    assert set(td.keys()) == {*OBS_KEYS, "value_target"}  # the loss does not write into the batch


# --------------------------------------------------------------------------- parity: acting sees what training sees


def _parity_case():
    """An observation ``s`` and the state ``s'`` its stop candidate propagates to (dyadic: exact arithmetic).

    Rows: two normal obstacles, a NaN position, an inf velocity, a NaN radius, a
    huge position, a huge velocity, a huge radius, and a padding row.
    """
    dt = 0.25
    p = torch.tensor([1.5, -2.25])
    rs = torch.tensor([[p[0], p[1], 0.5, -0.25, 0.3, 3.0, 4.5, 1.0, 0.75]])
    pos = torch.tensor([[[2.0, 0.5], [-1.0, -3.0], [math.nan, 0.0], [0.5, 0.5], [1.0, 1.0],
                         [1e30, -1e30], [3.0, 3.0], [-2.0, 2.0], [7.0, 7.0]]])
    vel = torch.tensor([[[0.5, -1.0], [0.25, 0.0], [0.0, 0.0], [math.inf, 0.0], [0.0, 0.0],
                         [0.0, 0.0], [1e30, -0.5], [0.0, 0.25], [9.0, 9.0]]])
    rad = torch.tensor([[0.3, 0.25, 0.3, 0.3, math.nan, 0.3, 0.3, 1e30, 0.3]])
    mask = torch.tensor([[True] * 8 + [False]])
    s = TensorDict({K.ROBOT_STATE: rs, K.OBS_POS: pos, K.OBS_VEL: vel, K.OBS_RADIUS: rad, K.OBS_MASK: mask}, [1])
    # The stop candidate: the robot stays at p with v' = 0, the obstacles move by their (clamped) velocity.
    rs_next = rs.clone()
    rs_next[:, 2:4] = 0.0
    step = vel.clamp(-MAX_SPEED, MAX_SPEED).nan_to_num(0.0, 0.0, 0.0) * dt
    s_next = s.clone()
    s_next[K.ROBOT_STATE] = rs_next
    s_next[K.OBS_POS] = pos + step
    return s, s_next


def test_loss_sees_the_features_the_lookahead_feeds_its_net():
    torch.manual_seed(0)
    net = VALUE_NETS["crit_lstm"]()
    acting, training = Spy(net), Spy(net)
    policy = LookaheadPolicy(acting)
    loss = ValueLoss(TensorDictModule(training, in_keys=VALUE_IN_KEYS, out_keys=VALUE_OUT_KEYS))
    s, s_next = _parity_case()
    with torch.no_grad():
        _, v_act, _ = policy.lookahead(*_inputs(s))
        v_train = loss._value(s_next, loss.value_network_params)
    (a_self, a_rows, a_mask), = acting.calls
    (t_self, t_rows, t_mask), = training.calls
    assert torch.equal(a_mask[0, 0], t_mask[0])
    assert t_mask[0].tolist() == [True, True, False, False, False, True, True, True, False]
    assert torch.equal(a_self[0, 0], t_self[0])
    real = t_mask[0]
    assert torch.equal(a_rows[0, 0][real], t_rows[0][real])  # the rows the nets read (padding is zeroed by them)
    # Huge rows are clamped, not dropped: position (distance da, column 11), velocity (vx1', vy1'), radius.
    assert torch.isfinite(t_rows).all()
    assert t_rows[0, 5, 11] == torch.linalg.vector_norm(torch.tensor([MAX_REL_POS, -MAX_REL_POS]))
    assert torch.linalg.vector_norm(t_rows[0, 6, 8:10]) == pytest.approx(math.hypot(MAX_SPEED, 0.5), rel=1e-6)
    assert t_rows[0, 7, 10] == MAX_RADIUS
    torch.testing.assert_close(v_act[0, 0], v_train[0, 0], atol=1e-6, rtol=0)


def test_value_model_matches_loss_value_and_lookahead_value():
    """One model: ``make_value_model(net)`` on an observation is the loss's ``V(s)``."""
    net = _shipped("crit_lstm")
    td = _obs((8,), 6, seed=6)
    with torch.no_grad():
        direct = make_value_model(net)(td.clone())[K.STATE_VALUE]
        loss = ValueLoss(net)
        assert torch.equal(loss._value(td, loss.value_network_params), direct)
        policy = LookaheadPolicy(net)
        assert policy.value_model[1] is net
        assert make_value_model(policy.value_model) is policy.value_model


# --------------------------------------------------------------------------- the module


def test_features_module_keys_and_no_parameters():
    f = JointStateFeatures()
    assert f.in_keys == [K.ROBOT_STATE, K.OBS_POS, K.OBS_VEL, K.OBS_RADIUS, K.OBS_MASK]
    assert f.out_keys == [K.SELF_STATE, K.JOINT_STATE, K.JOINT_MASK]
    assert list(f.parameters()) == [] and list(f.buffers()) == []
    net = make_value_net("sarl")
    model = make_value_model(net)
    assert isinstance(model, TensorDictSequential)
    assert set(model.in_keys) == set(f.in_keys)
    assert K.STATE_VALUE in model.out_keys
    assert net.in_keys == [K.SELF_STATE, K.JOINT_STATE, K.JOINT_MASK]
    assert list(model.state_dict()) == ["module.1." + k for k in net.state_dict()]


@pytest.mark.parametrize("lead", [(5,), (3, 2), (2, 81)])
def test_features_and_model_any_batch_dims(lead):
    torch.manual_seed(0)
    model = make_value_model(make_value_net("cadrl"))
    td = _obs(lead, 4, seed=7)
    td[K.OBS_VEL][(0,) * len(lead) + (1,)] = math.nan
    out = model(td.clone())
    assert out[K.SELF_STATE].shape == (*lead, 6) and out[K.JOINT_STATE].shape == (*lead, 4, 13)
    assert out[K.JOINT_MASK].shape == (*lead, 4) and out[K.JOINT_MASK].dtype == torch.bool
    assert out[K.STATE_VALUE].shape == (*lead, 1) and torch.isfinite(out[K.STATE_VALUE]).all()
    assert not out[K.JOINT_MASK][(0,) * len(lead) + (1,)]
    assert torch.equal(out[K.JOINT_MASK], td[K.OBS_MASK] & torch.isfinite(td[K.OBS_VEL]).all(-1))
    flat = model(td.reshape(-1).clone())
    torch.testing.assert_close(flat[K.STATE_VALUE].reshape(*lead, 1), out[K.STATE_VALUE], atol=1e-6, rtol=1e-6)


def test_sanitize_obstacles_masks_zeroes_and_clamps():
    p = torch.tensor([[1.0, 2.0]])
    pos = torch.tensor([[[2.0, 3.0], [math.nan, 0.0], [1e9, -1e9], [0.0, 0.0], [1.0, 1.0]]])
    vel = torch.tensor([[[0.5, 0.5], [0.0, 0.0], [1e9, -1e9], [0.0, math.inf], [0.0, 0.0]]])
    rad = torch.tensor([[0.5, 0.5, 1e9, 0.5, -1.0]])
    mask = torch.tensor([[True, True, True, True, True]])
    rel, v, r, m = sanitize_obstacles(p, pos, vel, rad, mask)
    assert m.tolist() == [[True, False, True, False, True]]
    # Dropped rows are zeroed in the world frame: relative position -p.
    assert rel.tolist() == [[[1.0, 1.0], [-1.0, -2.0], [MAX_REL_POS, -MAX_REL_POS], [-1.0, -2.0], [0.0, -1.0]]]
    assert v.tolist() == [[[0.5, 0.5], [0.0, 0.0], [MAX_SPEED, -MAX_SPEED], [0.0, 0.0], [0.0, 0.0]]]
    assert r.tolist() == [[0.5, 0.0, MAX_RADIUS, 0.0, 0.0]]
    # Padding rows are dropped whatever they hold.
    _, _, _, m = sanitize_obstacles(p, pos, vel, rad, torch.zeros_like(mask))
    assert not m.any()
    # Rows broadcast over a batch dim (the planner's candidates) give the values of the full tensors.
    big_p = torch.randn(3, 7, 2, generator=torch.Generator().manual_seed(8))
    ex = [t.unsqueeze(0).expand(3, 7, *t.shape) for t in (pos[0], vel[0], rad[0], mask[0])]
    for got, want in zip(sanitize_obstacles(big_p, *ex), sanitize_obstacles(big_p, *(t.contiguous() for t in ex))):
        assert got.shape == want.shape and torch.equal(got, want)
