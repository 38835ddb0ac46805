"""ORCA's linear programs on NumPy float32 arrays: the eager host path of ``orca.py``.

The same steps as the torch functions of ``orca.py`` (``_lp1_extras``, ``_bounds``, ``_candidate``,
``_lp2``, ``_projected``, ``_line_lp``, ``_lp3``), which the compiled and the non-CPU paths run, with the
rows gathered the way only a host can (data-dependent shapes). Eager on the CPU these loops work on small
arrays, where a NumPy call costs less than half of an ATen call. The arithmetic is RVO2's, operation for
operation: NumPy's float32 ``+ - * /``, ``sqrt``, ``minimum``/``maximum`` are the IEEE operations (no
contraction into fused multiply-adds), so the results are torch's bits.

* Masks are bool, and a branch is selected as ``a*m + b*~m`` on finite values (exact), as in ``orca.py``:
  ``np.where`` on an unpredictable mask is several times slower than the three products and sums.
* Constants are 0-dim float32 arrays: a Python-number operand costs NumPy a conversion per call.
* A pair of coordinates is often handled as one ``[2, R]`` operand (``p - q`` for both coordinates, then
  the two products of a determinant at once, ``e[::-1]`` swapping them): half the calls, the same
  operations.

Lines as in ``orca.py``: the geometry ``G`` ``[n, 4, R]`` (point, unit direction; direction 0 for no line)
and the LP1 quantities ``X`` ``[n, 3, R]``: t_left, t_right (lowered by ``2 * HUGE`` where the line has no
chord of the speed disc, so that ``t_left <= t_right`` is LP1's whole test) and the target (d·(opt - p),
or 1 where opt·d > 0 when maximising along a direction).
"""

from __future__ import annotations

import functools

import numpy as np

__all__ = ["lp1_extras", "lp2", "lp3"]

_F = np.float32
_ZERO, _ONE, _HALF = np.zeros((), _F), np.ones((), _F), np.full((), 0.5, _F)
_EPS, _NEG_EPS = np.full((), 1e-5, _F), np.full((), -1e-5, _F)  # RVO_EPSILON
# "no bound" in LP1's masked min/max (finite on purpose, far beyond any t, 2 * HUGE finite)
_HUGE, _TWO_HUGE = np.full((), 1e30, _F), np.full((), 2e30, _F)
_PX, _PY, _DX, _DY = 0, 1, 2, 3
_TL, _TR, _TP = 0, 1, 2


def _pick(m, a, b):
    """``a`` where ``m`` else ``b`` (bool mask; a, b finite): torch's ``b*(1-m) + a*m``, the same bits."""
    return a * m + b * ~m


def _det(g, res):
    """det(d, p - res) of line(s) ``g`` ``[..., 4, R]`` and points ``res`` ``[2, R]``: > 0 where ``res``
    violates the line."""
    e = g[..., _PX : _PY + 1, :] - res
    prod = g[..., _DX : _DY + 1, :] * e[..., ::-1, :]  # dx * ey, dy * ex
    return prod[..., 0, :] - prod[..., 1, :]


@functools.cache
def _before(n: int) -> tuple[np.ndarray, np.ndarray]:
    """``[j, i, 1]`` bool: j < i, and its negation."""
    keep = np.triu(np.ones((n, n), bool), 1)[..., None]
    return keep, ~keep


def lp1_extras(G: np.ndarray, r2, ox, oy, direction_opt: bool) -> np.ndarray:
    """The per-line LP1 quantities ``X`` ``[n, 3, R]`` of lines ``G`` (speed disc radius² ``r2``, target
    ``(ox, oy)``)."""
    px, py, dx, dy = G[:, _PX], G[:, _PY], G[:, _DX], G[:, _DY]
    b = px * dx + py * dy
    disc = (b * b + r2) - (px * px + py * py)
    sq = np.sqrt(np.maximum(disc, _ZERO))
    X = np.empty((G.shape[0], 3, G.shape[2]), _F)
    np.negative(b + sq, out=X[:, _TL])  # -b - sqrt(disc), same rounding
    np.subtract(sq, b, out=X[:, _TR])
    X[:, _TR] -= (disc < _ZERO) * _TWO_HUGE
    if direction_opt:
        np.greater(ox * dx + oy * dy, _ZERO, out=X[:, _TP])
    else:
        np.add(dx * (ox - px), dy * (oy - py), out=X[:, _TP])
    return X


def _lp1(gi, xi, gj, direction_opt: bool, keep=None):
    """LP1 on line(s) ``gi``/``xi`` ``[..., 4|3, R]`` after the earlier lines ``gj`` ``[i, ..., 4, R]``;
    ``keep`` (bool, broadcast against ``[i, ..., R]``) drops pairs. Returns ``(ok, p + t d [..., 2, R])``.

    A parallel earlier line with a negative numerator fails LP1; it is folded in as ``t_right = -HUGE`` so
    that the single test ``t_left <= t_right`` covers every failure.
    """
    t_left, t_right = xi[..., _TL, :], xi[..., _TR, :]
    if gj.shape[0]:
        prod = gi[..., _DX : _DY + 1, :] * gj[..., _DY : _PY : -1, :]  # dx_i * dy_j, dy_i * dx_j
        den = prod[..., 0, :] - prod[..., 1, :]  # det(d_i, d_j)
        e = gi[..., _PX : _PY + 1, :] - gj[..., _PX : _PY + 1, :]  # p_i - p_j
        prod = gj[..., _DX : _DY + 1, :] * e[..., ::-1, :]
        num = prod[..., 0, :] - prod[..., 1, :]  # det(d_j, p_i - p_j)
        not_right = den <= _EPS  # a right bound where den > eps, a left bound where den < -eps
        not_left = den >= _NEG_EPS
        par = not_right & not_left
        t = num / (den + par)  # a true division; the denominator is only shifted where the line is parallel
        par_fail = (num < _ZERO) & par
        if keep is not None:
            par_fail &= keep
            not_right |= ~keep
            not_left |= ~keep
        t_right = np.minimum(t_right, np.minimum.reduce(t + not_right * _HUGE - par_fail * _TWO_HUGE, 0))
        t_left = np.maximum(t_left, np.maximum.reduce(t - not_left * _HUGE, 0))
    if direction_opt:
        t = _pick(xi[..., _TP, :] > _ZERO, t_right, t_left)
    else:
        # the projection compared with t_left first, then t_right: a clamp whenever the interval is
        # non-empty, which is the only case in which the candidate is used
        t = np.minimum(np.maximum(xi[..., _TP, :], t_left), t_right)
    return t_left <= t_right, gi[..., _PX : _PY + 1, :] + t[..., None, :] * gi[..., _DX : _DY + 1, :]


def lp2(G: np.ndarray, X: np.ndarray, res: np.ndarray, direction_opt: bool, lazy: bool, need_fail: bool):
    """linearProgram2 over the lines ``(G, X)`` ``[n, 4|3, R]`` starting from ``res`` ``[2, R]``.

    Returns ``(res, ok, fail)``: RVO2's result (a failing LP1 keeps the previous result and stops the row),
    ``ok`` (bool) where no LP1 failed, and the index of the failing line (``n`` if none; int) if
    ``need_fail``. ``lazy`` solves LP1 only for the rows that violate the line, gathered; otherwise LP1 of
    every line is solved for every row up front and the sequential pass only picks the results.
    """
    n, _, R = G.shape
    res = res.copy()
    active = np.ones(R, bool)
    hist = np.empty((n, R), bool) if need_fail else None
    if not lazy and n:
        ok_all, cand_all = _lp1(G, X, G[:, None], direction_opt, _before(n)[0])
    for i in range(n):
        gi = G[i]
        viol = _det(gi, res) > _ZERO
        viol &= active
        if lazy:
            idx = viol.nonzero()[0]
            if 2 * idx.size <= R:  # few rows violate the line: LP1 on those rows only
                if idx.size:
                    gs = G[: i + 1].take(idx, 2)
                    ok, cand = _lp1(gs[i], X[i].take(idx, 1), gs[:i], direction_opt)
                    res[:, idx[ok]] = cand[:, ok]
                    active[idx] = ok
                if need_fail:
                    hist[i] = active
                continue
            ok, cand = _lp1(gi, X[i], G[:i], direction_opt)  # most rows do: all rows, no gathering
        else:
            ok, cand = ok_all[i], cand_all[i]
        res = _pick(viol & ok, cand, res)
        active &= ok | ~viol
        if need_fail:
            hist[i] = active
    return res, active, np.add.reduce(hist, 0) if need_fail else None


def _projected(gi, gq, keep):
    """LP3's lines: line(s) ``gi`` ``[4, R]`` bisected with each earlier line q (``gq`` ``[Q, 4, R]``),
    orca.md §6. Returns their geometry ``[Q, 4, R]``; pairs with ``keep`` (bool ``[Q, R]``) false and
    parallel pairs of the same direction get direction 0 (no line)."""
    pi, di = gi[_PX : _PY + 1], gi[_DX : _DY + 1]
    pq, dq = gq[:, _PX : _PY + 1], gq[:, _DX : _DY + 1]
    prod = di * dq[:, ::-1]  # dx_i * dy_q, dy_i * dx_q
    det_iq = prod[:, 0] - prod[:, 1]  # det(d_i, d_q)
    par = np.abs(det_iq) <= _EPS
    not_par = ~par
    prod = di * dq
    keep = keep & ~(par & (prod[:, 0] + prod[:, 1] > _ZERO))  # parallel, same direction: no line
    prod = dq * (pi - pq)[:, ::-1]  # dx_q * (py_i - py_q), dy_q * (px_i - px_q)
    t = (prod[:, 0] - prod[:, 1]) / (det_iq * not_par + par)
    out = np.empty(gq.shape, _F)
    # the intersection, or the midpoint of parallel lines
    np.add((pi + t[:, None] * di) * not_par[:, None], ((pi + pq) * _HALF) * par[:, None], out=out[:, :_DX])
    e = dq - di
    sq = e * e
    n2 = sq[:, 0] + sq[:, 1]
    inv = _ONE / np.sqrt(n2 + (n2 == _ZERO))  # |d_q - d_i| = 0 only for same-direction pairs (dropped)
    np.multiply(e, (inv * keep)[:, None], out=out[:, _DX:])
    return out


def _line_lp(gi, gq, keep, radius, hard, lazy_min: int):
    """LP3's solve on line(s) ``gi`` ``[4, R]``: LP2 over the hard (obstacle) lines ``hard`` ``[H, 4, R]``
    (or None) as they are, then its bisectors with the earlier agent lines ``gq`` ``[Q, 4, R]`` (pairs with
    ``keep`` ``[Q, R]`` false left out), maximising along ``perpL(d_i)`` within the speed disc of
    ``radius`` ``[R]``; lazy (see ``lp2``) from ``R * lines² >= lazy_min``. Returns ``(result [2, R], ok
    [R])``."""
    P = _projected(gi, gq, keep)
    if hard is not None:
        P = np.concatenate((hard, P))
    ox, oy = -gi[_DY], gi[_DX]
    X = lp1_extras(P, radius * radius, ox, oy, True)
    start = np.empty((2, gi.shape[1]), _F)
    np.multiply(ox, radius, out=start[0])
    np.multiply(oy, radius, out=start[1])
    n, _, R = P.shape
    res, ok, _ = lp2(P, X, start, True, R * n * n >= lazy_min, False)
    return res, ok


def lp3(G: np.ndarray, valid: np.ndarray, res: np.ndarray, begin: np.ndarray, radius: np.ndarray, H: int,
        lazy_min: int) -> np.ndarray:
    """linearProgram3 for the S rows where LP2 failed: lines ``G`` ``[K, 4, S]`` (``valid`` bool ``[K, S]``)
    of which the first ``H`` are obstacle lines (hard: never projected, always in the inner LP2), LP2's
    partial result ``res`` ``[2, S]``, its failing line ``begin`` (int ``[S]``, < K) and the speed limit
    ``radius`` ``[S]``; ``lazy_min`` as in ``_line_lp``. Returns the result ``[2, S]``.

    As ``orca.py``'s ``_lp3``: the failing line's inner LP2 for all rows at once, then, for the rows where a
    later line is violated by more than the current distance, the inner LP2s of those later lines (on the
    (line, row) pairs that may use them), picked by a sequential pass over the lines.
    """
    K, _, S = G.shape
    lines = np.arange(K)
    # the failing line b is projected against the agent lines H <= q < b; the trailing slots that no row
    # uses are left out (direction 0: never violated, and no later line they could constrain)
    Q = min(max(K - 1 - H, 0), max(int(begin.max()) - H, 0))
    gb = G[begin, :, np.arange(S)].T  # [4, S]
    keep = (lines[H : H + Q, None] < begin) & valid[H : H + Q]
    inner, ok = _line_lp(gb, G[H : H + Q], keep, radius, G[:H] if H else None, lazy_min)
    res = _pick(ok, inner, res)  # a failed inner LP2 keeps the saved result
    distance = _det(gb, res)
    later = (lines[:, None] > begin) & valid
    idx = np.logical_or.reduce((_det(G, res) > distance) & later, 0).nonzero()[0]
    if idx.size == 0:
        return res
    # the rows with a later line violated by more than `distance`: every later line's inner LP2 on the
    # (line, row) pairs that may pick it (they do not depend on LP3's running result, only whether they are
    # used does), then the sequential pass
    T = idx.size
    later = later.take(idx, 1)
    pairs = later.ravel().nonzero()[0]  # i * T + t
    pi, pt = np.divmod(pairs, T)
    rows = idx[pt]
    Q = max(0, int(pi.max()) - H)  # line i is projected against H <= q < i
    keep = (lines[H : H + Q, None] < pi) & valid[H : H + Q].take(rows, 1)
    inner_p, ok_p = _line_lp(G[pi, :, rows].T, G[H : H + Q].take(rows, 2), keep, radius[rows],
                             G[:H].take(rows, 2) if H else None, lazy_min)
    inner = np.zeros((2, K * T), _F)
    inner[:, pairs] = inner_p
    ok = np.zeros(K * T, bool)
    ok[pairs] = ok_p
    inner, ok = inner.reshape(2, K, T), ok.reshape(K, T)
    G, r, dist = G.take(idx, 2), res.take(idx, 1), distance[idx]
    for i in range(1, K):
        gi = G[i]
        cond = (_det(gi, r) > dist) & later[i]
        r = _pick(cond & ok[i], inner[:, i], r)
        dist = _pick(cond, _det(gi, r), dist)
    res[:, idx] = r
    return res
