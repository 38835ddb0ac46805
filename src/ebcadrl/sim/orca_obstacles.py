"""Polygon obstacles for the batched ORCA: RVO2's obstacle preprocessing and its obstacle ORCA lines.

``polygon_obstacles`` does, once per scene and on the host, what RVO2's ``addObstacle`` and
``processObstacles`` do: one obstacle vertex per polygon vertex (its edge's unit direction and whether the
vertex is convex), then the obstacle BSP tree, which *splits* every edge that straddles the line of an edge
chosen as a node (the pieces are obstacles of their own from then on, with a new convex vertex at the
split point). Both are emulated in float32 with RVO2's operation order, so the edges, split points and tree
are RVO2's. The result is an ``ObstacleSet`` of tensors, padded to the same number of edges per scene.

``obstacle_lines`` is, for every agent at once, the obstacle part of RVO2's ``computeNeighbors`` and
``computeNewVelocity`` (docs/orca.md §8):

* neighbours: the edges whose line has the agent strictly on its right (outside, for counter-clockwise
  polygons), within ``(timeHorizonObst * maxSpeed + radius)²`` by point-to-segment squared distance, and
  reached by RVO2's tree query (which skips the far side of a node whose line is out of range); sorted by
  distance, exact ties in the query's visit order (near side, node, far side), which is reproduced from the
  tree's ancestry without walking it (ties are common: the two edges of a corner are equally far from an
  agent in the corner's region);
* one line per edge, with the full correction and ``1/timeHorizonObst``: collision with a vertex or the
  edge, or the projection of the agent's velocity on the cut-off circles, the cut-off segment or a leg, with
  RVO2's rules for non-convex vertices, oblique views, and legs that point into the neighbouring edge
  ("foreign" legs give no line); an edge is skipped when the lines already made cover both its endpoints.

Every candidate line is computed for all edges at once; only the "already covered" skip, which depends on
the lines kept before, runs as a loop over the (few) edge slots. The kept lines are packed to the front, in
order, so that the linear programs see RVO2's ``orcaLines_`` (obstacle lines first, kept hard in LP3).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
import torch
from torch import Tensor

__all__ = ["ObstacleSet", "polygon_obstacles", "obstacle_lines"]

_EPS = np.float32(1e-5)  # RVO_EPSILON, for the host-side (numpy float32) preprocessing
_EPS_T = 1e-5  # the same against float32 tensors (a Python float compared with them is taken as 1e-5f)
_F = np.float32


# --------------------------------------------------------------------------------------------------------
# the processed obstacles


@dataclass(frozen=True)
class ObstacleSet:
    """RVO2's processed polygon obstacles of a batch of scenes, padded to ``E`` edges per scene.

    Batch shape ``S`` (``[]`` for one set shared by every scene of a call). Per edge (an obstacle of RVO2:
    a vertex and the edge that leaves it; edges split by the tree are several), float32:
    ``point1``/``point2`` ``[*S, E, 2]`` (m): the edge's start and end vertex; ``direction1`` its unit
    direction, ``direction2`` the next edge's and ``direction0`` the previous edge's (``[*S, E, 2]``);
    ``convex1``/``convex2`` ``[*S, E]``: 1 where the start / end vertex is convex; ``present`` ``[*S, E]``: 1
    for real edges (padding edges are a harmless unit segment). The obstacle tree: ``left``/``right``
    ``[*S, E, E]``, 1 where edge ``e`` (last index) lies in the left / right subtree of edge ``a``;
    ``size_left``/``size_right`` ``[*S, E]``: the sizes of each edge's two subtrees.
    """

    point1: Tensor
    point2: Tensor
    direction1: Tensor
    direction2: Tensor
    direction0: Tensor
    convex1: Tensor
    convex2: Tensor
    present: Tensor
    left: Tensor
    right: Tensor
    size_left: Tensor
    size_right: Tensor

    @property
    def batch_shape(self) -> torch.Size:
        return self.present.shape[:-1]

    @property
    def num_edges(self) -> int:
        return self.present.shape[-1]

    @property
    def device(self) -> torch.device:
        return self.present.device

    def to(self, device) -> ObstacleSet:
        """The same set on ``device``."""
        return ObstacleSet(**{f.name: getattr(self, f.name).to(device) for f in fields(self)})

    def flat(self, M: int) -> ObstacleSet:
        """The set with its batch dims flattened to one of size ``M`` (or 1 if shared by all scenes)."""
        m = 1
        for s in self.batch_shape:
            m *= s
        if m not in (1, M):
            raise ValueError(f"obstacles: batch shape {tuple(self.batch_shape)} does not match {M} scenes")
        E = self.num_edges
        lead = len(self.batch_shape) + 1  # batch dims and the edge dim
        return ObstacleSet(**{f.name: getattr(self, f.name).reshape(m, E, *getattr(self, f.name).shape[lead:])
                              for f in fields(self)})

    def padded(self, num_edges: int) -> ObstacleSet:
        """The same set with ``num_edges`` edge slots (≥ ``E``; the new ones are padding edges, as
        ``polygon_obstacles`` pads): the shape stays fixed when scenes are replaced (``with_rows``)."""
        E = self.num_edges
        if num_edges < E:
            raise ValueError(f"obstacles: cannot pad {E} edges to {num_edges}")
        if num_edges == E:
            return self
        extra = num_edges - E
        out = {}
        for f in fields(self):
            t = getattr(self, f.name)
            lead = len(self.batch_shape)
            if f.name in ("left", "right"):
                t = torch.nn.functional.pad(t, (0, extra, 0, extra))
            elif t.dim() == lead + 2:  # [*S, E, 2]
                fill = 1.0 if f.name in ("point2", "direction0", "direction1", "direction2") else 0.0
                pad = torch.zeros(*t.shape[:-2], extra, 2, dtype=t.dtype, device=t.device)
                pad[..., 0] = fill
                t = torch.cat([t, pad], dim=-2)
            else:  # [*S, E]
                t = torch.nn.functional.pad(t, (0, extra))
            out[f.name] = t
        return ObstacleSet(**out)

    def with_rows(self, rows: Tensor, other: ObstacleSet) -> ObstacleSet:
        """A copy of this flat set ``[M, E]`` whose scenes ``rows`` ([R] int64) are those of ``other``
        (flat ``[R, E]``, the same ``E``): a partial reset's new layouts."""
        if other.num_edges != self.num_edges:
            raise ValueError(f"obstacles: {other.num_edges} edges replace rows of a set of {self.num_edges}")
        return ObstacleSet(**{f.name: getattr(self, f.name).index_copy(0, rows, getattr(other, f.name))
                              for f in fields(self)})

    def rows(self, rows) -> ObstacleSet:
        """The scenes ``rows`` of a flat set (a shared set is returned as it is)."""
        if self.present.shape[0] == 1:
            return self
        return ObstacleSet(**{f.name: getattr(self, f.name)[rows] for f in fields(self)})


def _normalize(v: np.ndarray) -> np.ndarray:
    """RVO2's ``normalize``: ``v * (1 / sqrt(v·v))`` in float32 (``v`` float32 ``[..., 2]``)."""
    inv = _F(1) / np.sqrt(v[..., 0] * v[..., 0] + v[..., 1] * v[..., 1])
    return v * inv[..., None]


def _left_of(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """RVO2's ``leftOf(a, b, c) = det(a - c, b - a)`` in float32 (broadcasting ``[..., 2]``)."""
    u, w = a - c, b - a
    return u[..., 0] * w[..., 1] - u[..., 1] * w[..., 0]


class _Scene:
    """RVO2's obstacle list of one scene: ``addObstacle`` per polygon, then the tree with its splits."""

    def __init__(self, polygons: list[np.ndarray]):
        self.point, self.direction, self.convex, self.next, self.prev = [], [], [], [], []
        for verts in polygons:
            self._add(verts)
        self.left_child: dict[int, int | None] = {}
        self.right_child: dict[int, int | None] = {}
        self.root = self._build(list(range(len(self.point))))

    def _add(self, verts: np.ndarray) -> None:
        n, base = len(verts), len(self.point)
        nxt = np.roll(verts, -1, axis=0)
        prv = np.roll(verts, 1, axis=0)
        direction = _normalize(nxt - verts)
        convex = np.ones(n, dtype=bool) if n == 2 else _left_of(prv, verts, nxt) >= 0
        for i in range(n):
            self.point.append(verts[i].copy())
            self.direction.append(direction[i])
            self.convex.append(bool(convex[i]))
            self.next.append(base + (i + 1) % n)
            self.prev.append(base + (i - 1) % n)

    def _build(self, ids: list[int]) -> int | None:
        """``buildObstacleTreeRecursive``: the node of ``ids`` (splitting edges as RVO2 does); its root id."""
        if not ids:
            return None
        n = len(ids)
        p1 = np.stack([self.point[k] for k in ids])
        p2 = np.stack([self.point[self.next[k]] for k in ids])
        l1 = _left_of(p1[:, None], p2[:, None], p1[None])  # [i, j]: start of j left of edge i
        l2 = _left_of(p1[:, None], p2[:, None], p2[None])
        left = (l1 >= -_EPS) & (l2 >= -_EPS)
        right = ~left & (l1 <= _EPS) & (l2 <= _EPS)
        off = ~np.eye(n, dtype=bool)
        n_left = ((left | ~right) & off).sum(1)  # a straddling edge counts on both sides
        n_right = ((right | ~left) & off).sum(1)
        # the first edge with the smallest (larger side, smaller side); RVO2's early exit changes nothing
        key = [(max(a, b), min(a, b)) for a, b in zip(n_left.tolist(), n_right.tolist(), strict=True)]
        i = min(range(n), key=key.__getitem__)
        node = ids[i]
        i1, i2 = self.point[node], self.point[self.next[node]]
        left_ids, right_ids = [], []
        for j in range(n):
            if j == i:
                continue
            k = ids[j]
            if left[i, j]:
                left_ids.append(k)
            elif right[i, j]:
                right_ids.append(k)
            else:
                new = self._split(k, i1, i2)
                (left_ids, right_ids)[0 if l1[i, j] > 0 else 1].append(k)
                (right_ids, left_ids)[0 if l1[i, j] > 0 else 1].append(new)
        self.left_child[node] = self._build(left_ids)
        self.right_child[node] = self._build(right_ids)
        return node

    def _split(self, k: int, i1: np.ndarray, i2: np.ndarray) -> int:
        """Split edge ``k`` where it crosses the line ``i1 -> i2``; returns the new piece (the far part)."""
        j1, j2 = self.point[k], self.point[self.next[k]]
        e = i2 - i1
        a, b = j1 - i1, j1 - j2
        t = (e[0] * a[1] - e[1] * a[0]) / (e[0] * b[1] - e[1] * b[0])
        new = len(self.point)
        self.point.append(j1 + t * (j2 - j1))
        self.direction.append(self.direction[k])
        self.convex.append(True)
        self.next.append(self.next[k])
        self.prev.append(k)
        self.prev[self.next[k]] = new
        self.next[k] = new
        return new

    def subtrees(self) -> tuple[np.ndarray, np.ndarray]:
        """``[E, E]`` 0/1: edge ``e`` in the left / right subtree of edge ``a``."""
        E = len(self.point)
        left, right = np.zeros((E, E), np.float32), np.zeros((E, E), np.float32)

        def below(node):
            if node is None:
                return []
            out = [node]
            for child in (self.left_child[node], self.right_child[node]):
                out += below(child)
            return out

        for a in range(E):
            left[a, below(self.left_child[a])] = 1.0
            right[a, below(self.right_child[a])] = 1.0
        return left, right


def _polygons(vertices: Tensor, mask: Tensor | None) -> list[list[np.ndarray]]:
    """Validated polygons per scene: float32 ``[n, 2]`` arrays of the present vertices, in order."""
    if not isinstance(vertices, Tensor) or vertices.dim() < 3 or vertices.shape[-1] != 2:
        got = tuple(vertices.shape) if isinstance(vertices, Tensor) else type(vertices).__name__
        raise ValueError(f"vertices must be a [..., P, V, 2] tensor, got {got}")
    if mask is not None and (not isinstance(mask, Tensor) or mask.dtype != torch.bool
                             or mask.shape != vertices.shape[:-1]):
        raise ValueError(f"mask must be a bool tensor of shape {tuple(vertices.shape[:-1])}")
    P, V = vertices.shape[-3], vertices.shape[-2]
    verts = vertices.detach().to("cpu", torch.float32).reshape(-1, P, V, 2).numpy()
    present = (np.ones(verts.shape[:-1], dtype=bool) if mask is None
               else mask.detach().cpu().reshape(-1, P, V).numpy())
    if not np.isfinite(verts[present]).all():
        raise ValueError("vertices must be finite where present (found NaN or inf)")
    scenes = []
    for m in range(verts.shape[0]):
        polys = []
        for p in range(P):
            v = verts[m, p][present[m, p]]
            if len(v) == 0:
                continue
            if len(v) < 2:
                raise ValueError(f"vertices: polygon {p} of scene {m} has {len(v)} vertex, at least 2 needed")
            if (v == np.roll(v, -1, axis=0)).all(1).any():
                raise ValueError(f"vertices: polygon {p} of scene {m} has two equal consecutive vertices "
                                 "(a zero-length edge)")
            polys.append(v)
        scenes.append(polys)
    return scenes


def polygon_obstacles(vertices: Tensor, mask: Tensor | None = None) -> ObstacleSet:
    """RVO2's processed obstacles (``addObstacle`` per polygon, then ``processObstacles``) for every scene.

    vertices: ``[..., P, V, 2]`` (m), P polygons of up to V vertices per scene, each in RVO2's order
    (counter-clockwise for a solid polygon; two vertices make a two-sided segment); mask ``[..., P, V]``
    bool: the present vertices (taken in order; a polygon without any is absent). Runs on the host (a few
    ms per scene: do it once per layout) and returns an ``ObstacleSet`` of batch shape ``[...]`` on the
    vertices' device. Raises ValueError for non-finite vertices, a polygon of one vertex or a zero-length
    edge.
    """
    scenes = [_Scene(polys) for polys in _polygons(vertices, mask)]
    E = max([1] + [len(s.point) for s in scenes])
    M = len(scenes)
    out = {
        "point1": np.zeros((M, E, 2), np.float32), "point2": np.zeros((M, E, 2), np.float32),
        "direction1": np.zeros((M, E, 2), np.float32), "direction2": np.zeros((M, E, 2), np.float32),
        "direction0": np.zeros((M, E, 2), np.float32), "convex1": np.zeros((M, E), np.float32),
        "convex2": np.zeros((M, E), np.float32), "present": np.zeros((M, E), np.float32),
        "left": np.zeros((M, E, E), np.float32), "right": np.zeros((M, E, E), np.float32),
    }
    # padding edges: a unit segment along x (finite everywhere; never a neighbour)
    out["point2"][..., 0] = 1.0
    for key in ("direction0", "direction1", "direction2"):
        out[key][..., 0] = 1.0
    for m, s in enumerate(scenes):
        n = len(s.point)
        if n == 0:
            continue
        nxt, prv = np.array(s.next), np.array(s.prev)
        pts, dirs, cvx = np.stack(s.point), np.stack(s.direction), np.array(s.convex, np.float32)
        out["point1"][m, :n], out["point2"][m, :n] = pts, pts[nxt]
        out["direction1"][m, :n], out["direction2"][m, :n] = dirs, dirs[nxt]
        out["direction0"][m, :n] = dirs[prv]
        out["convex1"][m, :n], out["convex2"][m, :n] = cvx, cvx[nxt]
        out["present"][m, :n] = 1.0
        out["left"][m, :n, :n], out["right"][m, :n, :n] = s.subtrees()
    out["size_left"] = out["left"].sum(2)
    out["size_right"] = out["right"].sum(2)
    batch = vertices.shape[:-3]
    dev = vertices.device
    return ObstacleSet(**{k: torch.from_numpy(v).reshape(*batch, *v.shape[1:]).to(dev)
                          for k, v in out.items()})


# --------------------------------------------------------------------------------------------------------
# obstacle neighbours and lines (tensors; agents flattened to A rows, edges E)


def _det(ax, ay, bx, by):
    return ax * by - ay * bx


def _inv_norm(x: Tensor, y: Tensor) -> Tensor:
    """``1 / |(x, y)|`` as RVO2's ``normalize`` takes it (a correctly rounded sqrt; 1 where the vector is 0,
    where RVO2 gives NaN)."""
    n2 = x * x + y * y
    return (n2.double().sqrt_().float() + (n2 == 0)).reciprocal_()


def _edge_view(t: Tensor) -> Tensor:
    """``[m, E, ...]`` obstacle data -> ``[E, ..., 1, m]``: broadcasts against agents laid out ``[N, M]``
    (``m`` = M, or 1 for a set shared by every scene)."""
    return t.movedim(0, -1).unsqueeze(-2)


def _tree_sum(T: Tensor, W: Tensor) -> Tensor:
    """``sum_a T[a, e] * W[a]``: subtree matrix ``T`` ``[m, E(a), E(e)]`` (0/1) against ``W`` ``[E, C, M]``;
    returns ``[E(e), C, M]``. Exact: every product and sum is a small integer."""
    E, C, M = W.shape
    if T.shape[0] == 1:
        return (T[0].t() @ W.reshape(E, C * M)).view(E, C, M)
    return torch.bmm(T.transpose(1, 2), W.permute(2, 0, 1)).permute(1, 2, 0)


def _neighbours(ax, ay, bx, by, ex, ey, el2, ob: dict, rng2: Tensor, keep: Tensor):
    """RVO2's obstacle query: which edges are neighbours and their order. Inputs ``[E, N, M]`` (relative
    positions of the edge ends ``a``, ``b``, the edge vector ``e``, its squared length; edge-only ones may
    broadcast), ``rng2`` ``[N, M]``; ``keep`` ``[E, N, M]`` 0/1 (present edges of moving agents). Returns
    ``(s, order, count)``: the edge's projection parameter ``s`` ``[E, N, M]``, the edges in neighbour
    order ``[E, N, M]`` (long, neighbours first) and their number ``[N, M]``."""
    E = ax.shape[0]
    lo = _det(ax, ay, ex, ey)  # leftOf(p1, p2, agent): < 0 on the edge's right side
    dsl = (lo * lo) / el2
    s = ((-ax) * ex + (-ay) * ey) / el2
    seg = torch.where(s < 0, ax * ax + ay * ay,
                      torch.where(s > 1, bx * bx + by * by, _mid_dist(ex, ey, s, ob)))
    # the tree query visits the near side (left where lo >= 0), the node, then the far side, and skips the
    # far side of a node whose line is out of range. Edge e's visit rank: the size of its own near subtree
    # plus, for every ancestor a that has e on its far side, 1 + the size of a's near subtree.
    ge = (lo >= 0).float()  # [E(a), N, M]
    lt = 1.0 - ge
    near = ob["size_left"] * ge + ob["size_right"] * lt
    up = near + 1.0
    blocked = (dsl >= rng2).float()
    N = ax.shape[1]
    from_left = _tree_sum(ob["left"], torch.cat((lt * up, lt * blocked), 1))
    from_right = _tree_sum(ob["right"], torch.cat((ge * up, ge * blocked), 1))
    rank = near + from_left[:, :N] + from_right[:, :N]
    reached = (from_left[:, N:] + from_right[:, N:]) == 0
    ins = reached & (keep > 0) & (dsl < rng2) & (lo < 0) & (seg < rng2)
    d = torch.where(ins, seg, float("inf"))
    # sorted by distance, ties in visit order (RVO2's insertion is stable): a stable sort by distance of
    # the edges in rank order (ranks are unique; non-neighbours go last, by index)
    idx = torch.arange(E, dtype=torch.float32, device=ax.device).view(E, 1, 1)
    by_rank = torch.where(ins, rank, E + idx).argsort(0)
    by_dist = torch.sort(torch.gather(d, 0, by_rank), dim=0, stable=True).indices
    return s, torch.gather(by_rank, 0, by_dist), ins.sum(0)


def _mid_dist(ex, ey, s, ob):
    """``|p - (p1 + s (p2 - p1))|²`` in RVO2's order of operations (``insertObstacleNeighbor``)."""
    p1x, p1y, px, py = ob["p1x"], ob["p1y"], ob["px"], ob["py"]
    qx = px - (p1x + s * ex)
    qy = py - (p1y + s * ey)
    return qx * qx + qy * qy


def _legs(rx, ry, d2, r):
    """Left and right leg directions from a vertex at relative position ``(rx, ry)`` (``d2`` its squared
    length) for an agent of radius ``r``."""
    leg = (d2 - r * r).clamp_min(0.0).double().sqrt_().float()
    inv = torch.where(d2 > 0, d2, 1.0).reciprocal()
    left = ((rx * leg - ry * r) * inv, (rx * r + ry * leg) * inv)
    right = ((rx * leg + ry * r) * inv, ((-rx) * r + ry * leg) * inv)
    return left, right


def _candidates(ax, ay, bx, by, ex, ey, s, c1, c2, d0x, d0y, d1x, d1y, d2x, d2y, vx, vy, r, inv_t):
    """The line each neighbour edge would give (``computeNewVelocity``'s obstacle loop body after the
    "already covered" test). Edge slots ``[S, N, M]``: relative positions of its ends ``a``, ``b``, its
    vector ``e``, projection parameter ``s``, convexity of its ends ``c1``, ``c2`` (0/1), directions of
    the previous, own and next edge ``d0``, ``d1``, ``d2``; the agent's velocity ``v``, radius ``r`` and
    ``inv_t = 1/timeHorizonObst`` (``[N, M]`` or 0-dim). Returns ``(px, py, dx, dy, has)``: the line and
    whether there is one."""
    c1, c2 = c1 > 0, c2 > 0
    r2 = r * r
    da = ax * ax + ay * ay
    db = bx * bx + by * by
    lx_, ly_ = (-ax) - s * ex, (-ay) - s * ey
    dsl = lx_ * lx_ + ly_ * ly_
    zero = torch.zeros_like(ax)

    # collisions: a line through the origin
    coll_a = (s < 0) & (da <= r2)
    coll_b = ~coll_a & (s > 1) & (db <= r2)
    coll_e = ~coll_a & ~coll_b & (s >= 0) & (s <= 1) & (dsl <= r2)
    ia, ib = _inv_norm(-ay, ax), _inv_norm(-by, bx)
    cdx = torch.where(coll_a, (-ay) * ia, torch.where(coll_b, (-by) * ib, -d1x))
    cdy = torch.where(coll_a, ax * ia, torch.where(coll_b, bx * ib, -d1y))
    c_has = torch.where(coll_a, c1, torch.where(coll_b, c2 & (_det(bx, by, d2x, d2y) >= 0), coll_e))
    coll = coll_a | coll_b | coll_e

    # legs; an oblique view makes both legs come from one vertex
    obl_l = ~coll & (s < 0) & (dsl <= r2)
    obl_r = ~coll & ~obl_l & (s > 1) & (dsl <= r2)
    same = obl_l | obl_r
    (l1x, l1y), (r1x, r1y) = _legs(ax, ay, da, r)
    (l2x, l2y), (r2x, r2y) = _legs(bx, by, db, r)
    lx = torch.where(obl_r, l2x, torch.where(obl_l | c1, l1x, -d1x))
    ly = torch.where(obl_r, l2y, torch.where(obl_l | c1, l1y, -d1y))
    rx = torch.where(obl_l, r1x, torch.where(obl_r | c2, r2x, d1x))
    ry = torch.where(obl_l, r1y, torch.where(obl_r | c2, r2y, d1y))
    # the two vertices after the oblique cases' reassignment (obstacle2 = obstacle1 or the reverse)
    o1x, o1y = torch.where(obl_r, bx, ax), torch.where(obl_r, by, ay)
    o1c = torch.where(obl_r, c2, c1)
    nbx, nby = torch.where(obl_r, d1x, d0x), torch.where(obl_r, d1y, d0y)  # o1's previous edge
    o2x, o2y = torch.where(obl_l, ax, bx), torch.where(obl_l, ay, by)
    o2c = torch.where(obl_l, c1, c2)
    o2dx, o2dy = torch.where(obl_l, d1x, d2x), torch.where(obl_l, d1y, d2y)
    legs_has = ~(obl_l & ~c1) & ~(obl_r & ~c2)

    # legs pointing into the neighbouring edge are replaced by it ("foreign")
    lf = o1c & (_det(lx, ly, -nbx, -nby) >= 0)
    lx, ly = torch.where(lf, -nbx, lx), torch.where(lf, -nby, ly)
    rf = o2c & (_det(rx, ry, o2dx, o2dy) <= 0)
    rx, ry = torch.where(rf, o2dx, rx), torch.where(rf, o2dy, ry)

    lcx, lcy = inv_t * o1x, inv_t * o1y
    rcx, rcy = inv_t * o2x, inv_t * o2y
    cvx, cvy = rcx - lcx, rcy - lcy
    wlx, wly = vx - lcx, vy - lcy
    wrx, wry = vx - rcx, vy - rcy
    cv2 = cvx * cvx + cvy * cvy
    t = torch.where(same, 0.5, (wlx * cvx + wly * cvy) / torch.where(same, 1.0, cv2))
    t_left = wlx * lx + wly * ly
    t_right = wrx * rx + wry * ry
    rt = r * inv_t

    circ_l = ((t < 0) & (t_left < 0)) | (same & (t_left < 0) & (t_right < 0))
    circ_r = ~circ_l & (t > 1) & (t_right < 0)
    wx, wy = torch.where(circ_r, wrx, wlx), torch.where(circ_r, wry, wly)
    cx, cy = torch.where(circ_r, rcx, lcx), torch.where(circ_r, rcy, lcy)
    iw = _inv_norm(wx, wy)
    ux, uy = wx * iw, wy * iw
    circ_p = (cx + rt * ux, cy + rt * uy)
    circ_d = (uy, -ux)

    inf = float("inf")
    qx, qy = vx - (lcx + t * cvx), vy - (lcy + t * cvy)
    ds_cut = torch.where((t < 0) | (t > 1) | same, inf, qx * qx + qy * qy)
    qx, qy = vx - (lcx + t_left * lx), vy - (lcy + t_left * ly)
    ds_left = torch.where(t_left < 0, inf, qx * qx + qy * qy)
    qx, qy = vx - (rcx + t_right * rx), vy - (rcy + t_right * ry)
    ds_right = torch.where(t_right < 0, inf, qx * qx + qy * qy)
    on_cut = (ds_cut <= ds_left) & (ds_cut <= ds_right)
    on_left = ~on_cut & (ds_left <= ds_right)
    on_right = ~on_cut & ~on_left
    # cut-off segment: -d1 from the left cut-off; left leg: l from the left cut-off; right leg: -r from the
    # right cut-off; the point is the cut-off centre plus r/tau along perpL(direction)
    sdx = torch.where(on_cut, -d1x, torch.where(on_left, lx, -rx))
    sdy = torch.where(on_cut, -d1y, torch.where(on_left, ly, -ry))
    bcx, bcy = torch.where(on_right, rcx, lcx), torch.where(on_right, rcy, lcy)
    seg_p = (bcx + rt * (-sdy), bcy + rt * sdx)
    seg_has = ~(on_left & lf) & ~(on_right & rf)

    circ = circ_l | circ_r
    px = torch.where(coll, zero, torch.where(circ, circ_p[0], seg_p[0]))
    py = torch.where(coll, zero, torch.where(circ, circ_p[1], seg_p[1]))
    dx = torch.where(coll, cdx, torch.where(circ, circ_d[0], sdx))
    dy = torch.where(coll, cdy, torch.where(circ, circ_d[1], sdy))
    has = torch.where(coll, c_has, legs_has & (circ | seg_has))
    return px, py, dx, dy, has


def _edge_data(obstacles: ObstacleSet) -> dict[str, Tensor]:
    """The per-edge fields of a flat ``ObstacleSet`` (batch ``m``), ``[E, 1, m]`` to broadcast against
    agents laid out ``[N, M]``; the subtree matrices stay ``[m, E, E]`` (for ``_tree_sum``)."""
    p1, p2 = _edge_view(obstacles.point1), _edge_view(obstacles.point2)  # [E, 2, 1, m]
    d0, d1, d2 = (_edge_view(t) for t in (obstacles.direction0, obstacles.direction1, obstacles.direction2))
    out = {"p1x": p1[:, 0], "p1y": p1[:, 1], "p2x": p2[:, 0], "p2y": p2[:, 1], "d0x": d0[:, 0],
           "d0y": d0[:, 1], "d1x": d1[:, 0], "d1y": d1[:, 1], "d2x": d2[:, 0], "d2y": d2[:, 1]}
    for key, name in (("c1", "convex1"), ("c2", "convex2"), ("present", "present"),
                      ("size_left", "size_left"), ("size_right", "size_right")):
        out[key] = _edge_view(getattr(obstacles, name))
    out["left"], out["right"] = obstacles.left, obstacles.right
    return out


# the per-edge inputs of _candidates, gathered into neighbour order
_SLOT_FIELDS = ("ax", "ay", "bx", "by", "ex", "ey", "s", "c1", "c2", "d0x", "d0y", "d1x", "d1y", "d2x", "d2y")


def obstacle_lines(px: Tensor, py: Tensor, vx: Tensor, vy: Tensor, rad: Tensor, vmax: Tensor,
                   tau_obst: Tensor, obstacles: ObstacleSet, moving: Tensor | None,
                   trim: bool) -> tuple[Tensor, Tensor]:
    """The obstacle ORCA lines of every agent, in RVO2's order, packed to the front.

    Agents laid out ``[N, M]`` (M scenes innermost): position ``px``/``py`` (m), velocity ``vx``/``vy``
    (m/s), radius ``rad`` (m), speed limit ``vmax`` (m/s), ``tau_obst`` (``timeHorizonObst``, s; 0-dim or
    ``[N, M]``), ``moving`` 0/1 or None (frozen agents get no lines); ``obstacles`` flat, of batch ``[M]``
    or ``[1]``. ``trim`` (host only) drops the edge slots that no agent uses. Returns ``(G [H, 4, N*M],
    valid [H, N*M])``: the lines as the solver stores them (point, direction; unused slots all 0) and their
    0/1 mask.
    """
    ob = _edge_data(obstacles)
    ob["px"], ob["py"] = px, py
    E, (N, M) = ob["p1x"].shape[0], px.shape
    f = {"ax": ob["p1x"] - px, "ay": ob["p1y"] - py,  # relativePosition1 [E, N, M]
         "bx": ob["p2x"] - px, "by": ob["p2y"] - py,  # relativePosition2
         "ex": ob["p2x"] - ob["p1x"], "ey": ob["p2y"] - ob["p1y"]}  # obstacleVector [E, 1, m]
    el2 = f["ex"] * f["ex"] + f["ey"] * f["ey"]
    rng = tau_obst * vmax + rad
    keep = ob["present"].expand(E, N, M) if moving is None else ob["present"] * moving
    f["s"], order, count = _neighbours(f["ax"], f["ay"], f["bx"], f["by"], f["ex"], f["ey"], el2, ob,
                                       rng * rng, keep)
    S = int(count.max()) if trim else E  # slots any agent uses
    order = order[:S]
    for key in _SLOT_FIELDS:
        f[key] = torch.gather((ob[key] if key in ob else f[key]).expand(E, N, M), 0, order)
    inv_t = tau_obst.reciprocal()
    lx, ly, ldx, ldy, has = _candidates(**f, vx=vx, vy=vy, r=rad, inv_t=inv_t)
    has = has & (torch.arange(S, device=px.device).view(S, 1, 1) < count)  # the slot holds a neighbour
    G, valid = _cover(lx, ly, ldx, ldy, has, f["ax"], f["ay"], f["bx"], f["by"], rad, inv_t, trim)
    return G.view(G.shape[0], 4, N * M), valid.view(G.shape[0], N * M)


def _cover(lx, ly, ldx, ldy, has, ax, ay, bx, by, rad, inv_t, trim: bool):
    """RVO2's "already covered" skip over the edge slots (sequential: it depends on the lines kept so far),
    then the kept lines packed to the front. All ``[S, N, M]`` in neighbour order; returns ``(G [H, 4, N,
    M], valid [H, N, M])``."""
    E = lx.shape[0]
    rt = inv_t * rad
    kept = torch.zeros(lx.shape, dtype=torch.bool, device=lx.device)
    for k in range(E):
        if k == 0:
            kept[0] = has[0]
            continue
        px, py, dx, dy = lx[:k], ly[:k], ldx[:k], ldy[:k]
        c1 = (_det(inv_t * ax[k] - px, inv_t * ay[k] - py, dx, dy) - rt) >= -_EPS_T
        c2 = (_det(inv_t * bx[k] - px, inv_t * by[k] - py, dx, dy) - rt) >= -_EPS_T
        covered = (c1 & c2 & kept[:k]).any(0)
        kept[k] = has[k] & ~covered
    # pack: the n-th kept line of a row goes to slot n (RVO2's orcaLines_ has no gaps)
    dest = torch.where(kept, kept.long().cumsum(0) - 1, E)
    shape = lx.shape[1:]
    G = torch.zeros(E + 1, 4, *shape, dtype=torch.float32, device=lx.device)
    src = torch.stack((lx, ly, ldx, ldy), 1)  # the lines not kept go to the dropped slot E
    G.scatter_(0, dest.unsqueeze(1).expand(E, 4, *shape), src)
    valid = torch.zeros(E + 1, *shape, dtype=torch.float32, device=lx.device).scatter_(0, dest, kept.float())
    H = E
    if trim:
        H = int(kept.sum(0).max()) if kept.numel() else 0
    return G[:H], valid[:H]
