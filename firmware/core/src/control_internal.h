/* Internal to the core: the parameter checks and the unchecked computations
 * behind the control.h entry points, so that sy_controller_step can check its
 * parameters and inputs once per step and then run the stages. Each public
 * entry point is "check, then the same core", so there is one implementation
 * of every rule. The cores still turn a non-finite result (overflow from huge
 * but finite inputs) into SY_ERR_NONFINITE. */
#ifndef SAFEYAW_CONTROL_INTERNAL_H
#define SAFEYAW_CONTROL_INTERNAL_H

#include <stdint.h>
#include <string.h>

#include "compiler.h"
#include "safeyaw/control.h"

/* 1 if all n values are finite: x - x is 0 for finite x and NaN otherwise,
 * so one comparison at the end replaces a branch per value. Inlined and
 * written out (n is a constant at every call, at most 36). */
SY_INLINE int sy_all_finite(const float *x, int n)
{
    float acc = 0.0f;
    int i;
    SY_UNROLL(36)
    for (i = 0; i < n; i++) {
        acc += x[i] - x[i];
    }
    return acc == 0.0f;
}

/* 0 for finite x, NaN otherwise: a sum of these tested once replaces an
 * isfinite test and branch per value (as in sy_all_finite). */
SY_INLINE float sy_nan_unless_finite(float x)
{
    return x - x;
}

/* The bit pattern of *x: compared as integers, two floats cost two pipelined
 * LDRs and an EOR on the M4 instead of two VLDRs, a VCMP and a VMRS. */
SY_INLINE uint32_t sy_f32_bits(const float *x)
{
    uint32_t u;
    memcpy(&u, x, sizeof u);
    return u;
}

/* The general case of sy_symmetric_check: every entry checked for
 * finiteness, then the largest asymmetry against 1e-5 of the largest entry. */
sy_status_t sy_symmetric_check_full(const float *m, int n);

/* SY_ERR_NONFINITE unless every entry of the n x n row-major m is finite,
 * SY_ERR_RANGE unless max |m_ij - m_ji| <= 1e-5 max |m_ij|, else SY_OK (the
 * CLF's P, the inertia J; n a constant <= 6). A bit-for-bit symmetric m (the
 * usual case) has zero asymmetry and needs no largest entry, and its lower
 * triangle is finite if the upper one is. */
SY_INLINE sy_status_t sy_symmetric_check(const float *m, int n)
{
    uint32_t diff = 0;
    float acc = 0.0f;
    int i, j;

    SY_UNROLL(6)
    for (i = 0; i < n; i++) {
        SY_UNROLL(6)
        for (j = i; j < n; j++) {
            acc += m[i * n + j] - m[i * n + j];
        }
    }
    if (!(acc == 0.0f)) {
        return SY_ERR_NONFINITE;
    }
    SY_UNROLL(6)
    for (i = 0; i < n; i++) {
        SY_UNROLL(6)
        for (j = i + 1; j < n; j++) {
            diff |= sy_f32_bits(&m[i * n + j]) ^ sy_f32_bits(&m[j * n + i]);
        }
    }
    return diff == 0 ? SY_OK : sy_symmetric_check_full(m, n);
}

/* SY_ERR_NONFINITE if K is not finite. The small parameter checks are
 * inlined: the step runs each once, where a call costs a good part of it. */
SY_INLINE sy_status_t sy_ctl_position_params_check(const sy_ctl_position_params_t *params)
{
    return sy_all_finite(&params->k[0][0], 18) ? SY_OK : SY_ERR_NONFINITE;
}

/* e = [r_d - r; v_d - v], the tracking error of eq. LQR and of the CLF row:
 * computed once per step for both cores. */
SY_INLINE void sy_ctl_tracking_error(const float r_m[3], const float v_m_s[3], const float r_d_m[3],
                                     const float v_d_m_s[3], float e[6])
{
    int i;
    SY_UNROLL(3)
    for (i = 0; i < 3; i++) {
        e[i] = r_d_m[i] - r_m[i];
        e[i + 3] = v_d_m_s[i] - v_m_s[i];
    }
}

/* sy_ctl_position on checked parameters and the finite tracking error e
 * (a_d_m_s2 not NULL); writes mu_d_m_s2 also when it returns
 * SY_ERR_NONFINITE (overflow). */
sy_status_t sy_ctl_position_core(const sy_ctl_position_params_t *params, const float e[6],
                                 const float a_d_m_s2[3], float mu_d_m_s2[3]);

/* The thrust-parameter checks of sy_ctl_attitude_target. */
SY_INLINE sy_status_t sy_ctl_thrust_params_check(const sy_ctl_thrust_params_t *p)
{
    if (!(sy_nan_unless_finite(p->mass_kg) + sy_nan_unless_finite(p->gravity_m_s2) +
              sy_nan_unless_finite(p->tilt_max_rad) +
              sy_nan_unless_finite(p->min_vertical_force_n) ==
          0.0f)) {
        return SY_ERR_NONFINITE;
    }
    if (!(p->mass_kg > 0.0f) || !(p->gravity_m_s2 > 0.0f) || !(p->tilt_max_rad > 0.0f) ||
        !(p->tilt_max_rad < 0.5f * SY_PI) || !(p->min_vertical_force_n > 0.0f)) {
        return SY_ERR_RANGE;
    }
    return SY_OK;
}

/* sy_ctl_attitude_target on checked parameters, finite mu and |psi_d| <=
 * SY_MAX_ABS_ANGLE_RAD. */
sy_status_t sy_ctl_attitude_target_core(const sy_ctl_thrust_params_t *params,
                                        const float mu_m_s2[3], float psi_d_rad,
                                        sy_ctl_attitude_target_t *target);
/* The gain and inertia checks of sy_ctl_attitude. */
sy_status_t sy_ctl_attitude_params_check(const sy_ctl_attitude_params_t *params);
/* sy_ctl_attitude on checked parameters and finite w, w_d, wdot_d (not NULL);
 * q and q_d are still checked (sy_ctl_quat_error). */
sy_status_t sy_ctl_attitude_core(const sy_ctl_attitude_params_t *params, const float q[4],
                                 const float w_rad_s[3], const float q_d[4],
                                 const float w_d_rad_s[3], const float wdot_d_rad_s2[3],
                                 sy_ctl_attitude_out_t *out);

/* The mixer-parameter checks of sy_ctl_mix. */
SY_INLINE sy_status_t sy_ctl_mixer_params_check(const sy_ctl_mixer_params_t *params)
{
    if (!(sy_nan_unless_finite(params->arm_m) + sy_nan_unless_finite(params->thrust_to_torque_m) +
              sy_nan_unless_finite(params->thrust_max_n) ==
          0.0f)) {
        return SY_ERR_NONFINITE;
    }
    if (!(params->arm_m > 0.0f) || !(params->thrust_to_torque_m > 0.0f) ||
        !(params->thrust_max_n > 0.0f)) {
        return SY_ERR_RANGE;
    }
    return SY_OK;
}

/* sy_ctl_mix on checked parameters and finite thrust and torques. */
sy_status_t sy_ctl_mix_core(const sy_ctl_mixer_params_t *params, float thrust_n,
                            const float tau_n_m[3], sy_ctl_mix_out_t *out);

#endif /* SAFEYAW_CONTROL_INTERNAL_H */
