"""The Inductor passes of the compiled updates (``ebcadrl.training.inductor_passes``)."""

from __future__ import annotations

import torch
from torch.fx.experimental.proxy_tensor import make_fx

from ebcadrl.training.inductor_passes import UnfuseAddmm

aten = torch.ops.aten


def linear_relu_pair(bias, x, w, c):
    """Two plain addmm (a layer, and a product accumulated onto ``c``) and one with beta given."""
    h = torch.relu(torch.addmm(bias, x, w))
    return torch.addmm(c, h, w.t()), torch.addmm(c, h, w, beta=0.5)


def test_unfuse_addmm_rewrites_plain_addmm_and_keeps_the_values():
    """Every addmm with beta = alpha = 1 becomes mm + add (with fake-tensor metadata for Inductor);
    one with beta given is left alone; the graph computes the same values up to float32 rounding of
    where the bias is added (one rounding per output, so 1e-6 relative)."""
    g = torch.Generator().manual_seed(0)
    bias, x, w = torch.randn(8, generator=g), torch.randn(16, 8, generator=g), torch.randn(8, 8, generator=g)
    c = torch.randn(16, 8, generator=g)
    gm = make_fx(linear_relu_pair, tracing_mode="fake")(bias, x, w, c)
    targets = [n.target for n in gm.graph.nodes]
    assert targets.count(aten.addmm.default) == 3
    UnfuseAddmm()(gm.graph)
    gm.recompile()
    addmms = [n for n in gm.graph.nodes if n.target is aten.addmm.default]
    assert len(addmms) == 1 and addmms[0].kwargs  # only the beta=0.5 one is left
    mms = [n for n in gm.graph.nodes if n.target is aten.mm.default]
    assert all(isinstance(n.meta.get("val"), torch.Tensor) for n in mms)
    for got, want in zip(gm(bias, x, w, c), linear_relu_pair(bias, x, w, c), strict=True):
        torch.testing.assert_close(got, want, rtol=1e-6, atol=1e-6)
    assert UnfuseAddmm().uuid() == UnfuseAddmm().uuid()  # a stable cache key
