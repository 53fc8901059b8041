/* Position law, desired attitude, quaternion attitude law and mixer
 * (Bena, Zhao, Nguyen), Section II: eqs. LQR, QuaternionError,
 * AttitudeController, AttitudeIO, and f_d = m (mu - g).
 *
 * Conventions
 *  - World frame z up, g = [0, 0, -gravity]. Body frame x forward (camera
 *    axis), y left, z up (the Crazyflie's body frame).
 *  - Quaternions are [w, x, y, z], scalar first, Hamilton product, unit norm;
 *    q rotates body vectors into the world (v_w = q (x) v_b (x) q^-1), so the
 *    columns of R(q) are the body axes in world coordinates.
 *  - psi_d is the ZYX (yaw-pitch-roll) Euler yaw of q_d: the horizontal
 *    projection of the body x axis points along [cos psi_d, sin psi_d, 0].
 *
 * Desired attitude rule (sy_ctl_attitude_target), from f_d = m (mu - g):
 *  1. minimum vertical force: f_z <- max(f_z, min_vertical_force_n) > 0, so
 *     f is never zero, horizontal or pointing down (|f_d| ~ 0 gives the
 *     hover-up axis [0, 0, 1] with thrust min_vertical_force_n);
 *  2. tilt limit: if |f_xy| > f_z tan(tilt_max_rad), f_xy is scaled down to
 *     that length (direction kept, vertical component kept);
 *  3. z_b = f / |f|, collective thrust T = |f|;
 *  4. x_b = (y_c x z_b) / |y_c x z_b| with y_c = [-sin psi_d, cos psi_d, 0]
 *     (never zero since z_b . e_z > 0), y_b = z_b x x_b, q_d = quat([x_b y_b
 *     z_b]) by Shepperd's method, normalised and signed so that w >= 0.
 *  Status SY_CLAMPED when step 1 or 2 changed f.
 *
 * Attitude law (sy_ctl_attitude): q and q_d are normalised, q_e = q^-1 (x) q_d
 * = [m_e, n_e] (error in the body frame), sgn(m_e) with sgn(0) = +1 picks the
 * short way, nu = k_q n_e sgn(m_e) + k_w (w_d - w) + wdot_d,
 * tau = J nu + w x J w. For small errors n_e ~ theta/2, so k_q / 2 is the
 * angular stiffness.
 *
 * Mixer (sy_ctl_mix), Crazyflie 2.1 X layout seen from above, arm l at 45 deg,
 * a = l / sqrt(2), thrust-to-torque ratio k:
 *   M1 front-right (+a, -a) CCW    M2 back-right (-a, -a) CW
 *   M3 back-left   (-a, +a) CCW    M4 front-left (+a, +a) CW
 *   T = f1 + f2 + f3 + f4,  tau_x = a (-f1 - f2 + f3 + f4),
 *   tau_y = a (-f1 + f2 + f3 - f4),  tau_z = k (-f1 + f2 - f3 + f4)
 * (a CCW rotor pushes the body CW, -z). Saturation rule, 0 <= f_i <= f_max:
 *  1. T is clamped to [0, 4 f_max];
 *  2. roll/pitch first: their differential spans 2 (|tau_x| + |tau_y|) /
 *     (4 a); if that exceeds f_max, tau_x and tau_y are scaled by one factor
 *     (their ratio, the tilt direction, is kept) and tau_z = 0;
 *  3. collective next: if the top motor exceeds f_max, the collective thrust
 *     is reduced until it fits (roll/pitch kept, as the firmware's
 *     powerDistributionCap does); if instead the bottom motor would go below
 *     0, the collective is not raised (a zero-thrust command stays zero) and
 *     tau_x, tau_y are scaled by one factor until it fits;
 *  4. yaw last: tau_z is scaled by the largest factor in [0, 1] that keeps
 *     every motor in [0, f_max] with the collective and roll/pitch of step 3,
 *     so a yaw demand (psi_d may jump) never costs thrust or tilt.
 *  The achieved T and tau are recomputed from the clamped forces. Status
 *  SY_CLAMPED and sy_mix_flag_t bits say which steps acted.
 */
#ifndef SAFEYAW_CONTROL_H
#define SAFEYAW_CONTROL_H

#include "safeyaw/config.h"
#include "safeyaw/status.h"

/* Default LQR weights Q = diag(q_pos I3, q_vel I3), R = r_acc I3 (chosen
 * here): per axis K = [4, 4] 1/s^2, 1/s, a critically damped 2 rad/s loop. */
#define SY_CTL_LQR_Q_POS 16.0f /* [1/m^2 in units of r_acc / (m/s^2)^2] */
#define SY_CTL_LQR_Q_VEL 8.0f  /* [1/(m/s)^2, same scaling] */
#define SY_CTL_LQR_R_ACC 1.0f  /* [1/(m/s^2)^2] */

/* SY_CDEF_BEGIN */
typedef enum {
    SY_MIX_THRUST_CLAMPED = 1,     /* T was outside [0, 4 f_max] */
    SY_MIX_ROLL_PITCH_SCALED = 2,  /* tau_x, tau_y scaled to fit f_max (rule step 2) */
    SY_MIX_YAW_SCALED = 4,         /* tau_z scaled (rule steps 2 and 4) */
    SY_MIX_COLLECTIVE_REDUCED = 8, /* collective thrust lowered (step 3) */
    SY_MIX_TORQUE_SCALED = 16      /* tau_x, tau_y scaled at low thrust (step 3) */
} sy_mix_flag_t;

typedef struct {
    float k[3][6]; /* K_lqr: mu_d = K [r_d - r; v_d - v] + a_d, columns 0-2
                      [1/s^2], 3-5 [1/s] */
} sy_ctl_position_params_t;

typedef struct {
    float mass_kg;              /* m: vehicle mass, > 0 [kg] */
    float gravity_m_s2;         /* |g|, g = [0, 0, -gravity], > 0 [m/s^2] */
    float tilt_max_rad;         /* largest tilt of z_b from vertical, (0, pi/2) [rad] */
    float min_vertical_force_n; /* lower bound of the vertical force f_z, > 0 [N] */
} sy_ctl_thrust_params_t;

typedef struct {
    float force_n[3]; /* f after the rule (thrust vector along z_b) [N] */
    float thrust_n;   /* collective thrust T = |f| [N] */
    float q_d[4];     /* desired attitude [w, x, y, z], w >= 0 [-] */
} sy_ctl_attitude_target_t;

typedef struct {
    float k_q_per_s2;          /* k_q: roll/pitch quaternion error gain, > 0 [1/s^2] */
    float k_w_per_s;           /* k_omega: roll/pitch rate error gain, > 0 [1/s] */
    float k_q_yaw_per_s2;      /* k_q of the yaw axis (body z), > 0 [1/s^2] */
    float k_w_yaw_per_s;       /* k_omega of the yaw axis, > 0 [1/s] */
    float inertia_kg_m2[3][3]; /* J: body inertia, symmetric positive definite [kg
                                  m^2] */
} sy_ctl_attitude_params_t;

typedef struct {
    float tau_n_m[3];   /* tau: body torque (eq. AttitudeIO) [N m] */
    float nu_rad_s2[3]; /* nu: commanded angular acceleration (eq.
                           AttitudeController) [rad/s^2] */
    float q_e[4];       /* q_e = q^-1 (x) q_d [w, x, y, z] (eq. QuaternionError) [-] */
} sy_ctl_attitude_out_t;

typedef struct {
    float arm_m;              /* l: centre-to-motor distance, > 0 [m] */
    float thrust_to_torque_m; /* k: yaw torque per motor force, > 0 [m] */
    float thrust_max_n;       /* f_max: largest force of one motor, > 0 [N] */
} sy_ctl_mixer_params_t;

typedef struct {
    float force_n[4]; /* motor forces M1..M4 (layout above), in [0, f_max] [N] */
    float thrust_n;   /* achieved collective thrust [N] */
    float tau_n_m[3]; /* achieved body torques [N m] */
    int flags;        /* sy_mix_flag_t bits of the saturation steps taken */
} sy_ctl_mix_out_t;

/* K from sy_ctl_lqr_gains with SY_CTL_LQR_* weights. */
sy_ctl_position_params_t sy_ctl_position_params_default(void);
/* mass 0.029 kg (DESIGN.md, CF 2.1 with 2.1+ props), gravity 9.81 m/s^2
 * (paper, f_d equation), tilt_max 45 deg and min_vertical_force 0.1 m g
 * (chosen here: 45 deg is below the ~54 deg that 4 x 0.12 N can hold level). */
sy_ctl_thrust_params_t sy_ctl_thrust_params_default(void);
/* k_q = 800 1/s^2, k_w = 40 1/s (chosen here: small-angle loop
 * theta'' = -(k_q / 2) theta - k_w theta', 20 rad/s critically damped);
 * J = diag(16.571710, 16.655602, 29.261652) e-6 kg m^2 (Foerster 2015,
 * via crazyflie-firmware controller_lee.c). */
sy_ctl_attitude_params_t sy_ctl_attitude_params_default(void);
/* arm 0.046 m, k 0.0069928949 m, f_max 0.12 N: crazyflie-firmware 2a18fc29
 * platform_defaults_cf2.h, 2.1+ propellers with battery compensation (the default
 * build); python/safeyaw/sim/crazyflie.py uses the same values. */
sy_ctl_mixer_params_t sy_ctl_mixer_params_default(void);

/* Closed-form LQR of the decoupled double integrator x' = [v; mu] with
 * Q = diag(q_pos I3, q_vel I3), R = r_acc I3: per axis k1 = sqrt(q_pos/r_acc),
 * k2 = sqrt(q_vel/r_acc + 2 k1), P = r_acc [[k1 k2, k1], [k1, k2]]. Also the
 * default CLF rate: the smallest generalized eigenvalue of (Q + K^T R K, P).
 * Any output may be NULL. SY_ERR_RANGE unless q_pos > 0, q_vel >= 0, r_acc > 0.
 */
sy_status_t sy_ctl_lqr_gains(float q_pos, float q_vel, float r_acc, float k[3][6], float p[6][6],
                             float *clf_rate_per_s);
/* Eq. LQR: mu_d = K [r_d - r; v_d - v] + a_d. a_d_m_s2 may be NULL (zero). */
sy_status_t sy_ctl_position(const sy_ctl_position_params_t *params, const float r_m[3],
                            const float v_m_s[3], const float r_d_m[3], const float v_d_m_s[3],
                            const float a_d_m_s2[3], float mu_d_m_s2[3]);
/* f_d = m (mu - g) and q_d from f_d and psi_d by the rule above.
 * SY_ERR_RANGE if |psi_d_rad| > SY_MAX_ABS_ANGLE_RAD. sin/cos come from the
 * core's 0.5 deg table with correction (abs error <= 2e-7). */
sy_status_t sy_ctl_attitude_target(const sy_ctl_thrust_params_t *params, const float mu_m_s2[3],
                                   float psi_d_rad, sy_ctl_attitude_target_t *target);
/* Eq. QuaternionError: q_e = q^-1 (x) q_d after normalising both.
 * SY_ERR_RANGE if |q|^2 or |q_d|^2 is outside (0.25, 4). */
sy_status_t sy_ctl_quat_error(const float q[4], const float q_d[4], float q_e[4]);
/* Eqs. QuaternionError, AttitudeController, AttitudeIO. w_d_rad_s and
 * wdot_d_rad_s2 may be NULL (zero). */
sy_status_t sy_ctl_attitude(const sy_ctl_attitude_params_t *params, const float q[4],
                            const float w_rad_s[3], const float q_d[4], const float w_d_rad_s[3],
                            const float wdot_d_rad_s2[3], sy_ctl_attitude_out_t *out);
/* Collective thrust and body torques to the four motor forces (rule above). */
sy_status_t sy_ctl_mix(const sy_ctl_mixer_params_t *params, float thrust_n, const float tau_n_m[3],
                       sy_ctl_mix_out_t *out);
/* SY_CDEF_END */

#endif /* SAFEYAW_CONTROL_H */
