"""The authors' release's robot–wall test: an occupancy grid and a box of cells around the robot.

The release rasterises each wall into a ``G × G`` grid of ``resolution`` m cells over a square map of
``size_m`` m centred at 0 (cell index ``round((x + size_m/2) / resolution)``, G = 90 for 9 m and
0.1 m): a wall of ``d`` cells centred on cell ``c`` fills cells ``[round(c − d/2), round(c − d/2) + d)``,
clipped to ``[1, G)`` (row and column 0 are never filled). After the step it takes the robot's cell
``k`` and the half width ``s = ceil(radius / √2 / resolution)`` and reports a collision when a filled cell
lies in ``[k − s, k + s)`` clipped to ``[0, G)``, on both axes. For the robot's 0.3 m and 0.1 m cells that
is the wall's rectangle grown by 0.25 m at the post-step position (a box, so corners count, and only
inside the map). Computed in float64 like the release's numpy.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

__all__ = ["wall_grid_hit"]


def _cell(x: Tensor, size_m: float, resolution: float) -> Tensor:
    # torch.round is round-half-to-even, as Python's round in the release
    return torch.round((x.to(torch.float64) + size_m / 2) / resolution)


def wall_grid_hit(
    robot_position: Tensor,
    robot_radius: Tensor,
    wall_center: Tensor,
    wall_half_size: Tensor,
    *,
    size_m: float,
    resolution: float,
) -> Tensor:
    """Whether the robot at ``robot_position`` ``[..., 2]`` (m, after the step) with ``robot_radius``
    ``[...]`` (m) touches a filled cell of the walls ``wall_center ± wall_half_size`` ``[..., W, 2]`` (m;
    the leading dims broadcast). Returns ``[...]`` bool."""
    cells = round(size_m / resolution)
    k = _cell(robot_position, size_m, resolution).unsqueeze(-2)  # [..., 1, 2]
    s = torch.ceil(robot_radius.to(torch.float64) / math.sqrt(2.0) / resolution)[..., None, None]
    lo_r, hi_r = (k - s).clamp(min=0), (k + s).clamp(max=cells) - 1
    d = torch.round(2 * wall_half_size.to(torch.float64) / resolution)
    start = torch.round(_cell(wall_center, size_m, resolution) - d / 2)
    lo_w, hi_w = start.clamp(min=1), (start + d).clamp(max=cells) - 1
    overlap = (torch.maximum(lo_r, lo_w) <= torch.minimum(hi_r, hi_w)) & (lo_r <= hi_r) & (lo_w <= hi_w)
    return overlap.all(-1).any(-1)
