/* CLF-CBF-QP (eq. QPFilter): dual active-set solver on the least-distance
 * form, with the two-phase fallback documented in safeyaw/qp.h.
 *
 * Speed (exact up to rounding, the optimum does not depend on them): 1/|A_k|
 * and the unit slack c_k = (b_k - A_k . mu_d)/|A_k| are computed once per
 * solve, in the validation loop (rows of unit length to SY_QP_UNIT_TOL, as from
 * sy_cbf_row, keep their scale: the same row); every phase's CBF rows are an
 * affine map of them (no per-row setup per phase), and a row's unit LDP row
 * is formed only when it enters the working set; the first pass of the direct
 * solve (u = 0, equal weights) takes the row of least c_k from that loop; a
 * CBF row whose c_k exceeds the largest value its unit row can take at u is
 * skipped unevaluated (far obstacles cost one compare per pass); y = R^-T d_W
 * and u = Q y are updated column by column; the fallback phases start from
 * the previous phase's working set (rows with negative multipliers leave at
 * the first pass): phase 1 with the row of the Farkas certificate added,
 * phase 2 from phase 1's CBF rows only (its box corner rows, dependent in the
 * (mu, delta) space, are re-added as violated) and with the CLF row when mu1
 * violates it (delta > 0 near mu1).
 */
#include "safeyaw/qp.h"

#include <math.h>
#include <stdint.h>
#include <string.h>

#include "compiler.h"

_Static_assert(sizeof(sy_qp_work_t) <= SY_QP_WORK_BUDGET_BYTES,
               "sy_qp_work_t outgrew its budget (qp.h)");

/* Row layout of the LDP, for N CBF rows. */
#define ROW_CLF(n)      (n)
#define ROW_UPPER(n, j) ((n) + 1 + (j))
#define ROW_LOWER(n, j) ((n) + 4 + (j))
#define ROW_DELTA(n)    ((n) + 7)

SY_INLINE int qp_finite(float x)
{
    return fabsf(x) <= FLT_MAX; /* false for NaN */
}

/* SY_OK, SY_ERR_NONFINITE or SY_ERR_RANGE for n values bounded by bound. */
static sy_status_t qp_check(const float *v, int n, float bound)
{
    int i;
    for (i = 0; i < n; i++) {
        if (!qp_finite(v[i])) {
            return SY_ERR_NONFINITE;
        }
    }
    for (i = 0; i < n; i++) {
        if (fabsf(v[i]) > bound) {
            return SY_ERR_RANGE;
        }
    }
    return SY_OK;
}

/* The input rules of qp.h, the one statement of them: the status of the first one
 * broken, SY_OK if none. sy_qp_solve calls it only for inputs its cheap screens
 * (qp_scalars_ok, qp_rows' sums) do not pass; those test sufficient conditions
 * for these rules, never weaker ones (tests/test_qp_validation.py breaks each rule
 * alone, tests/fuzz/fuzz_qp.c all at once). */
static sy_status_t qp_validate(const sy_qp_problem_t *p, const sy_qp_settings_t *settings)
{
    sy_status_t st;
    int j;
    if (p->n_cbf < 0 || p->n_cbf > SY_MAX_OBSTACLES) {
        return SY_ERR_COUNT;
    }
    if (settings->max_iter < 1 || settings->max_iter > SY_QP_MAX_ITER_CAP) {
        return SY_ERR_RANGE;
    }
    /* Non-finite values first, then magnitudes, so NaN always reads as NaN. */
    {
        const float *groups[8];
        int sizes[8];
        int g;
        groups[0] = &p->a_cbf[0][0];
        sizes[0] = 3 * p->n_cbf;
        groups[1] = p->b_cbf;
        sizes[1] = p->n_cbf;
        groups[2] = p->a_clf;
        sizes[2] = 3;
        groups[3] = &p->b_clf;
        sizes[3] = 1;
        groups[4] = p->mu_d;
        sizes[4] = 3;
        groups[5] = p->mu_min;
        sizes[5] = 3;
        groups[6] = p->mu_max;
        sizes[6] = 3;
        groups[7] = p->h_diag;
        sizes[7] = 3;
        for (g = 0; g < 8; g++) {
            if (qp_check(groups[g], sizes[g], FLT_MAX) != SY_OK) {
                return SY_ERR_NONFINITE;
            }
        }
        if (!qp_finite(p->xi)) {
            return SY_ERR_NONFINITE;
        }
        for (g = 0; g < 7; g++) {
            st = qp_check(groups[g], sizes[g], SY_QP_MAX_ABS);
            if (st != SY_OK) {
                return st;
            }
        }
    }
    for (j = 0; j < 3; j++) {
        if (!(p->h_diag[j] >= SY_QP_WEIGHT_MIN && p->h_diag[j] <= SY_QP_WEIGHT_MAX)) {
            return SY_ERR_RANGE;
        }
        if (!(p->mu_min[j] <= p->mu_max[j])) {
            return SY_ERR_RANGE;
        }
    }
    if (!(p->xi >= SY_QP_WEIGHT_MIN && p->xi <= SY_QP_WEIGHT_MAX)) {
        return SY_ERR_RANGE;
    }
    {
        float hmin = p->h_diag[0], hmax = p->h_diag[0];
        for (j = 1; j < 3; j++) {
            hmin = p->h_diag[j] < hmin ? p->h_diag[j] : hmin;
            hmax = p->h_diag[j] > hmax ? p->h_diag[j] : hmax;
        }
        if (hmax > SY_QP_H_RATIO_MAX * hmin) {
            return SY_ERR_RANGE;
        }
    }
    return SY_OK;
}

/* The bit pattern of *x (for the weight checks below). */
SY_INLINE uint32_t qp_bits(const float *x)
{
    uint32_t u;
    memcpy(&u, x, sizeof u);
    return u;
}

/* sum |x_i|: NaN or inf for any non-finite x_i. */
SY_INLINE float qp_abs_sum(const float *x, int n)
{
    float s = 0.0f;
    int i;
    SY_UNROLL(3)
    for (i = 0; i < n; i++) {
        s += fabsf(x[i]);
    }
    return s;
}

/* Top bit set unless lo <= *x <= hi, for bit patterns of positive finite
 * bounds (positive floats order as their bit patterns): negative x (sign
 * bit) fails one of the two differences, NaN too. */
SY_INLINE uint32_t qp_outside(const float *x, uint32_t lo_bits, uint32_t hi_bits)
{
    const uint32_t b = qp_bits(x);
    return (b - lo_bits) | (hi_bits - b);
}

/* The checks of qp_validate on everything but the CBF rows, without early
 * exits: 1 if they pass. 0 when one fails or the bounded values are large
 * together (their sum above 1e6): then qp_validate decides. */
static int qp_scalars_ok(const sy_qp_problem_t *p, const sy_qp_settings_t *settings)
{
    static const float bounds[2] = {SY_QP_WEIGHT_MIN, SY_QP_WEIGHT_MAX};
    const uint32_t w_min = qp_bits(&bounds[0]), w_max = qp_bits(&bounds[1]);
    const float *h = p->h_diag;
    /* Every |x| <= 1e6 when their sum is (false for NaN and inf); a larger sum
     * of valid values only takes the slow path (qp_validate). */
    const float size = qp_abs_sum(p->a_clf, 3) + fabsf(p->b_clf) + qp_abs_sum(p->mu_d, 3) +
                       qp_abs_sum(p->mu_min, 3) + qp_abs_sum(p->mu_max, 3);
    uint32_t flags = qp_outside(&p->xi, w_min, w_max) | qp_outside(&h[0], w_min, w_max) |
                     qp_outside(&h[1], w_min, w_max) | qp_outside(&h[2], w_min, w_max);
    float hmin = h[0] < h[1] ? h[0] : h[1], hmax = h[0] < h[1] ? h[1] : h[0];
    int ok = (unsigned)p->n_cbf <= SY_MAX_OBSTACLES &&
             (unsigned)settings->max_iter - 1u < SY_QP_MAX_ITER_CAP && !(flags >> 31) &&
             size <= SY_QP_MAX_ABS;
    hmin = h[2] < hmin ? h[2] : hmin;
    hmax = h[2] > hmax ? h[2] : hmax;
    ok &= (p->mu_min[0] <= p->mu_max[0]) & (p->mu_min[1] <= p->mu_max[1]) &
          (p->mu_min[2] <= p->mu_max[2]);
    return ok && hmax <= SY_QP_H_RATIO_MAX * hmin;
}

SY_INLINE float qp_dot4(const float *a, const float *b)
{
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3];
}

SY_INLINE float qp_norm4(const float *v)
{
    return sqrtf(qp_dot4(v, v));
}

SY_INLINE float qp_max(float a, float b)
{
    return a > b ? a : b;
}

SY_INLINE float qp_clamp(float x, float lo, float hi)
{
    return x < lo ? lo : (x > hi ? hi : x);
}

/* 1 if CBF row a (slack = b - a . mu_d, size = |b| + |a . mu_d|) is violated
 * everywhere in the box beyond the rounding of its terms: the minimum over the
 * box of a . (mu - mu_d), taken per coordinate, exceeds the slack. */
static int qp_box_infeasible(const sy_qp_problem_t *p, const float *a, float slack, float size)
{
    float lowest = 0.0f;
    int j;
    SY_UNROLL(3)
    for (j = 0; j < 3; j++) {
        const float lo = a[j] * (p->mu_min[j] - p->mu_d[j]);
        const float hi = a[j] * (p->mu_max[j] - p->mu_d[j]);
        lowest += lo < hi ? lo : hi;
        size += fabsf(lo) + fabsf(hi);
    }
    return lowest - slack > SY_QP_TOL_BOX * size;
}

/* The fixed rows of a phase (0 CLF, 1-3 upper box, 4-6 lower box, 7 delta):
 * the CLF row and delta >= 0 only in the main phases (clf = 1; clf_inv = 0 marks
 * them unused). The CLF row g . x <= b_clf, g = (a_clf, -1), has unit row
 * (g .* xs)/s and d = (b_clf - g . x0)/s with s = 1/clf_inv = |g .* xs| > 0; the
 * box and delta rows are +-e_j (qp_row), scale xs_j, d = (+-bound -+ x0_j) /
 * xs_j. */
static void qp_set_fixed(sy_qp_work_t *ws, const sy_qp_problem_t *p, int clf)
{
    int j;
    ws->clf_inv = 0.0f;
    ws->dfix[ROW_CLF(0)] = 0.0f;
    if (clf) {
        /* |v| stays within float range: |g| <= 1e6 and xs <= 1e3 (input limits). */
        const float *g = p->a_clf;
        const float v0 = g[0] * ws->xs[0], v1 = g[1] * ws->xs[1], v2 = g[2] * ws->xs[2];
        const float v3 = -ws->xs[3];
        const float sc = sqrtf(v0 * v0 + v1 * v1 + v2 * v2 + v3 * v3), inv = 1.0f / sc;
        ws->clf_inv = inv;
        ws->mclf[0] = v0 * inv;
        ws->mclf[1] = v1 * inv;
        ws->mclf[2] = v2 * inv;
        ws->mclf[3] = v3 * inv;
        ws->dfix[ROW_CLF(0)] =
            (p->b_clf - (g[0] * ws->x0[0] + g[1] * ws->x0[1] + g[2] * ws->x0[2] - ws->x0[3])) * inv;
    }
    SY_UNROLL(3)
    for (j = 0; j < 3; j++) {
        const float inv = ws->sh[j]; /* 1 / xs_j */
        ws->dfix[ROW_UPPER(0, j)] = (p->mu_max[j] - ws->x0[j]) * inv;
        ws->dfix[ROW_LOWER(0, j)] = (ws->x0[j] - p->mu_min[j]) * inv;
    }
    ws->dfix[ROW_DELTA(0)] = 0.0f; /* x0_4 = 0 */
}

/* The original problem with every non-null CBF row relaxed by |A_k| relax:
 * rho_k = |A_k|/|A_k .* xs|, computed once (first = 1) and only for unequal
 * weights (equal weights: rho_k = sqrt(h_0) for every row). */
static void qp_setup_main(sy_qp_work_t *ws, const sy_qp_problem_t *p, float relax, int first)
{
    const float sh0 = sqrtf(p->h_diag[0]), xs0 = 1.0f / sh0;
    const int iso = p->h_diag[1] == p->h_diag[0] && p->h_diag[2] == p->h_diag[0];
    int k, j;
    SY_UNROLL(3)
    for (j = 0; j < 3; j++) {
        ws->x0[j] = p->mu_d[j];
        ws->sh[j] = sh0;
        ws->xs[j] = xs0;
    }
    for (j = 1; j < 3 && !iso; j++) {
        ws->sh[j] = sqrtf(p->h_diag[j]);
        ws->xs[j] = 1.0f / ws->sh[j];
    }
    ws->x0[3] = 0.0f;
    ws->sh[3] = sqrtf(p->xi);
    ws->xs[3] = 1.0f / ws->sh[3];
    ws->g4 = 0.0f;
    ws->beta = relax;
    ws->rho0 = iso ? sh0 : 0.0f;
    for (k = 0; first && !iso && k < p->n_cbf; k++) {
        const float *a = p->a_cbf[k];
        const float v0 = a[0] * ws->xs[0], v1 = a[1] * ws->xs[1], v2 = a[2] * ws->xs[2];
        if (ws->inv[k] > 0.0f) {
            ws->rho[k] = 1.0f / (sqrtf(v0 * v0 + v1 * v1 + v2 * v2) * ws->inv[k]);
        }
    }
    qp_set_fixed(ws, p, 1);
}

/* Phase 1: min 1/2 |mu - mu_d|^2 + 1/2 (t + lift)^2 s.t. A_k mu - |A_k| t <= b_k
 * (n_k mu - t <= c_k), box: rho_k = |(n_k, -1)|^-1 = sqrt(1/2). */
static void qp_setup_phase1(sy_qp_work_t *ws, const sy_qp_problem_t *p, float lift)
{
    int j;
    SY_UNROLL(4)
    for (j = 0; j < 4; j++) {
        ws->x0[j] = j < 3 ? p->mu_d[j] : -lift;
        ws->xs[j] = 1.0f;
        ws->sh[j] = 1.0f;
    }
    ws->g4 = -1.0f;
    ws->beta = -lift;
    ws->rho0 = sqrtf(0.5f);
    qp_set_fixed(ws, p, 0);
}

/* Scale rho_k of CBF row i in the current phase. */
SY_INLINE float qp_rho(const sy_qp_work_t *ws, int i)
{
    return ws->rho0 > 0.0f ? ws->rho0 : ws->rho[i];
}

/* Unit LDP row i of the current phase. */
SY_INLINE void qp_row(const sy_qp_work_t *ws, const sy_qp_problem_t *p, int i, float *m)
{
    int j;
    if (i < p->n_cbf) {
        const float *a = p->a_cbf[i];
        const float r = qp_rho(ws, i);
        const float rs = r * ws->inv[i];
        SY_UNROLL(3)
        for (j = 0; j < 3; j++) {
            m[j] = a[j] * ws->xs[j] * rs;
        }
        m[3] = ws->g4 * r;
    } else {
        const int f = i - p->n_cbf;
        SY_UNROLL(4)
        for (j = 0; j < 4; j++) {
            m[j] = f == ROW_CLF(0) ? ws->mclf[j] : 0.0f;
        }
        if (f >= ROW_DELTA(0)) {
            m[3] = -1.0f;
        } else if (f >= ROW_LOWER(0, 0)) {
            m[f - ROW_LOWER(0, 0)] = -1.0f;
        } else if (f >= ROW_UPPER(0, 0)) {
            m[f - ROW_UPPER(0, 0)] = 1.0f;
        }
    }
}

/* LDP right-hand side of row i of the current phase. */
SY_INLINE float qp_rhs(const sy_qp_work_t *ws, const sy_qp_problem_t *p, int i)
{
    return i < p->n_cbf ? qp_rho(ws, i) * (ws->c[i] + ws->beta) : ws->dfix[i - p->n_cbf];
}

/* 1 if row i exists in the current phase. */
static int qp_row_used(const sy_qp_work_t *ws, const sy_qp_problem_t *p, int i)
{
    const int f = i - p->n_cbf;
    return f < 0 ? ws->inv[i] > 0.0f : (f != ROW_CLF(0) && f != ROW_DELTA(0)) || ws->clf_inv > 0.0f;
}

/* Orthogonalise v_in against q[0..n-1]: v = residual, r_col = Q^T v_in; the
 * second pass runs when the first cancelled more than half of the squared
 * norm (the Kahan-Parlett criterion: with a weaker test nearly dependent rows
 * cycle to the iteration limit, as the nasty family of tests/test_qp_oracles.py
 * shows). */
static float qp_orth(const sy_qp_work_t *ws, int n, const float *v_in, float *v,
                     float *restrict r_col)
{
    /* The residual in registers: this runs for every addition and refactorisation. */
    float v0 = v_in[0], v1 = v_in[1], v2 = v_in[2], v3 = v_in[3];
    const float in2 = v0 * v0 + v1 * v1 + v2 * v2 + v3 * v3;
    float out2 = in2;
    int pass, k;
    for (pass = 0; pass < 2 && n > 0; pass++) {
        for (k = 0; k < n; k++) {
            const float *q = ws->q[k];
            const float c = q[0] * v0 + q[1] * v1 + q[2] * v2 + q[3] * v3;
            r_col[k] = pass ? r_col[k] + c : c;
            v0 -= c * q[0];
            v1 -= c * q[1];
            v2 -= c * q[2];
            v3 -= c * q[3];
        }
        out2 = v0 * v0 + v1 * v1 + v2 * v2 + v3 * v3;
        if (out2 >= 0.5f * in2) { /* twice is enough */
            break;
        }
    }
    v[0] = v0;
    v[1] = v1;
    v[2] = v2;
    v[3] = v3;
    return sqrtf(out2);
}

/* Append column k of R and Q from the residual of a row (k = current size),
 * and entry k of y = R^-T d_W for its right-hand side d: forward substitution
 * leaves the entries before k as they are. */
SY_INLINE void qp_qr_put(sy_qp_work_t *ws, int k, const float *v, const float *r_col, float rho,
                         float d)
{
    int i, j;
    float inv;
    if (rho < SY_QP_TOL_ABS) {
        rho = SY_QP_TOL_ABS;
    }
    inv = 1.0f / rho;
    SY_UNROLL(4)
    for (j = 0; j < 4; j++) {
        ws->q[k][j] = v[j] * inv;
    }
    for (i = 0; i < k; i++) {
        ws->r[i][k] = r_col[i];
        d -= r_col[i] * ws->y[i];
    }
    ws->r[k][k] = rho;
    ws->rinv[k] = inv; /* the triangular solves multiply: no division per pass */
    ws->y[k] = d * inv;
}

/* Append row `row` (residual v of its unit row m, r_col = Q^T m, right-hand side
 * dr) to the working set. */
SY_INLINE void qp_push(sy_qp_work_t *ws, int row, float dr, const float *v, const float *r_col,
                       float rho, float lam)
{
    const int n = ws->n_act;
    qp_qr_put(ws, n, v, r_col, rho, dr);
    ws->dw[n] = dr;
    ws->act[n] = row;
    ws->lam[n] = lam;
    ws->n_act = n + 1;
    ws->in_set |= 1ULL << row;
}

/* Drop working-set entry pos, keep the order of the others. Gram-Schmidt is
 * sequential, so only the columns from pos on are refactorised (their unit
 * rows rebuilt by qp_row). */
static void qp_remove(sy_qp_work_t *ws, const sy_qp_problem_t *p, int pos)
{
    int k;
    ws->in_set &= ~(1ULL << ws->act[pos]);
    ws->n_act--;
    for (k = pos; k < ws->n_act; k++) { /* shift entry k + 1 down, refactorise column k */
        float m[4], v[4], r_col[4], rho;
        ws->act[k] = ws->act[k + 1];
        ws->lam[k] = ws->lam[k + 1];
        ws->dw[k] = ws->dw[k + 1];
        qp_row(ws, p, ws->act[k], m);
        rho = qp_orth(ws, k, m, v, r_col);
        qp_qr_put(ws, k, v, r_col, rho, ws->dw[k]);
    }
    ws->rinv[ws->n_act] = 0.0f; /* the unused column gives y = lam* = 0 */
    ws->y[ws->n_act] = 0.0f;
}

/* Warm start: the rows of ws->act, then ws->extra (if >= 0), that exist in the
 * current phase and are linearly independent become the working set with
 * multipliers 0 (u = 0, the dual iterate lam = 0, is dual feasible for any
 * working set; the first pass of qp_ldp drops the rows whose equality
 * multipliers are negative). */
static void qp_warm(sy_qp_work_t *ws, const sy_qp_problem_t *p, int cbf_only)
{
    const int count = ws->n_act;
    int k;
    ws->n_act = 0;
    ws->in_set = 0ULL;
    /* In place: entry n_act <= k is written after act[k] is read. */
    for (k = 0; k <= count; k++) {
        const int row = k < count ? ws->act[k] : ws->extra;
        float m[4], v[4], r_col[4], rho;
        if (row < 0 || !qp_row_used(ws, p, row) || ws->n_act >= 4 ||
            (cbf_only && k < count && row >= p->n_cbf)) {
            continue;
        }
        qp_row(ws, p, row, m);
        rho = qp_orth(ws, ws->n_act, m, v, r_col);
        if (rho > SY_QP_TOL_DEP) {
            qp_push(ws, row, qp_rhs(ws, p, row), v, r_col, rho, 0.0f);
        }
    }
}

/* Row `row` with violation viol becomes the candidate if it is the worst so
 * far and beyond the rounding level of m . u - d, taken from the componentwise
 * size mag (so tiny-weight coordinates are not drowned by heavy ones), and
 * neither in the working set nor set aside (bit row of excl). */
SY_INLINE void qp_pick(int row, float viol, float mag, unsigned long long excl, float *worst,
                       int *add)
{
    if (viol > *worst && viol > SY_QP_TOL_REL * mag + SY_QP_TOL_ABS && !((excl >> row) & 1ULL)) {
        *worst = viol;
        *add = row;
    }
}

/* The box rows of coordinate j at u_j: u_j - dup_j (upper) and -u_j - dlo_j
 * (lower). up + lo = -(dup + dlo) <= 0 (mu_min <= mu_max): once up > worst
 * >= 0, lo cannot be. */
SY_INLINE void qp_pick_bound(int n, int j, float uj, const float *dfix, unsigned long long excl,
                             float *worst, int *add)
{
    const float dup = dfix[ROW_UPPER(0, j)], dlo = dfix[ROW_LOWER(0, j)];
    const float up = uj - dup, lo = -uj - dlo;
    if (up > *worst) {
        qp_pick(ROW_UPPER(n, j), up, fabsf(uj) + fabsf(dup), excl, worst, add);
    } else if (lo > *worst) {
        qp_pick(ROW_LOWER(n, j), lo, fabsf(uj) + fabsf(dlo), excl, worst, add);
    }
}

/* The fixed rows at u: the CLF row in full, the box and delta rows are
 * +-e_j. The rounding level is only needed for a row worse than the worst so
 * far. */
SY_INLINE void qp_pick_fixed(const sy_qp_work_t *ws, int n, const float *u, unsigned long long excl,
                             float *worst, int *add)
{
    const float u0 = u[0], u1 = u[1], u2 = u[2], u3 = u[3];
    const float *d = ws->dfix;
    if (ws->clf_inv > 0.0f) {
        const float *mi = ws->mclf;
        const float t0 = mi[0] * u0, t1 = mi[1] * u1, t2 = mi[2] * u2, t3 = mi[3] * u3;
        const float viol = t0 + t1 + t2 + t3 - d[ROW_CLF(0)];
        if (viol > *worst) {
            qp_pick(ROW_CLF(n), viol,
                    fabsf(t0) + fabsf(t1) + fabsf(t2) + fabsf(t3) + fabsf(d[ROW_CLF(0)]), excl,
                    worst, add);
        }
    }
    qp_pick_bound(n, 0, u0, d, excl, worst, add);
    qp_pick_bound(n, 1, u1, d, excl, worst, add);
    qp_pick_bound(n, 2, u2, d, excl, worst, add);
    if (ws->clf_inv > 0.0f && -u3 > *worst) {
        qp_pick(ROW_DELTA(n), -u3, fabsf(u3), excl, worst, add);
    }
}

/* The most violated row at ws->u beyond its componentwise rounding level, not
 * in the working set and not set aside; -1 if none. *worst = its violation.
 * CBF row k: m_k . u - d_k = rho_k e_k, e_k = (A_k . z) inv_k + s4 - c_k - beta
 * with z = xs .* u_mu, s4 = g4 u_4. Screening: (A_k . z) inv_k <= |z|, so rows
 * with c_k above that bound (plus a rounding margin well below the violation
 * threshold, which is >= 8 eps rho_k (|s4| + |c_k + beta|)) are skipped
 * unevaluated. */
static SY_NOINLINE int qp_most_violated(const sy_qp_work_t *ws, const sy_qp_problem_t *p,
                                        unsigned long long skip, float *worst_out)
{
    const int n = p->n_cbf;
    const float *u = ws->u;
    const float z0 = ws->xs[0] * u[0], z1 = ws->xs[1] * u[1], z2 = ws->xs[2] * u[2];
    const float s4 = ws->g4 * u[3];
    const float beta = ws->beta;
    const float cap = sqrtf(z0 * z0 + z1 * z1 + z2 * z2) * (1.0f + 16.0f * FLT_EPSILON) + s4 +
                      4.0f * FLT_EPSILON * (fabsf(s4) + fabsf(beta)) - beta;
    const unsigned long long excl = skip | ws->in_set;
    const float *cp;
    float worst = 0.0f;
    int add = -1;
    int i;
    for (cp = ws->c;; cp++) {
        const float *a;
        float t0, t1, t2, cb, e, r, viol;
        while (*cp >= cap) { /* cannot be violated (null rows: c = FLT_MAX; c[n] = -FLT_MAX) */
            cp++;
        }
        i = (int)(cp - ws->c);
        if (i >= n) {
            break;
        }
        a = p->a_cbf[i];
        t0 = a[0] * z0;
        t1 = a[1] * z1;
        t2 = a[2] * z2;
        cb = ws->c[i] + beta;
        e = (t0 + t1 + t2) * ws->inv[i] + s4 - cb;
        if (e <= 0.0f) {
            continue; /* viol = rho_k e > worst >= 0 needs e > 0 */
        }
        r = qp_rho(ws, i);
        viol = r * e;
        if (viol <= worst) {
            continue;
        }
        qp_pick(i, viol,
                r * ((fabsf(t0) + fabsf(t1) + fabsf(t2)) * ws->inv[i] + fabsf(s4) + fabsf(cb)),
                excl, &worst, &add);
    }
    qp_pick_fixed(ws, n, u, excl, &worst, &add);
    *worst_out = worst;
    return add;
}

/* The scan at u = 0 of a cold start (the direct solve, beta = 0) with equal
 * weights (rho_k = rho0 for every row): e_k = -c_k, so the CBF candidate is
 * the row of least unit slack, found by qp_rows (c_min_row). The same choice
 * as qp_most_violated at u = 0, without the pass over the rows. */
static int qp_most_violated_at_origin(const sy_qp_work_t *ws, const sy_qp_problem_t *p,
                                      float *worst_out)
{
    static const float origin[4] = {0.0f, 0.0f, 0.0f, 0.0f};
    float worst = 0.0f;
    int add = -1;
    const int k = ws->c_min_row;
    if (k >= 0) {
        const float c = ws->c[k];
        qp_pick(k, -ws->rho0 * c, ws->rho0 * fabsf(c), 0ULL, &worst, &add);
    }
    qp_pick_fixed(ws, p->n_cbf, origin, 0ULL, &worst, &add);
    *worst_out = worst;
    return add;
}

/* The iteration's bookkeeping between its steps. */
typedef struct {
    /* u = Q y over the first u_cols columns; -1: u is not of that form (after
     * a warm start or a removal) and is rebuilt at the next iterate. */
    int u_cols;
    /* Rows set aside while the working set is unchanged: dependent rows whose
     * violation is at the rounding level of u (no usable Farkas certificate). */
    unsigned long long skip;
    int stall; /* iterations since u last moved beyond rounding */
} qp_ldp_state_t;

/* Start: the unused columns of R (see the multipliers below) get y = rinv = 0
 * and finite entries (zeros here, then values of earlier working sets;
 * qp_qr_put writes a column, qp_remove clears the one it frees), u = 0, and
 * the working set from warm (1: the rows in ws->act, 2: their CBF rows, 0: empty). */
SY_INLINE void qp_ldp_start(sy_qp_work_t *ws, const sy_qp_problem_t *p, int warm,
                            qp_ldp_state_t *st)
{
    ws->r[0][1] = ws->r[0][2] = ws->r[0][3] = ws->r[1][2] = ws->r[1][3] = ws->r[2][3] = 0.0f;
    ws->y[0] = ws->y[1] = ws->y[2] = ws->y[3] = 0.0f;
    ws->rinv[0] = ws->rinv[1] = ws->rinv[2] = ws->rinv[3] = 0.0f;
    ws->u[0] = ws->u[1] = ws->u[2] = ws->u[3] = 0.0f;
    if (warm) {
        qp_warm(ws, p, warm == 2);
    } else {
        ws->n_act = 0;
        ws->in_set = 0ULL;
    }
    st->u_cols = ws->n_act > 0 ? -1 : 0;
    st->skip = 0ULL;
    st->stall = 0;
}

/* Equality multipliers of the working set W (n rows): R^T y = d_W (y kept by
 * qp_qr_put), R lam_star = -y. From 2 rows on written out for 4 columns: those
 * from n on have y = rinv = 0 and finite entries, so lam_star = 0 there.
 * Returns 1 if an entry is negative beyond the tolerance *tol. */
SY_INLINE int qp_eq_multipliers(const sy_qp_work_t *ws, int n, float *lam_star, float *tol)
{
    if (n <= 1) {
        lam_star[0] = -ws->y[0] * ws->rinv[0];
        lam_star[1] = lam_star[2] = lam_star[3] = 0.0f;
        *tol = SY_QP_TOL_REL * fabsf(lam_star[0]) + SY_QP_TOL_ABS;
        return lam_star[0] < -*tol;
    }
    const float (*const r)[4] = ws->r;
    const float *ri = ws->rinv;
    const float y0 = ws->y[0], y1 = ws->y[1], y2 = ws->y[2], y3 = ws->y[3];
    lam_star[3] = -y3 * ri[3];
    lam_star[2] = (-y2 - r[2][3] * lam_star[3]) * ri[2];
    lam_star[1] = (-y1 - r[1][2] * lam_star[2] - r[1][3] * lam_star[3]) * ri[1];
    lam_star[0] =
        (-y0 - r[0][1] * lam_star[1] - r[0][2] * lam_star[2] - r[0][3] * lam_star[3]) * ri[0];
    const float scale = qp_max(qp_max(fabsf(lam_star[0]), fabsf(lam_star[1])),
                               qp_max(fabsf(lam_star[2]), fabsf(lam_star[3])));
    const float t = SY_QP_TOL_REL * scale + SY_QP_TOL_ABS;
    *tol = t;
    return (lam_star[0] < -t) | (lam_star[1] < -t) | (lam_star[2] < -t) | (lam_star[3] < -t);
}

/* The row of W whose multiplier reaches 0 first on the way from lam to
 * lam_star (the entries from n on are 0), with the step *alpha; -1 when the
 * step rounds to a full one. */
SY_INLINE int qp_blocking_row(const sy_qp_work_t *ws, int n, const float *lam_star, float tol,
                              float *alpha)
{
    int block = -1;
    for (int k = 0; k < n; k++) {
        if (lam_star[k] < -tol) {
            const float a = ws->lam[k] / (ws->lam[k] - lam_star[k]);
            if (a < *alpha) {
                *alpha = a;
                block = k;
            }
        }
    }
    return block;
}

/* Dual step: lam moves by alpha towards lam_star (clamped at 0). */
SY_INLINE void qp_dual_step(sy_qp_work_t *ws, int n, const float *lam_star, float alpha)
{
    for (int k = 0; k < n; k++) {
        ws->lam[k] += alpha * (lam_star[k] - ws->lam[k]);
        if (ws->lam[k] < 0.0f) {
            ws->lam[k] = 0.0f;
        }
    }
}

/* lam_star is dual feasible: it and u = Q y are the new iterate (the entries
 * from n on are 0). u adds only the columns added since the last iterate,
 * unless a row left (then y changed from its column on: rebuilt); the stall
 * count grows while u moves by no more than rounding. */
SY_INLINE void qp_primal_update(sy_qp_work_t *ws, int n, const float *lam_star, qp_ldp_state_t *st)
{
    ws->lam[0] = lam_star[0] > 0.0f ? lam_star[0] : 0.0f;
    ws->lam[1] = lam_star[1] > 0.0f ? lam_star[1] : 0.0f;
    ws->lam[2] = lam_star[2] > 0.0f ? lam_star[2] : 0.0f;
    ws->lam[3] = lam_star[3] > 0.0f ? lam_star[3] : 0.0f;
    const int from = st->u_cols < 0 ? 0 : st->u_cols;
    const float *y = ws->y;
    float u0 = 0.0f, u1 = 0.0f, u2 = 0.0f, u3 = 0.0f, du;
    for (int k = from; k < n; k++) {
        const float yk = y[k];
        u0 += ws->q[k][0] * yk;
        u1 += ws->q[k][1] * yk;
        u2 += ws->q[k][2] * yk;
        u3 += ws->q[k][3] * yk;
    }
    /* du, |u|: 1-norms (no compare chains; a stall test to a factor 2) */
    if (st->u_cols >= 0) { /* u0..u3 are the change */
        du = fabsf(u0) + fabsf(u1) + fabsf(u2) + fabsf(u3);
        u0 += ws->u[0];
        u1 += ws->u[1];
        u2 += ws->u[2];
        u3 += ws->u[3];
    } else {
        du = fabsf(u0 - ws->u[0]) + fabsf(u1 - ws->u[1]) + fabsf(u2 - ws->u[2]) +
             fabsf(u3 - ws->u[3]);
    }
    ws->u[0] = u0;
    ws->u[1] = u1;
    ws->u[2] = u2;
    ws->u[3] = u3;
    st->u_cols = n;
    st->stall =
        du <= SY_QP_TOL_NOISE * (fabsf(u0) + fabsf(u1) + fabsf(u2) + fabsf(u3)) ? st->stall + 1 : 0;
}

/* Adding row `add` (slope m_add, right side d_add, violation `worst`) whose
 * part orthogonal to W is at most rounding (rho) or W is full. m_add = M_W^T c
 * with R c = Q^T m_add: moving lam_add up by s and lam_W down by s c keeps u
 * and lowers the dual objective; the step ends where a multiplier reaches 0 and
 * that row leaves. Repeat (lam_add pending) until m_add is independent of the
 * working set, then push it. With no positive c_k the ray p = (-c, 1) >= 0,
 * M^T p = 0, d^T p < 0 is a Farkas certificate: SY_QP_INFEASIBLE, unless the
 * violation is within the certificate's rounding or the problem is feasible by
 * construction (the fallback phases), when the row is set aside. */
SY_INLINE sy_status_t qp_add_dependent(sy_qp_work_t *ws, const sy_qp_problem_t *p, int add,
                                       float d_add, float worst, int feasible, const float *m_add,
                                       float *v, float *r_col, float rho, qp_ldp_state_t *st)
{
    float c[4];
    float lam_add = 0.0f, noise = 0.0f;
    int first = 1, block = -1;
    int n = ws->n_act;
    while (rho <= SY_QP_TOL_DEP || n >= 4) {
        float scale = 0.0f;
        for (int k = n - 1; k >= 0; k--) {
            float acc = r_col[k];
            for (int i = k + 1; i < n; i++) {
                acc -= ws->r[k][i] * c[i];
            }
            c[k] = acc * ws->rinv[k];
            if (fabsf(c[k]) > scale) {
                scale = fabsf(c[k]);
            }
        }
        if (first) {
            /* Rounding level of the certificate value d_add - c . d_W
             * (= minus the violation of m_add): the terms and |u|. */
            noise = fabsf(d_add) + qp_norm4(ws->u);
            for (int k = 0; k < n; k++) {
                noise += fabsf(c[k] * ws->dw[k]);
            }
            noise *= SY_QP_TOL_NOISE;
        }
        const float tol = SY_QP_TOL_REL * scale + SY_QP_TOL_ABS;
        float alpha = FLT_MAX;
        block = -1;
        for (int k = 0; k < n; k++) {
            if (c[k] > tol) {
                const float a = ws->lam[k] / c[k];
                if (a < alpha) {
                    alpha = a;
                    block = k;
                }
            }
        }
        if (block < 0) {
            break;
        }
        first = 0;
        for (int k = 0; k < n; k++) {
            ws->lam[k] -= alpha * c[k];
            if (ws->lam[k] < 0.0f) {
                ws->lam[k] = 0.0f;
            }
        }
        lam_add += alpha;
        qp_remove(ws, p, block);
        st->u_cols = -1;
        n = ws->n_act;
        rho = qp_orth(ws, n, m_add, v, r_col);
    }
    if (block >= 0) {
        st->skip = 0ULL;
        qp_push(ws, add, d_add, v, r_col, rho, lam_add);
        return SY_OK;
    }
    if (!feasible && (lam_add > 0.0f || worst > noise)) {
        ws->extra = add;
        return SY_QP_INFEASIBLE;
    }
    st->skip |= 1ULL << add;
    return SY_OK;
}

/* Dual active-set iteration on min 1/2 |u|^2 s.t. M u <= d (unit rows). On
 * return ws->u is the last dual-feasible primal point and ws->act/ws->lam the
 * working set with its multipliers. warm = 1 starts from the rows in ws->act
 * (qp_warm), warm = 2 from their CBF rows only, 0 from the empty set.
 * feasible = 1 for the fallback phases, feasible by construction: a Farkas
 * certificate there is rounding only. Each iteration either takes a dual step
 * (a multiplier of W reaches 0: that row leaves) or adds the most violated row. */
static sy_status_t qp_ldp(sy_qp_work_t *ws, const sy_qp_problem_t *p, int max_iter, int warm,
                          int feasible, int *iterations)
{
    qp_ldp_state_t st;
    int iter = 0;
    /* the first scan is at u = 0 of a cold start (a cold start is the direct
     * solve, beta = 0: qp_most_violated_at_origin) */
    int origin = !warm && ws->rho0 > 0.0f;
    qp_ldp_start(ws, p, warm, &st);
    for (;;) {
        const int n = ws->n_act;
        /* An empty working set with u = 0 (a cold start) has nothing to solve. */
        if (n > 0 || st.u_cols != 0) {
            float lam_star[4], tol, alpha = 1.0f;
            const int negative = qp_eq_multipliers(ws, n, lam_star, &tol);
            const int block = negative ? qp_blocking_row(ws, n, lam_star, tol, &alpha) : -1;
            if (block >= 0) {
                if (iter >= max_iter) {
                    *iterations = iter;
                    return SY_QP_ITERATION_LIMIT;
                }
                iter++;
                qp_dual_step(ws, n, lam_star, alpha);
                qp_remove(ws, p, block);
                st.u_cols = -1;
                st.skip = 0ULL;
                continue;
            }
            qp_primal_update(ws, n, lam_star, &st);
        }
        float worst, m_add[4], v[4], r_col[4];
        const int add = origin ? qp_most_violated_at_origin(ws, p, &worst)
                               : qp_most_violated(ws, p, st.skip, &worst);
        origin = 0;
        if (add < 0) {
            *iterations = iter;
            return SY_OK;
        }
        /* Anti-cycling at degenerate vertices: once u has not moved for
         * SY_QP_MAX_STALL iterations, a row violated only at the rounding
         * level is set aside until the working set changes. */
        const float d_add = qp_rhs(ws, p, add);
        if (st.stall >= SY_QP_MAX_STALL &&
            worst <= SY_QP_TOL_NOISE * (fabsf(d_add) + qp_norm4(ws->u))) {
            st.skip |= 1ULL << add;
            continue;
        }
        if (iter >= max_iter) {
            *iterations = iter;
            return SY_QP_ITERATION_LIMIT;
        }
        iter++;
        qp_row(ws, p, add, m_add);
        const float rho = qp_orth(ws, n, m_add, v, r_col);
        if (rho > SY_QP_TOL_DEP && n < 4) {
            qp_push(ws, add, d_add, v, r_col, rho, 0.0f);
            st.skip = 0ULL;
            continue;
        }
        if (qp_add_dependent(ws, p, add, d_add, worst, feasible, m_add, v, r_col, rho, &st) ==
            SY_QP_INFEASIBLE) {
            *iterations = iter;
            return SY_QP_INFEASIBLE;
        }
    }
}

/* mu from the LDP iterate, clamped into the box. */
static void qp_mu_from_u(const sy_qp_work_t *ws, const sy_qp_problem_t *p, float *mu)
{
    int j;
    SY_UNROLL(3)
    for (j = 0; j < 3; j++) {
        float x = ws->x0[j] + ws->xs[j] * ws->u[j];
        mu[j] = qp_finite(x) ? qp_clamp(x, p->mu_min[j], p->mu_max[j])
                             : qp_clamp(p->mu_d[j], p->mu_min[j], p->mu_max[j]);
    }
}

/* n_k . (mu - mu_d) - c_k for CBF row k, from the unit slacks: null rows
 * (inv 0, c FLT_MAX) give -FLT_MAX without a branch. */
SY_INLINE float qp_row_violation(const sy_qp_work_t *ws, const sy_qp_problem_t *p, int k,
                                 const float *dmu)
{
    const float *a = p->a_cbf[k];
    return (a[0] * dmu[0] + a[1] * dmu[1] + a[2] * dmu[2]) * ws->inv[k] - ws->c[k];
}

/* max_k (n_k . mu - c_k) over the non-null CBF rows, -FLT_MAX if none. Also
 * clears res->lambda_cbf and res->active_cbf (first N entries). With size
 * (the fallback only): *size = max (|n_k| . |mu| + |c_k|) over the rows
 * violated at mu (0 if none). */
static float qp_violation(const sy_qp_work_t *ws, const sy_qp_problem_t *p, const float *mu,
                          float *size, sy_qp_result_t *res)
{
    /* In registers: not reloaded after the stores to res. */
    const float dmu[3] = {mu[0] - p->mu_d[0], mu[1] - p->mu_d[1], mu[2] - p->mu_d[2]};
    const int n = p->n_cbf;
    float worst = -FLT_MAX, big = 0.0f;
    int k = 0;
    if (n <= 0) {
        /* nothing */
    } else if (size == 0) {
        do { /* (do-while: -Os would test at the top and branch back at the end) */
            const float v = qp_row_violation(ws, p, k, dmu);
            res->lambda_cbf[k] = 0.0f; /* here, not in a loop of its own: no memset call */
            res->active_cbf[k] = 0;
            worst = v > worst ? v : worst;
        } while (++k < n);
    } else {
        do {
            const float v = qp_row_violation(ws, p, k, dmu);
            res->lambda_cbf[k] = 0.0f;
            res->active_cbf[k] = 0;
            worst = v > worst ? v : worst;
            if (v > 0.0f) { /* size of the violated (relaxed, binding) rows only */
                const float *a = p->a_cbf[k];
                const float mag = (fabsf(a[0] * mu[0]) + fabsf(a[1] * mu[1]) + fabsf(a[2] * mu[2]) +
                                   fabsf(p->b_cbf[k])) *
                                  ws->inv[k];
                big = mag > big ? mag : big;
            }
        } while (++k < n);
    }
    if (size != 0) {
        *size = big;
    }
    return worst;
}

/* The result at mu, but status, phase, iterations and cbf_relax, given the CBF
 * violation viol at mu (-FLT_MAX: no rows) and lambda_cbf, active_cbf cleared. */
static void qp_fill_at(const sy_qp_work_t *ws, const sy_qp_problem_t *p, const float *mu,
                       int with_multipliers, float viol, sy_qp_result_t *res)
{
    int n = p->n_cbf;
    int j, k;
    float dv;
    SY_UNROLL(3)
    for (j = 0; j < 3; j++) {
        res->mu[j] = mu[j];
        res->mu_qp[j] = mu[j] - p->mu_d[j];
    }
    dv = p->a_clf[0] * mu[0] + p->a_clf[1] * mu[1] + p->a_clf[2] * mu[2] - p->b_clf;
    res->delta = dv > 0.0f ? dv : 0.0f;
    SY_UNROLL(6)
    for (j = 0; j < 6; j++) {
        res->lambda_box[j] = 0.0f;
    }
    res->lambda_clf = 0.0f;
    res->n_active_cbf = 0;
    res->clf_active = 0;
    if (with_multipliers) {
        for (k = 0; k < ws->n_act; k++) {
            int row = ws->act[k];
            if (row < n) { /* the row's scale is 1/(rho inv) */
                res->lambda_cbf[row] = ws->lam[k] * qp_rho(ws, row) * ws->inv[row];
                res->active_cbf[res->n_active_cbf++] = row;
            } else {
                /* 1/scale: the CLF's, 1/xs_j of a box or the delta row */
                const int f = row - n;
                const float is = f == ROW_CLF(0)       ? ws->clf_inv
                                 : f < ROW_LOWER(0, 0) ? ws->sh[f - ROW_UPPER(0, 0)]
                                 : f < ROW_DELTA(0)    ? ws->sh[f - ROW_LOWER(0, 0)]
                                                       : ws->sh[3];
                const float nu = ws->lam[k] * is;
                if (row == ROW_CLF(n)) {
                    res->lambda_clf = nu;
                    res->clf_active = 1;
                } else if (row < ROW_DELTA(n)) {
                    res->lambda_box[row - ROW_UPPER(n, 0)] = nu;
                }
            }
        }
    }
    res->cbf_violation = viol > -FLT_MAX ? viol : 0.0f;
}

/* The result at mu (qp_fill_at after the violation pass, which clears). */
static void qp_fill(const sy_qp_work_t *ws, const sy_qp_problem_t *p, const float *mu,
                    int with_multipliers, sy_qp_result_t *res)
{
    qp_fill_at(ws, p, mu, with_multipliers, qp_violation(ws, p, mu, 0, res), res);
}

/* What the CBF rows tell before any solve (flags of qp_rows). */
#define QP_ROWS_IN_RANGE      1 /* the range checks (as sums) pass; else qp_validate decides */
#define QP_ROWS_FEASIBLE      2 /* mu_d satisfies every non-null row */
#define QP_ROWS_NULL_VIOLATED 4 /* a constant row 0 <= b_k < 0 */

/* Per row, once for all phases: 1/|A_k| and the unit slack c_k at mu_d into
 * the workspace. A row with c_k < outside (the distance from mu_d to the box)
 * may be violated everywhere in the box (the minimum over the box of
 * n_k . (mu - mu_d) is at most outside): only those rows are tested. */
static SY_NOINLINE int qp_rows(sy_qp_work_t *restrict work, const sy_qp_problem_t *restrict problem,
                               float outside)
{
    const int n = problem->n_cbf;
    float norm2_sum = 0.0f, b_sum = 0.0f, c_min = FLT_MAX;
    int c_min_row = -1, box_row = -1, feasible = 1, null_violated = 0;
    int k = 0;
    if (n > 0) {
        do { /* (do-while: -Os would test at the top and branch back at the end) */
            const float *a = problem->a_cbf[k];
            const float a0 = a[0], a1 = a[1], a2 = a[2], b = problem->b_cbf[k];
            const float norm2 = a0 * a0 + a1 * a1 + a2 * a2;
            const float dot = a0 * problem->mu_d[0] + a1 * problem->mu_d[1] + a2 * problem->mu_d[2];
            float inv = 1.0f, c;
            /* Range checks as sums: every norm2 <= sum <= 1e12 implies every
             * |A_kj| <= 1e6; NaN and inf fail them too. */
            norm2_sum += norm2;
            b_sum += fabsf(b);
            /* Rows of unit length to rounding (as from sy_cbf_row) keep their
             * scale: n_k . mu <= c_k is the same row at any positive scale. */
            if (SY_UNLIKELY(fabsf(norm2 - 1.0f) > SY_QP_UNIT_TOL)) {
                /* max |A_kj| < 1e-9 implies norm2 < 3e-18: only then is the maximum needed. */
                if (norm2 < 4.0e-18f && fabsf(a0) < SY_QP_NULL_ROW && fabsf(a1) < SY_QP_NULL_ROW &&
                    fabsf(a2) < SY_QP_NULL_ROW) {
                    work->inv[k] = 0.0f;
                    work->c[k] = FLT_MAX;
                    null_violated |= b < 0.0f;
                    continue; /* (to the test of the do-while) */
                }
                /* 1e-9 <= max |A_kj| <= 1e6: the squares neither overflow nor underflow. */
                inv = 1.0f / sqrtf(norm2);
            }
            c = (b - dot) * inv; /* >= 0 iff dot <= b */
            work->inv[k] = inv;
            work->c[k] = c;
            if (c < c_min) {
                c_min = c;
                c_min_row = k;
            }
            if (c < outside) { /* (outside >= 0) */
                feasible &= c >= 0.0f;
                if (box_row < 0 && qp_box_infeasible(problem, a, b - dot, fabsf(b) + fabsf(dot))) {
                    box_row = k;
                }
            }
        } while (++k < n);
    }
    work->c[n] = -FLT_MAX; /* sentinel of the screening loop in qp_most_violated */
    work->c_min_row = c_min_row;
    work->box_row = box_row;
    return (norm2_sum <= SY_QP_MAX_ABS * SY_QP_MAX_ABS && b_sum <= SY_QP_MAX_ABS) |
           (feasible ? QP_ROWS_FEASIBLE : 0) | (null_violated ? QP_ROWS_NULL_VIOLATED : 0);
}

sy_qp_settings_t sy_qp_settings_default(void)
{
    sy_qp_settings_t s;
    s.max_iter = 100;
    return s;
}

/* 1 if mu_d is inside the box. */
SY_INLINE int qp_mu_d_inside(const sy_qp_problem_t *problem)
{
    const float *md = problem->mu_d, *lo = problem->mu_min, *hi = problem->mu_max;
    return (md[0] >= lo[0]) & (md[0] <= hi[0]) & (md[1] >= lo[1]) & (md[1] <= hi[1]) &
           (md[2] >= lo[2]) & (md[2] <= hi[2]);
}

/* The distance from mu_d to the box (0 when inside). */
SY_INLINE float qp_outside_box(const sy_qp_problem_t *problem, int inside)
{
    const float *md = problem->mu_d, *lo = problem->mu_min, *hi = problem->mu_max;
    float outside = 0.0f;
    for (int j = 0; j < 3 && !inside; j++) {
        const float gap = md[j] < lo[j] ? lo[j] - md[j] : md[j] > hi[j] ? md[j] - hi[j] : 0.0f;
        outside += gap * gap;
    }
    return inside ? 0.0f : sqrtf(outside);
}

/* Fast path: mu_d (with delta = 0) satisfies every row, so it is the optimum
 * (cost 0); the violation at mu_d is max_k -c_k = -min c_k: no pass over the rows. */
SY_INLINE sy_status_t qp_fast_path(sy_qp_work_t *work, const sy_qp_problem_t *problem,
                                   sy_qp_result_t *result)
{
    for (int k = 0; k < problem->n_cbf; k++) {
        result->lambda_cbf[k] = 0.0f;
        result->active_cbf[k] = 0;
    }
    qp_fill_at(work, problem, problem->mu_d, 0,
               work->c_min_row >= 0 ? -work->c[work->c_min_row] : -FLT_MAX, result);
    result->cbf_relax = 0.0f;
    result->status = SY_OK;
    result->phase = 0;
    result->iterations = 0;
    work->n_act = 0;
    return SY_OK;
}

/* The direct solve, unless the problem is infeasible on its face (a constant row
 * 0 <= b_k < 0, or a row violated everywhere in the box: box_row >= 0, whose
 * row and certifying box corner then seed phase 1's working set). Returns its
 * status with *result filled, or SY_QP_INFEASIBLE (result untouched) for the
 * fallback; *iterations: the iterations spent. */
SY_INLINE sy_status_t qp_direct(sy_qp_work_t *work, const sy_qp_problem_t *problem,
                                const sy_qp_settings_t *settings, int box_row, int null_violated,
                                sy_qp_result_t *result, int *iterations)
{
    const int n = problem->n_cbf;
    float mu[3];
    int it = 0;
    work->extra = -1;
    work->n_act = 0;
    *iterations = 0;
    if (box_row >= 0) {
        work->act[work->n_act++] = box_row;
        for (int j = 0; j < 3; j++) {
            const float a = problem->a_cbf[box_row][j];
            if (a != 0.0f) {
                work->act[work->n_act++] = a > 0.0f ? ROW_LOWER(n, j) : ROW_UPPER(n, j);
            }
        }
    }
    if (null_violated || box_row >= 0) {
        return SY_QP_INFEASIBLE;
    }
    qp_setup_main(work, problem, 0.0f, 1); /* rho_k computed here */
    const sy_status_t st = qp_ldp(work, problem, settings->max_iter, 0, 0, &it);
    *iterations = it;
    if (st != SY_QP_INFEASIBLE) {
        qp_mu_from_u(work, problem, mu);
        qp_fill(work, problem, mu, 1, result);
        result->cbf_relax = 0.0f;
        result->status = st;
        result->phase = 0;
        result->iterations = it;
    }
    return st;
}

/* Fallback. Phase 1: least uniform violation inside the box, warm started from
 * the rows that certified infeasibility (the direct solve's working set and the
 * row that could not enter it, or the pre-check's row and box corner). Phase 2:
 * the original cost with the CBF rows relaxed by relax, warm started from phase
 * 1's CBF rows (its box rows, dependent on them in (mu, delta), come back as
 * violated rows), and the CLF row if mu1 violates it (then delta > 0 near mu1:
 * the row is active). total: the iterations spent before. */
SY_INLINE sy_status_t qp_fallback(sy_qp_work_t *work, const sy_qp_problem_t *problem,
                                  const sy_qp_settings_t *settings, int cold_rows, int total,
                                  sy_qp_result_t *result)
{
    const int n = problem->n_cbf;
    float reach = 0.0f, size, mu[3], mu1[3];
    int it = 0;
    for (int j = 0; j < 3; j++) {
        const float lo = fabsf(problem->mu_d[j] - problem->mu_min[j]);
        const float hi = fabsf(problem->mu_d[j] - problem->mu_max[j]);
        const float e = lo > hi ? lo : hi;
        reach += e * e;
    }
    qp_setup_phase1(work, problem, SY_QP_LIFT * (1.0f + sqrtf(reach)));
    sy_status_t st = qp_ldp(work, problem, settings->max_iter, 1, 1, &it);
    total += it;
    if (st == SY_QP_INFEASIBLE) {
        for (int j = 0; j < 3; j++) {
            mu1[j] = qp_clamp(problem->mu_d[j], problem->mu_min[j], problem->mu_max[j]);
        }
    } else {
        qp_mu_from_u(work, problem, mu1);
    }
    const float viol = qp_violation(work, problem, mu1, &size, result); /* rewritten below */
    const float t1 = viol > 0.0f ? viol : 0.0f;
    const float relax = t1 + SY_QP_RELAX_REL * (1.0f + t1 + size);

    work->extra =
        problem->a_clf[0] * mu1[0] + problem->a_clf[1] * mu1[1] + problem->a_clf[2] * mu1[2] >
                problem->b_clf
            ? ROW_CLF(n)
            : -1;
    qp_setup_main(work, problem, relax, cold_rows);
    st = qp_ldp(work, problem, settings->max_iter, 2, 1, &it);
    total += it;
    if (st == SY_OK) {
        qp_mu_from_u(work, problem, mu);
        qp_fill(work, problem, mu, 1, result);
        result->phase = 1;
    } else {
        qp_fill(work, problem, mu1, 0, result);
        result->phase = 2;
    }
    result->cbf_relax = relax;
    result->status = SY_QP_INFEASIBLE;
    result->iterations = total;
    return SY_QP_INFEASIBLE;
}

sy_status_t sy_qp_solve(const sy_qp_problem_t *problem, const sy_qp_settings_t *settings,
                        sy_qp_work_t *work, sy_qp_result_t *result)
{
    sy_status_t st;
    int it;
    if (problem == 0 || settings == 0 || work == 0 || result == 0) {
        return SY_ERR_NULL;
    }
    /* Validation: the scalars here, the CBF rows inside the row loop below;
     * any failure is classified by the full qp_validate. */
    if (!qp_scalars_ok(problem, settings)) {
        st = qp_validate(problem, settings);
        if (st != SY_OK) {
            return st;
        }
    }
    /* Exact comparisons in the problem's own units. */
    const float *md = problem->mu_d;
    const int inside = qp_mu_d_inside(problem);
    int fast = inside &&
               problem->a_clf[0] * md[0] + problem->a_clf[1] * md[1] + problem->a_clf[2] * md[2] <=
                   problem->b_clf;
    const float outside = qp_outside_box(problem, inside);
    const int rows = qp_rows(work, problem, outside);
    fast &= (rows & QP_ROWS_FEASIBLE) != 0;
    const int box_row = work->box_row;
    const int null_violated = (rows & QP_ROWS_NULL_VIOLATED) != 0;
    if (!(rows & QP_ROWS_IN_RANGE)) {
        st = qp_validate(problem, settings);
        if (st != SY_OK) {
            return st;
        }
    }
    if (fast && !null_violated) {
        return qp_fast_path(work, problem, result);
    }
    st = qp_direct(work, problem, settings, box_row, null_violated, result, &it);
    if (st != SY_QP_INFEASIBLE) {
        return st;
    }
    return qp_fallback(work, problem, settings, null_violated || box_row >= 0, it, result);
}

sy_status_t sy_qp_solve_batch(const sy_qp_problem_t *problems, int count,
                              const sy_qp_settings_t *settings, sy_qp_work_t *work,
                              sy_qp_result_t *results)
{
    sy_status_t first = SY_OK;
    int i;
    if (problems == 0 || settings == 0 || work == 0 || results == 0) {
        return SY_ERR_NULL;
    }
    if (count < 0) {
        return SY_ERR_COUNT;
    }
    for (i = 0; i < count; i++) {
        sy_status_t st = sy_qp_solve(&problems[i], settings, work, &results[i]);
        if (st < 0) {
            static const sy_qp_result_t zero;
            results[i] = zero;
            results[i].status = st;
            if (first == SY_OK) {
                first = st;
            }
        }
    }
    return first;
}
