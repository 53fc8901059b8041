/* Position law (eq. LQR), f_d = m (mu - g), desired attitude, quaternion
 * attitude law (eqs. QuaternionError, AttitudeController, AttitudeIO) and the
 * Crazyflie 2.1 X mixer. Rules and conventions are written out in control.h. */
#include "safeyaw/control.h"

#include <math.h>
#include <stddef.h>

#include "control_internal.h"
#include "fastmath.h"
#include "safeyaw/vec3.h"

/* max/min without newlib calls (inputs are finite here). */
static inline float sy_ctl_max(float a, float b)
{
    return a > b ? a : b;
}

static inline float sy_ctl_min(float a, float b)
{
    return a < b ? a : b;
}

/* ------------------------------------------------------------------ defaults
 */

sy_ctl_position_params_t sy_ctl_position_params_default(void)
{
    sy_ctl_position_params_t p;
    /* [1/s^2 | 1/s] closed-form LQR with the SY_CTL_LQR_* weights */
    (void)sy_ctl_lqr_gains(SY_CTL_LQR_Q_POS, SY_CTL_LQR_Q_VEL, SY_CTL_LQR_R_ACC, p.k, NULL, NULL);
    return p;
}

sy_ctl_thrust_params_t sy_ctl_thrust_params_default(void)
{
    sy_ctl_thrust_params_t p;
    p.mass_kg = 0.029f;                             /* [kg] DESIGN.md: CF 2.1 with 2.1+ props */
    p.gravity_m_s2 = 9.81f;                         /* [m/s^2] paper, f_d equation */
    p.tilt_max_rad = 0.7853981634f;                 /* [rad] 45 deg, chosen here */
    p.min_vertical_force_n = 0.1f * 0.029f * 9.81f; /* [N] 0.1 m g, chosen here */
    return p;
}

sy_ctl_attitude_params_t sy_ctl_attitude_params_default(void)
{
    sy_ctl_attitude_params_t p;
    int i, j;
    /* [1/s^2], [1/s] roll/pitch: with the motors' 72 ms lag the axis is
     * tau s^3 + s^2 + k_w s + k_q / 2; k_q = 400 gives damping 0.19 (800: 0.07,
     * which rings with the mixer saturated; docs/controller.md) */
    p.k_q_per_s2 = 400.0f;
    p.k_w_per_s = 40.0f;
    /* [1/s^2], [1/s] yaw: (k_q/2)^(1/2) = 20 rad/s, critically damped without the
     * lag; the yaw shaping's limits are derived from these (controller.h) */
    p.k_q_yaw_per_s2 = 800.0f;
    p.k_w_yaw_per_s = 40.0f;
    for (i = 0; i < 3; i++) {
        for (j = 0; j < 3; j++) {
            p.inertia_kg_m2[i][j] = 0.0f;
        }
    }
    /* [kg m^2] DESIGN.md, Foerster 2015 (crazyflie-firmware controller_lee.c) */
    p.inertia_kg_m2[0][0] = 16.571710e-6f;
    p.inertia_kg_m2[1][1] = 16.655602e-6f;
    p.inertia_kg_m2[2][2] = 29.261652e-6f;
    return p;
}

sy_ctl_mixer_params_t sy_ctl_mixer_params_default(void)
{
    sy_ctl_mixer_params_t p;
    p.arm_m = 0.046f;                     /* [m] DESIGN.md, platform_defaults_cf2.h */
    p.thrust_to_torque_m = 0.0069928949f; /* [m] platform_defaults_cf2.h, 2.1+ props */
    p.thrust_max_n = 0.12f;               /* [N] DESIGN.md, THRUST_MAX per motor */
    return p;
}

/* ---------------------------------------------------------------------- LQR */

sy_status_t sy_ctl_lqr_gains(float q_pos, float q_vel, float r_acc, float k[3][6], float p[6][6],
                             float *clf_rate_per_s)
{
    float k1, k2, p11, p12, p22, m11, m12, m22, det_p, det_m, beta, disc;
    int i, j;

    if (!isfinite(q_pos) || !isfinite(q_vel) || !isfinite(r_acc)) {
        return SY_ERR_NONFINITE;
    }
    if (!(q_pos > 0.0f) || !(q_vel >= 0.0f) || !(r_acc > 0.0f)) {
        return SY_ERR_RANGE;
    }
    k1 = sqrtf(q_pos / r_acc);
    k2 = sqrtf(q_vel / r_acc + 2.0f * k1);
    p11 = r_acc * k1 * k2;
    p12 = r_acc * k1;
    p22 = r_acc * k2;
    /* M = Q + K^T R K per axis; smallest root of det(M - c P) = 0 written as
     * 2 det M / (beta + sqrt(beta^2 - 4 det P det M)) (no cancellation). */
    m11 = q_pos + r_acc * k1 * k1;
    m12 = r_acc * k1 * k2;
    m22 = q_vel + r_acc * k2 * k2;
    det_p = p11 * p22 - p12 * p12;
    det_m = m11 * m22 - m12 * m12;
    beta = m11 * p22 + m22 * p11 - 2.0f * m12 * p12;
    disc = sqrtf(sy_ctl_max(beta * beta - 4.0f * det_p * det_m, 0.0f));
    if (!isfinite(k2) || !isfinite(beta * beta) || !(beta + disc > 0.0f)) {
        return SY_ERR_RANGE;
    }
    if (k != NULL) {
        for (i = 0; i < 3; i++) {
            for (j = 0; j < 6; j++) {
                k[i][j] = 0.0f;
            }
            k[i][i] = k1;
            k[i][i + 3] = k2;
        }
    }
    if (p != NULL) {
        for (i = 0; i < 6; i++) {
            for (j = 0; j < 6; j++) {
                p[i][j] = 0.0f;
            }
        }
        for (i = 0; i < 3; i++) {
            p[i][i] = p11;
            p[i][i + 3] = p12;
            p[i + 3][i] = p12;
            p[i + 3][i + 3] = p22;
        }
    }
    if (clf_rate_per_s != NULL) {
        *clf_rate_per_s = 2.0f * det_m / (beta + disc);
    }
    return SY_OK;
}

/* ----------------------------------------------------------- position law */

sy_status_t sy_ctl_position(const sy_ctl_position_params_t *params, const float r_m[3],
                            const float v_m_s[3], const float r_d_m[3], const float v_d_m_s[3],
                            const float a_d_m_s2[3], float mu_d_m_s2[3])
{
    static const float zero[3] = {0.0f, 0.0f, 0.0f};
    float e[6], mu[3];
    sy_status_t status;

    if (params == NULL || r_m == NULL || v_m_s == NULL || r_d_m == NULL || v_d_m_s == NULL ||
        mu_d_m_s2 == NULL) {
        return SY_ERR_NULL;
    }
    if (a_d_m_s2 == NULL) {
        a_d_m_s2 = zero;
    }
    if (!sy_all_finite(r_m, 3) || !sy_all_finite(v_m_s, 3) || !sy_all_finite(r_d_m, 3) ||
        !sy_all_finite(v_d_m_s, 3) || !sy_all_finite(a_d_m_s2, 3) ||
        sy_ctl_position_params_check(params) != SY_OK) {
        return SY_ERR_NONFINITE;
    }
    sy_ctl_tracking_error(r_m, v_m_s, r_d_m, v_d_m_s, e);
    status = sy_ctl_position_core(params, e, a_d_m_s2, mu);
    if (status == SY_OK) {
        mu_d_m_s2[0] = mu[0];
        mu_d_m_s2[1] = mu[1];
        mu_d_m_s2[2] = mu[2];
    }
    return status;
}

sy_status_t sy_ctl_position_core(const sy_ctl_position_params_t *params, const float e[6],
                                 const float a_d_m_s2[3], float mu_d_m_s2[3])
{
    int i;

    SY_UNROLL(3)
    for (i = 0; i < 3; i++) { /* rows written out too: -Os keeps loops rolled */
        const float *k = params->k[i];
        mu_d_m_s2[i] = a_d_m_s2[i] + k[0] * e[0] + k[1] * e[1] + k[2] * e[2] + k[3] * e[3] +
                       k[4] * e[4] + k[5] * e[5];
    }
    /* stored before the check, as the safety cores (safety_internal.h) */
    return sy_all_finite(mu_d_m_s2, 3) ? SY_OK : SY_ERR_NONFINITE;
}

/* -------------------------------------------------------- desired attitude */

/* Unit quaternion [w, x, y, z] of the rotation matrix with columns x, y, z
 * (Shepperd: branch on the largest of w, x, y, z), signed so that w >= 0. */
static void sy_ctl_quat_from_axes(sy_v3_t xb, sy_v3_t yb, sy_v3_t zb, float q[4])
{
    /* R[i][j]: row i, column j; columns are xb, yb, zb. */
    const float r00 = xb.x, r01 = yb.x, r02 = zb.x;
    const float r10 = xb.y, r11 = yb.y, r12 = zb.y;
    const float r20 = xb.z, r21 = yb.z, r22 = zb.z;
    const float tr = r00 + r11 + r22;
    float s, r, w, x, y, z, inv;

    if (tr > 0.0f) {
        s = 2.0f * sqrtf(1.0f + tr);
        r = 1.0f / s; /* one division, three products */
        w = 0.25f * s;
        x = (r21 - r12) * r;
        y = (r02 - r20) * r;
        z = (r10 - r01) * r;
    } else if (r00 > r11 && r00 > r22) {
        s = 2.0f * sqrtf(sy_ctl_max(1.0f + r00 - r11 - r22, 0.0f));
        r = 1.0f / s;
        w = (r21 - r12) * r;
        x = 0.25f * s;
        y = (r01 + r10) * r;
        z = (r02 + r20) * r;
    } else if (r11 > r22) {
        s = 2.0f * sqrtf(sy_ctl_max(1.0f + r11 - r00 - r22, 0.0f));
        r = 1.0f / s;
        w = (r02 - r20) * r;
        x = (r01 + r10) * r;
        y = 0.25f * s;
        z = (r12 + r21) * r;
    } else {
        s = 2.0f * sqrtf(sy_ctl_max(1.0f + r22 - r00 - r11, 0.0f));
        r = 1.0f / s;
        w = (r10 - r01) * r;
        x = (r02 + r20) * r;
        y = (r12 + r21) * r;
        z = 0.25f * s;
    }
    inv = 1.0f / sqrtf(w * w + x * x + y * y + z * z);
    if (w < 0.0f) {
        inv = -inv;
    }
    q[0] = w * inv;
    q[1] = x * inv;
    q[2] = y * inv;
    q[3] = z * inv;
}

sy_status_t sy_ctl_attitude_target(const sy_ctl_thrust_params_t *params, const float mu_m_s2[3],
                                   float psi_d_rad, sy_ctl_attitude_target_t *target)
{
    sy_status_t status;

    if (params == NULL || mu_m_s2 == NULL || target == NULL) {
        return SY_ERR_NULL;
    }
    status = sy_ctl_thrust_params_check(params);
    if (status != SY_OK) {
        return status;
    }
    if (!sy_all_finite(mu_m_s2, 3) || !isfinite(psi_d_rad)) {
        return SY_ERR_NONFINITE;
    }
    if (!(fabsf(psi_d_rad) <= SY_MAX_ABS_ANGLE_RAD)) {
        return SY_ERR_RANGE;
    }
    return sy_ctl_attitude_target_core(params, mu_m_s2, psi_d_rad, target);
}

sy_status_t sy_ctl_attitude_target_core(const sy_ctl_thrust_params_t *params,
                                        const float mu_m_s2[3], float psi_d_rad,
                                        sy_ctl_attitude_target_t *target)
{
    sy_status_t status = SY_OK;
    const sy_v3_t mu = sy_v3_load(mu_m_s2);
    sy_v3_t f, zb, xb, yb, yc;
    float horiz, horiz_max, thrust, c, s;
    float q[4];

    /* f_d = m (mu - g), g = [0, 0, -gravity] */
    f = sy_v3_scale(sy_v3(mu.x, mu.y, mu.z + params->gravity_m_s2), params->mass_kg);
    if (!(sy_nan_unless_finite(f.x) + sy_nan_unless_finite(f.y) + sy_nan_unless_finite(f.z) ==
          0.0f)) {
        return SY_ERR_NONFINITE;
    }
    /* 1. minimum vertical force */
    if (f.z < params->min_vertical_force_n) {
        f.z = params->min_vertical_force_n;
        status = SY_CLAMPED;
    }
    /* 2. tilt limit on the horizontal part */
    horiz = sqrtf(f.x * f.x + f.y * f.y);
    sy_sincos(params->tilt_max_rad, &c, &s); /* table sin/cos: no newlib trig stack */
    horiz_max = f.z * (s / c);
    if (!(sy_nan_unless_finite(horiz) + sy_nan_unless_finite(horiz_max) == 0.0f)) {
        return SY_ERR_NONFINITE;
    }
    if (horiz > horiz_max) {
        const float k = horiz_max / horiz;
        f.x *= k;
        f.y *= k;
        status = SY_CLAMPED;
    }
    /* 3. body z axis and collective thrust */
    thrust = sy_v3_norm(f);
    if (!isfinite(thrust)) {
        return SY_ERR_NONFINITE;
    }
    zb = sy_v3_scale(f, 1.0f / thrust);
    /* 4. body x in the vertical plane of heading psi_d */
    sy_sincos(psi_d_rad, &c, &s);
    yc = sy_v3(-s, c, 0.0f);
    xb = sy_v3_cross(yc, zb);
    xb = sy_v3_scale(xb, 1.0f / sy_v3_norm(xb));
    yb = sy_v3_cross(zb, xb);
    sy_ctl_quat_from_axes(xb, yb, zb, q);

    sy_v3_store(f, target->force_n);
    target->thrust_n = thrust;
    target->q_d[0] = q[0];
    target->q_d[1] = q[1];
    target->q_d[2] = q[2];
    target->q_d[3] = q[3];
    return status;
}

/* ------------------------------------------------------------ attitude law */

/* Normalised copy of q; 0 if |q|^2 is outside (0.25, 4) or q is not finite.
 * Inlined: it runs twice per attitude step. */
SY_INLINE sy_status_t sy_ctl_quat_normalise(const float q[4], float out[4])
{
    float n2, inv;
    int i;

    if (!sy_all_finite(q, 4)) {
        return SY_ERR_NONFINITE;
    }
    n2 = q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3];
    if (!(n2 > 0.25f && n2 < 4.0f)) {
        return SY_ERR_RANGE;
    }
    inv = 1.0f / sqrtf(n2);
    SY_UNROLL(4)
    for (i = 0; i < 4; i++) {
        out[i] = q[i] * inv;
    }
    return SY_OK;
}

/* sy_ctl_quat_error without the NULL checks, inlined into the attitude law. */
SY_INLINE sy_status_t sy_ctl_quat_error_core(const float q[4], const float q_d[4], float q_e[4])
{
    float a[4], b[4];
    sy_v3_t av, bv, ev;
    sy_status_t status;

    status = sy_ctl_quat_normalise(q, a);
    if (status != SY_OK) {
        return status;
    }
    status = sy_ctl_quat_normalise(q_d, b);
    if (status != SY_OK) {
        return status;
    }
    /* q^-1 = conj(q) for a unit q: [a0, -av]; Hamilton product with b. */
    av = sy_v3_neg(sy_v3_load(a + 1));
    bv = sy_v3_load(b + 1);
    ev = sy_v3_add(sy_v3_add(sy_v3_scale(bv, a[0]), sy_v3_scale(av, b[0])), sy_v3_cross(av, bv));
    q_e[0] = a[0] * b[0] - sy_v3_dot(av, bv);
    sy_v3_store(ev, q_e + 1);
    return SY_OK;
}

sy_status_t sy_ctl_quat_error(const float q[4], const float q_d[4], float q_e[4])
{
    if (q == NULL || q_d == NULL || q_e == NULL) {
        return SY_ERR_NULL;
    }
    return sy_ctl_quat_error_core(q, q_d, q_e);
}

sy_status_t sy_symmetric_check_full(const float *m, int n)
{
    float acc = 0.0f, mmax = 0.0f, asym = 0.0f;
    int i, j;

    for (i = 0; i < n * n; i++) {
        acc += m[i] - m[i];
    }
    if (!(acc == 0.0f)) {
        return SY_ERR_NONFINITE;
    }
    for (i = 0; i < n * n; i++) {
        mmax = sy_ctl_max(mmax, fabsf(m[i]));
    }
    for (i = 0; i < n; i++) {
        for (j = i + 1; j < n; j++) {
            asym = sy_ctl_max(asym, fabsf(m[i * n + j] - m[j * n + i]));
        }
    }
    return asym <= 1.0e-5f * mmax ? SY_OK : SY_ERR_RANGE;
}

sy_status_t sy_ctl_attitude_params_check(const sy_ctl_attitude_params_t *p)
{
    const float (*j)[3] = p->inertia_kg_m2;
    float m2, m3;
    sy_status_t status;

    if (!(sy_nan_unless_finite(p->k_q_per_s2) + sy_nan_unless_finite(p->k_w_per_s) +
              sy_nan_unless_finite(p->k_q_yaw_per_s2) + sy_nan_unless_finite(p->k_w_yaw_per_s) ==
          0.0f)) {
        return SY_ERR_NONFINITE;
    }
    status = sy_symmetric_check(&j[0][0], 3);
    if (status != SY_OK) {
        return status;
    }
    if (!(p->k_q_per_s2 > 0.0f) || !(p->k_w_per_s > 0.0f) || !(p->k_q_yaw_per_s2 > 0.0f) ||
        !(p->k_w_yaw_per_s > 0.0f)) {
        return SY_ERR_RANGE;
    }
    /* Sylvester: leading principal minors positive (J positive definite). */
    m2 = j[0][0] * j[1][1] - j[0][1] * j[1][0];
    m3 = j[0][0] * (j[1][1] * j[2][2] - j[1][2] * j[2][1]) -
         j[0][1] * (j[1][0] * j[2][2] - j[1][2] * j[2][0]) +
         j[0][2] * (j[1][0] * j[2][1] - j[1][1] * j[2][0]);
    if (!(j[0][0] > 0.0f) || !(m2 > 0.0f) || !(m3 > 0.0f)) {
        return SY_ERR_RANGE;
    }
    return SY_OK;
}

sy_status_t sy_ctl_attitude(const sy_ctl_attitude_params_t *params, const float q[4],
                            const float w_rad_s[3], const float q_d[4], const float w_d_rad_s[3],
                            const float wdot_d_rad_s2[3], sy_ctl_attitude_out_t *out)
{
    static const float zero[3] = {0.0f, 0.0f, 0.0f};
    sy_status_t status;

    if (params == NULL || q == NULL || w_rad_s == NULL || q_d == NULL || out == NULL) {
        return SY_ERR_NULL;
    }
    status = sy_ctl_attitude_params_check(params);
    if (status != SY_OK) {
        return status;
    }
    if (w_d_rad_s == NULL) {
        w_d_rad_s = zero;
    }
    if (wdot_d_rad_s2 == NULL) {
        wdot_d_rad_s2 = zero;
    }
    if (!sy_all_finite(w_rad_s, 3) || !sy_all_finite(w_d_rad_s, 3) ||
        !sy_all_finite(wdot_d_rad_s2, 3)) {
        return SY_ERR_NONFINITE;
    }
    return sy_ctl_attitude_core(params, q, w_rad_s, q_d, w_d_rad_s, wdot_d_rad_s2, out);
}

sy_status_t sy_ctl_attitude_core(const sy_ctl_attitude_params_t *params, const float q[4],
                                 const float w_rad_s[3], const float q_d[4],
                                 const float w_d_rad_s[3], const float wdot_d_rad_s2[3],
                                 sy_ctl_attitude_out_t *out)
{
    const sy_v3_t w = sy_v3_load(w_rad_s);
    const sy_v3_t w_d = sy_v3_load(w_d_rad_s);
    const sy_v3_t wdot_d = sy_v3_load(wdot_d_rad_s2);
    float q_e[4];
    sy_v3_t n_e, nu, jw, tau;
    float sgn;
    sy_status_t status = sy_ctl_quat_error_core(q, q_d, q_e);
    if (status != SY_OK) {
        return status;
    }
    /* eq. AttitudeController, sgn(0) = +1, with the yaw axis's own gains (ours:
     * the paper has one k_q and one k_omega) */
    sgn = q_e[0] >= 0.0f ? 1.0f : -1.0f;
    n_e = sy_v3_load(q_e + 1);
    {
        const sy_v3_t dw = sy_v3_sub(w_d, w);
        const float kq = params->k_q_per_s2 * sgn, kw = params->k_w_per_s;
        nu = sy_v3(kq * n_e.x + kw * dw.x + wdot_d.x, kq * n_e.y + kw * dw.y + wdot_d.y,
                   params->k_q_yaw_per_s2 * sgn * n_e.z + params->k_w_yaw_per_s * dw.z + wdot_d.z);
    }
    /* eq. AttitudeIO */
    jw = sy_v3_mat_mul(&params->inertia_kg_m2[0][0], w);
    tau = sy_v3_add(sy_v3_mat_mul(&params->inertia_kg_m2[0][0], nu), sy_v3_cross(w, jw));
    if (!(sy_nan_unless_finite(nu.x) + sy_nan_unless_finite(nu.y) + sy_nan_unless_finite(nu.z) +
              sy_nan_unless_finite(tau.x) + sy_nan_unless_finite(tau.y) +
              sy_nan_unless_finite(tau.z) ==
          0.0f)) {
        return SY_ERR_NONFINITE;
    }
    sy_v3_store(tau, out->tau_n_m);
    sy_v3_store(nu, out->nu_rad_s2);
    out->q_e[0] = q_e[0];
    out->q_e[1] = q_e[1];
    out->q_e[2] = q_e[2];
    out->q_e[3] = q_e[3];
    return SY_OK;
}

/* ------------------------------------------------------------------- mixer */

/* Motor i's force is f_i = T/4 + (SX_i tau_x / a + SY_i tau_y / a + SZ_i
 * tau_z / k) / 4 with SX = [-1, -1, 1, 1], SY = [-1, 1, 1, -1] and SZ = [-1, 1,
 * -1, 1] (layout in control.h). With u = (tau_x + tau_y) / (4 a), v = (tau_x -
 * tau_y) / (4 a) and w = tau_z / (4 k) the roll/pitch parts are [-u, -v, u, v]
 * and the yaw parts [-w, w, -w, w], bit for bit: a sign flip is exact. */
sy_status_t sy_ctl_mix(const sy_ctl_mixer_params_t *params, float thrust_n, const float tau_n_m[3],
                       sy_ctl_mix_out_t *out)
{
    sy_status_t status;

    if (params == NULL || tau_n_m == NULL || out == NULL) {
        return SY_ERR_NULL;
    }
    status = sy_ctl_mixer_params_check(params);
    if (status != SY_OK) {
        return status;
    }
    if (!isfinite(thrust_n) || !sy_all_finite(tau_n_m, 3)) {
        return SY_ERR_NONFINITE;
    }
    return sy_ctl_mix_core(params, thrust_n, tau_n_m, out);
}

sy_status_t sy_ctl_mix_core(const sy_ctl_mixer_params_t *params, float thrust_n,
                            const float tau_n_m[3], sy_ctl_mix_out_t *out)
{
    float a, k, inv_a, inv_k, fmax, t, tx, ty, tz, span_rp, lam, hi, scale, u, v, w;
    float rp[4], yw[4], f[4];
    int flags = 0, i;

    a = params->arm_m * 0.70710678118f;
    k = params->thrust_to_torque_m;
    fmax = params->thrust_max_n;

    /* 1. collective thrust within [0, 4 f_max] */
    if (thrust_n < 0.0f || thrust_n > 4.0f * fmax) {
        thrust_n = sy_ctl_min(sy_ctl_max(thrust_n, 0.0f), 4.0f * fmax);
        flags |= SY_MIX_THRUST_CLAMPED;
    }
    t = 0.25f * thrust_n;
    tx = tau_n_m[0];
    ty = tau_n_m[1];
    tz = tau_n_m[2];

    /* 2. roll/pitch alone must span at most f_max */
    inv_a = 1.0f / a; /* two divisions instead of ten */
    inv_k = 1.0f / k;
    span_rp = 0.5f * (fabsf(tx) + fabsf(ty)) * inv_a;
    if (!(sy_nan_unless_finite(span_rp) + sy_nan_unless_finite(tz * inv_k) == 0.0f)) {
        return SY_ERR_NONFINITE;
    }
    if (span_rp > fmax) {
        scale = fmax / span_rp;
        tx *= scale;
        ty *= scale;
        flags |= SY_MIX_ROLL_PITCH_SCALED;
        if (tz != 0.0f) {
            tz = 0.0f;
            flags |= SY_MIX_YAW_SCALED;
        }
    }
    /* 3. collective against roll/pitch: lower it if the top motor saturates;
     * if the bottom one would go negative, scale roll/pitch instead of raising
     * the thrust (rp is symmetric: max = -min = span_rp / 2). */
    u = 0.25f * (tx + ty) * inv_a;
    v = 0.25f * (tx - ty) * inv_a;
    w = 0.25f * tz * inv_k;
    hi = sy_ctl_max(fabsf(u), fabsf(v)); /* the top motor's roll/pitch part */
    if (t + hi > fmax) {
        t = fmax - hi;
        flags |= SY_MIX_COLLECTIVE_REDUCED;
    } else if (t - hi < 0.0f) {
        scale = t / hi;
        u *= scale;
        v *= scale;
        flags |= SY_MIX_TORQUE_SCALED;
    }
    rp[0] = -u;
    rp[1] = -v;
    rp[2] = u;
    rp[3] = v;
    yw[0] = -w;
    yw[1] = w;
    yw[2] = -w;
    yw[3] = w;
    /* 4. yaw last, from the headroom left: largest lam in [0, 1] with
     * 0 <= t + rp_i + lam yw_i <= f_max for every motor. */
    lam = 1.0f;
    SY_UNROLL(4)
    for (i = 0; i < 4; i++) {
        const float base = t + rp[i];
        if (yw[i] > 0.0f && base + yw[i] > fmax) {
            lam = sy_ctl_min(lam, sy_ctl_max((fmax - base) / yw[i], 0.0f));
        } else if (yw[i] < 0.0f && base + yw[i] < 0.0f) {
            lam = sy_ctl_min(lam, sy_ctl_max(base / -yw[i], 0.0f));
        }
    }
    if (lam < 1.0f) {
        flags |= SY_MIX_YAW_SCALED;
    }
    SY_UNROLL(4)
    for (i = 0; i < 4; i++) {
        const float d = rp[i] + lam * yw[i];
        f[i] = sy_ctl_min(sy_ctl_max(t + d, 0.0f), fmax); /* rounding guard only */
        out->force_n[i] = f[i];
    }
    out->thrust_n = f[0] + f[1] + f[2] + f[3];
    out->tau_n_m[0] = a * (-f[0] - f[1] + f[2] + f[3]);
    out->tau_n_m[1] = a * (-f[0] + f[1] + f[2] - f[3]);
    out->tau_n_m[2] = k * (-f[0] + f[1] - f[2] + f[3]);
    out->flags = flags;
    return flags != 0 ? SY_CLAMPED : SY_OK;
}
