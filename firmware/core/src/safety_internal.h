/* Internal to the core: the parameter checks and the unchecked computations
 * behind sy_cbf_row and sy_clf_row, so that sy_controller_step can check its
 * parameters and inputs once per step and then run the stages. Each public
 * entry point is "check, then the same core", so there is one implementation
 * of every rule. The cores still turn a non-finite result (overflow from huge
 * but finite inputs) into SY_ERR_NONFINITE, but write *row before that check
 * (the step's rows are scratch; the public entry points copy on success). A
 * store after the check becomes an IT-predicated VSTR, which the emulated M4
 * bench (unicorn with a memory-write hook) can leave in a corrupt IT state. */
#ifndef SAFEYAW_SAFETY_INTERNAL_H
#define SAFEYAW_SAFETY_INTERNAL_H

#include <math.h>

#include "control_internal.h" /* sy_all_finite */
#include "safeyaw/safety.h"
#include "safeyaw/vec3.h"

/* SY_ERR_NONFINITE or SY_ERR_RANGE (R < 0, zeta < 1, omega_n <= 0, reversal
 * not 0 or 1), else SY_OK.
 * The small checks are inlined: the step runs each once, where a call costs
 * a good part of the check. */
SY_INLINE sy_status_t sy_cbf_params_check(const sy_cbf_params_t *params)
{
    if (!(sy_nan_unless_finite(params->radius_m) + sy_nan_unless_finite(params->zeta) +
              sy_nan_unless_finite(params->omega_n_rad_s) ==
          0.0f)) {
        return SY_ERR_NONFINITE;
    }
    if (!(params->radius_m >= 0.0f) || !(params->zeta >= 1.0f) || !(params->omega_n_rad_s > 0.0f) ||
        (params->reversal != 0 && params->reversal != 1)) {
        return SY_ERR_RANGE;
    }
    return SY_OK;
}

/* sy_cbf_row on checked parameters and finite inputs (ac_m_s2 not NULL).
 * Inlined: the step runs it once per obstacle, where the call (seven
 * pointers, three on the stack) costs about a fifth of it again. */
SY_INLINE sy_status_t sy_cbf_row_core(const sy_cbf_params_t *params, const float r_m[3],
                                      const float v_m_s[3], const float rc_m[3],
                                      const float vc_m_s[3], const float ac_m_s2[3],
                                      sy_cbf_row_t *row)
{
    sy_status_t status = SY_OK;
    const sy_v3_t ac = sy_v3_load(ac_m_s2);
    const sy_v3_t d = sy_v3_sub(sy_v3_load(rc_m), sy_v3_load(r_m));
    const sy_v3_t vc = sy_v3_load(vc_m_s);
    const sy_v3_t w = sy_v3_sub(vc, sy_v3_load(v_m_s));
    sy_v3_t u, w_perp;
    float n, curvature, barrier, rate, b, k1, k0;

    n = sy_v3_norm(d);
    if (n >= SY_CBF_MIN_DIST_M) {
        u = sy_v3_scale(d, 1.0f / n);
        rate = sy_v3_dot(u, w);
        /* |w|^2 - (u.w)^2 as |w - (u.w) u|^2: never negative. */
        w_perp = sy_v3_sub(w, sy_v3_scale(u, rate));
        curvature = sy_v3_norm2(w_perp) / n;
    } else {
        u = sy_v3(0.0f, 0.0f, -1.0f);
        rate = sy_v3_dot(u, w);
        curvature = 0.0f;
        status = SY_CLAMPED;
    }
    if (params->reversal) {
        /* ours: drop the obstacle's receding radial speed u . v_c > 0 from B'
         * (v_c moved along u only, so the curvature term keeps its value) */
        const float away = sy_v3_dot(u, vc);
        rate -= away > 0.0f ? away : 0.0f;
    }
    barrier = n - params->radius_m;
    k1 = 2.0f * params->zeta * params->omega_n_rad_s;
    k0 = params->omega_n_rad_s * params->omega_n_rad_s;
    b = sy_v3_dot(u, ac) + curvature + k1 * rate + k0 * barrier;
    sy_v3_store(u, row->a); /* stored before the check: see the top of this file */
    row->b = b;
    row->barrier_m = barrier;
    row->barrier_rate_m_s = rate;
    if (!(sy_nan_unless_finite(b) + sy_nan_unless_finite(barrier) + sy_nan_unless_finite(rate) ==
          0.0f)) {
        return SY_ERR_NONFINITE; /* overflow from huge inputs */
    }
    return status;
}

/* The P and rate checks of sy_clf_row. */
sy_status_t sy_clf_params_check(const sy_clf_params_t *params);
/* sy_clf_row on checked parameters and the tracking error e
 * (sy_ctl_tracking_error; a_d_m_s2 not NULL). */
sy_status_t sy_clf_row_core(const sy_clf_params_t *params, const float e[6],
                            const float a_d_m_s2[3], sy_clf_row_t *row);

#endif /* SAFEYAW_SAFETY_INTERNAL_H */
