"""Value networks and obstacle orderings (docs/design.md §4-5; docs/planner.md)."""
from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule

from torchrl_daecrit import keys as K
from torchrl_daecrit.errors import ConfigError
from torchrl_daecrit.geometry import rotate_joint_state
from torchrl_daecrit.models import (
    VALUE_NETS,
    CADRLValue,
    CritLSTMValue,
    JointStateFeatures,
    SARLValue,
    SortedLSTMValue,
    criticality,
    criticality_order,
    distance_order,
    make_value_model,
    make_value_net,
)

NETS = sorted(VALUE_NETS)


def _gen(seed: int) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def _random_rows(lead, n, seed=0):
    """Random (finite) rotated rows of a realistic scale."""
    g = _gen(seed)
    robot = torch.zeros(*lead, 9)
    robot[..., :2] = torch.rand(*lead, 2, generator=g) * 6 - 3
    robot[..., 2:4] = torch.rand(*lead, 2, generator=g) * 2 - 1
    robot[..., 4] = 0.3
    robot[..., 5:7] = torch.rand(*lead, 2, generator=g) * 8 - 4
    robot[..., 7] = 1.0
    pos = torch.rand(*lead, n, 2, generator=g) * 8 - 4
    vel = torch.rand(*lead, n, 2, generator=g) * 2 - 1
    rad = 0.2 + 0.2 * torch.rand(*lead, n, generator=g)
    return rotate_joint_state(robot, pos, vel, rad)


def _sensitive(net):
    """Scale the freshly initialised weights up: an untrained net is nearly flat in its input."""
    with torch.no_grad():
        for p in net.parameters():
            p.mul_(3.0)
    return net


# --------------------------------------------------------------------------- rotation


def test_rotation_matches_hand_computation():
    # Robot at (1, 1) with goal (1, 5): the frame's x axis is world +y (rot = pi/2).
    robot = torch.tensor([1.0, 1.0, 0.5, 0.2, 0.3, 1.0, 5.0, 1.0, 0.7])
    pos = torch.tensor([[2.0, 1.0]])
    vel = torch.tensor([[0.0, -1.0]])
    rad = torch.tensor([0.4])
    self_state, rows = rotate_joint_state(robot, pos, vel, rad)
    # x' = x cos + y sin = y ; y' = y cos - x sin = -x  (cos = 0, sin = 1)
    expected_self = torch.tensor([4.0, 1.0, 0.0, 0.3, 0.2, -0.5])
    expected_obs = torch.tensor([0.0, -1.0, -1.0, 0.0, 0.4, 1.0, 0.7])
    torch.testing.assert_close(self_state, expected_self, atol=1e-6, rtol=0)
    torch.testing.assert_close(rows[0], torch.cat([expected_self, expected_obs]), atol=1e-6, rtol=0)


# --------------------------------------------------------------------------- orderings


def _hand_scene():
    """Robot at the origin, goal on +x, moving at 1 m/s along +x; obstacles shuffled + 2 padding."""
    robot = torch.tensor([0.0, 0.0, 1.0, 0.0, 0.3, 10.0, 0.0, 1.0, 0.0])
    # name: (pos, vel)  -- tau from |dp + t dv| = 0.6
    scene = {
        "side": ((0.0, 2.0), (1.0, 0.0)),  # rel vel 0: never collides, da 2
        "head_on": ((3.0, 0.0), (-1.0, 0.0)),  # closing at 2 m/s: tau = 2.4 / 2 = 1.2 s
        "behind": ((-5.0, 0.0), (0.0, 0.0)),  # moving away: never collides, da 5
        "static_ahead": ((6.0, 0.0), (0.0, 0.0)),  # closing at 1 m/s: tau = 5.4 s
        "pad1": ((0.1, 0.0), (-5.0, 0.0)),
        "pad2": ((0.0, 0.0), (0.0, 0.0)),
    }
    names = list(scene)
    pos = torch.tensor([scene[k][0] for k in names])
    vel = torch.tensor([scene[k][1] for k in names])
    rad = torch.full((len(names),), 0.3)
    mask = torch.tensor([not k.startswith("pad") for k in names])
    _, rows = rotate_joint_state(robot, pos, vel, rad)
    return names, rows, mask


def test_criticality_values_hand_scene():
    names, rows, mask = _hand_scene()
    crit = dict(zip(names, criticality(rows).tolist()))
    assert crit["side"] == 0.0 and crit["behind"] == 0.0
    assert crit["head_on"] == pytest.approx(1 / 1.2, rel=1e-5)
    assert crit["static_ahead"] == pytest.approx(1 / 5.4, rel=1e-5)


def test_criticality_order_head_on_last_padding_after():
    names, rows, mask = _hand_scene()
    order = [names[i] for i in criticality_order(rows, mask).tolist()]
    # No predicted collision first by decreasing distance, then criticality ascending.
    assert order[:4] == ["behind", "side", "static_ahead", "head_on"]
    assert set(order[4:]) == {"pad1", "pad2"}


def test_distance_order_closest_last():
    names, rows, mask = _hand_scene()
    order = [names[i] for i in distance_order(rows, mask).tolist()]
    assert order[:4] == ["static_ahead", "behind", "head_on", "side"]


def test_overlap_is_most_critical():
    robot = torch.tensor([0.0, 0.0, 0.0, 0.0, 0.3, 10.0, 0.0, 1.0, 0.0])
    pos = torch.tensor([[0.5, 0.0], [2.0, 0.0]])  # first overlaps (0.5 < 0.6)
    vel = torch.tensor([[0.0, 0.0], [-1.0, 0.0]])
    _, rows = rotate_joint_state(robot, pos, vel, torch.full((2,), 0.3))
    assert math.isinf(criticality(rows)[0].item())
    assert criticality_order(rows, torch.tensor([True, True])).tolist() == [1, 0]


def test_crit_lstm_feeds_rows_in_criticality_order():
    names, rows, mask = _hand_scene()
    torch.manual_seed(0)
    net = _sensitive(CritLSTMValue())
    self_state = rows[0, :6]
    want = [names.index(k) for k in ("behind", "side", "static_ahead", "head_on")]
    with torch.no_grad():
        out, _ = net.lstm(rows[want].unsqueeze(1))
        expected = net.mlp(torch.cat([self_state, out[-1, 0]]))
        got = net(self_state, rows, mask)
        out_wrong, _ = net.lstm(rows[want[::-1]].unsqueeze(1))
        wrong = net.mlp(torch.cat([self_state, out_wrong[-1, 0]]))
    torch.testing.assert_close(got, expected)
    assert (wrong - expected).abs().item() > 1e-3  # the order matters at this scale


# --------------------------------------------------------------------------- invariances


@pytest.mark.parametrize("name", NETS)
def test_value_invariant_to_order_and_padding_garbage(name):
    torch.manual_seed(0)  # only the weights; the data use seeded generators
    net = _sensitive(VALUE_NETS[name]())
    g = _gen(1)
    lead, n = (5, 3), 7
    self_state, rows = _random_rows(lead, n, seed=2)
    mask = torch.rand(*lead, n, generator=g) < 0.6
    mask[0, 0] = False  # one scene without obstacles
    with torch.no_grad():
        base = net(self_state, rows, mask)
        perm = torch.randperm(n, generator=g)
        shuffled = net(self_state, rows[..., perm, :], mask[..., perm])
        garbage = rows.clone()
        junk = torch.tensor([math.nan, math.inf, -math.inf, 1e30, -7.0])
        garbage[~mask] = junk[torch.randint(5, (int((~mask).sum()), 13), generator=g)]
        noisy = net(self_state, garbage, mask)
        # Extra padding columns do not matter either.
        wider = net(
            self_state,
            torch.cat([rows, torch.full((*lead, 3, 13), math.nan)], -2),
            torch.cat([mask, torch.zeros(*lead, 3, dtype=torch.bool)], -1),
        )
        # Control: un-masking the padding rows (zeros) is a real change and must show.
        changed = net(self_state, rows, torch.ones_like(mask))
    assert base.shape == (*lead, 1) and torch.isfinite(base).all()
    torch.testing.assert_close(shuffled, base, atol=1e-6, rtol=1e-5)
    torch.testing.assert_close(noisy, base, atol=0, rtol=0)
    torch.testing.assert_close(wider, base, atol=1e-6, rtol=1e-5)
    assert (changed - base).abs().max() > 1e-2 * base.abs().max()


@pytest.mark.parametrize("name", NETS)
def test_zero_obstacles_finite_and_consistent(name):
    net = VALUE_NETS[name]()
    self_state, rows = _random_rows((4,), 5, seed=3)
    with torch.no_grad():
        none = net(self_state, rows[:, :0], torch.zeros(4, 0, dtype=torch.bool))
        masked = net(self_state, rows, torch.zeros(4, 5, dtype=torch.bool))
    assert none.shape == (4, 1) and torch.isfinite(none).all()
    torch.testing.assert_close(masked, none)


def test_gradients_finite_with_nan_padding():
    net = CritLSTMValue()
    self_state, rows = _random_rows((6,), 4, seed=4)
    mask = torch.tensor([[1, 1, 0, 0]] * 6, dtype=torch.bool)
    rows = rows.clone()
    rows[~mask] = math.nan
    net(self_state, rows, mask).sum().backward()
    assert all(torch.isfinite(p.grad).all() for p in net.parameters())


def test_lstm_chunking_does_not_change_value():
    torch.manual_seed(0)
    a = SortedLSTMValue(chunk=1024)
    b = SortedLSTMValue(chunk=7)
    b.load_state_dict(a.state_dict())
    self_state, rows = _random_rows((40,), 6, seed=5)
    mask = torch.rand(40, 6, generator=_gen(6)) < 0.7
    with torch.no_grad():
        torch.testing.assert_close(a(self_state, rows, mask), b(self_state, rows, mask))


def test_length_buckets_match_the_full_padded_lstm_values_and_gradients():
    """Running each length-sorted chunk only to its longest sequence equals running all N steps."""
    torch.manual_seed(0)
    net = SortedLSTMValue(chunk=5)
    self_state, rows = _random_rows((23,), 9, seed=7)
    mask = torch.rand(23, 9, generator=_gen(8)) < 0.5
    mask[0], mask[1] = False, True  # one empty scene, one full one

    def reference():  # the unbucketed computation: all N steps, output read at the last real row
        r = torch.where(mask.unsqueeze(-1), rows, torch.zeros(()))
        idx = net._order_fn(r, mask)
        seq = r.gather(1, idx.unsqueeze(-1).expand(-1, -1, 13)).transpose(0, 1)
        out, _ = net.lstm(seq)
        length = mask.sum(-1)
        h = out[(length - 1).clamp_min(0), torch.arange(23)] * (length > 0).unsqueeze(-1)
        return net.mlp(torch.cat([self_state, h], -1))

    got, ref = net(self_state, rows, mask), reference()
    torch.testing.assert_close(got, ref, atol=1e-6, rtol=1e-5)
    g_got = torch.autograd.grad(got.sum(), list(net.parameters()))
    g_ref = torch.autograd.grad(ref.sum(), list(net.parameters()))
    for a, b in zip(g_got, g_ref):
        torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-4)


def test_cadrl_is_min_over_pairs():
    net = CADRLValue()
    self_state, rows = _random_rows((3,), 4, seed=7)
    mask = torch.tensor([[1, 1, 1, 1], [1, 0, 1, 0], [0, 0, 0, 1]], dtype=torch.bool)
    with torch.no_grad():
        pair = net.mlp(rows).squeeze(-1)
        expected = torch.stack([pair[i][mask[i]].min() for i in range(3)]).unsqueeze(-1)
        torch.testing.assert_close(net(self_state, rows, mask), expected)


def test_sarl_attention_weights_masked():
    net = SARLValue()
    _, rows = _random_rows((3,), 5, seed=8)
    mask = torch.tensor([[1, 1, 1, 1, 1], [1, 0, 1, 0, 0], [0, 0, 0, 0, 0]], dtype=torch.bool)
    with torch.no_grad():
        w, _ = net.attention_weights(rows, mask)
    assert (w[~mask] == 0).all()
    torch.testing.assert_close(w.sum(-1), torch.tensor([1.0, 1.0, 0.0]))


def test_sarl_matches_crowdnav_formula():
    """Value = mlp3([self, sum_i softmax_i(attention([e_i, mean e])) mlp2(e_i)]) over the real rows."""
    torch.manual_seed(0)
    net = _sensitive(SARLValue())
    self_state, rows = _random_rows((4,), 6, seed=10)
    mask = torch.tensor([[1, 1, 1, 1, 1, 1], [1, 0, 1, 0, 1, 0], [0, 0, 1, 0, 0, 0], [1, 1, 0, 0, 0, 0]]).bool()
    with torch.no_grad():
        got = net(self_state, rows, mask)
        for i in range(4):
            e = net.mlp1(rows[i][mask[i]])
            scores = net.attention(torch.cat([e, e.mean(0, keepdim=True).expand_as(e)], -1)).squeeze(-1)
            crowd = (torch.softmax(scores, 0).unsqueeze(-1) * net.mlp2(e)).sum(0)
            torch.testing.assert_close(got[i], net.mlp3(torch.cat([self_state[i], crowd])), atol=1e-4, rtol=1e-5)


# --------------------------------------------------------------------------- registry


@pytest.mark.parametrize(
    "name, params", [("crit_lstm", 46_851), ("lstm_rl", 46_851), ("sarl", 96_502), ("cadrl", 27_401)]
)
def test_registry_sizes_match_crowdnav(name, params):
    module = make_value_net(name)
    assert sum(p.numel() for p in module.parameters()) == params  # CrowdNav's parameter counts (docs/planner.md)
    self_state, rows = _random_rows((2, 3), 4, seed=9)
    td = TensorDict(
        {K.SELF_STATE: self_state, K.JOINT_STATE: rows, K.JOINT_MASK: torch.ones(2, 3, 4, dtype=torch.bool)},
        batch_size=[2, 3],
    )
    assert module.in_keys == [K.SELF_STATE, K.JOINT_STATE, K.JOINT_MASK]
    assert module(td)[K.STATE_VALUE].shape == (2, 3, 1)


@pytest.mark.parametrize("name", NETS)
def test_value_model_is_features_then_net_with_the_nets_weights(name):
    net = make_value_net(name)
    model = make_value_model(net)
    assert isinstance(model[0], JointStateFeatures) and model[1] is net
    # The weights live in make_value_net's module: checkpoints keep their keys.
    assert all(k.startswith("module.") for k in net.state_dict())
    assert list(model.state_dict()) == ["module.1." + k for k in net.state_dict()]
    plain = make_value_model(VALUE_NETS[name]())  # a bare net is wrapped to read the feature keys
    assert plain[1].in_keys == [K.SELF_STATE, K.JOINT_STATE, K.JOINT_MASK] and plain[1].out_keys == [K.STATE_VALUE]


def test_registry_unknown_name_lists_valid():
    with pytest.raises(ConfigError, match="crit_lstm.*lstm_rl.*sarl"):
        make_value_net("transformer")
    with pytest.raises(ValueError, match="in_keys"):
        make_value_model(TensorDictModule(CADRLValue(), in_keys=["a", "b", "c"], out_keys=[K.STATE_VALUE]))


def test_bad_inputs_raise():
    with pytest.raises(ValueError, match="ordering"):
        SortedLSTMValue(order="random")
    with pytest.raises(ValueError, match="rows"):
        CritLSTMValue()(torch.zeros(2, 6), torch.zeros(2, 3, 7), torch.ones(2, 3, dtype=torch.bool))
