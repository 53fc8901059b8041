/* CBF and CLF rows of the CLF-CBF-QP (Bena, Zhao, Nguyen), Section II.
 *
 * CBF row (eqs. SphericalSafeSet, CBF, CBFConstraint, LinearCBFConstraint) for
 * a moving spherical obstacle. With d = r_c - r, w = v_c - v, n = |d|, u = d/n:
 *   B   = n - R
 *   B'  = u . w
 *   B'' = (|w|^2 - (u . w)^2) / n + u . (a_c - mu)
 *   h   = B'' + 2 zeta omega_n B' + omega_n^2 B
 * h is affine in the UAV acceleration mu, and h(mu) >= 0 is exactly
 *   A_cbf mu <= b_cbf,  A_cbf = u^T,
 *   b_cbf = u . a_c + |w - (u . w) u|^2 / n + 2 zeta omega_n B' + omega_n^2 B,
 * so h(mu) = b_cbf - A_cbf mu (sy_cbf_eval).
 * Degenerate geometry: if n < SY_CBF_MIN_DIST_M the UAV is at the obstacle
 * centre (deep inside the barrier) and u is undefined. The row then uses
 * u = [0, 0, -1] (the obstacle is treated as directly below, so the row pushes
 * the UAV up, away from the ground) and drops the curvature term; B = n - R
 * and B' = u . w as usual. The status is SY_CLAMPED; no NaN is produced.
 *
 * CLF row: V = e^T P e with e = [r_d - r; v_d - v] and P the Riccati solution
 * of the LQR (eq. LQR, sy_ctl_lqr_gains). Along e' = [v_d - v; a_d - mu],
 *   V' = 2 (P e) . e' ,
 * and V' <= -c V is a_clf . mu <= b_clf with g = (P e)[3:6],
 *   a_clf = -2 g,  b_clf = -c V - 2 (P e)[0:3] . (v_d - v) - 2 g . a_d.
 * Rate rule: c is the parameter rate_per_s. Its default is the largest c that
 * the nominal LQR input mu_d = K e + a_d meets for every e, i.e. the smallest
 * generalized eigenvalue of (Q + K^T R K, P) (since V' = -e^T (Q + K^T R K) e
 * along the LQR loop); see sy_ctl_lqr_gains. Any 0 <= c <= that value keeps
 * mu_d feasible for the CLF row with zero slack (up to rounding).
 *
 * Frames: world ENU-like, z up, SI units; mu is the acceleration of the UAV.
 */
#ifndef SAFEYAW_SAFETY_H
#define SAFEYAW_SAFETY_H

#include "safeyaw/config.h"
#include "safeyaw/status.h"

/* Below this centre distance the CBF direction is undefined (see above) [m]. */
#define SY_CBF_MIN_DIST_M 1.0e-3f

/* SY_CDEF_BEGIN */
typedef struct {
    float radius_m;      /* R: barrier radius incl. the UAV size, >= 0 [m] */
    float zeta;          /* zeta: damping of the barrier dynamics, >= 1 [-] */
    float omega_n_rad_s; /* omega_n: natural frequency of the barrier dynamics, >
                            0 [rad/s] */
    int reversal;        /* ours, not the paper's: 1: B' takes no credit for an obstacle
                            moving away (it may reverse unseen: docs/tracks.md); 0: the
                            paper's B' = u . (v_c - v) */
} sy_cbf_params_t;

typedef struct {
    float a[3];             /* A_cbf: unit vector from the UAV to the obstacle centre [-] */
    float b;                /* b_cbf: bound of A_cbf mu [m/s^2] */
    float barrier_m;        /* B = |r_c - r| - R [m] */
    float barrier_rate_m_s; /* B' = dB/dt [m/s] */
} sy_cbf_row_t;

typedef struct {
    float p[6][6];    /* P: CLF weight, symmetric, positive diagonal [V/m^2, V s^2/m^2] */
    float rate_per_s; /* c: required decay V' <= -c V, >= 0 [1/s] */
} sy_clf_params_t;

typedef struct {
    float a[3];  /* a_clf = -2 (P e)[3:6], dV/dt = a_clf . mu + ... [V s/m] */
    float b;     /* b_clf: bound of a_clf . mu [V/s] */
    float value; /* V = e^T P e [V] */
} sy_clf_row_t;

/* R = 0.15 m (paper Sec. IV: 10 cm obstacles, safety factor 1.5), zeta = 1
 * (critically damped barrier), omega_n = 2 rad/s (chosen here). */
sy_cbf_params_t sy_cbf_params_default(void);
/* P and c from sy_ctl_lqr_gains with the default LQR weights (control.h). */
sy_clf_params_t sy_clf_params_default(void);

/* CBF row for one moving spherical obstacle. ac_m_s2 may be NULL (obstacle
 * acceleration 0). Returns SY_OK, SY_CLAMPED (degenerate geometry, see
 * above), or an error: SY_ERR_NULL, SY_ERR_NONFINITE (inputs or results),
 * SY_ERR_RANGE (R < 0, zeta < 1, omega_n <= 0). */
sy_status_t sy_cbf_row(const sy_cbf_params_t *params, const float r_m[3], const float v_m_s[3],
                       const float rc_m[3], const float vc_m_s[3], const float ac_m_s2[3],
                       sy_cbf_row_t *row);
/* h(mu) = b_cbf - A_cbf mu (eq. CBF at the acceleration mu) [m/s^2]. */
sy_status_t sy_cbf_eval(const sy_cbf_row_t *row, const float mu_m_s2[3], float *h_m_s2);
/* CLF row. a_d_m_s2 may be NULL (zero reference acceleration). SY_ERR_RANGE if
 * P is not symmetric (relative 1e-5), has a non-positive diagonal, or c < 0. */
sy_status_t sy_clf_row(const sy_clf_params_t *params, const float r_m[3], const float v_m_s[3],
                       const float r_d_m[3], const float v_d_m_s[3], const float a_d_m_s2[3],
                       sy_clf_row_t *row);
/* SY_CDEF_END */

#endif /* SAFEYAW_SAFETY_H */
