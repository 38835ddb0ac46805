"""Batched ORCA: RVO2's agent-agent algorithm for every agent of every environment at once.

The computation follows ``docs/orca.md`` (RVO2 2.0 as bundled in Python-RVO2) step by step, in float32 and
in RVO2's order of operations, and reproduces the reference trajectories bit for bit where distances do not
tie exactly:

* neighbours: the ``max_neighbors`` nearest other present agents with ``dx*dx + dy*dy < neighbor_dist²``
  (raw float32 coordinates), in ascending distance; exact distance ties go to the lower agent index (RVO2
  breaks them in kd-tree visit order, which shows only in symmetric set-ups, orca.md §10.3);
* one ORCA half-plane per neighbour (orca.md §3), linearProgram2 with linearProgram1 (§5) and, where LP2
  fails, linearProgram3 (§6); every agent reads its neighbours' *old* velocities (a Jacobi update);
* optionally, polygon obstacles (``orca_obstacles.py``: RVO2's processed obstacles and obstacle lines,
  orca.md §8), whose lines come first and stay hard in LP3; without them nothing here changes.

Implementation notes (why the code looks the way it does):

* Structure of arrays with the environment index innermost (``[N, M]``, flattened to ``A = N*M`` rows);
  Python loops run only over the constraint index (at most ``K = min(max_neighbors, N - 1)``).
* Masks are float32 0/1 tensors and a branch is selected as ``a*m + b*(1-m)`` on finite values, which is
  exact. In eager CPU PyTorch ``torch.where`` and bool-valued comparisons cost several times more than float
  arithmetic, so comparisons write into float32 ``out=`` buffers. ``addcmul`` is only ever used with a 0/1
  factor, where a fused multiply-add cannot change the result; every other product is rounded on its own.
* ``torch.sqrt`` is not correctly rounded for float32 on the CPU (about 0.7% of inputs are one ulp off);
  RVO2's ``std::sqrt`` is, so square roots are taken in float64 and rounded (exact, 53 >= 2*24 + 2), or,
  eager on the CPU, by NumPy's float32 square root (correctly rounded, and cheaper than the round trip).
* On the CPU, LP3 runs only on the rows where LP2 failed, and large batches are solved in cache-sized
  blocks. Eager there, the linear programs run on NumPy views of the lines (``orca_host_lp.py``, the same
  float32 arithmetic: a NumPy call costs less than half of an ATen call on their small arrays), solving
  LP1 only for the rows that violate the current line (gathered). On other devices the same steps run
  masked over the whole batch (the torch functions here), so the hot path never syncs with the host.
* ``compile=True`` runs the same arithmetic through ``torch.compile`` in two fixed-shape pieces: everything
  up to the end of LP2 (masked, one graph per block shape), and LP3's three stages on the gathered rows
  (masked, dynamic in the number of rows). Only the row gathers between them stay eager. Inductor fuses the
  ~1500 small ops of a step into a few loops, so the step stops being bound by memory traffic and dispatch.
* Coincident agents with equal velocities make RVO2 divide by ``|w| = 0`` (NaN). Here ``w/|w|`` is replaced by
  ``(+1, 0)`` for the agent with the lower index and ``(-1, 0)`` for the other, so the pair is pushed apart
  along x, reciprocally, and the result stays finite. Every other case is RVO2's arithmetic.
"""

from __future__ import annotations

import functools
from dataclasses import fields

import numpy as np
import torch
from torch import Tensor

from ebcadrl.sim import orca_host_lp as host_lp
from ebcadrl.sim.orca_c import c_kernel_unavailable, orca_step_c
from ebcadrl.sim.orca_obstacles import ObstacleSet, obstacle_lines, polygon_obstacles

__all__ = ["ORCA_KERNELS", "ObstacleSet", "orca_kernel", "orca_velocities", "polygon_obstacles",
           "preferred_velocity"]

_EPS = 1e-5  # RVO_EPSILON; compared against float32 tensors, so it is the float32 value 1e-5f
_BIG = float(torch.finfo(torch.float32).max)  # marks neighbours already taken in the selection
_HUGE = 1e30  # "no bound" in LP1's masked min/max (finite on purpose, far beyond any t, 2 * _HUGE finite)
_RESPONSIBILITIES = ("full", "half")
ORCA_KERNELS = ("auto", "c", "torch")  # orca_velocities(kernel=...)
# Devices on which rows are gathered (data-dependent shapes: a host sync, free on the CPU) and the batch is
# split into cache-sized blocks; elsewhere everything runs masked on the full batch, without syncs.
_HOST_DEVICES = ("cpu",)
_BLOCK_AGENTS = 8192  # agents per block on the CPU (larger batches are solved block by block)
_LAZY_MIN = 50_000  # rows * lines² from which LP1 is solved lazily on gathered rows (eager CPU), not up front
_PAIRS_MIN = 1024  # LP3 rows * lines from which only the (line, row) pairs it may use are solved (compiled)
_AUTO_C = True  # kernel="auto" takes the C step where it applies (the tests turn it off to reach the others)


# --------------------------------------------------------------------------------------------------------
# small float-mask helpers (exact for finite inputs)


_CONSTANTS: dict[float, Tensor] = {}


def _const(value: float, like: Tensor):
    """``value`` as a cached 0-dim float32 CPU tensor for eager CPU ops on ``like`` (the same float32
    arithmetic: a Python number is rounded to the tensor's float32 too), else the number itself. Eager
    PyTorch wraps every Python-number operand into a fresh 0-dim tensor, which costs about as much as
    the op itself on the small tensors of the LP loops."""
    if like.device.type != "cpu" or torch.compiler.is_compiling():
        return value
    t = _CONSTANTS.get(value)
    if t is None:
        t = _CONSTANTS[value] = torch.tensor(value, dtype=torch.float32)
    return t


def _cmp(op, a: Tensor, b, shape=None) -> Tensor:
    out = torch.empty(a.shape if shape is None else shape, dtype=torch.float32, device=a.device)
    return op(a, _const(b, a) if isinstance(b, float) else b, out=out)


def _gt(a, b, shape=None):
    return _cmp(torch.gt, a, b, shape)


def _ge(a, b, shape=None):
    return _cmp(torch.ge, a, b, shape)


def _lt(a, b, shape=None):
    return _cmp(torch.lt, a, b, shape)


def _le(a, b, shape=None):
    return _cmp(torch.le, a, b, shape)


def _eq(a, b, shape=None):
    return _cmp(torch.eq, a, b, shape)


def _pick(m: Tensor, a: Tensor, b: Tensor, not_m: Tensor | None = None) -> Tensor:
    """``a`` where ``m == 1`` else ``b`` (m is a 0/1 float mask; a, b finite)."""
    if not_m is None:
        not_m = _const(1.0, m) - m
    return torch.addcmul(b * not_m, a, m)


def _sqrt(x: Tensor) -> Tensor:
    """Correctly rounded float32 square root.

    ``torch.sqrt`` on float32 CPU tensors is not correctly rounded (about 0.7% of inputs are off by one ulp),
    and RVO2's ``std::sqrt`` is; the float64 square root rounded to float32 is exact (53 >= 2*24 + 2).
    Eager on the CPU, NumPy's float32 square root (the IEEE instruction, correctly rounded) gives the same
    bits without the float64 round trip, whose square root costs several times more.
    """
    if x.device.type == "cpu" and not torch.compiler.is_compiling():
        return torch.from_numpy(np.asarray(np.sqrt(x.numpy())))  # (a 0-dim input gives a NumPy scalar)
    return x.double().sqrt_().float()


def _det(ax, ay, bx, by):
    return ax * by - ay * bx


# --------------------------------------------------------------------------------------------------------
# linear programs
#
# A set of lines for R independent rows is a pair of float32 tensors: the geometry G [n, 4, R] (point px, py
# and unit direction dx, dy of each line) and X [n, 4, R], the LP1 quantities that depend on one line alone
# (t_left, t_right of the line's chord of the speed disc, 1 if it has one, and LP1's target). An unused
# (padding) line has direction (0, 0): it is then never violated (det = 0) and LP1 ignores it as an earlier
# line (parallel, numerator 0), exactly as if it were not there.

_PX, _PY, _DX, _DY = 0, 1, 2, 3
_TL, _TR, _OK, _TP = 0, 1, 2, 3  # _TP: d·(opt - p) (projection) or 1 if opt·d > 0 (direction_opt)


def _lp1_extras(G: Tensor, r2: Tensor, ox: Tensor, oy: Tensor, direction_opt: bool) -> Tensor:
    """The per-line LP1 quantities X ``[n, 4, R]`` of lines ``G`` (speed disc radius² ``r2``, target opt)."""
    px, py, dx, dy = G[:, _PX], G[:, _PY], G[:, _DX], G[:, _DY]
    b = px * dx + py * dy
    disc = (b * b + r2) - (px * px + py * py)
    ok = _ge(disc, 0.0)
    sq = _sqrt(disc.clamp_min_(0.0))
    t_left = (b + sq).neg_()  # -b - sqrt(disc), same rounding
    t_right = sq - b
    target = _gt(ox * dx + oy * dy, 0.0) if direction_opt else dx * (ox - px) + dy * (oy - py)
    return torch.stack((t_left, t_right, ok, target), 1)


def _bounds(gi: Tensor, xi: Tensor, gj: Tensor, keep: Tensor | None = None):
    """LP1's loop over earlier lines: line(s) ``gi``/``xi`` ``[..., 4, R]`` against ``gj`` ``[i, ..., 4, R]``.

    Returns ``(t_left, t_right, ok)``. A parallel earlier line with a negative numerator fails LP1; it is
    folded in as ``t_right = -HUGE`` so that the single test ``t_left <= t_right`` covers every failure.
    ``keep`` (0/1, broadcast against ``[i, ..., R]``) drops pairs.
    """
    dx, dy = gi[..., _DX, :], gi[..., _DY, :]
    den = dx * gj[..., _DY, :] - dy * gj[..., _DX, :]  # det(d_i, d_j)
    e = gi[..., _PX : _PY + 1, :] - gj[..., _PX : _PY + 1, :]  # p_i - p_j
    num = gj[..., _DX, :] * e[..., 1, :] - gj[..., _DY, :] * e[..., 0, :]  # det(d_j, p_i - p_j)
    not_right = _le(den, _EPS)  # a right bound where den > eps, a left bound where den < -eps
    not_left = _ge(den, -_EPS)
    par = not_right * not_left
    t = num / (den + par)  # a true division; the denominator is only shifted where the line is parallel
    par_fail = _lt(num, 0.0).mul_(par)
    if keep is not None:
        par_fail.mul_(keep)
        drop = _const(1.0, keep) - keep
        not_right = torch.maximum(not_right, drop)
        not_left = torch.maximum(not_left, drop)
    tr = torch.add(t, not_right, alpha=_HUGE).sub_(par_fail, alpha=2 * _HUGE).amin(0)
    tl = torch.sub(t, not_left, alpha=_HUGE).amax(0)
    t_left = torch.maximum(xi[..., _TL, :], tl)
    t_right = torch.minimum(xi[..., _TR, :], tr)
    return t_left, t_right, xi[..., _OK, :] * _le(t_left, t_right)


def _candidate(gi: Tensor, xi: Tensor, t_left: Tensor, t_right: Tensor, direction_opt: bool) -> Tensor:
    """LP1's result ``p + t d`` ``[..., 2, R]`` on line(s) ``gi`` for the interval ``[t_left, t_right]``."""
    if direction_opt:
        t = _pick(xi[..., _TP, :], t_right, t_left)
    else:
        # the projection compared with t_left first, then t_right: a clamp whenever the interval is
        # non-empty, which is the only case in which the candidate is used
        t = torch.minimum(torch.maximum(xi[..., _TP, :], t_left), t_right)
    return gi[..., _PX : _PY + 1, :] + t.unsqueeze(-2) * gi[..., _DX : _DY + 1, :]


def _lp2(G: Tensor, X: Tensor, res: Tensor, direction_opt: bool, need_fail: bool):
    """linearProgram2 over the lines ``(G, X)`` ``[n, 4, R]`` starting from ``res`` ``[2, R]``, masked: LP1
    of every line is solved for every row up front and the sequential pass only picks the results.

    Returns ``(res, ok, fail)``: RVO2's result (a failing LP1 keeps the previous result and stops the row),
    ``ok`` = 1 where no LP1 failed, and the index of the failing line (``n`` if none; float) if ``need_fail``.
    """
    n, _, R = G.shape
    active = torch.ones(R, dtype=torch.float32, device=G.device)
    hist = torch.empty(n, R, dtype=torch.float32, device=G.device) if need_fail else None
    if n:
        lines = torch.arange(n, device=G.device)
        keep = _lt(lines.view(n, 1), lines.view(1, n), (n, n)).view(n, n, 1)  # [j, i]: j < i
        t_left, t_right, ok_all = _bounds(G, X, G.unsqueeze(1), keep)
        cand_all = _candidate(G, X, t_left, t_right, direction_opt)
    res = res.clone()
    for i in range(n):
        gi = G[i]
        e = gi[_PX : _PY + 1] - res
        viol = _gt(gi[_DX] * e[1] - gi[_DY] * e[0], 0.0).mul_(active)  # det(d, p - res) > 0
        upd = viol * ok_all[i]
        res = _pick(upd, cand_all[i], res)
        active = active - viol + upd
        if need_fail:
            hist[i] = active
    fail = hist.sum(0) if need_fail else None
    return res, active, fail


def _projected(gi: Tensor, gq: Tensor, keep: Tensor) -> Tensor:
    """LP3's lines: line i (``gi`` ``[4, *B]``) bisected with each earlier line q (``gq`` ``[Q, 4, *B']``,
    broadcast), orca.md §6. Returns their geometry ``[Q, 4, *B]``; pairs with ``keep`` = 0 and parallel pairs
    of the same direction get direction 0 (no line)."""
    pxi, pyi, dxi, dyi = gi[_PX], gi[_PY], gi[_DX], gi[_DY]
    pxq, pyq, dxq, dyq = gq[:, _PX], gq[:, _PY], gq[:, _DX], gq[:, _DY]
    det_iq = dxi * dyq - dyi * dxq  # det(d_i, d_q)
    par = _le(det_iq.abs(), _EPS)
    not_par = _const(1.0, par) - par
    same = _gt(dxi * dxq + dyi * dyq, 0.0)
    keep = (_const(1.0, par) - par * same).mul_(keep)
    t = (dxq * (pyi - pyq) - dyq * (pxi - pxq)) / torch.addcmul(par, det_iq, not_par)
    px = torch.addcmul((pxi + t * dxi).mul_(not_par), (pxi + pxq) * 0.5, par)
    py = torch.addcmul((pyi + t * dyi).mul_(not_par), (pyi + pyq) * 0.5, par)
    ex = dxq - dxi
    ey = dyq - dyi
    n2 = ex * ex + ey * ey
    inv = _sqrt(n2 + _eq(n2, 0.0)).reciprocal_()  # |d_q - d_i| = 0 only for same-direction pairs (dropped)
    return torch.stack((px, py, (ex * inv).mul_(keep), (ey * inv).mul_(keep)), 1)


def _line_lp(gi: Tensor, gq: Tensor, keep: Tensor, radius: Tensor, hard: Tensor | None = None):
    """LP3's solve on line(s) ``gi`` ``[4, R]``: LP2 over the hard (obstacle) lines ``hard`` ``[H, 4, R]``
    as they are, then its bisectors with the earlier agent lines ``gq`` ``[Q, 4, R]`` (pairs with ``keep``
    ``[Q, R]`` = 0 left out), maximising along ``perpL(d_i)`` within the speed disc of ``radius`` ``[R]``.
    Returns ``(result [2, R], ok [R])``."""
    P = _projected(gi, gq, keep)
    if hard is not None:
        P = torch.cat((hard, P))
    ox, oy = -gi[_DY], gi[_DX]
    X = _lp1_extras(P, radius * radius, ox, oy, True)
    res, ok, _ = _lp2(P, X, torch.stack((ox * radius, oy * radius)), True, False)
    return res, ok


def _lp3_first(G: Tensor, valid: Tensor, res: Tensor, begin: Tensor, radius: Tensor, Q: int, H: int = 0):
    """LP3's first pass (see ``_lp3``): the failing line ``begin`` of every row, projected against the agent
    lines ``H <= q < min(begin, H + Q)`` (the first ``H`` lines are hard). Returns ``(res [2, S], distance
    [S], later [K, S], more [S])``: the result after that line, its distance, the 0/1 mask of the later used
    lines, and whether a later one is violated by more than the distance."""
    K, _, S = G.shape
    lines = torch.arange(K, device=G.device, dtype=torch.float32)
    failed = _lt(begin, float(K))  # without gathering rows, LP2's successes come along (begin = K)
    b_idx = begin.clamp_max(K - 1).to(torch.long)
    gb = torch.gather(G, 0, b_idx.view(1, 1, S).expand(1, 4, S))[0]
    keep = _lt(lines[H : H + Q].view(Q, 1), begin, (Q, S)).mul_(valid[H : H + Q])
    inner, ok = _line_lp(gb, G[H : H + Q], keep, radius, G[:H] if H else None)
    res = _pick(ok.mul_(failed), inner, res)  # a failed inner LP2 keeps the saved result
    e = gb[_PX : _PY + 1] - res
    distance = gb[_DX] * e[1] - gb[_DY] * e[0]
    later = _gt(lines.view(K, 1), begin, (K, S)).mul_(valid)
    e = G[:, _PX : _PY + 1] - res
    more = _gt(G[:, _DX] * e[:, 1] - G[:, _DY] * e[:, 0], distance).mul_(later).amax(0)
    return res, distance, later, more


def _lp3_later(G: Tensor, later: Tensor, res: Tensor, distance: Tensor, inner: Tensor, ok: Tensor) -> Tensor:
    """LP3's sequential pass over the later lines of T rows (see ``_lp3``): lines ``G`` ``[K, 4, T]``, mask
    ``later`` ``[K, T]``, running ``res`` ``[2, T]`` and ``distance`` ``[T]``, the solves on every line
    ``inner`` ``[2, K, T]`` / ``ok`` ``[K, T]``. Returns the final result ``[2, T]``."""
    for i in range(1, G.shape[0]):
        gl = G[i]
        e = gl[_PX : _PY + 1] - res
        cond = _gt(gl[_DX] * e[1] - gl[_DY] * e[0], distance).mul_(later[i])
        upd = cond * ok[i]
        res = _pick(upd, inner[:, i], res)
        e = gl[_PX : _PY + 1] - res
        distance = _pick(cond, gl[_DX] * e[1] - gl[_DY] * e[0], distance)
    return res


@functools.cache
def _compiled_lp3():
    """``(_lp3_first, _line_lp, _lp3_later)`` through ``torch.compile``, masked and dynamic in the number of
    rows (the number of lines is an unrolled loop count: callers always project against ``K - 1``)."""
    return tuple(torch.compile(f, dynamic=True) for f in (_lp3_first, _line_lp, _lp3_later))


def _lp3(G: Tensor, valid: Tensor, res: Tensor, begin: Tensor, radius: Tensor, gather: bool,
         compiled: bool = False, H: int = 0) -> Tensor:
    """linearProgram3 for S rows: lines ``G`` ``[K, 4, S]`` (``valid`` ``[K, S]``) of which the first ``H``
    are obstacle lines (hard: never projected, always in the inner LP2), LP2's partial result ``res``
    ``[2, S]``, its failing line ``begin`` ``[S]`` (float) and the speed limit ``radius`` ``[S]``.
    ``gather`` gathers rows (CPU); ``compiled`` runs the three stages of ``_compiled_lp3``. (Eager on the
    CPU, ``orca_host_lp.lp3`` runs instead.)

    LP3 always visits the failing line first (LP2's partial result violates it); that inner LP2 is solved for
    all rows at once. A later line is visited only while it is violated by more than the current distance,
    which few rows ever see: for those rows, the inner LP2s of all later lines are solved at once (they do
    not depend on LP3's running result, only whether they are used does), and a sequential pass over the
    lines picks them.
    """
    K, _, S = G.shape
    dev = G.device
    lines = torch.arange(K, device=dev, dtype=torch.float32)
    first, line_lp, later_pass = _compiled_lp3() if compiled else (_lp3_first, _line_lp, _lp3_later)
    Qa = max(K - 1 - H, 0)  # agent lines that can be projected (line b against H <= q < b; never the last)
    res, distance, later, more = first(G, valid, res, begin, radius, Qa, H)
    # pass 2: the rows with a later line violated by more than `distance`
    if gather:
        idx = more.nonzero().squeeze(1)
        T = idx.numel()
        if T == 0:
            return res
        G2, valid2, later2 = G.index_select(2, idx), valid.index_select(1, idx), later.index_select(1, idx)
        res2, dist2 = res.index_select(1, idx), distance.index_select(0, idx)
        rad2 = radius.index_select(0, idx)
    else:
        T = S
        G2, valid2, later2, res2, dist2, rad2 = G, valid, later * more, res, distance, radius
    gi = G2.transpose(0, 1)  # [4, K, T]: line i of every row
    if gather and K * T >= _PAIRS_MIN:
        # only the (line, row) pairs with a later line can ever be picked: solve those, gathered (the others
        # keep ok = 0 and a finite result that the pass below multiplies by 0)
        pairs = later2.view(K * T).nonzero().squeeze(1)  # i * T + t
        pi = pairs.div(T, rounding_mode="floor")
        pt = pairs - pi * T
        gip = gi.reshape(4, K * T).index_select(1, pairs)
        pif = pi.to(torch.float32)
        keep2 = _lt(lines[H : H + Qa].view(Qa, 1), pif, (Qa, pairs.numel()))  # line i against H <= q < i
        keep2.mul_(valid2[H : H + Qa].index_select(1, pt))
        hard = G2[:H].index_select(2, pt) if H else None
        inner_p, ok_p = line_lp(gip, G2[H : H + Qa].index_select(2, pt), keep2, rad2.index_select(0, pt),
                                hard)
        inner = torch.zeros(2, K * T, dtype=torch.float32, device=dev).index_copy_(1, pairs, inner_p)
        ok = torch.zeros(K * T, dtype=torch.float32, device=dev).index_copy_(0, pairs, ok_p)
    else:
        q = lines[H : H + Qa].view(Qa, 1, 1)
        keep2 = _lt(q, lines.view(1, K, 1), (Qa, K, 1)) * valid2[H : H + Qa].unsqueeze(1)
        keep2 = keep2 * later2.unsqueeze(0)
        gq = G2[H : H + Qa].unsqueeze(2).expand(Qa, 4, K, T).reshape(Qa, 4, K * T)
        hard = G2[:H].unsqueeze(2).expand(H, 4, K, T).reshape(H, 4, K * T) if H else None
        inner, ok = line_lp(gi.reshape(4, K * T), gq, keep2.view(Qa, K * T), rad2.repeat(K), hard)
    res2 = later_pass(G2, later2, res2, dist2, inner.view(2, K, T), ok.view(K, T))
    if gather:
        return res.index_copy_(1, idx, res2)
    return res2


# --------------------------------------------------------------------------------------------------------
# public API


@functools.lru_cache(maxsize=16)
def _constants(N: int, M: int, device: torch.device):
    """Index tensors for the [N, M] layout: self-exclusion mask, local indices j [N, 1], environment and
    agent ids of the flattened rows."""
    diag = torch.zeros(N, N, 1, dtype=torch.float32, device=device)
    ar = torch.arange(N, device=device)
    diag[ar, ar, 0] = float("inf")
    j_idx = torch.arange(N, dtype=torch.float32, device=device).view(N, 1)  # local agent index j
    a = torch.arange(N * M, device=device)
    env = a % M  # environment of each agent in the flattened [N*M] layout
    agent = (a // M).to(torch.float32)  # local agent index
    return diag, j_idx, env, agent


def _obstacle_tensors(obstacles: ObstacleSet) -> tuple[Tensor, ...]:
    """The tensors of an ``ObstacleSet`` in field order (``dataclasses.astuple`` would copy them)."""
    return tuple(getattr(obstacles, f.name) for f in fields(obstacles))


def _to_nm(t: Tensor, M: int, N: int) -> Tensor:
    """``[..., N]`` -> contiguous ``[N, M]`` (environment innermost)."""
    return t.reshape(M, N).t().contiguous()


def _param(name: str, value, batch_shape, N: int, M: int, device) -> Tensor:
    """A per-agent parameter (Python number or float32 ``[..., N]`` tensor) -> 0-dim or ``[M, N]`` float32."""
    if isinstance(value, Tensor):
        if value.dtype != torch.float32:
            raise ValueError(f"{name} must be float32, got {value.dtype}")
        if value.device != device:
            raise ValueError(f"{name} is on {value.device}, expected {device}")
        try:
            value = torch.broadcast_to(value, (*batch_shape, N))
        except RuntimeError as err:
            raise ValueError(f"{name} of shape {tuple(value.shape)} does not match [..., N] = "
                             f"{(*batch_shape, N)}") from err
        return value.reshape(M, N)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{name} must be a float or a float32 tensor, got {type(value).__name__}")
    if not value > 0:
        raise ValueError(f"{name} must be positive, got {value}")
    return torch.full((), float(value), dtype=torch.float32, device=device)


def _agent_nm(t: Tensor, M: int, N: int) -> Tensor:
    """0-dim parameters stay 0-dim; ``[M, N]`` ones become ``[N*M]`` in the block layout."""
    return t if t.dim() == 0 else _to_nm(t, M, N).view(N * M)


def orca_velocities(
    position: Tensor,
    velocity: Tensor,
    pref_velocity: Tensor,
    radius: Tensor,
    max_speed: Tensor,
    *,
    time_step,
    neighbor_dist,
    max_neighbors: int,
    time_horizon,
    static: Tensor | None = None,
    present: Tensor | None = None,
    static_responsibility: str = "full",
    obstacles: ObstacleSet | None = None,
    time_horizon_obst=None,
    compile: bool = False,
    kernel: str = "auto",
) -> Tensor:
    """One ORCA step (RVO2's ``computeNewVelocity`` for every agent): the new velocities, m/s.

    position, velocity, pref_velocity: float32 ``[..., N, 2]`` (m, m/s, m/s); radius (m) and max_speed
    (m/s): float32 ``[..., N]``; any number of leading batch dims, CPU or CUDA. ``time_step`` (s),
    ``neighbor_dist`` (m) and ``time_horizon`` (s): Python floats or float32 ``[..., N]`` per-agent tensors;
    ``max_neighbors``: int (the number of constraint lines is ``K = min(max_neighbors, N - 1)``).
    ``static`` ``[..., N]`` bool: static discs; they never move (new velocity 0, their velocity is taken as
    0) and a moving neighbour gives them the full ORCA correction (``p = v + u``) with
    ``static_responsibility="full"`` or RVO2's zero-speed-agent half (``v + u/2``) with ``"half"``.
    ``present`` ``[..., N]`` bool: absent agents are nobody's neighbour and get velocity 0.
    ``obstacles``: polygon obstacles (``polygon_obstacles``; batch shape ``[...]``, or ``[]`` for one set
    shared by every scene), avoided as RVO2 does (obstacle lines first, hard in LP3), with
    ``time_horizon_obst`` (s; float or ``[..., N]``, required with obstacles). Without obstacles the
    result is bit for bit the same as before they existed.
    ``compile``: run the step through ``torch.compile`` (see the module notes): the same bits, more
    agent-steps/s, and more again with two threads (Inductor's loops use OpenMP), after a compilation
    per process the first time (Inductor's disk cache makes later processes start faster) and per new
    block shape (docs/performance.md).
    ``kernel``: ``"c"`` runs the step as one scalar C loop (``orca_c``: CPU, no obstacles; the same
    bits, faster than eager and compiled torch); ``"torch"`` the torch/NumPy step (eager, or compiled
    with ``compile``); ``"auto"`` the C loop wherever it applies, else torch (``orca_kernel``), so
    ``compile`` matters for obstacles and accelerators.

    Returns the new velocity, float32 ``[..., N, 2]``. Integrate with ``p + v * time_step``.
    """
    if static_responsibility not in _RESPONSIBILITIES:
        raise ValueError(f"static_responsibility must be one of {_RESPONSIBILITIES}, "
                         f"got {static_responsibility!r}")
    if not isinstance(position, Tensor) or position.dim() < 2 or position.shape[-1] != 2:
        got = tuple(position.shape) if isinstance(position, Tensor) else type(position).__name__
        raise ValueError(f"position must be a [..., N, 2] tensor, got {got}")
    shape2 = position.shape
    batch_shape, N = shape2[:-2], shape2[-2]
    device = position.device
    for name, t, want in (("position", position, shape2), ("velocity", velocity, shape2),
                          ("pref_velocity", pref_velocity, shape2), ("radius", radius, shape2[:-1]),
                          ("max_speed", max_speed, shape2[:-1])):
        if not isinstance(t, Tensor):
            raise ValueError(f"{name} must be a tensor")
        if t.dtype != torch.float32:
            raise ValueError(f"{name} must be float32, got {t.dtype}")
        if t.shape != want:
            raise ValueError(f"{name} must have shape {tuple(want)}, got {tuple(t.shape)}")
        if t.device != device:
            raise ValueError(f"{name} is on {t.device}, expected {device}")
    for name, t in (("static", static), ("present", present)):
        if t is not None and (not isinstance(t, Tensor) or t.dtype != torch.bool or t.shape != shape2[:-1]
                              or t.device != device):
            raise ValueError(f"{name} must be a bool tensor of shape {tuple(shape2[:-1])} on {device}")
    if isinstance(max_neighbors, bool) or not isinstance(max_neighbors, int) or max_neighbors < 0:
        raise ValueError(f"max_neighbors must be a non-negative int, got {max_neighbors!r}")
    if not isinstance(compile, bool):
        raise ValueError(f"compile must be a bool, got {compile!r}")
    if kernel not in ORCA_KERNELS:
        raise ValueError(f"kernel must be one of {ORCA_KERNELS}, got {kernel!r}")
    if obstacles is not None:
        if not isinstance(obstacles, ObstacleSet):
            raise ValueError("obstacles must be an ObstacleSet (from polygon_obstacles), got "
                             f"{type(obstacles).__name__}")
        if obstacles.device != device:
            raise ValueError(f"obstacles are on {obstacles.device}, expected {device}")
        if tuple(obstacles.batch_shape) not in ((), tuple(batch_shape)):
            raise ValueError(f"obstacles have batch shape {tuple(obstacles.batch_shape)}, expected "
                             f"{tuple(batch_shape)} or () (shared)")
        if time_horizon_obst is None:
            raise ValueError("time_horizon_obst is required with obstacles")

    M = 1
    for s in batch_shape:
        M *= s
    if N * M == 0:
        return torch.zeros_like(position)
    K = min(max_neighbors, N - 1)
    dt = _param("time_step", time_step, batch_shape, N, M, device)
    tau = _param("time_horizon", time_horizon, batch_shape, N, M, device)
    nd = _param("neighbor_dist", neighbor_dist, batch_shape, N, M, device)
    full = static_responsibility == "full"
    if orca_kernel(kernel, device, obstacles) == "c":
        flat = [t.reshape(M, N, 2) for t in (position, velocity, pref_velocity)]
        flat += [None if t is None else t.reshape(M, N) for t in (radius, max_speed, static, present)]
        return orca_step_c(*flat[:5], dt, tau, nd, *flat[5:], K, full).reshape(shape2)
    obst = tau_obst = None
    if obstacles is not None:
        obst = obstacles.flat(M)
        tau_obst = _param("time_horizon_obst", time_horizon_obst, batch_shape, N, M, device)
    args = [position.reshape(M, N, 2), velocity.reshape(M, N, 2), pref_velocity.reshape(M, N, 2),
            radius.reshape(M, N), max_speed.reshape(M, N), dt, tau, nd,
            None if static is None else static.reshape(M, N),
            None if present is None else present.reshape(M, N)]
    # Environments are independent; on the CPU they are solved in blocks that stay cache-resident.
    # environments per block: a power of two (a compiled block is fastest with few, round shapes)
    step = 1 << (max(1, _BLOCK_AGENTS // N).bit_length() - 1) if device.type in _HOST_DEVICES else M
    if step >= M:
        return _orca_block(*args, obst, tau_obst, K, full, compile).reshape(shape2)
    out = []
    for m in range(0, M, step):
        rows = torch.arange(m, m + step, device=device).clamp_max_(M - 1)
        if m + step <= M:
            rows = slice(m, m + step)
        elif not compile:
            rows = slice(m, M)
        # (a compiled block keeps one shape: the last block repeats the last environment up to full size)
        block = (a if a is None or a.dim() == 0 else a[rows] for a in args)
        obst_rows = None if obst is None else obst.rows(rows)
        tau_rows = tau_obst if tau_obst is None or tau_obst.dim() == 0 else tau_obst[rows]
        out.append(_orca_block(*block, obst_rows, tau_rows, K, full, compile))
    return torch.cat(out)[:M].reshape(shape2)


def orca_kernel(kernel: str, device, obstacles: ObstacleSet | None = None) -> str:
    """The step ``orca_velocities`` runs for these settings: ``"c"`` (``orca_c``) or ``"torch"``.
    ``kernel="auto"`` takes the C step on the CPU without obstacles where it can be built; ``"c"`` where
    it cannot run raises ``ValueError`` saying why."""
    device = torch.device(device)
    why = None
    if device.type not in _HOST_DEVICES:
        why = f"it runs on the CPU, the tensors are on {device}"
    elif obstacles is not None:
        why = "it has no polygon obstacles (kernel='torch' avoids them)"
    elif kernel != "torch":
        why = c_kernel_unavailable()
    if kernel == "c":
        if why is not None:
            raise ValueError(f"kernel='c' cannot run this step: {why}")
        return "c"
    return "c" if kernel == "auto" and why is None and _AUTO_C else "torch"


def _nearest(D: Tensor, K: int, j_idx: Tensor, fused: bool) -> tuple[Tensor, Tensor]:
    """The ``K`` smallest entries of every column of ``D`` ``[N, A]`` (squared distances, +inf for self and
    absent agents), ascending, exact ties to the lower index. Returns their values and indices ``j``, both
    float32 ``[K, A]``; slots beyond the finite entries come out ``>= FLT_MAX`` (never valid).

    Eager (``fused=False``, overwrites ``D``): each pick is lifted by FLT_MAX in place (six ops per pass).
    Compiled (``fused=True``): the k-th pick is the first (distance, index) pair after the (k-1)-th in
    lexicographic order, so every pass reads the original ``D``; Inductor would otherwise re-derive the
    running copy inside every pass (K² work). Both give the same bits.
    """
    N, A = D.shape
    if fused:
        dist, slot = [], []
        d_prev = torch.full((A,), -1.0, dtype=torch.float32, device=D.device)
        s_prev = d_prev
        for _ in range(K):
            after = (D > d_prev) | ((D == d_prev) & (j_idx > s_prev))
            d_prev = torch.where(after, D, float("inf")).amin(0)
            s_prev = torch.where(after & (D == d_prev), j_idx, float(N - 1)).amin(0)
            dist.append(d_prev)
            slot.append(s_prev)
        return torch.stack(dist), torch.stack(slot)
    dist = torch.empty(K, A, dtype=torch.float32, device=D.device)
    slot = torch.empty(K, A, dtype=torch.float32, device=D.device)
    eq = torch.empty(N, A, dtype=torch.float32, device=D.device)
    j_rev = float(N) - j_idx  # N - j: the largest among equal minima is the lowest index
    for k in range(K):
        torch.amin(D, 0, out=dist[k])
        torch.eq(D, dist[k], out=eq)
        eq.mul_(j_rev)
        torch.amax(eq, 0, out=slot[k])
        torch.eq(eq, slot[k], out=eq)
        D.add_(eq, alpha=_BIG)  # take the chosen one out: it becomes >= FLT_MAX (or inf), never valid
    return dist, float(N) - slot


def _orca_lines(px, py, vx, vy, rad, pres, stat, moving, inv_dt, inv_tau, nd, K: int, full: bool, diag, j_idx,
                env, agent, fused: bool = False):
    """The ``K`` nearest neighbours of every agent and its ORCA lines (orca.md §2-3), in the ``[N, M]``
    layout (``px`` … ``rad``, ``pres``/``stat``/``moving`` masks or None) and the flat ``A = N*M`` one
    (parameters). Returns ``(G, valid)``: lines ``[K, 4, A]`` and the 0/1 mask of used lines ``[K, A]``.
    Fixed shapes, no host syncs."""
    N, M = px.shape
    A = N * M
    # --- neighbours: squared distances [j, i, m] from raw coordinates, self and absent excluded
    dx = px.unsqueeze(1) - px.unsqueeze(0)
    dy = py.unsqueeze(1) - py.unsqueeze(0)
    D = dx.mul_(dx).add_(dy.mul_(dy)).add_(diag)
    if pres is not None:
        D.add_(torch.where(pres, 0.0, float("inf")).unsqueeze(1))
    dist, j = _nearest(D.view(N, A), K, j_idx, fused)
    nd2 = (nd * nd).clamp_max(_BIG)
    valid = _lt(dist, nd2, (K, A))
    g = j.to(torch.long).mul_(M).add_(env)  # its flat index in the [N, M] layout
    cols = (px, py, vx, vy, rad) + ((stat.to(torch.float32),) if stat is not None else ())
    src = torch.stack(cols).view(len(cols), A)
    nb = src.index_select(1, g.view(-1)).view(src.shape[0], K, A)
    pxa, pya, vxa, vya, ra = px.view(A), py.view(A), vx.view(A), vy.view(A), rad.view(A)

    # --- ORCA lines [K, A] (orca.md §3)
    # (nb is a fresh gather: its rows are overwritten in place, same operations, fewer temporaries)
    xx = nb[0].sub_(pxa)  # relative position p_B - p_A
    xy = nb[1].sub_(pya)
    nux = torch.sub(vxa, nb[2], out=nb[2])  # relative velocity v_A - v_B
    nuy = torch.sub(vya, nb[3], out=nb[3])
    d2 = (xx * xx).add_(xy * xy)
    R = nb[4].add_(ra)  # r_B + r_A = r_A + r_B (addition commutes exactly)
    R2 = R * R
    coll = _le(d2, R2)  # collision (d² <= R²) uses 1/Δt in place of 1/τ
    not_coll = _const(1.0, coll) - coll
    inv = torch.addcmul(inv_tau * not_coll, inv_dt, coll)
    wx = nux - inv * xx
    wy = nuy - inv * xy
    wl2 = wx * wx + wy * wy
    s = wx * xx + wy * xy
    cut = _lt(s, 0.0).mul_(_gt(s * s, R2 * wl2))
    circ = torch.maximum(coll, cut)
    not_circ = _const(1.0, circ) - circ
    # cut-off circle / collision: project on the circle of radius R*inv around x*inv
    wl = _sqrt(wl2)
    zero = _eq(wl, 0.0)  # coincident agents with equal velocities (NaN in RVO2), see module doc
    inv_wl = (wl + zero).reciprocal_()
    sgn = torch.sign(j - agent).mul_(zero)
    uwx = torch.addcmul(sgn, wx, inv_wl)
    uwy = wy * inv_wl
    c = R * inv - wl
    # legs
    leg = _sqrt((d2 - R2).clamp_min_(0.0))
    inv_d2 = torch.addcmul(coll, d2, not_coll).reciprocal_()
    # sl = +1 on the left leg, -1 on the right one: ldx = sl*(a1 - sl*b1), i.e. a1 - b1 or -(a1 + b1), and
    # ldy = c1 + sl*e1, i.e. c1 + e1 or c1 - e1 (products by +-1 and x + (-y) = x - y are exact)
    sl = _gt(_det(xx, xy, wx, wy), 0.0).mul_(2.0).sub_(1.0)
    ldx = (xx * leg).sub_((xy * R).mul_(sl)).mul_(sl).mul_(inv_d2)
    ldy = (xx * R).add_((xy * leg).mul_(sl)).mul_(inv_d2)
    dp = nux * ldx + nuy * ldy
    dirx = _pick(circ, uwy, ldx, not_circ)
    diry = _pick(circ, uwx.neg(), ldy, not_circ)
    ux = _pick(circ, c * uwx, dp * ldx - nux, not_circ)
    uy = _pick(circ, c * uwy, dp * ldy - nuy, not_circ)
    if stat is not None and full:
        share = nb[5].mul(0.5).add_(0.5)  # 1 against a static disc, 1/2 against an agent
        lpx = vxa + share * ux
        lpy = vya + share * uy
    else:
        lpx = vxa + 0.5 * ux
        lpy = vya + 0.5 * uy
    if moving is not None:  # frozen agents solve nothing
        valid = valid.mul_(moving.view(1, A))
    G = torch.stack((lpx * valid, lpy * valid, dirx * valid, diry * valid), 1)  # unused: direction 0
    return G, valid


def _block_lines(position, velocity, pref_velocity, radius, max_speed, dt, tau, nd, static, present, obst,
                 tau_obst, constants, K: int, full: bool, fused: bool, trim: bool = False):
    """Everything of ``_orca_block`` up to the linear programs, in the flattened ``[N*M]`` layout:
    neighbours, obstacle and agent ORCA lines and LP2's start (``constants``: ``_constants(N, M, device)``;
    ``fused`` as in ``_nearest``; ``obst``: the tensors of a flat ``ObstacleSet`` or None, ``tau_obst`` their
    time horizon; ``trim`` drops the obstacle slots no row uses, a host sync). With ``trim=False`` the shapes
    are fixed and nothing syncs with the host. Returns ``(res [2, A], G [L, 4, A], valid [L, A], vmax [A],
    moving [N, M] bool or None, ox [A], oy [A])``: the ``L = H + K`` lines are the ``H`` obstacle lines,
    then the agent lines (``G`` and ``valid`` None without any line), ``(ox, oy)`` the preferred velocity."""
    M, N = radius.shape
    A = N * M
    inv_dt = _agent_nm(dt, M, N).reciprocal()
    inv_tau = _agent_nm(tau, M, N).reciprocal()
    nd = _agent_nm(nd, M, N)

    # Structure of arrays [N, M]. Absent agents are zeroed (so that everything stays finite), static
    # discs and absent agents get velocity 0.
    P = position.permute(2, 1, 0)
    V = velocity.permute(2, 1, 0)
    O = pref_velocity.permute(2, 1, 0)
    px, py = P[0].contiguous(), P[1].contiguous()
    vx, vy = V[0].contiguous(), V[1].contiguous()
    rad = _to_nm(radius, M, N)
    pres = _to_nm(present, M, N) if present is not None else None
    stat = _to_nm(static, M, N) if static is not None else None
    moving = pres if stat is None else (~stat if pres is None else pres & ~stat)
    if pres is not None:
        px, py, rad = (torch.where(pres, t, 0.0) for t in (px, py, rad))
    if moving is not None:
        vx, vy = (torch.where(moving, t, 0.0) for t in (vx, vy))
    ox, oy = O[0].reshape(A), O[1].reshape(A)
    vmax = _to_nm(max_speed, M, N).view(A)
    r2 = vmax * vmax

    # LP2's start: the preferred velocity, shortened to the speed disc (RVO2: normalize(opt) * radius).
    o2 = ox * ox + oy * oy
    over = _gt(o2, r2)
    not_over = _const(1.0, over) - over
    inv_o = _sqrt(torch.addcmul(not_over, o2, over)).reciprocal_()
    res = torch.stack((_pick(over, (ox * inv_o) * vmax, ox, not_over),
                       _pick(over, (oy * inv_o) * vmax, oy, not_over)))
    if K == 0 and obst is None:
        return res, None, None, vmax, moving, ox, oy
    G, valid = _orca_lines(px, py, vx, vy, rad, pres, stat, moving, inv_dt, inv_tau, nd, K, full, *constants,
                           fused=fused)
    if obst is not None:
        mov = None if moving is None else moving.to(torch.float32)
        tau_o = _agent_nm(tau_obst, M, N)
        Go, valid_o = obstacle_lines(px, py, vx, vy, rad, vmax.view(N, M),
                                     tau_o if tau_o.dim() == 0 else tau_o.view(N, M), ObstacleSet(*obst), mov,
                                     trim)
        G = torch.cat((Go, G))
        valid = torch.cat((valid_o, valid))
    return res, G, valid, vmax, moving, ox, oy


def _block_lp2(*args, fused: bool):
    """``_block_lines`` and LP2, masked (``args`` as there, up to ``full``). Fixed shapes, no host syncs:
    the stage compiles into one graph. Returns ``(res [2, A], G, valid, fail [A], vmax, moving)`` (``G``,
    ``valid`` and ``fail`` None without any line)."""
    res, G, valid, vmax, moving, ox, oy = _block_lines(*args, fused=fused)
    if G is None:
        return res, None, None, None, vmax, moving
    res, _, fail = _lp2(G, _lp1_extras(G, vmax * vmax, ox, oy, False), res, False, True)
    return res, G, valid, fail, vmax, moving


@functools.cache
def _compiled_block_lp2():
    """``_block_lp2`` (fused) through ``torch.compile``: one graph per block shape (static shapes vectorise
    better here than symbolic ones)."""
    return torch.compile(functools.partial(_block_lp2, fused=True), dynamic=False)


def _host_lp(res: Tensor, G: Tensor, valid: Tensor, vmax: Tensor, ox: Tensor, oy: Tensor, H: int) -> Tensor:
    """LP2 and, on the rows where it fails, LP3, eager on the CPU: ``orca_host_lp`` on NumPy views of the
    ``_block_lines`` results (``H`` obstacle lines first). Returns the result ``[2, A]``."""
    g, vm = G.numpy(), vmax.numpy()
    L, _, A = g.shape
    X = host_lp.lp1_extras(g, vm * vm, ox.numpy(), oy.numpy(), False)
    r, _, fail = host_lp.lp2(g, X, res.numpy(), False, A * L * L >= _LAZY_MIN, True)
    idx = (fail < L).nonzero()[0]
    if idx.size:
        r[:, idx] = host_lp.lp3(g.take(idx, 2), valid.numpy()[:, idx] > 0, r[:, idx], fail[idx], vm[idx], H,
                                _LAZY_MIN)
    return torch.from_numpy(r)


def _orca_block(position, velocity, pref_velocity, radius, max_speed, dt, tau, nd, static, present,
                obstacles, tau_obst, K: int, full: bool, compiled: bool = False) -> Tensor:
    """``orca_velocities`` for ``[M, N, ...]`` inputs (validated; parameters 0-dim or ``[M, N]``;
    ``obstacles`` a flat ``ObstacleSet`` of these M scenes or shared, or None); ``compiled`` runs the
    compiled stages (``_compiled_block_lp2``, ``_compiled_lp3``)."""
    M, N = radius.shape
    host = position.device.type in _HOST_DEVICES
    obst = None if obstacles is None else _obstacle_tensors(obstacles)
    args = (position, velocity, pref_velocity, radius, max_speed, dt, tau, nd, static, present, obst,
            tau_obst, _constants(N, M, position.device), K, full)
    graph = compiled and (K > 0 or obst is not None)  # a step without lines has nothing to compile
    if host and not graph:
        res, G, valid, vmax, moving, ox, oy = _block_lines(*args, fused=False, trim=True)
        if G is not None and G.shape[0]:
            res = _host_lp(res, G, valid, vmax, ox, oy, G.shape[0] - K)
    else:
        stage = _compiled_block_lp2() if graph else functools.partial(_block_lp2, fused=False)
        res, G, valid, fail, vmax, moving = stage(*args)
        L = 0 if G is None else G.shape[0]
        if L > 0:  # LP3 on the rows where LP2 failed
            H = L - K
            if host:
                idx = _lt(fail, float(L)).nonzero().squeeze(1)
                if idx.numel():
                    res.index_copy_(1, idx, _lp3(G.index_select(2, idx), valid.index_select(1, idx),
                                                 res.index_select(1, idx), fail.index_select(0, idx),
                                                 vmax.index_select(0, idx), True, compiled, H))
            else:
                res = _lp3(G, valid, res, fail, vmax, False, compiled, H)

    out = res.view(2, N, M)
    if moving is not None:
        out = torch.where(moving, out, 0.0)
    return out.permute(2, 1, 0)


def preferred_velocity(position: Tensor, goal: Tensor, v_pref: Tensor, time_step) -> Tensor:
    """Velocity towards the goal at ``v_pref``, slowed so that one step never overshoots it.

    position, goal: ``[..., N, 2]`` (m); v_pref: ``[..., N]`` (m/s); time_step: float or ``[..., N]`` (s).
    Speed is ``min(v_pref, dist / time_step)`` and the velocity ``(goal - p) / dist * speed`` (the reference
    data's rule, here in float32); 0 at the goal. Returns ``[..., N, 2]`` m/s.
    """
    d = goal - position
    dist = _sqrt(d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1])
    # a tensor divisor keeps this a true division on every device (CUDA turns "/ python_float" into a
    # multiplication by the reciprocal)
    dt = torch.as_tensor(time_step, dtype=torch.float32, device=position.device)
    speed = torch.minimum(v_pref, dist / dt)
    at_goal = (dist == 0).unsqueeze(-1)
    safe = torch.where(at_goal, 1.0, dist.unsqueeze(-1))
    return torch.where(at_goal, 0.0, d / safe * speed.unsqueeze(-1))


def unit_preferred_velocity(position: Tensor, goal: Tensor) -> Tensor:
    """The authors' release's preferred velocity: ``(goal − p) / max(|goal − p|, 1)``, the unit vector
    towards the goal, or the offset itself within 1 m of it (RVO2 then keeps the answer within the
    agent's max speed, v_pref). position, goal: ``[..., N, 2]`` m → ``[..., N, 2]`` m/s."""
    d = goal - position
    dist = _sqrt(d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1])
    return d / torch.clamp(dist, min=1.0).unsqueeze(-1)
