"""FLOP counts of the paper's network and the ``torch.mm`` roofs the bench compares against: the same
matrix products (shapes, row counts, order, precision) run bare, without the network around them.

A product is a ``(rows, in, out)`` triple: ``[rows, in] @ [in, out]``, ``2·rows·in·out`` FLOPs."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import torch

from ebcadrl.models.features import state_chunks
from ebcadrl.models.sarl import SARL

Product = tuple[int, int, int]


def _sarl_products(net: SARL, states: int, entities: int) -> list[tuple[Product, bool]]:
    """``sarl_layer_shapes`` with, per product, whether its input is the network's input (the
    features: no gradient flows into them)."""
    chunks = [c.stop - c.start for c in state_chunks(states, net.chunk_rows, entities)]
    g_dim = net.mlp1[-1].out_features
    a0 = net.attention[0]
    out: list[tuple[Product, bool]] = []
    for e in chunks:
        rows = e * entities
        out += [((rows, layer.in_features, layer.out_features), k == 0) for k, layer in enumerate(net.mlp1)]
        out.append(((rows, g_dim, a0.out_features), False))
        if net.with_global_state:
            out.append(((e, g_dim, a0.out_features), False))
        out += [((rows, layer.in_features, layer.out_features), False) for layer in net.attention[1:]]
        out += [((rows, layer.in_features, layer.out_features), False) for layer in net.mlp2[:-1]]
        out.append(((e, net.mlp2[-1].in_features, net.mlp2[-1].out_features), False))
    out += [((states, layer.in_features, layer.out_features), False) for layer in net.mlp3]
    return out


def sarl_layer_shapes(net: SARL, states: int, entities: int) -> list[Product]:
    """The matrix products of ``net`` on ``states`` joint states of ``entities`` slots, as
    ``(rows, in, out)`` triples in the order the forward pass runs them, chunked as ``SARL.forward``
    chunks its input (``chunk_rows`` entity rows per chunk, whole joint states).

    Per chunk of ``e`` states (``e·N`` entity rows): φ_g (mlp1), ψ_α's first layer on g_i and (with the
    global state) once per state on g_m, ψ_α's other layers, ψ_h (mlp2) but its last layer, which
    runs once per state on the attention-weighted sum; then f_v (mlp3) once on all states. Absent
    entity slots are computed like present ones, so they count.
    """
    return [shape for shape, _ in _sarl_products(net, states, entities)]


def sarl_backward_shapes(net: SARL, states: int, entities: int) -> list[Product]:
    """The matrix products of the backward pass through ``net`` on ``states`` joint states, in the
    reverse order of the forward's: per forward product ``[r, i] @ [i, o]`` the weight's gradient
    ``[o, r] @ [r, i]`` and, unless its input is the features, the input's gradient ``[r, o] @ [o, i]``.
    Each costs what its forward product does."""
    shapes: list[Product] = []
    for (r, i, o), is_input in reversed(_sarl_products(net, states, entities)):
        shapes.append((o, r, i))
        if not is_input:
            shapes.append((r, o, i))
    return shapes


def _pooling_flops(net: SARL, entities: int) -> int:
    """FLOPs per joint state of the pooling products: the masked mean of g_i (with the global state)
    and the attention-weighted sum of ψ_h's last hidden layer."""
    g_dim, c_dim = net.mlp1[-1].out_features, net.mlp2[-1].in_features
    return 2 * entities * c_dim + (2 * entities * g_dim if net.with_global_state else 0)


def product_flops(shapes: Sequence[Product]) -> int:
    """FLOPs of ``shapes``: ``2·rows·in·out`` each."""
    return sum(2 * r * i * o for r, i, o in shapes)


def sarl_flops(net: SARL, states: int, entities: int) -> tuple[int, int]:
    """FLOPs of ``net`` on ``states`` joint states of ``entities`` slots: ``(matmul, total)``.

    matmul: 2·in·out per row of every Linear (``sarl_layer_shapes``). total adds the pooling products:
    the masked mean of g_i (2·N·G per state, with the global state) and the attention-weighted sum of
    ψ_h's last hidden layer (2·N·H per state). Biases, ReLUs, the softmax and the feature construction
    are not counted. For EB-CADRL (17 → …, paper widths) and N = 27 that is 10.39 + 0.022 MFLOP per
    joint state.
    """
    matmul = product_flops(sarl_layer_shapes(net, states, entities))
    return matmul, matmul + states * _pooling_flops(net, entities)


def sarl_update_flops(net: SARL, states: int, entities: int, target_states: int = 0) -> tuple[int, int]:
    """FLOPs of one SGD update of ``net`` on a batch of ``states`` joint states: ``(matmul, total)`` of
    the forward pass, the backward pass (``sarl_backward_shapes``; the pooling products' gradients
    cost twice their forward) and, for labels computed at sample time, the target network's forward
    pass on ``target_states`` next states. The optimizer step is not counted."""
    forward, forward_total = sarl_flops(net, states, entities)
    backward = product_flops(sarl_backward_shapes(net, states, entities))
    target, target_total = sarl_flops(net, target_states, entities) if target_states else (0, 0)
    matmul = forward + backward + target
    return matmul, forward_total + backward + 2 * (forward_total - forward) + target_total


def sarl_update_shapes(net: SARL, states: int, entities: int, target_states: int = 0) -> list[Product]:
    """The matrix products of one SGD update (``sarl_update_flops``), in the order they run."""
    target = sarl_layer_shapes(net, target_states, entities) if target_states else []
    return target + sarl_layer_shapes(net, states, entities) + sarl_backward_shapes(net, states, entities)


def matmul_roof(shapes: Sequence[Product], dtype: torch.dtype,
                device: torch.device) -> tuple[Callable[[], None], int]:
    """Plain ``torch.mm`` over ``shapes`` (``(rows, in, out)``, run in order) in ``dtype`` on random
    inputs: what the same matrix products achieve without the network around them. Returns the
    function that runs them once (under inference mode) and its FLOPs."""
    gen = torch.Generator().manual_seed(0)
    xs = {(r, i): torch.randn(r, i, generator=gen).to(device, dtype) for r, i, _ in shapes}
    ws = {(i, o): (torch.randn(i, o, generator=gen) / math.sqrt(i)).to(device, dtype)
          for _, i, o in shapes}

    def run() -> None:
        with torch.inference_mode():
            for r, i, o in shapes:
                torch.mm(xs[(r, i)], ws[(i, o)])

    return run, product_flops(shapes)
