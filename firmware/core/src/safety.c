/* CBF and CLF rows of the CLF-CBF-QP (eqs. SphericalSafeSet, CBF,
 * LinearCBFConstraint, QPFilter). The maths is written out in safety.h. */
#include "safeyaw/safety.h"

#include <math.h>
#include <stddef.h>

#include "safety_internal.h"
#include "safeyaw/control.h"
#include "safeyaw/vec3.h"

sy_cbf_params_t sy_cbf_params_default(void)
{
    sy_cbf_params_t p;
    p.radius_m = 0.15f;     /* [m] paper Sec. IV: 0.10 m obstacle x safety factor 1.5 */
    p.zeta = 1.0f;          /* [-] critically damped barrier dynamics (chosen here) */
    p.omega_n_rad_s = 2.0f; /* [rad/s] chosen here */
    p.reversal = 0;         /* the paper's barrier rate */
    return p;
}

sy_clf_params_t sy_clf_params_default(void)
{
    sy_clf_params_t p;
    /* [P units] and [1/s]: from the default LQR weights (control.h). */
    (void)sy_ctl_lqr_gains(SY_CTL_LQR_Q_POS, SY_CTL_LQR_Q_VEL, SY_CTL_LQR_R_ACC, NULL, p.p,
                           &p.rate_per_s);
    return p;
}

sy_status_t sy_cbf_row(const sy_cbf_params_t *params, const float r_m[3], const float v_m_s[3],
                       const float rc_m[3], const float vc_m_s[3], const float ac_m_s2[3],
                       sy_cbf_row_t *row)
{
    static const float zero[3] = {0.0f, 0.0f, 0.0f};
    sy_cbf_row_t result;
    sy_status_t status;

    if (params == NULL || r_m == NULL || v_m_s == NULL || rc_m == NULL || vc_m_s == NULL ||
        row == NULL) {
        return SY_ERR_NULL;
    }
    status = sy_cbf_params_check(params);
    if (status != SY_OK) {
        return status;
    }
    if (ac_m_s2 == NULL) {
        ac_m_s2 = zero;
    }
    if (!sy_all_finite(r_m, 3) || !sy_all_finite(v_m_s, 3) || !sy_all_finite(rc_m, 3) ||
        !sy_all_finite(vc_m_s, 3) || !sy_all_finite(ac_m_s2, 3)) {
        return SY_ERR_NONFINITE;
    }
    status = sy_cbf_row_core(params, r_m, v_m_s, rc_m, vc_m_s, ac_m_s2, &result);
    if (status >= 0) {
        *row = result;
    }
    return status;
}

sy_status_t sy_cbf_eval(const sy_cbf_row_t *row, const float mu_m_s2[3], float *h_m_s2)
{
    sy_v3_t a, mu;
    float h;

    if (row == NULL || mu_m_s2 == NULL || h_m_s2 == NULL) {
        return SY_ERR_NULL;
    }
    a = sy_v3_load(row->a);
    mu = sy_v3_load(mu_m_s2);
    if (!sy_v3_isfinite(a) || !sy_v3_isfinite(mu) || !isfinite(row->b)) {
        return SY_ERR_NONFINITE;
    }
    h = row->b - sy_v3_dot(a, mu);
    if (!isfinite(h)) {
        return SY_ERR_NONFINITE;
    }
    *h_m_s2 = h;
    return SY_OK;
}

/* P must be finite, symmetric within 1e-5 of its largest entry and have a
 * positive diagonal. */
static sy_status_t sy_clf_check_p(const float p[6][6])
{
    const sy_status_t status = sy_symmetric_check(&p[0][0], 6);
    if (status != SY_OK) {
        return status;
    }
    return p[0][0] > 0.0f && p[1][1] > 0.0f && p[2][2] > 0.0f && p[3][3] > 0.0f && p[4][4] > 0.0f &&
                   p[5][5] > 0.0f
               ? SY_OK
               : SY_ERR_RANGE;
}

sy_status_t sy_clf_params_check(const sy_clf_params_t *params)
{
    sy_status_t status = sy_clf_check_p(params->p);
    if (status != SY_OK) {
        return status;
    }
    if (!isfinite(params->rate_per_s)) {
        return SY_ERR_NONFINITE;
    }
    if (!(params->rate_per_s >= 0.0f)) {
        return SY_ERR_RANGE;
    }
    return SY_OK;
}

sy_status_t sy_clf_row(const sy_clf_params_t *params, const float r_m[3], const float v_m_s[3],
                       const float r_d_m[3], const float v_d_m_s[3], const float a_d_m_s2[3],
                       sy_clf_row_t *row)
{
    static const float zero[3] = {0.0f, 0.0f, 0.0f};
    float e[6];
    sy_clf_row_t result;
    sy_status_t status;

    if (params == NULL || r_m == NULL || v_m_s == NULL || r_d_m == NULL || v_d_m_s == NULL ||
        row == NULL) {
        return SY_ERR_NULL;
    }
    status = sy_clf_params_check(params);
    if (status != SY_OK) {
        return status;
    }
    if (a_d_m_s2 == NULL) {
        a_d_m_s2 = zero;
    }
    if (!sy_all_finite(r_m, 3) || !sy_all_finite(v_m_s, 3) || !sy_all_finite(r_d_m, 3) ||
        !sy_all_finite(v_d_m_s, 3) || !sy_all_finite(a_d_m_s2, 3)) {
        return SY_ERR_NONFINITE;
    }
    sy_ctl_tracking_error(r_m, v_m_s, r_d_m, v_d_m_s, e);
    status = sy_clf_row_core(params, e, a_d_m_s2, &result);
    if (status >= 0) {
        *row = result;
    }
    return status;
}

sy_status_t sy_clf_row_core(const sy_clf_params_t *params, const float e[6],
                            const float a_d_m_s2[3], sy_clf_row_t *row)
{
    const sy_v3_t a_d = sy_v3_load(a_d_m_s2);
    const sy_v3_t e_v = sy_v3_load(e + 3);
    float pe[6];
    sy_v3_t g, pe_r;
    float value, b;
    int i;

    value = 0.0f;
    SY_UNROLL(6)
    for (i = 0; i < 6; i++) { /* inner product written out as well */
        const float *pi = params->p[i];
        const float s =
            pi[0] * e[0] + pi[1] * e[1] + pi[2] * e[2] + pi[3] * e[3] + pi[4] * e[4] + pi[5] * e[5];
        pe[i] = s;
        value += e[i] * s;
    }
    pe_r = sy_v3_load(pe);
    g = sy_v3_load(pe + 3);
    b = -params->rate_per_s * value - 2.0f * sy_v3_dot(pe_r, e_v) - 2.0f * sy_v3_dot(g, a_d);
    g = sy_v3_scale(g, -2.0f);
    sy_v3_store(g, row->a); /* stored before the check: see safety_internal.h */
    row->b = b;
    row->value = value;
    if (!(sy_nan_unless_finite(b) + sy_nan_unless_finite(value) + sy_nan_unless_finite(g.x) +
              sy_nan_unless_finite(g.y) + sy_nan_unless_finite(g.z) ==
          0.0f)) {
        return SY_ERR_NONFINITE;
    }
    return SY_OK;
}
