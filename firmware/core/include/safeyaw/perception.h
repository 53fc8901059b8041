/* Safety-aware perception (Bena, Zhao, Nguyen), Section III.
 *
 * Risk density Phi (eq. PolarDensityFunction) from CBF-derived peaks (eq. Peak)
 * and confidences (eq. Dissipation), sensor quality Q (eqs.
 * BinaryQualityFunction, PolarQualityFunction), the analytic radial integral
 * H(theta), the objective Gamma(psi) (eq. ObjectiveFunction4) and the yaw
 * search (eqs. ObjectiveFunction5, DesiredYaw).
 *
 * Numerics (see docs/perception.md, "Perception numerics"):
 *  - H uses atan2 instead of the paper's arctan of a quotient, which is wrong
 *    by pi wherever 2c + b*rho < 0 (obstacle inside the range, large beta).
 *  - H and its analytic slope are sampled once per call on a uniform grid;
 *    Gamma at any psi is the window integral of the cubic Hermite interpolant
 *    of Q H: a dot product of weights with the window's node values, and the
 *    search grid reuses one set of weights for all points with the same edge
 *    fractions.
 *  - The best grid local maxima are refined by regula falsi on the exact slope
 *    of the same interpolant, so psi_d is not limited to the search increment.
 * Angle steps (H sampling and search increment) must be multiples of 0.5 deg
 * that divide 360 deg, so node cosines come from one const table.
 */
#ifndef SAFEYAW_PERCEPTION_H
#define SAFEYAW_PERCEPTION_H

#include "safeyaw/config.h"
#include "safeyaw/status.h"

/* SY_CDEF_BEGIN */
typedef enum { SY_QUALITY_COSINE = 0, SY_QUALITY_BINARY = 1 } sy_quality_t;

typedef struct {
    float half_fov_rad; /* sigma: FOV half-angle, [SY_MIN_HALF_FOV_RAD, pi) [rad] */
    float kappa_rad;    /* kappa: quality fall-off angle, [sigma, pi] [rad] */
    float range_m;      /* rho: sensor range, > 0 [m] */
    int quality;        /* sy_quality_t */
} sy_sensor_t;

typedef struct {
    float
        increment_rad; /* yaw search grid step, 0.5 deg multiple dividing 360 deg, >= 1 deg [rad] */
    float penalty;     /* epsilon: rate penalty weight, >= 0 [Gamma units / rad^2] */
    float h_step_rad;  /* H sampling step, same rule as increment_rad [rad] */
    int max_candidates; /* grid local maxima refined, [1, SY_MAX_CANDIDATES] */
} sy_search_t;

typedef struct {
    int count;                    /* N, [0, SY_MAX_POIS] */
    float r_m[SY_MAX_POIS];       /* r_k: range of point k, >= 0 [m] */
    float theta_rad[SY_MAX_POIS]; /* theta_k: bearing in the inertially aligned body frame [rad] */
    float alpha[SY_MAX_POIS];     /* alpha_k: peak height, >= 0 [density units] */
    float beta_per_m2[SY_MAX_POIS]; /* beta_k: dissipation, > 0 [1/m^2] */
} sy_pois_t;

/* Caller-owned workspace: H and its slope sampled on the grid, and scratch between
 * calls. Callers may read grid_nodes (M, the samples of H, set by the prepare and
 * search calls); the other fields are the search's own, in a private header. */
#include "safeyaw/internal/perception_work.h"

typedef struct {
    float psi_d_rad; /* desired yaw, (-pi, pi] [rad] */
    float gamma_bar; /* Gamma-bar(psi_d) */
    float gamma_max; /* largest Gamma on the search grid (diagnostic) */
    int evaluations; /* Gamma evaluations spent (grid + refinement) */
} sy_yaw_result_t;

/* Parameters of the perception step: peaks and confidences from h and tau. */
typedef struct {
    float alpha_obs;    /* nominal peak height, >= 0 */
    float gamma;        /* risk decay rate, >= 0 [1/(m/s^2)] */
    float beta_obs;     /* nominal dissipation, > 0 [1/m^2] */
    float lambda_per_s; /* confidence decay rate, >= 0 [1/s] */
    sy_sensor_t sensor;
    sy_search_t search;
} sy_perception_params_t;

typedef struct {
    int count;                            /* obstacles, [0, SY_MAX_POIS] */
    float r_m[SY_MAX_POIS];               /* horizontal range to the obstacle centre [m] */
    float theta_rad[SY_MAX_POIS];         /* bearing in the inertially aligned frame [rad] */
    float h[SY_MAX_POIS];                 /* CBF constraint value h_k (eq. CBF) [m/s^2] */
    float tau_s[SY_MAX_POIS];             /* time since last seen, >= 0 [s] */
    int explore;                          /* ours: 1 adds the exploration term E (below), 0 not */
    float explore_h[SY_EXPLORE_BEARINGS]; /* e_j of E, used when explore = 1 */
} sy_perception_input_t;

/* Defaults used by the firmware and the Python bindings (units as above). */
sy_sensor_t sy_sensor_default(void);
sy_search_t sy_search_default(void);
sy_perception_params_t sy_perception_params_default(void);

/* Eq. Peak: alpha[i] = alpha_obs exp(-gamma h[i]). The exponent is clamped to
 * SY_RISK_EXP_MAX (status SY_CLAMPED) so alpha stays finite. */
sy_status_t sy_risk_peak(const float *h, int n, float alpha_obs, float gamma, float *alpha);
/* Eq. Dissipation: beta[i] = beta_obs exp(-lambda tau[i]). */
sy_status_t sy_confidence(const float *tau_s, int n, float beta_obs, float lambda_per_s,
                          float *beta);
/* Eq. PolarDensityFunction at n points (r_m[i], theta_rad[i]). */
sy_status_t sy_density(const sy_pois_t *pois, const float *r_m, const float *theta_rad, int n,
                       float *phi);
/* Eqs. BinaryQualityFunction / PolarQualityFunction at n offsets psi - theta. */
sy_status_t sy_quality(const sy_sensor_t *sensor, const float *delta_rad, int n, float *q);
/* H(theta) = int_0^rho Phi(r, theta) r dr, analytic, at n angles, and its slope
 * dH/dtheta (as the H grid samples it) when dh_dtheta is not NULL. */
sy_status_t sy_radial_integral(const sy_pois_t *pois, const sy_sensor_t *sensor,
                               const float *theta_rad, int n, float *h, float *dh_dtheta);
/* Sample H and dH/dtheta on the grid of search->h_step_rad. */
sy_status_t sy_objective_prepare(const sy_pois_t *pois, const sy_sensor_t *sensor,
                                 const sy_search_t *search, sy_perception_work_t *work);
/* Gamma (eq. ObjectiveFunction4) at n yaw angles from a prepared workspace (which
 * holds the scratch weights, hence not const). */
sy_status_t sy_objective_eval(sy_perception_work_t *work, const float *psi_rad, int n,
                              float *gamma);
/* Eqs. ObjectiveFunction5 and DesiredYaw: global maximiser of Gamma-bar. */
sy_status_t sy_desired_yaw(const sy_pois_t *pois, const sy_sensor_t *sensor,
                           const sy_search_t *search, float psi_prev_rad,
                           sy_perception_work_t *work, sy_yaw_result_t *result);
/* The firmware's perception step: alpha and beta from h and tau, then the search;
 * with input->explore = 1 the exploration term E (below) is added to H
 * (input->explore not 0 or 1: SY_ERR_RANGE). */
sy_status_t sy_perception_step(const sy_perception_params_t *params,
                               const sy_perception_input_t *input, float psi_prev_rad,
                               sy_perception_work_t *work, sy_yaw_result_t *result);

/* Exploration term (ours, not the paper's; docs/perception.md "Exploration"):
 * explore_h[j] = e_j >= 0 (<= SY_EXPLORE_MAX) is the radial integral of the
 * exploration density at bearing theta_j = -pi + j 2 pi / SY_EXPLORE_BEARINGS;
 * between bearings E(theta) = e_j + (e_j+1 - e_j) s(f), s(f) = f^2 (3 - 2 f)
 * (f the fraction of the way to bearing j + 1): a C1 partition of unity. E is
 * added to H before the search, so Gamma(psi) = int (H + E) Q (eq.
 * ObjectiveFunction4). sy_explore_density evaluates E and dE/dtheta at n angles. */
sy_status_t sy_explore_density(const float *explore_h, const float *theta_rad, int n, float *e,
                               float *de_dtheta);
/* sy_objective_prepare with E added (explore_h as above). */
sy_status_t sy_objective_prepare_explore(const sy_pois_t *pois, const sy_sensor_t *sensor,
                                         const sy_search_t *search, const float *explore_h,
                                         sy_perception_work_t *work);
/* sy_desired_yaw with E added (explore_h as above; NULL: sy_desired_yaw). */
sy_status_t sy_desired_yaw_explore(const sy_pois_t *pois, const sy_sensor_t *sensor,
                                   const sy_search_t *search, const float *explore_h,
                                   float psi_prev_rad, sy_perception_work_t *work,
                                   sy_yaw_result_t *result);
/* SY_CDEF_END */

#endif /* SAFEYAW_PERCEPTION_H */
