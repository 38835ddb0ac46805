"""CADRL value network: a pairwise MLP per (robot, entity) row, the joint value is the minimum.

The pairwise network (13 → 150 → 100 → 100 → 1, ReLU between layers) values the robot against one
entity at a time; the value of the joint state is the worst pair, min over the present entities.

With no entity present the minimum over an empty set would be +∞; we use instead the pairwise value
of a phantom row made of the robot's own features and zeros for every entity column. It is finite,
differentiable and still depends on the robot's state (its goal distance), so a lookahead keeps
ranking actions by the network, not by the immediate reward alone. Scenes of the paper always hold
entities; this only keeps degenerate inputs well defined.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from ebcadrl.models.features import (
    ENTITY_FEATURES,
    ROBOT_FEATURES,
    TYPED_ENTITY_FEATURES,
    flatten_rows,
    robot_state,
    zero_absent,
)
from ebcadrl.models.sarl import linear_stack, run_value_mlp


class CADRL(nn.Module):
    """CADRL: ``forward(features [..., N, F], present [..., N]) → [..., 1]``.

    Args:
        input_dim: F, 13 (the paper's baseline) or 17 with the entity-type one-hot.
        hidden: hidden widths of the pairwise MLP (a final width-1 layer is added).
    """

    def __init__(self, input_dim: int = ENTITY_FEATURES, hidden: Sequence[int] = (150, 100, 100)) -> None:
        super().__init__()
        self.input_dim = int(input_dim)
        if self.input_dim <= ROBOT_FEATURES:
            raise ValueError(f"CADRL: input_dim must exceed the {ROBOT_FEATURES} robot features")
        self.entity_type = self.input_dim == TYPED_ENTITY_FEATURES
        self.mlp = linear_stack(self.input_dim, [*hidden, 1])

    def pairwise(self, features: torch.Tensor) -> torch.Tensor:
        """Pairwise values ``[..., N]`` of rows ``[..., N, F]`` (no masking)."""
        return run_value_mlp(self.mlp, features)[..., 0]

    def forward(self, features: torch.Tensor, present: torch.Tensor) -> torch.Tensor:
        """Value ``[..., 1]``: min of the pairwise values over present entities (phantom row if none)."""
        x, mask, lead = flatten_rows(features, present, self.input_dim, "CADRL")
        e, n, f = x.shape
        pair = self.pairwise(zero_absent(x, mask).reshape(e * n, f)).view(e, n)
        worst = pair.masked_fill(~mask, torch.inf).amin(dim=-1)  # [E]

        robot = robot_state(x, mask)
        phantom = torch.cat([robot, robot.new_zeros(e, f - ROBOT_FEATURES)], dim=-1)
        empty_value = self.pairwise(phantom)  # [E], cheap: one row per joint state
        value = torch.where(mask.any(dim=-1), worst, empty_value)
        return value.reshape(*lead, 1)
