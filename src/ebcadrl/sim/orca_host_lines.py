"""ORCA's neighbours and agent lines on NumPy float32 arrays: the eager host path of ``orca.py``.

The same steps as ``orca.py``'s ``_block_lines`` prelude, ``_nearest`` and ``_orca_lines``, which the compiled
and the non-CPU paths run, in the same float32 operations (NumPy's ``+ - * /``, ``sqrt`` and comparisons
are the IEEE ones; every product is rounded on its own, as in torch, whose ``addcmul`` is only used there
with 0/1 factors). Eager on the CPU, NumPy's calls cost less than ATen's and its comparisons into bool
masks several times less; the ``[K, a]`` work runs on chunks of whole environments that stay in the core's
cache. Masks are bool (float32 0/1 where used more than once: a float32 * bool product costs about twice a
float32 one), a branch is ``a*m + b*~m`` on finite values (as ``orca_host_lp``), constants are 0-dim
float32 arrays.

The neighbour selection is one sort of int64 keys (the distance's float64 bits, the agent index in the low
bits) and gives exactly the ``(distance, index)`` pairs of ``orca.py``'s eager ``_nearest``, the slots beyond
the finite entries included.
"""

from __future__ import annotations

import functools

import numpy as np

__all__ = ["block_lines"]

_F = np.float32
_ZERO, _ONE, _TWO, _HALF = (np.full((), x, _F) for x in (0.0, 1.0, 2.0, 0.5))
_BIG = np.finfo(_F).max  # float32 FLT_MAX: "taken" in orca.py's _nearest
_INF = np.full((), np.inf, _F)
CHUNK_AGENTS = 1024  # agents per chunk of the lines stage


@functools.cache
def _exclusion(N: int) -> np.ndarray:
    """``[N, 1, N]`` float32: +inf on the diagonal (an agent is not its own neighbour), else 0."""
    e = np.zeros((N, 1, N), _F)
    e[np.arange(N), 0, np.arange(N)] = np.inf
    return e


def _nearest(D: np.ndarray, K: int) -> tuple[np.ndarray, np.ndarray]:
    """The ``K`` smallest entries of every row of ``D`` ``[A, N]`` (non-negative squared distances, +inf for
    self and absent agents), ascending, exact ties to the lower index. Returns their values and indices,
    ``[K, A]`` float32 and int64.

    As ``orca.py``'s eager ``_nearest`` (which lifts each pick by FLT_MAX), slots beyond the F finite entries
    of a row hold the picks whose lifted value stays finite, FLT_MAX, in index order, then index 0 at +inf.
    """
    A, N = D.shape
    low = (1 << max(1, (N - 1).bit_length())) - 1
    # A float32 widened to float64 leaves the low 29 mantissa bits zero, and non-negative doubles order like
    # their int64 bits: the index in those bits breaks ties (an infinity becomes a NaN pattern, still last).
    key = D.astype(np.float64).view(np.int64)
    key |= np.arange(N, dtype=np.int64)
    key.sort(axis=1)
    key = np.ascontiguousarray(key[:, :K].T)
    j = key & low
    key &= ~low
    dist = key.view(np.float64).astype(_F)
    F = np.add.reduce(dist < _INF, 0)  # finite entries taken
    short = (F < K).nonzero()[0]
    if short.size:
        d, js, f = dist[:, short], j[:, short], F[short]
        k = np.arange(K)[:, None]
        with np.errstate(over="ignore"):
            again = (k < f) & (d + _BIG < _INF)  # taken once, lifted to FLT_MAX: picked again, by index
        order = np.sort(np.where(again, js, N), 0)
        n2 = np.add.reduce(again, 0)
        rank = k - f
        second = (rank >= 0) & (rank < n2)
        beyond = rank >= n2
        js = np.where(second, np.take_along_axis(order, np.clip(rank, 0, K - 1), 0), js)
        j[:, short] = np.where(beyond, 0, js)
        dist[:, short] = np.where(beyond, _INF, np.where(second, _BIG, d))
    return dist, j


def _lines(px, py, vx, vy, rad, pres, stat, moving, inv_dt, inv_tau, nd, K: int, full: bool):
    """``_chunk_lines`` on chunks of about ``CHUNK_AGENTS`` agents (whole environments), whose ``[K, a]``
    temporaries stay in the core's cache; the same results in the ``[N, M]`` layout."""
    N, M = px.shape
    step = max(1, CHUNK_AGENTS // N)
    if step >= M:
        return _chunk_lines(px, py, vx, vy, rad, pres, stat, moving, inv_dt, inv_tau, nd, K, full)
    G = np.empty((K, 4, N, M), _F)
    valid = np.empty((K, N, M), bool)

    def cut(t, s):  # [N, M] arrays and [A] parameters -> those of the environments s
        if t is None or t.ndim == 0:
            return t
        return t[:, s] if t.ndim == 2 else t.reshape(N, M)[:, s].ravel()

    for m in range(0, M, step):
        s = slice(m, min(m + step, M))
        g, v = _chunk_lines(*(cut(t, s) for t in (px, py, vx, vy, rad, pres, stat, moving, inv_dt, inv_tau,
                                                  nd)), K, full)
        G[..., s] = g.reshape(K, 4, N, -1)
        valid[..., s] = v.reshape(K, N, -1)
    return G.reshape(K, 4, N * M), valid.reshape(K, N * M)


def _chunk_lines(px, py, vx, vy, rad, pres, stat, moving, inv_dt, inv_tau, nd, K: int, full: bool):
    """``orca.py``'s ``_orca_lines``: the ``K`` nearest neighbours of every agent and its ORCA lines, from
    ``[N, M]`` arrays (``pres``/``stat``/``moving`` bool or None; parameters 0-dim or ``[A]``). Returns
    ``(G [K, 4, A], valid [K, A] bool)``."""
    N, M = px.shape
    A = N * M
    # squared distances [i, m, j] from raw coordinates (orca.py: dx*dx + dy*dy, then + inf to exclude)
    dx = px[:, :, None] - px.T[None]
    dy = py[:, :, None] - py.T[None]
    dx *= dx
    dy *= dy
    dx += dy
    dx += _exclusion(N)
    if pres is not None:
        dx += np.where(pres.T, _ZERO, _INF)[None]
    dist, j = _nearest(dx.reshape(A, N), K)
    nd2 = np.minimum(nd * nd, _BIG)
    valid = dist < nd2
    g = j * M
    g += np.arange(A) % M
    cols = (px, py, vx, vy, rad) + ((stat.astype(_F),) if stat is not None and full else ())
    src = np.stack(cols).reshape(len(cols), A)
    nb = src.take(g, 1)  # [c, K, A]
    pxa, pya, vxa, vya, ra = px.reshape(A), py.reshape(A), vx.reshape(A), vy.reshape(A), rad.reshape(A)

    xx = nb[0] - pxa  # relative position p_B - p_A
    xy = nb[1] - pya
    nux = vxa - nb[2]  # relative velocity v_A - v_B
    nuy = vya - nb[3]
    d2 = xx * xx + xy * xy
    R = nb[4] + ra
    R2 = R * R
    coll_b = d2 <= R2  # collision uses 1/dt in place of 1/tau
    coll = coll_b.astype(_F)
    not_coll = _ONE - coll
    inv = inv_tau * not_coll + inv_dt * coll
    wx = nux - inv * xx
    wy = nuy - inv * xy
    wl2 = wx * wx + wy * wy
    s = wx * xx + wy * xy
    circ = (coll_b | ((s < _ZERO) & (s * s > R2 * wl2))).astype(_F)  # collision or cut-off circle
    not_circ = _ONE - circ
    wl = np.sqrt(wl2)
    zero = wl == _ZERO  # coincident agents with equal velocities (see orca.py)
    inv_wl = _ONE / (wl + zero)
    agent = (np.arange(A) // M).astype(_F)
    sgn = np.sign(j.astype(_F) - agent) * zero
    uwx = sgn + wx * inv_wl
    uwy = wy * inv_wl
    c = R * inv - wl
    leg = np.sqrt(np.maximum(d2 - R2, _ZERO))
    inv_d2 = _ONE / (coll + d2 * not_coll)
    # sl = +1 on the left leg, -1 on the right one (as in orca.py)
    sl = (xx * wy - xy * wx > _ZERO) * _TWO - _ONE
    ldx = ((xx * leg) - (xy * R) * sl) * sl * inv_d2
    ldy = ((xx * R) + (xy * leg) * sl) * inv_d2
    dp = nux * ldx + nuy * ldy
    dirx = uwy * circ + ldx * not_circ
    diry = -uwx * circ + ldy * not_circ
    ux = (c * uwx) * circ + (dp * ldx - nux) * not_circ
    uy = (c * uwy) * circ + (dp * ldy - nuy) * not_circ
    if len(cols) == 6:
        share = nb[5] * _HALF + _HALF  # 1 against a static disc, 1/2 against an agent
        lpx = vxa + share * ux
        lpy = vya + share * uy
    else:
        lpx = vxa + _HALF * ux
        lpy = vya + _HALF * uy
    if moving is not None:  # frozen agents solve nothing
        valid &= moving.reshape(1, A)
    G = np.empty((K, 4, A), _F)
    used = valid.astype(_F)
    for c_, t in enumerate((lpx, lpy, dirx, diry)):
        np.multiply(t, used, out=G[:, c_])  # unused: direction 0
    return G, valid


def _nm(t: np.ndarray) -> np.ndarray:
    """``[M, N]`` -> contiguous ``[N, M]``."""
    return np.ascontiguousarray(t.T)


def _flat(t: np.ndarray) -> np.ndarray:
    """A parameter, 0-dim or ``[M, N]``, as 0-dim or ``[N*M]``."""
    return t if t.ndim == 0 else _nm(t).reshape(-1)


def block_lines(position, velocity, pref_velocity, radius, max_speed, dt, tau, nd, static, present, K: int,
                full: bool):
    """``orca.py``'s ``_block_lines`` without the obstacles, on NumPy arrays: ``position``, ``velocity``,
    ``pref_velocity`` ``[M, N, 2]``, ``radius``, ``max_speed`` ``[M, N]``, parameters 0-dim or ``[M, N]``,
    ``static``/``present`` bool ``[M, N]`` or None. Returns ``(res [2, A], G [K, 4, A] or None, valid [K, A]
    bool or None, vmax [A], moving [N, M] bool or None, ox [A], oy [A], (px, py, vx, vy, rad) [N, M])``."""
    M, N = radius.shape
    A = N * M
    inv_dt = _ONE / _flat(dt)
    inv_tau = _ONE / _flat(tau)
    nd = _flat(nd)
    px, py = _nm(position[..., 0]), _nm(position[..., 1])
    vx, vy = _nm(velocity[..., 0]), _nm(velocity[..., 1])
    rad = _nm(radius)
    pres = _nm(present) if present is not None else None
    stat = _nm(static) if static is not None else None
    moving = pres if stat is None else (~stat if pres is None else pres & ~stat)
    if pres is not None:
        px, py, rad = (np.where(pres, t, _ZERO) for t in (px, py, rad))
    if moving is not None:
        vx, vy = (np.where(moving, t, _ZERO) for t in (vx, vy))
    ox, oy = _nm(pref_velocity[..., 0]).reshape(A), _nm(pref_velocity[..., 1]).reshape(A)
    vmax = _nm(max_speed).reshape(A)

    # LP2's start: the preferred velocity, shortened to the speed disc (RVO2: normalize(opt) * radius)
    o2 = ox * ox + oy * oy
    over = o2 > vmax * vmax
    not_over = ~over
    inv_o = _ONE / np.sqrt(not_over + o2 * over)
    res = np.stack(((ox * inv_o) * vmax * over + ox * not_over, (oy * inv_o) * vmax * over + oy * not_over))
    G = valid = None
    if K:
        G, valid = _lines(px, py, vx, vy, rad, pres, stat, moving, inv_dt, inv_tau, nd, K, full)
    return res, G, valid, vmax, moving, ox, oy, (px, py, vx, vy, rad)
