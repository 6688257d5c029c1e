"""The learners' speed shortcuts compute the same bits as the plain formulas they replace."""
import copy

import torch

from reprolib.learners.agent import RunningMoments
from reprolib.learners.nets import clip_grad_norm_per_group_


def _plain_clip(grads, max_norm):
    """The per-group clip as written before its shortcuts: square, sum, scale every gradient."""
    flat = [g.reshape(g.shape[0], -1) for g in grads]
    norm = torch.stack([(f * f).sum(1) for f in flat]).sum(0).sqrt()
    coef = torch.clamp(max_norm / (norm + 1e-6), max=1.0)
    return norm, [g * coef.view(-1, *([1] * (g.dim() - 1))) for g in grads]


def test_per_group_clip_is_bit_identical_to_the_plain_formula_clipped_or_not():
    gen = torch.Generator().manual_seed(0)
    shapes = [(5, 64, 256), (5, 1, 256), (5, 7, 3)]
    for scale in (10.0, 1e-3):  # every group clipped / no group clipped (the multiply is skipped)
        ps = [torch.nn.Parameter(torch.zeros(s)) for s in shapes]
        grads = [torch.randn(s, generator=gen) * scale for s in shapes]
        grads[0][2] *= 1e-4  # one group below the bound while the others are clipped
        for p, g in zip(ps, grads):
            p.grad = g.clone()
        norm, want = _plain_clip(grads, 0.5)
        got = clip_grad_norm_per_group_(ps, 0.5)
        assert torch.equal(got, norm)
        assert all(torch.equal(p.grad, w) for p, w in zip(ps, want))
        assert (norm > 0.5).any() == (scale > 1.0)


def _plain_normalise(rm, x):
    return torch.clamp((x - rm.mean.to(torch.float32)) / rm.std(), -rm.clip, rm.clip)


def test_running_moments_cache_follows_every_change_of_the_statistics():
    gen = torch.Generator().manual_seed(1)
    rm = RunningMoments(3, 4)
    x = torch.randn(3, 6, 4, generator=gen) * 5 + 2
    assert torch.equal(rm.normalise(x), x)  # no statistics yet
    for _ in range(3):  # update in place
        rm.update(torch.randn(3, 10, 4, generator=gen) * 3 - 1)
        assert torch.equal(rm.normalise(x), _plain_normalise(rm, x))
    other = RunningMoments(3, 4)
    other.update(torch.randn(3, 50, 4, generator=gen) * 9)
    rm.load_state_dict(other.state_dict())  # copied into the buffers
    assert torch.equal(rm.normalise(x), _plain_normalise(other, x))
    with torch.no_grad():
        rm.var.mul_(4.0)  # any in-place change
    assert torch.equal(rm.normalise(x), _plain_normalise(rm, x))
    rm.mean = torch.ones_like(rm.mean)  # a replaced buffer
    assert torch.equal(rm.normalise(x), _plain_normalise(rm, x))
    twin = copy.deepcopy(rm)
    twin.update(torch.randn(3, 5, 4, generator=gen))
    assert torch.equal(twin.normalise(x), _plain_normalise(twin, x))
    assert torch.equal(rm.normalise(x), _plain_normalise(rm, x))
    mean, std = rm.moments32()
    assert mean.dtype == std.dtype == torch.float32
