"""Walls as the crowd's ORCA sees them: axis-aligned rectangles turned into RVO2 polygon obstacles.

The scene gives each wall as a centre and half sizes (``scenarios.sample_scenes``); here they become
counter-clockwise rectangles and RVO2's processed obstacles (``orca_obstacles.polygon_obstacles``),
padded to a fixed number of edges so that a partial reset can replace some scenes' rows in place.
"""

from __future__ import annotations

import torch
from torch import Tensor

from ebcadrl.sim.orca_obstacles import ObstacleSet, polygon_obstacles

__all__ = ["max_wall_edges", "wall_obstacles", "wall_polygons"]

# Counter-clockwise corners of the unit square [-1, 1]², RVO2's order for a solid polygon.
_CORNERS = ((-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0))


def wall_polygons(center: Tensor, half_size: Tensor) -> Tensor:
    """The rectangles ``center ± half_size`` (m, ``[..., W, 2]`` each) as counter-clockwise
    vertices ``[..., W, 4, 2]``."""
    corner = torch.tensor(_CORNERS, dtype=center.dtype, device=center.device)
    return center.unsqueeze(-2) + corner * half_size.unsqueeze(-2)


def max_wall_edges(count: int) -> int:
    """An upper bound on RVO2's obstacle edges for ``count`` axis-aligned rectangles, tree cuts
    included: ``4W (2W − 1)``.

    The obstacle tree splits an edge only where the line of another edge strictly crosses it, and a
    piece is never cut twice by one line; a horizontal edge is crossed only by the (at most
    ``2(W − 1)``) vertical lines of the other walls, so it ends in at most ``2W − 1`` pieces (likewise
    a vertical one)."""
    return 4 * count * (2 * count - 1)


def wall_obstacles(center: Tensor, half_size: Tensor) -> ObstacleSet:
    """RVO2's processed obstacles of each scene's walls: ``center``, ``half_size`` ``[B, W, 2]`` (m) →
    an ``ObstacleSet`` of batch ``[B]`` with ``max_wall_edges(W)`` edge slots, on ``center``'s device
    (built on the host, once per layout)."""
    obstacles = polygon_obstacles(wall_polygons(center, half_size))
    return obstacles.padded(max_wall_edges(center.shape[-2]))
