/* The SARL / EB-CADRL value network's bfloat16 inference, fused, on Intel AMX (see sarl_amx.py).

   One call values E joint states of N entity slots. The states run in blocks of a few joint states
   (about 432 entity rows), and each block goes through the whole network before the next one starts:
   its intermediates stay in the core's L2, and the work that the unfused graph did in separate
   memory-bound passes happens inside the matrix products' epilogues, on 16 x 16 float32 tiles while
   they are still in L1:

     - every layer's bias and ReLU, and the rounding of its output to bfloat16;
     - the per-state term of psi_alpha's first layer (the g_m half), added to each entity row;
     - the attention score head (a dot product with psi_alpha's last hidden layer, in float32);
     - the attention-weighted sum of psi_h's last hidden layer (float32 accumulation).

   Products: C (float32) = A (bfloat16, row-major, width padded to a multiple of 32) x W, W packed
   for the tile unit (VNNI pairs of k, see pack_vnni in sarl_amx.py), 2 x 2 tiles of 16 x 16 at a
   time. Every intermediate is rounded to bfloat16 where the unfused graph rounds it, and every sum
   the unfused graph does in float32 is float32 here too.
*/
#include <immintrin.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <sys/syscall.h>
#include <unistd.h>

#define ARCH_REQ_XCOMP_PERM 0x1023
#define XFEATURE_XTILEDATA 18

typedef struct {
    int64_t in, out;     /* real widths */
    int64_t kp, np;      /* K padded to 32, N padded to 16 */
    const uint16_t* w;   /* [np / 16][kp / 32][16][32] bfloat16 */
    const float* b;      /* [np] (zeros past out) or NULL */
} layer_t;

typedef struct {
    int64_t input_dim, robot_features, with_global_state;
    int64_t n_mlp1, n_att_mid, n_mlp2_hidden, n_mlp3_hidden;
    const layer_t* mlp1;        /* phi_g, ReLU after each */
    layer_t att_g, att_m;       /* psi_alpha's first layer: g_i half (with the bias), g_m half */
    const layer_t* att_mid;     /* psi_alpha's other hidden layers */
    const float* att_head;      /* [att hidden width] float32 */
    float att_head_b;
    const layer_t* mlp2_hidden; /* psi_h but its last layer */
    layer_t mlp2_last;          /* psi_h's last (linear) layer, on the weighted sum */
    const layer_t* mlp3_hidden; /* f_v but its last layer */
    const float* mlp3_head;     /* [f_v hidden width] float32 */
    float mlp3_head_b;
} net_t;

typedef struct {
    uint8_t palette, start;
    uint8_t reserved[14];
    uint16_t colsb[16];
    uint8_t rows[16];
} __attribute__((packed)) tile_config_t;

int ebc_amx_request(void) { return (int)syscall(SYS_arch_prctl, ARCH_REQ_XCOMP_PERM, XFEATURE_XTILEDATA); }

static inline int64_t round_up(int64_t x, int64_t m) { return (x + m - 1) / m * m; }

static void configure_tiles(void) {
    tile_config_t c;
    memset(&c, 0, sizeof c);
    c.palette = 1;
    for (int t = 0; t < 8; ++t) { c.colsb[t] = 64; c.rows[t] = 16; }
    _tile_loadconfig(&c);
}

/* ---------------------------------------------------------------------------------- bfloat16 */

static inline __m512 bf16_to_f32(__m256i v) {
    return _mm512_castsi512_ps(_mm512_slli_epi32(_mm512_cvtepu16_epi32(v), 16));
}
static inline __m256i f32_to_bf16(__m512 v) { return (__m256i)_mm512_cvtneps_pbh(v); }
/* v rounded to bfloat16 and back: the value the unfused graph stores */
static inline __m512 round_bf16(__m512 v) { return bf16_to_f32(f32_to_bf16(v)); }

/* ---------------------------------------------------------------------------------- epilogues */

enum { STORE_BF16, STORE_F32, SCORE, POOL };

typedef struct {
    int kind, relu;
    const float* bias;      /* [np] or NULL */
    const float* bias_scale;/* bias * bias_scale[row] when set (psi_h's last bias times sum w) */
    const float* addend;    /* addend[row / group][col], ld addend_ld (psi_alpha's g_m term) */
    int64_t addend_ld, group;
    void* out;              /* STORE_*: out[row][col], ld out_ld, cols [out_cols, out_width) zeroed */
    int64_t out_ld, out_cols, out_width;
    const float* head;      /* SCORE: score[row] += sum_c bf16(act[c]) * head[c] */
    float* score;
    const float* row_weight;/* POOL: pooled[row / group][c] += row_weight[row] * bf16(act[c]) */
    float* pooled;
    int64_t pooled_ld;
} epilogue_t;

/* Tiles' float32 results in tile[32][32] for rows [r0, r1) x cols [c0, c0 + 16 * nt). */
static void run_epilogue(const epilogue_t* e, const float* tile, int64_t r0, int64_t r1, int64_t c0, int nt) {
    const __m512 zero = _mm512_setzero_ps();
    for (int64_t r = r0; r < r1; ++r) {
        const float* t = tile + (r - r0) * 32;
        if (e->kind == POOL && e->row_weight[r] == 0.0f) continue; /* absent entity: adds exactly 0 */
        __m512 dot = zero;
        for (int j = 0; j < nt; ++j) {
            const int64_t c = c0 + 16 * j;
            __m512 v = _mm512_loadu_ps(t + 16 * j);
            if (e->bias) {
                __m512 b = _mm512_loadu_ps(e->bias + c);
                v = e->bias_scale ? _mm512_fmadd_ps(b, _mm512_set1_ps(e->bias_scale[r]), v) : _mm512_add_ps(v, b);
            }
            if (e->addend) v = _mm512_add_ps(v, _mm512_loadu_ps(e->addend + (r / e->group) * e->addend_ld + c));
            if (e->relu) v = _mm512_max_ps(v, zero);
            switch (e->kind) {
            case STORE_BF16: {
                uint16_t* o = (uint16_t*)e->out + r * e->out_ld + c;
                const int64_t left = e->out_width - c;
                if (left >= 16) _mm256_storeu_si256((__m256i*)o, f32_to_bf16(v));
                else if (left > 0) _mm256_mask_storeu_epi16(o, (__mmask16)((1u << left) - 1u), f32_to_bf16(v));
                break;
            }
            case STORE_F32:
                _mm512_storeu_ps((float*)e->out + r * e->out_ld + c, v);
                break;
            case SCORE:
                dot = _mm512_fmadd_ps(round_bf16(v), _mm512_loadu_ps(e->head + c), dot);
                break;
            case POOL: {
                float* p = e->pooled + (r / e->group) * e->pooled_ld + c;
                _mm512_storeu_ps(p, _mm512_fmadd_ps(_mm512_set1_ps(e->row_weight[r]), round_bf16(v), _mm512_loadu_ps(p)));
                break;
            }
            }
        }
        if (e->kind == SCORE) e->score[r] += _mm512_reduce_add_ps(dot);
    }
}

/* The bfloat16 columns [out_cols, out_width) of rows [0, rows) set to 0: the next product's K padding. */
static void zero_padding(const epilogue_t* e, int64_t rows) {
    if (e->kind != STORE_BF16) return;
    for (int64_t r = 0; r < rows; ++r)
        for (int64_t c = round_up(e->out_cols, 16); c < e->out_width; ++c) ((uint16_t*)e->out)[r * e->out_ld + c] = 0;
}

/* ------------------------------------------------------------------------------------ products */

/* a [rows(padded to 32), lda] bfloat16 times layer l, each 32 x 32 block through the epilogue. */
static void product(const uint16_t* a, int64_t lda, int64_t rows, const layer_t* l, const epilogue_t* e) {
    float tile[32 * 32] __attribute__((aligned(64)));
    const int64_t kt = l->kp / 32;
    for (int64_t m = 0; m < rows; m += 32) {
        const int two_rows = rows - m > 16;
        const uint16_t* a0 = a + m * lda;
        const uint16_t* a1 = a0 + 16 * lda;
        for (int64_t n = 0; n < l->np; n += 32) {
            const int nt = l->np - n > 16 ? 2 : 1;
            const uint16_t* w0 = l->w + (n / 16) * kt * 512;
            const uint16_t* w1 = w0 + kt * 512;
            _tile_zero(0); _tile_zero(1); _tile_zero(2); _tile_zero(3);
            if (two_rows && nt == 2) {
                for (int64_t k = 0; k < kt; ++k) {
                    _tile_loadd(4, a0 + 32 * k, lda * 2);
                    _tile_loadd(6, w0 + 512 * k, 64);
                    _tile_dpbf16ps(0, 4, 6);
                    _tile_loadd(7, w1 + 512 * k, 64);
                    _tile_dpbf16ps(1, 4, 7);
                    _tile_loadd(5, a1 + 32 * k, lda * 2);
                    _tile_dpbf16ps(2, 5, 6);
                    _tile_dpbf16ps(3, 5, 7);
                }
            } else {
                for (int64_t k = 0; k < kt; ++k) {
                    _tile_loadd(4, a0 + 32 * k, lda * 2);
                    _tile_loadd(6, w0 + 512 * k, 64);
                    _tile_dpbf16ps(0, 4, 6);
                    if (nt == 2) { _tile_loadd(7, w1 + 512 * k, 64); _tile_dpbf16ps(1, 4, 7); }
                    if (two_rows) { _tile_loadd(5, a1 + 32 * k, lda * 2); _tile_dpbf16ps(2, 5, 6); }
                }
            }
            _tile_stored(0, tile, 128);
            if (nt == 2) _tile_stored(1, tile + 16, 128);
            if (two_rows) _tile_stored(2, tile + 16 * 32, 128);
            if (two_rows && nt == 2) _tile_stored(3, tile + 16 * 32 + 16, 128);
            run_epilogue(e, tile, m, rows < m + 32 ? rows : m + 32, n, nt);
        }
    }
    zero_padding(e, rows);
}

static epilogue_t store(void* out, int64_t ld, const layer_t* l, int relu) {
    epilogue_t e = {0};
    e.kind = STORE_BF16; e.relu = relu; e.bias = l->b;
    e.out = out; e.out_ld = ld; e.out_cols = l->out; e.out_width = round_up(l->out, 32);
    return e;
}

/* ------------------------------------------------------------------------------------ one block */

typedef struct {
    uint16_t *x, *h[2], *g, *mean, *state_in;
    float *term, *score, *weight, *pooled, *weight_sum;
    int64_t width, rows_cap, states_cap;
} workspace_t;

static int64_t widest(const net_t* net) {
    int64_t w = round_up(net->input_dim, 32);
#define WIDEN(l) do { int64_t o = round_up((l).out, 32); if (o > w) w = o; if ((l).kp > w) w = (l).kp; } while (0)
    for (int64_t i = 0; i < net->n_mlp1; ++i) WIDEN(net->mlp1[i]);
    WIDEN(net->att_g);
    WIDEN(net->att_m);
    for (int64_t i = 0; i < net->n_att_mid; ++i) WIDEN(net->att_mid[i]);
    for (int64_t i = 0; i < net->n_mlp2_hidden; ++i) WIDEN(net->mlp2_hidden[i]);
    WIDEN(net->mlp2_last);
    for (int64_t i = 0; i < net->n_mlp3_hidden; ++i) WIDEN(net->mlp3_hidden[i]);
#undef WIDEN
    return w;
}

static int workspace_init(workspace_t* ws, const net_t* net, int64_t rows, int64_t states) {
    memset(ws, 0, sizeof *ws);
    ws->width = widest(net);
    ws->rows_cap = round_up(rows, 32);
    ws->states_cap = round_up(states, 32);
    const int64_t rw = ws->rows_cap * ws->width, sw = ws->states_cap * ws->width;
    const size_t bf = sizeof(uint16_t), f = sizeof(float);
    /* calloc: the rows past a block's last row are read by the tile loads (their results dropped) */
    ws->x = calloc(rw, bf); ws->h[0] = calloc(rw, bf); ws->h[1] = calloc(rw, bf); ws->g = calloc(rw, bf);
    ws->mean = calloc(sw, bf); ws->state_in = calloc(sw, bf);
    ws->term = calloc(sw, f); ws->pooled = calloc(sw, f);
    ws->score = calloc(ws->rows_cap, f); ws->weight = calloc(ws->rows_cap, f); ws->weight_sum = calloc(ws->states_cap, f);
    return ws->x && ws->h[0] && ws->h[1] && ws->g && ws->mean && ws->state_in && ws->term && ws->pooled &&
           ws->score && ws->weight && ws->weight_sum;
}

static void workspace_free(workspace_t* ws) {
    free(ws->x); free(ws->h[0]); free(ws->h[1]); free(ws->g); free(ws->mean); free(ws->state_in);
    free(ws->term); free(ws->pooled); free(ws->score); free(ws->weight); free(ws->weight_sum);
}

/* `count` layers from `in` (ld ws->width), ReLU after each, alternating between the two scratch
   buffers (the last output into `out` when given); returns the buffer that holds the output. */
static uint16_t* run_chain(workspace_t* ws, const layer_t* layers, int64_t count, uint16_t* in, int64_t rows,
                           uint16_t* out) {
    for (int64_t i = 0; i < count; ++i) {
        uint16_t* dst = out && i == count - 1 ? out : ws->h[in == ws->h[0]];
        epilogue_t e = store(dst, ws->width, &layers[i], 1);
        product(in, ws->width, rows, &layers[i], &e);
        in = dst;
    }
    return in;
}

/* Values of joint states [0, S) of a block: x [S, N, F] float32, present [S, N]. */
static void block(const net_t* net, workspace_t* ws, const float* x, const uint8_t* present, int64_t S, int64_t N,
                  float* value) {
    const int64_t F = net->input_dim, W = ws->width, R = S * N;

    /* inputs in bfloat16, absent rows 0; the robot's columns from each state's first present row */
    const int64_t x_width = net->mlp1[0].kp; /* what the first product reads */
    for (int64_t r = 0; r < R; ++r) {
        uint16_t* row = ws->x + r * W;
        memset(row, 0, x_width * sizeof(uint16_t));
        if (!present[r]) continue;
        for (int64_t c = 0; c < F; c += 16) {
            const __mmask16 m = F - c >= 16 ? 0xffff : (__mmask16)((1u << (F - c)) - 1u);
            _mm256_mask_storeu_epi16(row + c, m, f32_to_bf16(_mm512_maskz_loadu_ps(m, x + r * F + c)));
        }
    }

    /* phi_g */
    uint16_t* g = run_chain(ws, net->mlp1, net->n_mlp1, ws->x, R, ws->g);
    const int64_t g_dim = net->mlp1[net->n_mlp1 - 1].out;

    /* g_m (masked mean, float32 sum, rounded to bfloat16) and its term of psi_alpha's first layer */
    const layer_t* att_last = net->n_att_mid ? &net->att_mid[net->n_att_mid - 1] : &net->att_g;
    epilogue_t first = store(NULL, W, &net->att_g, 1);
    if (net->with_global_state) {
        for (int64_t s = 0; s < S; ++s) {
            int64_t count = 0;
            for (int64_t i = 0; i < N; ++i) count += present[s * N + i] != 0;
            const float inv = 1.0f / (float)(count > 0 ? count : 1);
            uint16_t* mean = ws->mean + s * W;
            memset(mean, 0, W * sizeof(uint16_t));
            for (int64_t c = 0; c < g_dim; c += 16) {
                const __mmask16 m = g_dim - c >= 16 ? 0xffff : (__mmask16)((1u << (g_dim - c)) - 1u);
                __m512 sum = _mm512_setzero_ps();
                for (int64_t i = 0; i < N; ++i)
                    if (present[s * N + i])
                        sum = _mm512_add_ps(sum, bf16_to_f32(_mm256_maskz_loadu_epi16(m, g + (s * N + i) * W + c)));
                _mm256_mask_storeu_epi16(mean + c, m, f32_to_bf16(_mm512_mul_ps(sum, _mm512_set1_ps(inv))));
            }
        }
        epilogue_t t = {0};
        t.kind = STORE_F32; t.out = ws->term; t.out_ld = W;
        product(ws->mean, W, S, &net->att_m, &t);
        first.addend = ws->term; first.addend_ld = W; first.group = N;
    }

    /* psi_alpha, its last hidden layer's epilogue scoring each row */
    for (int64_t r = 0; r < R; ++r) ws->score[r] = net->att_head_b;
    epilogue_t score = {0};
    score.kind = SCORE; score.relu = 1; score.bias = att_last->b; score.head = net->att_head; score.score = ws->score;
    if (net->n_att_mid == 0) {
        score.addend = first.addend; score.addend_ld = first.addend_ld; score.group = first.group;
        product(g, W, R, &net->att_g, &score);
    } else {
        first.out = ws->h[0];
        product(g, W, R, &net->att_g, &first);
        uint16_t* hidden = run_chain(ws, net->att_mid, net->n_att_mid - 1, ws->h[0], R, NULL);
        product(hidden, W, R, att_last, &score);
    }

    /* masked softmax over each state's present rows (weights 0 when none is present) */
    for (int64_t s = 0; s < S; ++s) {
        const uint8_t* p = present + s * N;
        float* w = ws->weight + s * N;
        const float* sc = ws->score + s * N;
        float top = -INFINITY, total = 0.0f;
        for (int64_t i = 0; i < N; ++i) if (p[i] && sc[i] > top) top = sc[i];
        for (int64_t i = 0; i < N; ++i) { w[i] = p[i] ? expf(sc[i] - top) : 0.0f; total += w[i]; }
        float wsum = 0.0f;
        for (int64_t i = 0; i < N; ++i) { w[i] = total > 0.0f ? w[i] / total : 0.0f; wsum += w[i]; }
        ws->weight_sum[s] = wsum;
    }

    /* psi_h's hidden layers, the last one's epilogue accumulating the weighted sum */
    const int64_t h_dim = net->mlp2_last.in;
    memset(ws->pooled, 0, S * W * sizeof(float));
    if (net->n_mlp2_hidden == 0) {
        for (int64_t r = 0; r < R; ++r) {
            if (ws->weight[r] == 0.0f) continue;
            float* p = ws->pooled + (r / N) * W;
            for (int64_t c = 0; c < h_dim; ++c) {
                uint32_t bits = (uint32_t)g[r * W + c] << 16;
                float v;
                memcpy(&v, &bits, 4);
                p[c] += ws->weight[r] * v;
            }
        }
    } else {
        const layer_t* z_layer = &net->mlp2_hidden[net->n_mlp2_hidden - 1];
        uint16_t* hidden = run_chain(ws, net->mlp2_hidden, net->n_mlp2_hidden - 1, g, R, NULL);
        epilogue_t pool = {0};
        pool.kind = POOL; pool.relu = 1; pool.bias = z_layer->b; pool.row_weight = ws->weight;
        pool.pooled = ws->pooled; pool.pooled_ld = W; pool.group = N;
        product(hidden, W, R, z_layer, &pool);
    }

    /* per state: [robot, psi_h's last layer on the pooled vector] through f_v */
    const int64_t rf = net->robot_features;
    for (int64_t s = 0; s < S; ++s) {
        uint16_t* mean = ws->mean + s * W; /* the pooled vector in bfloat16, as the unfused graph rounds it */
        memset(mean, 0, W * sizeof(uint16_t));
        for (int64_t c = 0; c < h_dim; c += 16) {
            const __mmask16 m = h_dim - c >= 16 ? 0xffff : (__mmask16)((1u << (h_dim - c)) - 1u);
            _mm256_mask_storeu_epi16(mean + c, m, f32_to_bf16(_mm512_maskz_loadu_ps(m, ws->pooled + s * W + c)));
        }
        uint16_t* in = ws->state_in + s * W;
        memset(in, 0, W * sizeof(uint16_t));
        /* the robot's columns from the first present row (row 0 when none is present), in bfloat16 */
        int64_t first_row = 0;
        while (first_row < N && !present[s * N + first_row]) ++first_row;
        if (first_row == N) first_row = 0;
        const float* robot = x + (s * N + first_row) * F;
        for (int64_t c = 0; c < rf; c += 16) {
            const __mmask16 m = rf - c >= 16 ? 0xffff : (__mmask16)((1u << (rf - c)) - 1u);
            _mm256_mask_storeu_epi16(in + c, m, f32_to_bf16(_mm512_maskz_loadu_ps(m, robot + c)));
        }
    }
    epilogue_t crowd = {0};
    crowd.kind = STORE_BF16; crowd.bias = net->mlp2_last.b; crowd.bias_scale = ws->weight_sum;
    crowd.out = ws->state_in + rf; crowd.out_ld = W; crowd.out_cols = net->mlp2_last.out;
    crowd.out_width = round_up(rf + net->mlp2_last.out, 32) - rf;
    product(ws->mean, W, S, &net->mlp2_last, &crowd);

    const layer_t* v_last = &net->mlp3_hidden[net->n_mlp3_hidden - 1];
    uint16_t* hidden = run_chain(ws, net->mlp3_hidden, net->n_mlp3_hidden - 1, ws->state_in, S, NULL);
    for (int64_t s = 0; s < S; ++s) value[s] = net->mlp3_head_b;
    epilogue_t head = {0};
    head.kind = SCORE; head.relu = 1; head.bias = v_last->b; head.head = net->mlp3_head; head.score = value;
    product(hidden, W, S, v_last, &head);
}

/* value [E] of features x [E, N, F] (float32) and present [E, N]; blocks of block_states joint
   states over `threads` OpenMP threads. Returns 0, or -1 when a workspace cannot be allocated. */
int ebc_sarl_forward(const net_t* net, const float* x, const uint8_t* present, int64_t E, int64_t N,
                     float* value, int64_t block_states, int threads) {
    const int64_t blocks = (E + block_states - 1) / block_states;
    int failed = 0;
#pragma omp parallel num_threads(threads) reduction(| : failed)
    {
        workspace_t ws;
        if (!workspace_init(&ws, net, block_states * N, block_states)) {
            failed = 1;
        } else {
            configure_tiles();
#pragma omp for schedule(static)
            for (int64_t b = 0; b < blocks; ++b) {
                const int64_t s0 = b * block_states, S = E - s0 < block_states ? E - s0 : block_states;
                block(net, &ws, x + s0 * N * net->input_dim, present + s0 * N, S, N, value + s0);
            }
            _tile_release();
        }
        workspace_free(&ws);
    }
    return failed ? -1 : 0;
}
