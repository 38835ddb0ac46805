/* ORCA's step without polygon obstacles as one scalar C loop over the agents (ebcadrl.sim.orca_c).
 *
 * The arithmetic of ebcadrl.sim.orca, which is RVO2's in float32, operation for operation: the K
 * nearest present other agents with d² < nd², ascending, exact ties to the lower index; one ORCA line
 * each (orca.md §3, with the coincident-agents rule of orca.py's module notes); linearProgram2 with
 * linearProgram1 and, where LP2 fails, linearProgram3 (§5-6). Compiled with -ffp-contract=off and
 * without -ffast-math, every + - * / and sqrtf is one IEEE float32 operation, so the results are the
 * torch path's bits.
 *
 * Layout: p, v, pref, out [M][N][2]; radius, vmax, inv_dt, inv_tau, nd2 [M][N]; present, is_static
 * [M][N] bytes (0/1), or NULL for all present / none static. full: a static neighbour gets the whole
 * correction (v + u), else half of it.
 */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#define EPS 1e-5f

typedef struct { float px, py, dx, dy; } Line;

static inline float det(float ax, float ay, float bx, float by) {
    float p = ax * by, q = ay * bx;
    return p - q;
}

static int lp1(const Line *L, int i, float r, float ox, float oy, int dir_opt, float *rx, float *ry) {
    const float px = L[i].px, py = L[i].py, dx = L[i].dx, dy = L[i].dy;
    const float b = px * dx + py * dy;
    const float disc = (b * b + r * r) - (px * px + py * py);
    if (disc < 0.0f) return 0;
    const float s = sqrtf(disc);
    float tl = -b - s, tr = -b + s;
    for (int j = 0; j < i; ++j) {
        const float den = det(dx, dy, L[j].dx, L[j].dy);
        const float num = det(L[j].dx, L[j].dy, px - L[j].px, py - L[j].py);
        if (fabsf(den) <= EPS) {
            if (num < 0.0f) return 0;
            continue;
        }
        const float t = num / den;
        if (den >= 0.0f) { if (t < tr) tr = t; }
        else if (t > tl) tl = t;
        if (tl > tr) return 0;
    }
    float t;
    if (dir_opt) t = (ox * dx + oy * dy > 0.0f) ? tr : tl;
    else {
        t = dx * (ox - px) + dy * (oy - py);
        t = t < tl ? tl : (t > tr ? tr : t);
    }
    *rx = px + t * dx;
    *ry = py + t * dy;
    return 1;
}

/* Returns the number of lines satisfied (n when LP2 succeeds); res holds the result so far. */
static int lp2(const Line *L, int n, float r, float ox, float oy, int dir_opt, float *res) {
    if (dir_opt) { res[0] = ox * r; res[1] = oy * r; }
    else {
        const float sq = ox * ox + oy * oy;
        if (sq > r * r) {
            const float inv = 1.0f / sqrtf(sq);
            res[0] = (ox * inv) * r; res[1] = (oy * inv) * r;
        } else { res[0] = ox; res[1] = oy; }
    }
    for (int i = 0; i < n; ++i) {
        if (det(L[i].dx, L[i].dy, L[i].px - res[0], L[i].py - res[1]) > 0.0f) {
            float x, y;
            if (!lp1(L, i, r, ox, oy, dir_opt, &x, &y)) return i;
            res[0] = x; res[1] = y;
        }
    }
    return n;
}

/* proj: room for n - 1 lines */
static void lp3(const Line *L, int n, int begin, float r, float *res, Line *proj) {
    float distance = 0.0f;
    for (int i = begin; i < n; ++i) {
        const float px = L[i].px, py = L[i].py, dx = L[i].dx, dy = L[i].dy;
        if (det(dx, dy, px - res[0], py - res[1]) > distance) {
            int m = 0;
            for (int j = 0; j < i; ++j) {
                const float ex = L[j].dx, ey = L[j].dy;
                const float d = det(dx, dy, ex, ey);
                float qx, qy;
                if (fabsf(d) <= EPS) {
                    if (dx * ex + dy * ey > 0.0f) continue;
                    qx = (px + L[j].px) * 0.5f; qy = (py + L[j].py) * 0.5f;
                } else {
                    const float t = det(ex, ey, px - L[j].px, py - L[j].py) / d;
                    qx = px + t * dx; qy = py + t * dy;
                }
                const float ux = ex - dx, uy = ey - dy;
                const float inv = 1.0f / sqrtf(ux * ux + uy * uy);
                proj[m].px = qx; proj[m].py = qy; proj[m].dx = ux * inv; proj[m].dy = uy * inv;
                ++m;
            }
            float tmp[2];
            if (lp2(proj, m, r, -dy, dx, 1, tmp) == m) { res[0] = tmp[0]; res[1] = tmp[1]; }
            distance = det(dx, dy, px - res[0], py - res[1]);
        }
    }
}

int ebc_orca_step(int64_t M, int64_t N, int64_t K, const float *p, const float *v, const float *pref,
                  const float *radius, const float *vmax, const float *inv_dt, const float *inv_tau,
                  const float *nd2, const uint8_t *present, const uint8_t *is_static, int full, float *out) {
    /* one workspace for the whole call: neighbours, their lines, LP3's projected lines, sort keys */
    const int64_t L = K > 0 ? K : 1;
    Line *lines = malloc(2 * L * sizeof(Line));
    int *nb = malloc(L * sizeof(int));
    uint64_t *key = malloc(N * sizeof(uint64_t));
    if (!lines || !nb || !key) { free(lines); free(nb); free(key); return -1; }
    Line *proj = lines + L;
    for (int64_t m = 0; m < M; ++m) {
        const int64_t o = m * N;
        const float *P = p + 2 * o, *V = v + 2 * o, *O = pref + 2 * o;
        const uint8_t *pres = present ? present + o : 0, *stat = is_static ? is_static + o : 0;
        for (int64_t a = 0; a < N; ++a) {
            float *res = out + 2 * (o + a);
            if ((pres && !pres[a]) || (stat && stat[a])) { res[0] = 0.0f; res[1] = 0.0f; continue; }
            /* the K nearest present others with d² < nd², ascending, ties to the lower index: K passes
             * of a branch-free minimum over (d², index) keys, the bits of a non-negative float ordered as
             * an unsigned integer's (a sorted insertion's compares are unpredictable) */
            const float ax = P[2 * a], ay = P[2 * a + 1], lim = nd2[o + a];
            for (int64_t b = 0; b < N; ++b) {
                const float ddx = ax - P[2 * b], ddy = ay - P[2 * b + 1];
                const float d2 = ddx * ddx + ddy * ddy;
                uint32_t bits;
                memcpy(&bits, &d2, sizeof bits);
                key[b] = (b == a || (pres && !pres[b])) ? UINT64_MAX : ((uint64_t)bits << 32) | (uint64_t)b;
            }
            int k = 0;
            while (k < K) {
                uint64_t m0 = UINT64_MAX, m1 = UINT64_MAX, m2 = UINT64_MAX, m3 = UINT64_MAX;
                int64_t b = 0;
                for (; b + 4 <= N; b += 4) {
                    m0 = key[b] < m0 ? key[b] : m0;
                    m1 = key[b + 1] < m1 ? key[b + 1] : m1;
                    m2 = key[b + 2] < m2 ? key[b + 2] : m2;
                    m3 = key[b + 3] < m3 ? key[b + 3] : m3;
                }
                for (; b < N; ++b) m0 = key[b] < m0 ? key[b] : m0;
                m0 = m1 < m0 ? m1 : m0;
                m2 = m3 < m2 ? m3 : m2;
                const uint64_t best = m2 < m0 ? m2 : m0;
                const uint32_t bits = (uint32_t)(best >> 32);
                float d2;
                memcpy(&d2, &bits, sizeof d2);
                if (best == UINT64_MAX || !(d2 < lim)) break;
                nb[k++] = (int)(uint32_t)best;
                key[(uint32_t)best] = UINT64_MAX;
            }
            const float vax = V[2 * a], vay = V[2 * a + 1], ra = radius[o + a];
            const float idt = inv_dt[o + a], itau = inv_tau[o + a];
            for (int i = 0; i < k; ++i) {
                const int b = nb[i];
                const int b_static = stat && stat[b];
                const float vbx = b_static ? 0.0f : V[2 * b], vby = b_static ? 0.0f : V[2 * b + 1];
                const float xx = P[2 * b] - ax, xy = P[2 * b + 1] - ay;
                const float nux = vax - vbx, nuy = vay - vby;
                const float d2 = xx * xx + xy * xy;
                const float R = radius[o + b] + ra, R2 = R * R;
                const int coll = d2 <= R2;
                const float inv = coll ? idt : itau;
                const float wx = nux - inv * xx, wy = nuy - inv * xy;
                const float wl2 = wx * wx + wy * wy, s = wx * xx + wy * xy;
                float dirx, diry, ux, uy;
                if (coll || (s < 0.0f && s * s > R2 * wl2)) {
                    const float wl = sqrtf(wl2);
                    const float zero = wl == 0.0f ? 1.0f : 0.0f;  /* coincident, equal velocities */
                    const float inv_wl = 1.0f / (wl + zero);
                    const float sgn = zero * (b > a ? 1.0f : -1.0f);
                    const float uwx = sgn + wx * inv_wl, uwy = wy * inv_wl;
                    const float c = R * inv - wl;
                    dirx = uwy; diry = -uwx;
                    ux = c * uwx; uy = c * uwy;
                } else {
                    const float leg = sqrtf(d2 - R2), inv_d2 = 1.0f / d2;
                    float ldx, ldy;
                    if (det(xx, xy, wx, wy) > 0.0f) {
                        ldx = (xx * leg - xy * R) * inv_d2;
                        ldy = (xx * R + xy * leg) * inv_d2;
                    } else {
                        ldx = -(xx * leg + xy * R) * inv_d2;
                        ldy = (xx * R - xy * leg) * inv_d2;
                    }
                    const float dp = nux * ldx + nuy * ldy;
                    dirx = ldx; diry = ldy;
                    ux = dp * ldx - nux; uy = dp * ldy - nuy;
                }
                const float share = (full && b_static) ? 1.0f : 0.5f;
                lines[i].px = vax + share * ux; lines[i].py = vay + share * uy;
                lines[i].dx = dirx; lines[i].dy = diry;
            }
            const int count = lp2(lines, k, vmax[o + a], O[2 * a], O[2 * a + 1], 0, res);
            if (count < k) lp3(lines, k, count, vmax[o + a], res, proj);
        }
    }
    free(lines); free(nb); free(key);
    return 0;
}
