"""SARL's batched path: chunked forward with in-place ReLUs, the same maths as the plain forward.

``reference_value`` below is the forward as it was before chunking (one pass over every state,
``nn.Sequential`` layers): the values must agree within float rounding, the lookahead's actions
must be the same.
"""
from __future__ import annotations

import pytest
import torch
from torch import nn

from torchrl_daecrit import keys as K
from torchrl_daecrit.models.sarl import SARLValue
from torchrl_daecrit.planning import LookaheadPolicy


def reference_value(net: SARLValue, self_state, rows, mask) -> torch.Tensor:
    """The one-pass SARL forward (Sequential layers, out-of-place ReLUs)."""
    mask = mask.bool().expand(rows.shape[:-1])
    m = mask.unsqueeze(-1)
    rows = torch.where(m, rows, torch.zeros((), dtype=rows.dtype))
    e = net.mlp1(rows)
    count = mask.sum(-1, keepdim=True).clamp_min(1).unsqueeze(-1).to(e.dtype)
    mean = (e * m).sum(-2, keepdim=True) / count
    first, d = net.attention[0], e.shape[-1]
    pre = nn.functional.linear(e, first.weight[:, :d], first.bias) + nn.functional.linear(mean, first.weight[:, d:])
    scores = net.attention[1:](pre).squeeze(-1).masked_fill(~mask, float("-inf"))
    top = scores.amax(-1, keepdim=True) if scores.shape[-1] else scores.new_zeros(*scores.shape[:-1], 1)
    top = torch.where(torch.isfinite(top), top, torch.zeros((), dtype=top.dtype))
    w = torch.exp(scores - top) * mask
    w = w / w.sum(-1, keepdim=True).clamp_min(torch.finfo(w.dtype).tiny)
    crowd = (w.unsqueeze(-1) * net.mlp2(e)).sum(-2)
    return net.mlp3(torch.cat([self_state, crowd], -1))


def random_inputs(lead, n, seed=0):
    g = torch.Generator().manual_seed(seed)
    self_state = torch.randn(*lead, 6, generator=g)
    rows = torch.randn(*lead, n, 13, generator=g) * 2
    mask = torch.rand(*lead, n, generator=g) < 0.7
    if n:
        mask.view(-1, n)[:3] = False  # scenes without any real obstacle
    rows[~mask] = float("nan")  # padding rows are never read
    return self_state, rows, mask


@pytest.mark.parametrize("n", [0, 1, 5, 10])
def test_chunked_values_equal_the_one_pass_forward(n):
    torch.manual_seed(0)
    net = SARLValue(chunk_rows=64)
    s, r, m = random_inputs((6, 81), n)
    with torch.no_grad():
        got = net(s, r, m)
        want = reference_value(net, s, r, m)
    assert got.shape == (6, 81, 1) and torch.isfinite(got).all()
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-6)


def test_small_batch_is_one_pass_and_bitwise_unchanged():
    torch.manual_seed(1)
    net = SARLValue()
    s, r, m = random_inputs((81,), 10, seed=1)  # the lookahead at B = 1: 810 rows, one chunk
    with torch.no_grad():
        assert torch.equal(net(s, r, m), reference_value(net, s, r, m))


def test_forward_runs_in_chunks_of_chunk_rows(monkeypatch):
    net = SARLValue(chunk_rows=100)
    sizes = []
    inner = net._value

    def spy(self_state, rows, mask):
        sizes.append(rows.shape[0])
        return inner(self_state, rows, mask)

    monkeypatch.setattr(net, "_value", spy)
    s, r, m = random_inputs((4, 81), 10)
    with torch.no_grad():
        out = net(s, r, m)
    assert sizes == [10] * 32 + [4] and out.shape == (4, 81, 1)  # 100 rows // 10 obstacles = 10 states


def test_chunked_gradients_match():
    torch.manual_seed(2)
    net = SARLValue(chunk_rows=50)
    s, r, m = random_inputs((40,), 5, seed=2)
    r = torch.nan_to_num(r)
    ref = SARLValue(chunk_rows=50)
    ref.load_state_dict(net.state_dict())
    net(s, r, m).sum().backward()
    reference_value(ref, s, r, m).sum().backward()
    for (name, p), q in zip(net.named_parameters(), ref.parameters()):
        torch.testing.assert_close(p.grad, q.grad, rtol=1e-4, atol=1e-6, msg=name)


def test_lookahead_actions_identical_to_one_pass():
    """Seeded scenes at B = 64: the chunked net picks the same 81-way actions as one pass."""
    torch.manual_seed(3)
    chunked = SARLValue()
    one_pass = SARLValue(chunk_rows=10**9)
    one_pass.load_state_dict(chunked.state_dict())
    g = torch.Generator().manual_seed(3)
    B, n = 64, 10
    rs = torch.zeros(B, 9)
    rs[:, :2] = torch.rand(B, 2, generator=g) * 6 - 3
    rs[:, 2:4] = torch.rand(B, 2, generator=g) * 2 - 1
    rs[:, 4], rs[:, 7] = 0.3, 1.0
    rs[:, 5:7] = torch.rand(B, 2, generator=g) * 8 - 4
    td = {
        K.ROBOT_STATE: rs,
        K.OBS_POS: torch.rand(B, n, 2, generator=g) * 8 - 4,
        K.OBS_VEL: torch.rand(B, n, 2, generator=g) * 2 - 1,
        K.OBS_RADIUS: torch.full((B, n), 0.3),
        K.OBS_MASK: torch.rand(B, n, generator=g) < 0.8,
    }
    from tensordict import TensorDict

    td = TensorDict(td, batch_size=[B])
    with torch.no_grad():
        a = LookaheadPolicy(chunked)(td.clone())
        b = LookaheadPolicy(one_pass)(td.clone())
    assert torch.equal(a[K.ACTION], b[K.ACTION])
    torch.testing.assert_close(a[K.ACTION_VALUE], b[K.ACTION_VALUE], rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("bad", [0, -1, 2.5, True])
def test_bad_chunk_rows_is_refused(bad):
    with pytest.raises(ValueError, match="chunk_rows"):
        SARLValue(chunk_rows=bad)


def test_padding_rows_are_left_out_of_the_row_layers_with_the_same_values_and_gradients(monkeypatch):
    # Training batches hold 1..10 real obstacles in 10 slots: the row layers run on the real rows only.
    torch.manual_seed(2)
    net = SARLValue()
    s, r, m = random_inputs((100,), 10, seed=2)
    seen = []
    inner = net.mlp1[0].forward
    monkeypatch.setattr(net.mlp1[0], "forward", lambda x: seen.append(x.shape[0]) or inner(x))
    got = net(s, r, m)
    assert seen == [int(m.sum())] and seen[0] < m.numel()
    want = reference_value(net, s, torch.nan_to_num(r), m)
    torch.testing.assert_close(got, want, rtol=1e-6, atol=1e-7)
    g_got = torch.autograd.grad(got.sum(), list(net.parameters()))
    g_want = torch.autograd.grad(want.sum(), list(net.parameters()))
    for a, b in zip(g_got, g_want):
        assert torch.isfinite(a).all()
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6 * float(b.abs().max()) + 1e-9)
    seen.clear()
    full = torch.ones_like(m)
    net(s, torch.nan_to_num(r), full)  # no padding: the plain pass over all rows
    assert seen == [m.shape[0]]  # one [100, 10, 13] input
