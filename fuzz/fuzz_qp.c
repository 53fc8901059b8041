/* libFuzzer target: sy_qp_solve (eq. QPFilter) on arbitrary problems.
 *
 * Build and run: `make fuzz` (FUZZ_SECONDS per target), or by hand from the
 * repository root:
 *   clang -g -O1 -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=undefined \
 *       -Ifirmware/core/include -Ifirmware/core/src fuzz/fuzz_qp.c firmware/core/src/[a-z]*.c \
 *       -lm -o fuzz/build/fuzz_qp && fuzz/build/fuzz_qp -max_total_time=60
 *
 * Input decoding: every float is one mode byte then its payload (see fz_float):
 * a raw 32-bit pattern (NaN, inf, subnormal, huge), an entry of a table of
 * special values, or a 16-bit fixed-point value scaled to the field's natural
 * range (most modes, so the solver's deep paths are reached too). The CBF row
 * count comes from one byte and spans [-4, 35] (outside [0, 32] must be
 * SY_ERR_COUNT); max_iter spans [-2, 125] plus raw patterns.
 *
 * Invariants (abort on violation): a negative status leaves the result
 * byte-identical; any other status is OK, INFEASIBLE or ITERATION_LIMIT, equals
 * result.status, and mu is finite and inside [mu_min, mu_max], mu_qp = mu - mu_d
 * is finite, delta >= 0 is finite, iterations >= 0, phase in {0, 1, 2}; and an
 * accepted problem obeys every input rule of qp.h (fz_rules_hold, written from the
 * header's field comments, not from qp.c: the solver's cheap screens must never
 * accept what its rules reject).
 */
#include <float.h>
#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "safeyaw/qp.h"

#include "fuzz_input.h"

/* A positive weight: mostly in (0, scale], sometimes raw. */
static float fz_weight(fz_t *f, float scale)
{
    const float x = fz_float(f, scale);
    return (isfinite(x) && fabsf(x) < scale) ? fabsf(x) + 1e-3f : x;
}

/* Report the violated invariant (its line) and abort: libFuzzer saves the input. */
static void fz_fail_at(int line)
{
    fprintf(stderr, "%s:%d: invariant violated\n", __FILE__, line);
    abort();
}
#define fz_fail() fz_fail_at(__LINE__)

/* 1 if every value of v is finite with |v_i| <= SY_QP_MAX_ABS. */
static int fz_bounded(const float *v, int n)
{
    for (int i = 0; i < n; i++) {
        if (!isfinite(v[i]) || fabsf(v[i]) > SY_QP_MAX_ABS) {
            return 0;
        }
    }
    return 1;
}

/* The input rules of qp.h's sy_qp_problem_t and sy_qp_settings_t. */
static int fz_rules_hold(const sy_qp_problem_t *pb, const sy_qp_settings_t *settings)
{
    float hmin = FLT_MAX, hmax = 0.0f;
    if (pb->n_cbf < 0 || pb->n_cbf > SY_MAX_OBSTACLES || settings->max_iter < 1 ||
        settings->max_iter > SY_QP_MAX_ITER_CAP) {
        return 0;
    }
    if (!fz_bounded(&pb->a_cbf[0][0], 3 * pb->n_cbf) || !fz_bounded(pb->b_cbf, pb->n_cbf) ||
        !fz_bounded(pb->a_clf, 3) || !fz_bounded(&pb->b_clf, 1) || !fz_bounded(pb->mu_d, 3) ||
        !fz_bounded(pb->mu_min, 3) || !fz_bounded(pb->mu_max, 3)) {
        return 0;
    }
    for (int j = 0; j < 3; j++) {
        const float h = pb->h_diag[j];
        if (!(h >= SY_QP_WEIGHT_MIN && h <= SY_QP_WEIGHT_MAX) ||
            !(pb->mu_min[j] <= pb->mu_max[j])) {
            return 0;
        }
        hmin = h < hmin ? h : hmin;
        hmax = h > hmax ? h : hmax;
    }
    return pb->xi >= SY_QP_WEIGHT_MIN && pb->xi <= SY_QP_WEIGHT_MAX &&
           hmax <= SY_QP_H_RATIO_MAX * hmin;
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    static sy_qp_work_t work;
    sy_qp_problem_t pb;
    sy_qp_settings_t settings;
    sy_qp_result_t res, before;
    fz_t f = {data, size};

    memset(&pb, 0, sizeof pb);
    pb.n_cbf = (int)(fz_u8(&f) % 40) - 4;
    const int rows = pb.n_cbf < 0 ? 0 : (pb.n_cbf > SY_MAX_OBSTACLES ? SY_MAX_OBSTACLES : pb.n_cbf);
    for (int k = 0; k < rows; k++) {
        for (int j = 0; j < 3; j++) {
            pb.a_cbf[k][j] = fz_float(&f, 2.0f);
        }
        pb.b_cbf[k] = fz_float(&f, 20.0f);
    }
    for (int j = 0; j < 3; j++) {
        pb.a_clf[j] = fz_float(&f, 10.0f);
        pb.mu_d[j] = fz_float(&f, 10.0f);
        const float lo = fz_float(&f, 10.0f), hi = fz_float(&f, 10.0f);
        /* mostly an ordered box, sometimes as decoded (possibly inverted) */
        if (fz_u8(&f) & 1) {
            pb.mu_min[j] = lo;
            pb.mu_max[j] = hi;
        } else {
            pb.mu_min[j] = -fabsf(lo);
            pb.mu_max[j] = fabsf(hi);
        }
        pb.h_diag[j] = fz_weight(&f, 4.0f);
    }
    pb.b_clf = fz_float(&f, 20.0f);
    pb.xi = fz_weight(&f, 100.0f);
    settings = sy_qp_settings_default();
    {
        const uint8_t m = fz_u8(&f);
        if (m == 255) {
            settings.max_iter = (int)fz_u32(&f);
        } else if (m >= 128) {
            settings.max_iter = (int)(m - 130);
        }
    }

    memset(&res, 0xA5, sizeof res);
    memcpy(&before, &res, sizeof res);
    const sy_status_t status = sy_qp_solve(&pb, &settings, &work, &res);
    if (status < 0) {
        if (memcmp(&res, &before, sizeof res) != 0) {
            fz_fail(); /* errors must leave the result untouched */
        }
        return 0;
    }
    if (status != SY_OK && status != SY_QP_INFEASIBLE && status != SY_QP_ITERATION_LIMIT) {
        fz_fail();
    }
    if (!fz_rules_hold(&pb, &settings)) {
        fz_fail(); /* an input that breaks a rule was accepted */
    }
    if ((int)status != res.status || res.iterations < 0 || res.phase < 0 || res.phase > 2) {
        fz_fail();
    }
    for (int j = 0; j < 3; j++) {
        if (!isfinite(res.mu[j]) || !isfinite(res.mu_qp[j])) {
            fz_fail();
        }
        if (!(res.mu[j] >= pb.mu_min[j] && res.mu[j] <= pb.mu_max[j])) {
            fz_fail(); /* outside the box */
        }
    }
    if (!isfinite(res.delta) || !(res.delta >= 0.0f) || !isfinite(res.cbf_relax) ||
        !isfinite(res.cbf_violation)) {
        fz_fail();
    }
    if (res.n_active_cbf < 0 || res.n_active_cbf > SY_MAX_OBSTACLES) {
        fz_fail();
    }
    return 0;
}
