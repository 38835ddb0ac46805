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

/* The first min(n, 16) of 16 lanes. */
static inline __mmask16 lanes(int64_t n) { return n >= 16 ? (__mmask16)0xffff : (__mmask16)((1u << n) - 1u); }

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
                if (left > 0) _mm256_mask_storeu_epi16(o, lanes(left), f32_to_bf16(v));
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

/* count float32 values from src to bfloat16 at dst. */
static void to_bf16(uint16_t* dst, const float* src, int64_t count) {
    for (int64_t c = 0; c < count; c += 16)
        _mm256_mask_storeu_epi16(dst + c, lanes(count - c), f32_to_bf16(_mm512_maskz_loadu_ps(lanes(count - c), src + c)));
}

/* Stage 1: the block's entity rows in bfloat16, absent rows 0 (what the first product reads). */
static void load_rows(const net_t* net, workspace_t* ws, const float* x, const uint8_t* present, int64_t R) {
    const int64_t F = net->input_dim, width = net->mlp1[0].kp;
    for (int64_t r = 0; r < R; ++r) {
        uint16_t* row = ws->x + r * ws->width;
        memset(row, 0, width * sizeof(uint16_t));
        if (present[r]) to_bf16(row, x + r * F, F);
    }
}

/* Stage 2: per state, g_m (the masked mean of g, summed in float32, rounded to bfloat16) times
   psi_alpha's g_m half: ws->term [S, W] float32, added to each entity row by the next product. */
static void global_term(const net_t* net, workspace_t* ws, const uint16_t* g, const uint8_t* present, int64_t S,
                        int64_t N) {
    const int64_t W = ws->width, g_dim = net->mlp1[net->n_mlp1 - 1].out;
    for (int64_t s = 0; s < S; ++s) {
        int64_t count = 0;
        for (int64_t i = 0; i < N; ++i) count += present[s * N + i] != 0;
        const __m512 inv = _mm512_set1_ps(1.0f / (float)(count > 0 ? count : 1));
        uint16_t* mean = ws->mean + s * W;
        memset(mean, 0, W * sizeof(uint16_t));
        for (int64_t c = 0; c < g_dim; c += 16) {
            const __mmask16 m = lanes(g_dim - c);
            __m512 sum = _mm512_setzero_ps();
            for (int64_t i = 0; i < N; ++i)
                if (present[s * N + i])
                    sum = _mm512_add_ps(sum, bf16_to_f32(_mm256_maskz_loadu_epi16(m, g + (s * N + i) * W + c)));
            _mm256_mask_storeu_epi16(mean + c, m, f32_to_bf16(_mm512_mul_ps(sum, inv)));
        }
    }
    epilogue_t term = {0};
    term.kind = STORE_F32; term.out = ws->term; term.out_ld = W;
    product(ws->mean, W, S, &net->att_m, &term);
}

/* Stage 3: psi_alpha on every row (its last hidden layer's epilogue computing the scores), then the
   masked softmax per state: ws->weight [S * N] (0 for absent rows; all 0 when none is present) and
   ws->weight_sum [S]. */
static void attention_weights(const net_t* net, workspace_t* ws, const uint16_t* g, const uint8_t* present,
                              int64_t S, int64_t N) {
    const int64_t W = ws->width, R = S * N;
    const layer_t* last = net->n_att_mid ? &net->att_mid[net->n_att_mid - 1] : &net->att_g;
    for (int64_t r = 0; r < R; ++r) ws->score[r] = net->att_head_b;
    epilogue_t score = {0};
    score.kind = SCORE; score.relu = 1; score.bias = last->b; score.head = net->att_head; score.score = ws->score;
    epilogue_t first = store(ws->h[0], W, &net->att_g, 1);
    if (net->with_global_state) {
        epilogue_t* takes_term = net->n_att_mid ? &first : &score;
        takes_term->addend = ws->term; takes_term->addend_ld = W; takes_term->group = N;
    }
    if (net->n_att_mid == 0) {
        product(g, W, R, &net->att_g, &score);
    } else {
        product(g, W, R, &net->att_g, &first);
        const uint16_t* hidden = run_chain(ws, net->att_mid, net->n_att_mid - 1, ws->h[0], R, NULL);
        product(hidden, W, R, last, &score);
    }

    for (int64_t s = 0; s < S; ++s) {
        const uint8_t* p = present + s * N;
        const float* sc = ws->score + s * N;
        float* w = ws->weight + s * N;
        float top = -INFINITY, total = 0.0f, sum = 0.0f;
        for (int64_t i = 0; i < N; ++i) if (p[i] && sc[i] > top) top = sc[i];
        for (int64_t i = 0; i < N; ++i) { w[i] = p[i] ? expf(sc[i] - top) : 0.0f; total += w[i]; }
        for (int64_t i = 0; i < N; ++i) { w[i] = total > 0.0f ? w[i] / total : 0.0f; sum += w[i]; }
        ws->weight_sum[s] = sum;
    }
}

/* Stage 4: the attention-weighted sum of psi_h's last hidden layer (its epilogue accumulating it in
   float32; of g itself when psi_h has one layer), rounded to bfloat16: ws->mean [S, W]. */
static void pool(const net_t* net, workspace_t* ws, uint16_t* g, int64_t S, int64_t N) {
    const int64_t W = ws->width, R = S * N, h_dim = net->mlp2_last.in;
    memset(ws->pooled, 0, S * W * sizeof(float));
    if (net->n_mlp2_hidden == 0) {
        for (int64_t r = 0; r < R; ++r) {
            if (ws->weight[r] == 0.0f) continue;
            float* p = ws->pooled + (r / N) * W;
            const __m512 w = _mm512_set1_ps(ws->weight[r]);
            for (int64_t c = 0; c < h_dim; c += 16) {
                const __mmask16 m = lanes(h_dim - c);
                const __m512 v = bf16_to_f32(_mm256_maskz_loadu_epi16(m, g + r * W + c));
                _mm512_mask_storeu_ps(p + c, m, _mm512_fmadd_ps(w, v, _mm512_maskz_loadu_ps(m, p + c)));
            }
        }
    } else {
        const layer_t* z = &net->mlp2_hidden[net->n_mlp2_hidden - 1];
        const uint16_t* hidden = run_chain(ws, net->mlp2_hidden, net->n_mlp2_hidden - 1, g, R, NULL);
        epilogue_t e = {0};
        e.kind = POOL; e.relu = 1; e.bias = z->b; e.row_weight = ws->weight;
        e.pooled = ws->pooled; e.pooled_ld = W; e.group = N;
        product(hidden, W, R, z, &e);
    }
    for (int64_t s = 0; s < S; ++s) {
        memset(ws->mean + s * W, 0, W * sizeof(uint16_t));
        to_bf16(ws->mean + s * W, ws->pooled + s * W, h_dim);
    }
}

/* Stage 5: per state, f_v on [robot, psi_h's last layer on the pooled vector]: value [S]. The robot's
   columns come from the state's first present row (row 0 when none is present), as robot_state
   reads them. */
static void state_values(const net_t* net, workspace_t* ws, const float* x, const uint8_t* present, int64_t S,
                         int64_t N, float* value) {
    const int64_t W = ws->width, rf = net->robot_features;
    for (int64_t s = 0; s < S; ++s) {
        int64_t first = 0;
        while (first < N && !present[s * N + first]) ++first;
        uint16_t* in = ws->state_in + s * W;
        memset(in, 0, W * sizeof(uint16_t));
        to_bf16(in, x + (s * N + (first < N ? first : 0)) * net->input_dim, rf);
    }
    epilogue_t crowd = {0};
    crowd.kind = STORE_BF16; crowd.bias = net->mlp2_last.b; crowd.bias_scale = ws->weight_sum;
    crowd.out = ws->state_in + rf; crowd.out_ld = W; crowd.out_cols = net->mlp2_last.out;
    crowd.out_width = round_up(rf + net->mlp2_last.out, 32) - rf;
    product(ws->mean, W, S, &net->mlp2_last, &crowd);

    const layer_t* last = &net->mlp3_hidden[net->n_mlp3_hidden - 1];
    const uint16_t* hidden = run_chain(ws, net->mlp3_hidden, net->n_mlp3_hidden - 1, ws->state_in, S, NULL);
    for (int64_t s = 0; s < S; ++s) value[s] = net->mlp3_head_b;
    epilogue_t head = {0};
    head.kind = SCORE; head.relu = 1; head.bias = last->b; head.head = net->mlp3_head; head.score = value;
    product(hidden, W, S, last, &head);
}

/* Values of a block's joint states [0, S): x [S, N, F] float32, present [S, N]. */
static void block(const net_t* net, workspace_t* ws, const float* x, const uint8_t* present, int64_t S, int64_t N,
                  float* value) {
    load_rows(net, ws, x, present, S * N);
    uint16_t* g = run_chain(ws, net->mlp1, net->n_mlp1, ws->x, S * N, ws->g); /* phi_g */
    if (net->with_global_state) global_term(net, ws, g, present, S, N);
    attention_weights(net, ws, g, present, S, N);
    pool(net, ws, g, S, N);
    state_values(net, ws, x, present, S, N, value);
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
        const int ready = workspace_init(&ws, net, block_states * N, block_states);
        if (ready) configure_tiles();
        /* every thread must reach the loop, ready or not */
#pragma omp for schedule(static)
        for (int64_t b = 0; b < blocks; ++b) {
            if (!ready) { failed = 1; continue; }
            const int64_t s0 = b * block_states, S = E - s0 < block_states ? E - s0 : block_states;
            block(net, &ws, x + s0 * N * net->input_dim, present + s0 * N, S, N, value + s0);
        }
        if (ready) _tile_release();
        workspace_free(&ws);
    }
    return failed ? -1 : 0;
}
