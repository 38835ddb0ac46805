"""SARL value network with social attentive pooling; EB-CADRL is SARL on the 17 typed features.

Per entity row x_i (robot state + entity i, see ``features.py``)::

    g_i = φ_g(x_i)                 mlp1, ReLU after every layer (the last one too)
    h_i = ψ_h(g_i)                 mlp2, ReLU between layers only (its last, linear layer runs after
                                   the weighted sum, once per joint state: same values)
    g_m = masked mean of g_i over present entities
    α_i = ψ_α([g_i, g_m])          attention → 1, ReLU between layers only
    c   = Σ_i softmax(α)_i h_i     softmax over present entities
    V   = f_v([robot state, c])    mlp3 → 1, ReLU between layers only

Absent entities contribute exactly nothing. With no entity present, c = 0 (the empty weighted sum)
and V = f_v([robot state, 0]), which is finite and still depends on the robot's state.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from ebcadrl.models.features import (
    ROBOT_FEATURES,
    TYPED_ENTITY_FEATURES,
    flatten_rows,
    robot_state,
    state_chunks,
    zero_absent,
)


def linear_stack(in_dim: int, widths: Sequence[int]) -> nn.ModuleList:
    """Linear layers ``in_dim → widths[0] → … → widths[-1]``; the caller applies the activations."""
    dims = [int(in_dim), *(int(w) for w in widths)]
    if len(dims) < 2 or any(d <= 0 for d in dims):
        raise ValueError(f"layer widths must be a non-empty list of positive ints, got {list(widths)}")
    return nn.ModuleList(nn.Linear(a, b) for a, b in zip(dims[:-1], dims[1:], strict=True))


def run_mlp(layers: nn.ModuleList, x: torch.Tensor, last_relu: bool = False) -> torch.Tensor:
    """``x [..., in] → [..., out]`` through ``layers``, ReLU between layers (and after the last one when
    ``last_relu``). The ReLUs run in place on fresh layer outputs, never on ``x``."""
    last = len(layers) - 1
    for k, layer in enumerate(layers):
        x = layer(x)
        if k < last or last_relu:
            x = torch.relu_(x)
    return x


def float32_head(layer: nn.Linear, x: torch.Tensor) -> torch.Tensor:
    """``x [..., in] → [..., 1]`` through the width-1 ``layer`` in float32, whatever the precision of
    ``x`` and of the layers before it (bfloat16 autocast or weights). Eager: a float32 ``linear``.
    Inside a compiled graph: a product and a sum over ``in``, which Inductor fuses with ``x``'s cast
    into one reduction, where a width-1 product would be a cast kernel and a matrix-vector call that
    each read all of ``x``."""
    weight = layer.weight.float()
    bias = None if layer.bias is None else layer.bias.float()
    if torch.compiler.is_compiling():
        out = (x.float() * weight[0]).sum(dim=-1, keepdim=True)
        return out if bias is None else out + bias
    with torch.autocast(x.device.type, enabled=False):
        return nn.functional.linear(x.float(), weight, bias)


def run_value_mlp(layers: nn.ModuleList, x: torch.Tensor) -> torch.Tensor:
    """``x [..., in] → [..., 1]``: ``run_mlp`` of a value MLP whose last layer has width 1, that last
    layer in float32 (``float32_head``). A bfloat16 value keeps 8 significant bits, so many of the
    lookahead's 81 candidate values would come out equal and the tie go to the first action; the
    float32 head costs nothing (one dot product per state)."""
    if len(layers) > 1:
        x = run_mlp(layers[:-1], x, last_relu=True)
    return float32_head(layers[-1], x)


# Up to this many entity slots, a compiled inference graph sums over the entity axis unrolled (below).
_UNROLLED_ENTITY_SUM = 64


def entity_weighted_sum(weights: torch.Tensor, values: torch.Tensor) -> torch.Tensor:
    """``Σ_i weights[e, i] · values[e, i, :]``: ``weights [E, N]`` (float32), ``values [E, N, D]`` →
    ``[E, D]`` in ``values``' dtype.

    Eager: one ``bmm`` in ``values``' dtype (N separate ops would cost more in dispatch than they
    save). Inside a compiled graph the sum runs in float32, in the form Inductor turns into fast
    kernels on a CPU:

    * without gradients (acting, evaluation) and N ≤ 64, unrolled over the N slots: one elementwise
      kernel over ``[E, D]``, where a ``bmm`` is E tiny products and a reduction over the middle axis a
      strided loop, both slower;
    * with gradients (compiled updates), a broadcast product summed over the slots: its backward is
      a broadcast product and a row reduction. A ``bmm``'s backward became two fused kernels with a
      strided inner loop, a large share of a bfloat16 update on the paper-size network; the unrolled
      form's backward made the updates slower than the ``bmm``.

    The measurements behind both: docs/performance.md (the diary, commits 07e44f2 and a3866d0).
    """
    n = values.shape[1]
    if not torch.compiler.is_compiling():
        return torch.bmm(weights[:, None, :].to(values.dtype), values)[:, 0]
    if torch.is_grad_enabled() or n > _UNROLLED_ENTITY_SUM:
        return (values.float() * weights[..., None]).sum(dim=1).to(values.dtype)
    total = values[:, 0].float() * weights[:, :1]
    for i in range(1, n):
        total = total + values[:, i].float() * weights[:, i : i + 1]
    return total.to(values.dtype)


class SARL(nn.Module):
    """SARL / EB-CADRL value network: ``forward(features [..., N, F], present [..., N]) → [..., 1]``.

    Args:
        input_dim: F, 17 for EB-CADRL (with the entity-type one-hot), 13 for SARL and SARL-GP.
        mlp1: widths of φ_g. mlp2: widths of ψ_h (its last width is the size of c).
        attention: hidden widths of ψ_α, at least one (a final width-1 layer is added).
        mlp3: hidden widths of f_v (a final width-1 layer is added).
        with_global_state: feed [g_i, g_m] to ψ_α (True, the paper) or g_i alone.
        chunk_rows: entity rows per chunk in the forward pass; a speed knob only (bigger inputs are
            processed in chunks of whole joint states, which keeps the intermediates in cache).
    """

    def __init__(
        self,
        input_dim: int = TYPED_ENTITY_FEATURES,
        mlp1: Sequence[int] = (300, 200),
        mlp2: Sequence[int] = (200, 100),
        attention: Sequence[int] = (200, 200),
        mlp3: Sequence[int] = (300, 200, 200),
        with_global_state: bool = True,
        chunk_rows: int = 4096,
    ) -> None:
        super().__init__()
        if len(attention) == 0:  # ψ_α's first layer sees [g_i, g_m]; its last is the score head
            raise ValueError("attention must have at least one hidden width, got []")
        self.input_dim = int(input_dim)
        self.entity_type = self.input_dim == TYPED_ENTITY_FEATURES
        self.with_global_state = bool(with_global_state)
        self.chunk_rows = int(chunk_rows)
        g_dim = int(mlp1[-1])
        self.mlp1 = linear_stack(self.input_dim, mlp1)
        self.mlp2 = linear_stack(g_dim, mlp2)
        self.attention = linear_stack(2 * g_dim if self.with_global_state else g_dim, [*attention, 1])
        self.mlp3 = linear_stack(ROBOT_FEATURES + int(mlp2[-1]), [*mlp3, 1])

    def forward(
        self, features: torch.Tensor, present: torch.Tensor, return_attention: bool = False
    ) -> torch.Tensor | tuple[torch.Tensor, torch.Tensor]:
        """Value ``[..., 1]`` of each joint state; with ``return_attention`` also the softmax weights
        ``[..., N]`` (0 for absent entities, rows sum to 1 when any entity is present)."""
        x, mask, lead = flatten_rows(features, present, self.input_dim, "SARL")
        e, n, _ = x.shape
        # Large inputs (a lookahead over many envs) run in chunks of whole joint states, whose
        # intermediates stay in cache (docs/performance.md). Same function; only the last float bit
        # may differ from one pass.
        chunks = state_chunks(e, self.chunk_rows, n)
        if len(chunks) <= 1:
            crowd, weights = self._crowd(x, mask)
        else:
            parts = [self._crowd(x[c], mask[c]) for c in chunks]
            crowd = torch.cat([c for c, _ in parts])
            weights = torch.cat([w for _, w in parts])

        robot = robot_state(x, mask).to(crowd.dtype)
        value = run_value_mlp(self.mlp3, torch.cat([robot, crowd], dim=-1))
        value = value.reshape(*lead, 1)
        if return_attention:
            n_in = features.shape[-2]  # n is 1 when the input had no entity slots
            return value, weights[:, :n_in].reshape(*lead, n_in)
        return value

    def _crowd(self, x: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Crowd vectors ``c [E, C]`` and attention weights ``[E, N]`` of flattened rows ``x [E, N, F]``."""
        e, n, f = x.shape
        # Per-entity layers run on 2-D [E·N, ·] tensors: Linear then uses addmm, whose bias handling
        # is cheaper than the matmul + broadcast add it does on 3-D inputs (most of all in bfloat16).
        g = run_mlp(self.mlp1, zero_absent(x, mask).reshape(e * n, f), last_relu=True)  # [E·N, G]
        g_dim = g.shape[-1]

        a0 = self.attention[0]
        a_hidden = torch.nn.functional.linear(g, a0.weight[:, :g_dim], a0.bias)  # [E·N, A1]
        if self.with_global_state:
            # ψ_α's first layer on [g_i, g_m], split: the g_m half is applied once per joint state.
            count = mask.sum(dim=-1, keepdim=True).clamp_min(1)
            g_mean = entity_weighted_sum(mask / count, g.view(e, n, g_dim))  # [E, G], masked mean
            g_mean_term = g_mean @ a0.weight[:, g_dim:].T.to(g_mean.dtype)  # [E, A1]
            a_hidden.view(e, n, -1).add_(g_mean_term[:, None])
        hidden = run_mlp(self.attention[1:-1], torch.relu_(a_hidden), last_relu=True)
        scores = float32_head(self.attention[-1], hidden).view(e, n)  # float32 logits

        # Masked softmax with a finite fill: no NaN even when nothing is present (then weights = 0).
        filled = scores.masked_fill(~mask, torch.finfo(scores.dtype).min)
        weights = torch.softmax(filled, dim=-1).masked_fill(~mask, 0.0)  # [E, N]

        # ψ_h's last layer is linear, so it commutes with the weighted sum and runs once per joint
        # state on Σ_i w_i z_i instead of on every entity row: a tenth of the network's FLOPs. Its bias
        # enters as b·Σ_i w_i: 0 when no entity is present.
        z = run_mlp(self.mlp2[:-1], g, last_relu=True).view(e, n, -1)  # [E, N, H]
        pooled = entity_weighted_sum(weights, z)  # [E, H]
        last = self.mlp2[-1]
        crowd = torch.nn.functional.linear(pooled, last.weight.to(pooled.dtype))  # [E, C]
        if last.bias is not None:
            crowd = crowd + (weights.sum(dim=-1, keepdim=True) * last.bias).to(crowd.dtype)
        return crowd, weights  # [E, C], [E, N]
