"""LSTM-RL value network: an LSTM reads the entities from the farthest to the closest.

The present entities of each joint state are ordered by decreasing distance d_i (feature 11), so the
closest one is read last and weighs most in the final hidden state h_n; then
``[robot state, h_n] → 150 → 100 → 100 → 1`` (ReLU between layers).

Padding is exactly inert: present entities are sorted first and the LSTM runs on a packed sequence
with one length per joint state, so absent rows are never read. With no entity present, h_n is the
LSTM's initial state, 0, as for an empty sequence.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn
from torch.nn.utils.rnn import pack_padded_sequence

from ebcadrl.models.features import (
    DISTANCE_FEATURE,
    ENTITY_FEATURES,
    ROBOT_FEATURES,
    TYPED_ENTITY_FEATURES,
    flatten_rows,
    robot_state,
    zero_absent,
)
from ebcadrl.models.sarl import linear_stack, run_value_mlp


class LSTMRL(nn.Module):
    """LSTM-RL: ``forward(features [..., N, F], present [..., N]) → [..., 1]``.

    Args:
        input_dim: F, 13 (the paper's baseline) or 17 with the entity-type one-hot.
        lstm_hidden: size of the LSTM state.
        mlp: hidden widths of the value MLP on [robot state, h_n] (a final width-1 layer is added).
    """

    def __init__(
        self, input_dim: int = ENTITY_FEATURES, lstm_hidden: int = 50, mlp: Sequence[int] = (150, 100, 100)
    ) -> None:
        super().__init__()
        self.input_dim = int(input_dim)
        if self.input_dim <= DISTANCE_FEATURE:
            raise ValueError(
                f"LSTMRL: input_dim must include the distance feature (index {DISTANCE_FEATURE})"
            )
        if int(lstm_hidden) <= 0:
            raise ValueError(f"LSTMRL: lstm_hidden must be positive, got {lstm_hidden}")
        self.entity_type = self.input_dim == TYPED_ENTITY_FEATURES
        self.lstm = nn.LSTM(self.input_dim, int(lstm_hidden), batch_first=True)
        self.mlp = linear_stack(ROBOT_FEATURES + int(lstm_hidden), [*mlp, 1])

    def forward(self, features: torch.Tensor, present: torch.Tensor) -> torch.Tensor:
        """Value ``[..., 1]`` of each joint state. On CUDA the sequence lengths go to the host (one
        sync per call), as ``pack_padded_sequence`` requires."""
        x, mask, lead = flatten_rows(features, present, self.input_dim, "LSTMRL")
        e, n, f = x.shape
        # Present entities first, by decreasing distance; absent ones after them (key -inf). Stable,
        # so equal distances keep their slot order whatever padding surrounds them.
        key = x[..., DISTANCE_FEATURE].masked_fill(~mask, -torch.inf)
        order = key.argsort(dim=-1, descending=True, stable=True)
        rows = zero_absent(x, mask).gather(1, order[..., None].expand(e, n, f))
        lengths = mask.sum(dim=-1)
        # pack_padded_sequence rejects empty sequences: read one (zeroed) row, then discard its h_n.
        packed = pack_padded_sequence(
            rows, lengths.clamp_min(1).cpu(), batch_first=True, enforce_sorted=False
        )
        _, (h_n, _) = self.lstm(packed)
        h = torch.where((lengths > 0)[:, None], h_n[-1], h_n.new_zeros(()))  # [E, H]
        value = run_value_mlp(self.mlp, torch.cat([robot_state(x, mask), h], dim=-1))
        return value.reshape(*lead, 1)
