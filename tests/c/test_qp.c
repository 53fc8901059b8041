/* C unit tests of qp.c: the CLF-CBF-QP (eq. QPFilter), its fallback and input checks. */
#include <float.h>
#include <limits.h>
#include <math.h>
#include <stddef.h>
#include <string.h>

#include "check.h"
#include "safeyaw/qp.h"

static sy_qp_work_t work; /* caller-owned, static: never on the test's stack */

static sy_qp_problem_t base_problem(void)
{
    sy_qp_problem_t p;
    int j;
    p.n_cbf = 0;
    for (j = 0; j < 3; j++) {
        p.a_clf[j] = 0.0f;
        p.mu_d[j] = 0.0f;
        p.mu_min[j] = -5.0f;
        p.mu_max[j] = 5.0f;
        p.h_diag[j] = 1.0f;
    }
    p.b_clf = 1.0f;
    p.xi = 10.0f;
    return p;
}

static void add_row(sy_qp_problem_t *p, float a0, float a1, float a2, float b)
{
    p->a_cbf[p->n_cbf][0] = a0;
    p->a_cbf[p->n_cbf][1] = a1;
    p->a_cbf[p->n_cbf][2] = a2;
    p->b_cbf[p->n_cbf] = b;
    p->n_cbf++;
}

static int inside_box(const sy_qp_problem_t *p, const sy_qp_result_t *r)
{
    int j;
    for (j = 0; j < 3; j++) {
        if (!(r->mu[j] >= p->mu_min[j] && r->mu[j] <= p->mu_max[j])) {
            return 0;
        }
    }
    return 1;
}

static void test_unconstrained(void)
{
    sy_qp_problem_t p = base_problem();
    sy_qp_settings_t s = sy_qp_settings_default();
    sy_qp_result_t r;
    p.mu_d[0] = 1.0f;
    p.mu_d[1] = -2.0f;
    p.mu_d[2] = 0.5f;
    CHECK(sy_qp_solve(&p, &s, &work, &r) == SY_OK);
    CHECK_NEAR(r.mu[0], 1.0f, 1e-6);
    CHECK_NEAR(r.mu[1], -2.0f, 1e-6);
    CHECK_NEAR(r.mu[2], 0.5f, 1e-6);
    CHECK(r.delta == 0.0f && r.iterations == 0 && r.phase == 0);
}

/* One active CBF row with H = diag(1, 4, 1): the projection in the H metric. */
static void test_single_row_weighted(void)
{
    sy_qp_problem_t p = base_problem();
    sy_qp_settings_t s = sy_qp_settings_default();
    sy_qp_result_t r;
    p.mu_d[0] = 2.0f;
    p.mu_d[1] = 2.0f;
    p.h_diag[1] = 4.0f;
    add_row(&p, 1.0f, 1.0f, 0.0f, 1.0f); /* mu_x + mu_y <= 1 */
    CHECK(sy_qp_solve(&p, &s, &work, &r) == SY_OK);
    /* mu = mu_d - lambda H^-1 a, a.mu = 1: lambda (1 + 1/4) = 3. */
    CHECK_NEAR(r.mu[0], 2.0f - 2.4f, 1e-5);
    CHECK_NEAR(r.mu[1], 2.0f - 0.6f, 1e-5);
    CHECK_NEAR(r.lambda_cbf[0], 2.4f, 1e-5);
    CHECK(r.n_active_cbf == 1 && r.active_cbf[0] == 0);
    CHECK(r.cbf_violation <= 1e-5f);
}

/* CLF row with slack: a.mu <= b + delta, cost 1/2|mu - mu_d|^2 + 1/2 xi delta^2. */
static void test_clf_slack(void)
{
    sy_qp_problem_t p = base_problem();
    sy_qp_settings_t s = sy_qp_settings_default();
    sy_qp_result_t r;
    p.mu_d[2] = 3.0f;
    p.a_clf[2] = 1.0f;
    p.b_clf = 1.0f;
    p.xi = 4.0f;
    CHECK(sy_qp_solve(&p, &s, &work, &r) == SY_OK);
    /* mu_z = 3 - nu, delta = nu / xi, mu_z = 1 + delta: nu = 2 xi / (1 + xi) = 1.6. */
    CHECK_NEAR(r.mu[2], 1.4f, 1e-5);
    CHECK_NEAR(r.delta, 0.4f, 1e-5);
    CHECK(r.clf_active == 1);
    CHECK_NEAR(r.lambda_clf, 1.6f, 1e-5);
}

/* Duplicate and parallel rows, and the box. */
static void test_degenerate_rows(void)
{
    sy_qp_problem_t p = base_problem();
    sy_qp_settings_t s = sy_qp_settings_default();
    sy_qp_result_t r;
    p.mu_d[0] = 9.0f;
    add_row(&p, 1.0f, 0.0f, 0.0f, 2.0f);
    add_row(&p, 1.0f, 0.0f, 0.0f, 2.0f);
    add_row(&p, 1000.0f, 0.0f, 0.0f, 2000.0f);
    add_row(&p, 0.001f, 0.0f, 0.0f, 0.003f);
    CHECK(sy_qp_solve(&p, &s, &work, &r) == SY_OK);
    CHECK_NEAR(r.mu[0], 2.0f, 1e-5);
    p.mu_d[0] = -9.0f;
    CHECK(sy_qp_solve(&p, &s, &work, &r) == SY_OK);
    CHECK(r.mu[0] == -5.0f);
    CHECK(r.lambda_box[3] > 0.0f);
}

/* mu_x <= -6 and mu_x >= 6 in the box [-5, 5]: the documented fallback. */
static void test_infeasible_fallback(void)
{
    sy_qp_problem_t p = base_problem();
    sy_qp_settings_t s = sy_qp_settings_default();
    sy_qp_result_t r;
    float t1 = 6.0f, margin;
    p.mu_d[0] = 1.0f;
    p.mu_d[1] = 2.0f;
    add_row(&p, 1.0f, 0.0f, 0.0f, -6.0f);
    add_row(&p, -2.0f, 0.0f, 0.0f, -12.0f);
    CHECK(sy_qp_solve(&p, &s, &work, &r) == SY_QP_INFEASIBLE);
    CHECK(r.status == SY_QP_INFEASIBLE && r.phase == 1);
    CHECK(inside_box(&p, &r));
    margin = SY_QP_RELAX_REL * (1.0f + t1 + 6.0f);
    CHECK_NEAR(r.cbf_relax, t1 + margin, 1e-4);
    CHECK_NEAR(r.mu[0], margin, 1e-4); /* mu_x <= -6 + t_relax is active */
    CHECK_NEAR(r.mu[1], 2.0f, 1e-5);   /* untouched coordinate */
    CHECK_NEAR(r.cbf_violation, t1 + margin, 1e-4);
}

/* The same infeasible pair with the CLF row mu_y <= 0 + delta violated at the
 * phase-1 point (phase 2 starts with it): min 1/2 (y - 2)^2 + 5 delta^2 with
 * delta = y gives y = delta = 2/11, lambda_clf = xi delta = 20/11. */
static void test_infeasible_fallback_clf(void)
{
    sy_qp_problem_t p = base_problem();
    sy_qp_settings_t s = sy_qp_settings_default();
    sy_qp_result_t r;
    float margin = SY_QP_RELAX_REL * (1.0f + 6.0f + 6.0f);
    p.mu_d[0] = 1.0f;
    p.mu_d[1] = 2.0f;
    p.a_clf[1] = 1.0f;
    p.b_clf = 0.0f;
    add_row(&p, 1.0f, 0.0f, 0.0f, -6.0f);
    add_row(&p, -2.0f, 0.0f, 0.0f, -12.0f);
    CHECK(sy_qp_solve(&p, &s, &work, &r) == SY_QP_INFEASIBLE);
    CHECK(r.phase == 1 && r.clf_active == 1 && inside_box(&p, &r));
    CHECK_NEAR(r.mu[0], margin, 1e-4);
    CHECK_NEAR(r.mu[1], 2.0f / 11.0f, 1e-5);
    CHECK_NEAR(r.delta, 2.0f / 11.0f, 1e-5);
    CHECK_NEAR(r.lambda_clf, 20.0f / 11.0f, 1e-4);
}

/* Many obstacles all around: the box cannot satisfy them; output still finite. */
static void test_crowded_infeasible(void)
{
    sy_qp_problem_t p = base_problem();
    sy_qp_settings_t s = sy_qp_settings_default();
    sy_qp_result_t r;
    int k;
    for (k = 0; k < SY_MAX_OBSTACLES; k++) {
        float a = 6.2831853f * (float)k / (float)SY_MAX_OBSTACLES;
        add_row(&p, -cosf(a), -sinf(a), 0.3f * (float)(k % 3 - 1), -1.0f);
    }
    CHECK(sy_qp_solve(&p, &s, &work, &r) == SY_QP_INFEASIBLE);
    CHECK(inside_box(&p, &r));
    CHECK(isfinite(r.mu[0]) && isfinite(r.mu[1]) && isfinite(r.mu[2]) && isfinite(r.delta));
    CHECK(r.cbf_relax > 0.9f && r.cbf_violation <= r.cbf_relax);
    CHECK(r.iterations > 0 && r.iterations <= 3 * s.max_iter);
}

static void test_iteration_limit(void)
{
    sy_qp_problem_t p = base_problem();
    sy_qp_settings_t s = sy_qp_settings_default();
    sy_qp_result_t r;
    p.mu_d[0] = 4.0f;
    p.mu_d[1] = 4.0f;
    add_row(&p, 1.0f, 0.0f, 0.0f, 1.0f);
    add_row(&p, 0.0f, 1.0f, 0.0f, 1.0f);
    add_row(&p, 1.0f, 1.0f, 1.0f, 1.0f);
    s.max_iter = 1;
    CHECK(sy_qp_solve(&p, &s, &work, &r) == SY_QP_ITERATION_LIMIT);
    CHECK(r.status == SY_QP_ITERATION_LIMIT && inside_box(&p, &r));
}

static void test_invalid_inputs(void)
{
    sy_qp_problem_t p = base_problem();
    sy_qp_settings_t s = sy_qp_settings_default();
    sy_qp_result_t r;
    r.status = 77;
    CHECK(sy_qp_solve(NULL, &s, &work, &r) == SY_ERR_NULL);
    CHECK(sy_qp_solve(&p, NULL, &work, &r) == SY_ERR_NULL);
    CHECK(sy_qp_solve(&p, &s, NULL, &r) == SY_ERR_NULL);
    CHECK(sy_qp_solve(&p, &s, &work, NULL) == SY_ERR_NULL);
    p.n_cbf = SY_MAX_OBSTACLES + 1;
    CHECK(sy_qp_solve(&p, &s, &work, &r) == SY_ERR_COUNT);
    p.n_cbf = -1;
    CHECK(sy_qp_solve(&p, &s, &work, &r) == SY_ERR_COUNT);
    p = base_problem();
    p.mu_d[1] = NAN;
    CHECK(sy_qp_solve(&p, &s, &work, &r) == SY_ERR_NONFINITE);
    p = base_problem();
    p.xi = INFINITY;
    CHECK(sy_qp_solve(&p, &s, &work, &r) == SY_ERR_NONFINITE);
    p = base_problem();
    add_row(&p, 1.0f, NAN, 0.0f, 1.0f);
    CHECK(sy_qp_solve(&p, &s, &work, &r) == SY_ERR_NONFINITE);
    p = base_problem();
    p.b_clf = 1.0e7f;
    CHECK(sy_qp_solve(&p, &s, &work, &r) == SY_ERR_RANGE);
    p = base_problem();
    p.h_diag[2] = 0.0f;
    CHECK(sy_qp_solve(&p, &s, &work, &r) == SY_ERR_RANGE);
    p = base_problem();
    p.xi = -1.0f;
    CHECK(sy_qp_solve(&p, &s, &work, &r) == SY_ERR_RANGE);
    p = base_problem();
    p.mu_min[0] = 6.0f;
    CHECK(sy_qp_solve(&p, &s, &work, &r) == SY_ERR_RANGE);
    p = base_problem();
    s.max_iter = 0;
    CHECK(sy_qp_solve(&p, &s, &work, &r) == SY_ERR_RANGE);
    CHECK(r.status == 77); /* errors leave the result untouched */
    s.max_iter = INT_MIN;  /* no overflow in the range test (fuzz_qp found one) */
    CHECK(sy_qp_solve(&p, &s, &work, &r) == SY_ERR_RANGE);
    s.max_iter = SY_QP_MAX_ITER_CAP + 1;
    CHECK(sy_qp_solve(&p, &s, &work, &r) == SY_ERR_RANGE);
    s.max_iter = SY_QP_MAX_ITER_CAP;
    CHECK(sy_qp_solve(&p, &s, &work, &r) == SY_OK);
}

static void test_batch(void)
{
    static sy_qp_problem_t probs[3];
    static sy_qp_result_t res[3];
    sy_qp_settings_t s = sy_qp_settings_default();
    int i;
    for (i = 0; i < 3; i++) {
        probs[i] = base_problem();
        probs[i].mu_d[0] = (float)i;
    }
    probs[1].h_diag[0] = -1.0f;
    CHECK(sy_qp_solve_batch(probs, 3, &s, &work, res) == SY_ERR_RANGE);
    CHECK(res[0].status == SY_OK && res[1].status == SY_ERR_RANGE && res[2].status == SY_OK);
    CHECK_NEAR(res[2].mu[0], 2.0f, 1e-6);
}

/* The result does not depend on what the workspace held before: zeroed, all
 * bits set (NaN patterns) and left over from another problem (its row scales
 * from other weights) give the same
 * bytes. Covers the direct solve, the CLF slack, a row violated everywhere in
 * the box with unequal weights (the direct solve is skipped) and a violated
 * constant row. */
static void test_workspace_history(void)
{
    sy_qp_problem_t probs[4];
    sy_qp_settings_t s = sy_qp_settings_default();
    int i, fill;
    for (i = 0; i < 4; i++) {
        probs[i] = base_problem();
        probs[i].h_diag[1] = 4.0f;
        probs[i].h_diag[2] = 9.0f;
        probs[i].mu_d[0] = 1.0f;
        probs[i].mu_d[1] = -2.0f;
        add_row(&probs[i], 0.6f, 0.8f, 0.0f, -1.0f);
    }
    probs[1].a_clf[0] = 1.0f;
    probs[1].b_clf = -3.0f;
    add_row(&probs[2], 1.0f, 0.0f, 0.0f, -10.0f); /* mu_0 <= -10, box mu_0 >= -5 */
    probs[2].a_clf[1] = 1.0f;
    probs[2].b_clf = -4.0f;
    add_row(&probs[3], 0.0f, 0.0f, 0.0f, -1.0f); /* 0 <= -1 */
    for (i = 0; i < 4; i++) {
        sy_qp_result_t ref, r;
        sy_status_t st_ref, st;
        memset(&work, 0, sizeof work);
        memset(&ref, 0, sizeof ref);
        st_ref = sy_qp_solve(&probs[i], &s, &work, &ref);
        CHECK(st_ref == (i < 2 ? SY_OK : SY_QP_INFEASIBLE));
        for (fill = 0; fill < 2; fill++) {
            if (fill == 0) {
                memset(&work, 0xff, sizeof work);
            } else { /* the same rows, other weights, feasible: a direct solve */
                sy_qp_problem_t other = probs[i];
                sy_qp_result_t r_other;
                other.h_diag[0] = 9.0f;
                other.h_diag[2] = 1.0f;
                other.mu_d[0] = 2.0f;
                other.mu_min[0] = -20.0f;
                other.b_cbf[other.n_cbf - 1] = i == 3 ? 1.0f : other.b_cbf[other.n_cbf - 1];
                CHECK(sy_qp_solve(&other, &s, &work, &r_other) == SY_OK && r_other.iterations > 0);
            }
            memset(&r, 0, sizeof r);
            st = sy_qp_solve(&probs[i], &s, &work, &r);
            CHECK(st == st_ref && memcmp(&r, &ref, sizeof r) == 0);
        }
    }
}

/* Values at the input limits are valid even when many are large together (the
 * quick range check sums them; qp_validate then decides). */
static void test_large_valid_values(void)
{
    sy_qp_problem_t p = base_problem();
    sy_qp_settings_t s = sy_qp_settings_default();
    sy_qp_result_t r;
    int j;
    for (j = 0; j < 3; j++) {
        p.mu_min[j] = -SY_QP_MAX_ABS;
        p.mu_max[j] = SY_QP_MAX_ABS;
    }
    p.mu_d[0] = 1.0f;
    CHECK(sy_qp_solve(&p, &s, &work, &r) == SY_OK);
    CHECK(r.phase == 0 && r.iterations == 0 && r.mu[0] == 1.0f);
    add_row(&p, 1.0f, 0.0f, 0.0f, -2.0f); /* mu_0 <= -2 */
    CHECK(sy_qp_solve(&p, &s, &work, &r) == SY_OK);
    CHECK_NEAR(r.mu[0], -2.0f, 1e-5);
    p.mu_max[2] = 2.0f * SY_QP_MAX_ABS; /* beyond the limit: still rejected */
    CHECK(sy_qp_solve(&p, &s, &work, &r) == SY_ERR_RANGE);
}

int main(void)
{
    test_unconstrained();
    test_single_row_weighted();
    test_clf_slack();
    test_degenerate_rows();
    test_infeasible_fallback();
    test_infeasible_fallback_clf();
    test_crowded_infeasible();
    test_iteration_limit();
    test_invalid_inputs();
    test_batch();
    test_workspace_history();
    test_large_valid_values();
    return check_report("test_qp");
}
