/* Safety-aware perception: Section III of Bena, Zhao, Nguyen (see perception.h). */
#include "safeyaw/perception.h"

#include <math.h>
#include <string.h>

#include "fastmath.h"
#include "trig_table.h"

#define TABLE_STEP_RAD (SY_TWO_PI / (float)SY_TRIG_TABLE_SIZE) /* 0.5 deg */
/* A grid maximum is refined unless its parabola vertex lies more than this fraction
 * below the best refined value (the vertex errs by far less on resolved peaks). */
#define SY_CANDIDATE_MARGIN 0.1f

/* ---- validation ------------------------------------------------------------------ */

static int finite_in(float x, float lo, float hi)
{
    return isfinite(x) && x >= lo && x <= hi;
}

SY_INLINE sy_status_t check_scalar(float x, float lo, float hi)
{
    if (!isfinite(x)) {
        return SY_ERR_NONFINITE;
    }
    return (x >= lo && x <= hi) ? SY_OK : SY_ERR_RANGE;
}

static sy_status_t check_array(const float *x, int n, float lo, float hi)
{
    for (int i = 0; i < n; i++) {
        const sy_status_t status = check_scalar(x[i], lo, hi);
        if (status != SY_OK) {
            return status;
        }
    }
    return SY_OK;
}

static sy_status_t check_sensor(const sy_sensor_t *sensor)
{
    if (!sensor) {
        return SY_ERR_NULL;
    }
    if (!isfinite(sensor->half_fov_rad) || !isfinite(sensor->kappa_rad) ||
        !isfinite(sensor->range_m)) {
        return SY_ERR_NONFINITE;
    }
    const float sigma = sensor->half_fov_rad;
    if (!(sigma >= SY_MIN_HALF_FOV_RAD && sigma < SY_PI) || !(sensor->kappa_rad >= sigma) ||
        !(sensor->kappa_rad <= SY_PI) || !(sensor->range_m > 0.0f) ||
        !(sensor->range_m <= SY_DISTANCE_MAX_M)) {
        return SY_ERR_RANGE;
    }
    if (sensor->quality != SY_QUALITY_COSINE && sensor->quality != SY_QUALITY_BINARY) {
        return SY_ERR_RANGE;
    }
    return SY_OK;
}

static sy_status_t check_pois(const sy_pois_t *pois)
{
    if (!pois) {
        return SY_ERR_NULL;
    }
    if (pois->count < 0 || pois->count > SY_MAX_POIS) {
        return SY_ERR_COUNT;
    }
    const int n = pois->count;
    sy_status_t status = check_array(pois->r_m, n, 0.0f, SY_DISTANCE_MAX_M);
    if (status == SY_OK) {
        status = check_array(pois->theta_rad, n, -SY_MAX_ABS_ANGLE_RAD, SY_MAX_ABS_ANGLE_RAD);
    }
    if (status == SY_OK) {
        status = check_array(pois->alpha, n, 0.0f, SY_ALPHA_MAX);
    }
    if (status == SY_OK) {
        status = check_array(pois->beta_per_m2, n, SY_BETA_MIN, SY_BETA_MAX);
    }
    return status;
}

/* Table entries per step, if step_rad is a 0.5 deg multiple dividing 360 deg giving
 * between min_steps and max_steps steps per turn; 0 otherwise. */
static int table_stride(float step_rad, int min_steps, int max_steps)
{
    if (!isfinite(step_rad) || !(step_rad > 0.0f) || !(step_rad <= SY_TWO_PI)) {
        return 0; /* also keeps the float-to-int conversion below defined */
    }
    const float quanta = step_rad / TABLE_STEP_RAD;
    const float rounded = sy_floor(quanta + 0.5f);
    if (fabsf(quanta - rounded) > 1e-3f || rounded < 1.0f || rounded > (float)SY_TRIG_TABLE_SIZE) {
        return 0;
    }
    const int stride = (int)rounded;
    const int steps = SY_TRIG_TABLE_SIZE / stride;
    if (SY_TRIG_TABLE_SIZE % stride != 0 || steps < min_steps || steps > max_steps) {
        return 0;
    }
    return stride;
}

/* Also gives the table strides of the search increment and of the H step. */
static sy_status_t check_search(const sy_search_t *search, int *search_stride, int *h_stride)
{
    if (!search) {
        return SY_ERR_NULL;
    }
    if (!isfinite(search->increment_rad) || !isfinite(search->h_step_rad) ||
        !isfinite(search->penalty)) {
        return SY_ERR_NONFINITE;
    }
    *search_stride = table_stride(search->increment_rad, SY_MIN_SEARCH, SY_MAX_SEARCH);
    *h_stride = table_stride(search->h_step_rad, SY_MIN_GRID, SY_MAX_GRID);
    if (!*search_stride || !*h_stride || !finite_in(search->penalty, 0.0f, SY_RATE_MAX) ||
        search->max_candidates < 1 || search->max_candidates > SY_MAX_CANDIDATES) {
        return SY_ERR_RANGE;
    }
    return SY_OK;
}

/* ---- defaults --------------------------------------------------------------------- */

sy_sensor_t sy_sensor_default(void)
{
    sy_sensor_t sensor = {
        .half_fov_rad = 0.5f * 1.1519173f, /* AI-deck HM01B0 + stock lens: 66 deg horizontal */
        .kappa_rad = 0.7853982f,           /* 45 deg: quality 0.42 at the FOV edge */
        .range_m = 3.0f,                   /* AprilTag detection range used by the sim */
        .quality = SY_QUALITY_COSINE,
    };
    return sensor;
}

sy_search_t sy_search_default(void)
{
    sy_search_t search = {
        .increment_rad = 9.0f * (SY_PI / 180.0f), /* the paper's flight setting */
        .penalty = 0.0f,
        .h_step_rad =
            9.0f * (SY_PI / 180.0f), /* Hermite: psi_d within 0.5 deg (docs/perception.md) */
        .max_candidates = 4,
    };
    return search;
}

sy_perception_params_t sy_perception_params_default(void)
{
    sy_perception_params_t params = {
        .alpha_obs = 1.0f,
        .gamma = 0.5f,        /* risk e-folds per 2 m/s^2 of CBF margin */
        .beta_obs = 10.0f,    /* peak half-width about 0.3 m when just seen */
        .lambda_per_s = 1.0f, /* confidence e-folds per second unseen */
        .sensor = sy_sensor_default(),
        .search = sy_search_default(),
    };
    return params;
}

/* ---- density terms ---------------------------------------------------------------- */

sy_status_t sy_risk_peak(const float *h, int n, float alpha_obs, float gamma, float *alpha)
{
    if (!h || !alpha) {
        return SY_ERR_NULL;
    }
    if (n < 0) {
        return SY_ERR_COUNT;
    }
    sy_status_t status = check_scalar(alpha_obs, 0.0f, SY_ALPHA_OBS_MAX);
    if (status == SY_OK) {
        status = check_scalar(gamma, 0.0f, SY_RATE_MAX);
    }
    if (status == SY_OK) {
        status = check_array(h, n, -INFINITY, INFINITY);
    }
    if (status != SY_OK) {
        return status;
    }
    for (int i = 0; i < n; i++) {
        float exponent = -gamma * h[i];
        if (exponent > SY_RISK_EXP_MAX) {
            exponent = SY_RISK_EXP_MAX;
            status = SY_CLAMPED;
        }
        alpha[i] = alpha_obs * sy_exp_fast(exponent);
    }
    return status;
}

sy_status_t sy_confidence(const float *tau_s, int n, float beta_obs, float lambda_per_s,
                          float *beta)
{
    if (!tau_s || !beta) {
        return SY_ERR_NULL;
    }
    if (n < 0) {
        return SY_ERR_COUNT;
    }
    sy_status_t status = check_scalar(beta_obs, SY_BETA_MIN, SY_BETA_MAX);
    if (status == SY_OK) {
        status = check_scalar(lambda_per_s, 0.0f, SY_RATE_MAX);
    }
    if (status == SY_OK) {
        status = check_array(tau_s, n, 0.0f, INFINITY);
    }
    if (status != SY_OK) {
        return status;
    }
    for (int i = 0; i < n; i++) {
        beta[i] = beta_obs * sy_exp_fast(-lambda_per_s * tau_s[i]);
        if (!(beta[i] >= SY_BETA_MIN)) { /* long unseen: flattest density allowed */
            beta[i] = SY_BETA_MIN;
            status = SY_CLAMPED;
        }
    }
    return status;
}

sy_status_t sy_density(const sy_pois_t *pois, const float *r_m, const float *theta_rad, int n,
                       float *phi)
{
    sy_status_t status = check_pois(pois);
    if (status != SY_OK) {
        return status;
    }
    if (!r_m || !theta_rad || !phi) {
        return SY_ERR_NULL;
    }
    if (n < 0) {
        return SY_ERR_COUNT;
    }
    status = check_array(r_m, n, 0.0f, SY_DISTANCE_MAX_M);
    if (status == SY_OK) {
        status = check_array(theta_rad, n, -SY_MAX_ABS_ANGLE_RAD, SY_MAX_ABS_ANGLE_RAD);
    }
    if (status != SY_OK) {
        return status;
    }
    for (int i = 0; i < n; i++) {
        float c, s;
        sy_sincos(theta_rad[i], &c, &s);
        float sum = 0.0f;
        for (int k = 0; k < pois->count; k++) {
            float ck, sk;
            sy_sincos(pois->theta_rad[k], &ck, &sk);
            /* Cartesian distance: the law of cosines cancels near the point. */
            const float dx = r_m[i] * c - pois->r_m[k] * ck;
            const float dy = r_m[i] * s - pois->r_m[k] * sk;
            sum += pois->alpha[k] / (pois->beta_per_m2[k] * (dx * dx + dy * dy) + 1.0f);
        }
        phi[i] = sum;
    }
    return SY_OK;
}

/* sin^2(kappa / 2) = (1 - cos kappa) / 2, without cancellation for small kappa. */
static float half_versine(float kappa_rad)
{
    float c, s;
    sy_sincos(0.5f * kappa_rad, &c, &s);
    return s * s;
}

/* 1 / (1 - cos kappa) */
static float quality_scale(float kappa_rad)
{
    return 0.5f / half_versine(kappa_rad);
}

/* Eq. PolarQualityFunction as sin((kappa+d)/2) sin((kappa-d)/2) / sin^2(kappa/2), the
 * cancellation-free form of (cos d - cos kappa) / (1 - cos kappa). */
static float quality_of(float delta, const sy_sensor_t *sensor)
{
    const float d = sy_wrap_pi(delta);
    if (fabsf(d) > sensor->half_fov_rad) {
        return 0.0f;
    }
    if (sensor->quality == SY_QUALITY_BINARY) {
        return 1.0f;
    }
    float c, s_plus, s_minus;
    sy_sincos(0.5f * (sensor->kappa_rad + d), &c, &s_plus);
    sy_sincos(0.5f * (sensor->kappa_rad - d), &c, &s_minus);
    const float q = 2.0f * s_plus * s_minus * quality_scale(sensor->kappa_rad);
    return (q > 1.0f) ? 1.0f : q; /* Q <= 1 exactly; rounding can exceed it by an ulp */
}

sy_status_t sy_quality(const sy_sensor_t *sensor, const float *delta_rad, int n, float *q)
{
    sy_status_t status = check_sensor(sensor);
    if (status != SY_OK) {
        return status;
    }
    if (!delta_rad || !q) {
        return SY_ERR_NULL;
    }
    if (n < 0) {
        return SY_ERR_COUNT;
    }
    status = check_array(delta_rad, n, -SY_MAX_ABS_ANGLE_RAD, SY_MAX_ABS_ANGLE_RAD);
    if (status != SY_OK) {
        return status;
    }
    for (int i = 0; i < n; i++) {
        q[i] = quality_of(delta_rad[i], sensor);
    }
    return SY_OK;
}

/* ---- H(theta) --------------------------------------------------------------------- */

/* Per-point constants of H as a function of c = cos(theta - theta_k), with g = beta r^2,
 * c_k = g + 1 and Q^2 = q^2 / beta = c_k - g c^2 = 1 + g sin^2(theta - theta_k) >= 1:
 *   H_k = a0 ln(u) + a1 c A / Q,   u = 1 + x0 - x1 c,   A = atan2(e Q, y0 - y1 c),
 * e = rho sqrt(beta), which is the paper's H with a = beta, b = -2 beta r c,
 * c_k = beta r^2 + 1, and atan2 in place of arctan of the quotient (its argument's
 * denominator 2c_k + b rho changes sign inside the range). Differentiating under the
 * integral (d/dtheta of the density's denominator is 2 beta r r_k s) gives
 *   dH_k/dtheta = s / Q^2 (a2 (y0 - y1 c) / u - a3 A / Q),   a2 = alpha r rho / c_k,
 * a3 = a1 c_k, checked against finite differences in tests/c/test_perception.c. */
typedef struct {
    float cos_theta, sin_theta;
    float sin2_gain;        /* g: Q^2 = 1 + g sin^2 */
    float atan_x0, atan_x1; /* y0, y1: the atan2 denominator y0 - y1 c */
    float atan_y_per_q;     /* e: the atan2 numerator over Q */
    float log_u0, log_u1;   /* x0, x1: u = 1 + x0 - x1 c */
    float w_log, w_atan;    /* a0, a1: H_k = a0 ln(u) + a1 c A / Q */
    float w_dlog, w_datan;  /* a2, a3: dH_k/dtheta weights */
} h_terms_t;

static void h_terms(const sy_pois_t *pois, int k, float rho, h_terms_t *t)
{
    const float beta = pois->beta_per_m2[k], r = pois->r_m[k], alpha = pois->alpha[k];
    const float ck = beta * r * r + 1.0f;
    const float root = sqrtf(beta);
    const float inv_ck = 1.0f / ck, inv_root = 1.0f / root; /* two divisions, not five */
    sy_sincos(pois->theta_rad[k], &t->cos_theta, &t->sin_theta);
    t->sin2_gain = beta * r * r;
    t->atan_x0 = ck;
    t->atan_x1 = beta * r * rho;
    t->atan_y_per_q = rho * root;
    t->log_u0 = beta * rho * rho * inv_ck;
    t->log_u1 = 2.0f * beta * r * rho * inv_ck;
    t->w_log = 0.5f * alpha * (inv_root * inv_root);
    t->w_atan = alpha * r * inv_root;
    t->w_dlog = alpha * r * rho * inv_ck;
    t->w_datan = t->w_atan * ck;
}

/* H_k and dH_k/dtheta at one node, in *h and *dh. One VSQRT and one VDIV per term: the atan2
 * quotient, 1/Q, 1/u and the log's reduced argument share one reciprocal. Its factors
 * are bounded: Q >= 1, |x| > e Q where x is a factor, the log's den in [1.7, 2.42],
 * its mantissa in (0.7, 1.42]. */
SY_INLINE void h_term(const h_terms_t *t, float c, float s, float *h, float *dh)
{
    const float q2 = 1.0f + t->sin2_gain * (s * s); /* from sin: >= 1, no cancellation near c = 1 */
    const float q = sqrtf(q2);
    const float x = t->atan_x0 - t->atan_x1 * c;
    const float y = t->atan_y_per_q * q;
    /* atan2(y, x) = base + atan(n / d), |n / d| <= 1: steep (|x| <= y) as pi/2 - atan(x / y) */
    const int steep = fabsf(x) <= y;
    const float n = steep ? -x : y;
    const float d = steep ? y : x;
    const float base = steep ? SY_HALF_PI : ((x > 0.0f) ? 0.0f : SY_PI);
    const sy_log1p_reduced_t log = sy_log1p_reduce(t->log_u0 - t->log_u1 * c);
    const float log_den = log.den * log.mant;
    const float qd = q * d;
    const float inv = 1.0f / (qd * log_den);
    const float inv_qd = log_den * inv;
    const float angle_q = (base + sy_atan_unit(n * q * inv_qd)) * (d * inv_qd);
    const float den_inv = qd * inv; /* 1 / (log.den mant) */
    const float log_u = log.offset + sy_two_atanh_small(log.num * (log.mant * den_inv));
    const float inv_u = log.den * den_inv * log.inv_pow2;
    const float inv_q = d * inv_qd;
    *h = t->w_log * log_u + t->w_atan * c * angle_q;
    *dh = s * (inv_q * inv_q) * (t->w_dlog * x * inv_u - t->w_datan * angle_q);
}

sy_status_t sy_radial_integral(const sy_pois_t *pois, const sy_sensor_t *sensor,
                               const float *theta_rad, int n, float *h, float *dh_dtheta)
{
    sy_status_t status = check_pois(pois);
    if (status == SY_OK) {
        status = check_sensor(sensor);
    }
    if (status != SY_OK) {
        return status;
    }
    if (!theta_rad || !h) {
        return SY_ERR_NULL;
    }
    if (n < 0) {
        return SY_ERR_COUNT;
    }
    status = check_array(theta_rad, n, -SY_MAX_ABS_ANGLE_RAD, SY_MAX_ABS_ANGLE_RAD);
    if (status != SY_OK) {
        return status;
    }
    for (int i = 0; i < n; i++) {
        h[i] = 0.0f;
        if (dh_dtheta) {
            dh_dtheta[i] = 0.0f;
        }
    }
    for (int k = 0; k < pois->count; k++) { /* each point's constants once */
        h_terms_t t;
        h_terms(pois, k, sensor->range_m, &t);
        for (int i = 0; i < n; i++) {
            float c, s, value, slope;
            sy_sincos(theta_rad[i], &c, &s);
            h_term(&t, c * t.cos_theta + s * t.sin_theta, s * t.cos_theta - c * t.sin_theta, &value,
                   &slope);
            h[i] += value;
            if (dh_dtheta) {
                dh_dtheta[i] += slope;
            }
        }
    }
    return SY_OK;
}

/* ---- Gamma from the sampled H ------------------------------------------------------- */

/* A point of the circle on the H grid: cell j, fraction u in [0, 1), whole turns. */
typedef struct {
    int cell;
    int turns;
    float u;
} grid_point_t;

/* Locate the angle -pi + (quanta + fraction) * 0.5 deg, fraction in [0, 1). Angles
 * within 3 turns below -pi are supported (window edges never reach that far). */
SY_INLINE grid_point_t locate(const sy_perception_work_t *work, int quanta, float fraction)
{
    const int stride = work->table_stride;
    const int shifted = quanta + 3 * SY_TRIG_TABLE_SIZE; /* >= 0 */
    const int node = shifted / stride;                   /* floor: shifted >= 0 */
    grid_point_t p;
    p.u = ((float)(shifted - node * stride) + fraction) * work->inv_table_stride;
    p.turns = node / work->grid_nodes - 3;
    p.cell = node - (p.turns + 3) * work->grid_nodes;
    return p;
}

SY_INLINE grid_point_t locate_angle(const sy_perception_work_t *work, float theta)
{
    const float x = (theta + SY_PI) * (1.0f / TABLE_STEP_RAD);
    const float whole = sy_floor(x);
    return locate(work, (int)whole, x - whole);
}

/* Gamma is the integral over the window of the Hermite interpolant of
 * g(theta) = Q(theta - psi) H(theta), whose node data are g_n = a_n H_n and
 * G_n = b_n H_n + a_n D_n (slope times the step h, D_n = h dH/dtheta), with
 * a_n = cos(theta_n - psi) - cos kappa and b_n = h sin(psi - theta_n) (binary: 1 and
 * 0), times the quality scale. With the low edge in cell A at fraction u and the high
 * edge in cell B at v, in steps,
 *   Gamma / (scale h) = sum_{n=A..B} g_n - (g_A + g_B) / 2 + (G_A - G_B) / 12
 *                       + w(v) . (g_B, G_B, g_B+1, G_B+1) - w(u) . (g_A, G_A, g_A+1, G_A+1):
 * the trapezoid sum of the whole cells (their slope terms cancel inside) and the two
 * partial cells. That is linear in the node data, so Gamma is a dot product of fixed
 * weights with H on nodes A .. B+1 and with D on A, A+1, B, B+1. The weights depend on
 * theta_n - psi only: the grid search builds them once per repeat of the edge
 * fractions, and the slopes at a candidate grid point and its neighbours (the
 * refinement's brackets) take one set of slope weights. At any other psi (the
 * refinement's trials, sy_objective_eval) the trapezoid part is
 * instead k . sum_{n=A..B} H_n (cos theta_n, sin theta_n, 1), since its weights are
 * linear in the node's cos and sin; those sums are kept for the next psi on the same
 * nodes. The sums run over the window alone, so the rounding scales with the window,
 * not with the whole turn (a narrow camera needs that).
 *
 * dGamma/dpsi is the same form with (a_n, b_n) -> (da_n/dpsi, db_n/dpsi) =
 * (-b_n / h, h (a_n + cos kappa)) (binary: 0, 0) plus the edges' motion,
 * (w'(v) . (g_B ..) - w'(u) . (g_A ..)) / h. */
typedef struct {
    float cos_psi, sin_psi;
    int quanta;          /* psi = -pi + quanta table steps on grid windows, else -1 */
    grid_point_t lo, hi; /* the window edges */
} window_t;

/* Nodes between the window's edge cells: B - A. */
SY_INLINE int window_span(const sy_perception_work_t *work, const window_t *win)
{
    return win->hi.cell - win->lo.cell + work->grid_nodes * (win->hi.turns - win->lo.turns);
}

/* The trapezoid's weight on nodes A .. B, a_n or da_n/dpsi = sin(theta_n - psi), is
 * linear in the node's cos and sin: k[0] cos theta_n + k[1] sin theta_n + k[2]. */
SY_INLINE void interior_coefficients(const sy_perception_work_t *work, const window_t *win,
                                     int slope, float k[3])
{
    const int binary = work->quality == SY_QUALITY_BINARY;
    k[0] = binary ? 0.0f : slope ? -win->sin_psi : win->cos_psi;
    k[1] = binary ? 0.0f : slope ? win->cos_psi : win->sin_psi;
    k[2] = binary ? (slope ? 0.0f : 1.0f) : slope ? 0.0f : -work->cos_kappa;
}

/* The weights of one window edge on H (eh) and D (ed) at the nodes C, C + 1 of its
 * cell: the trapezoid's end correction at C and the partial cell, with sign -1 at the
 * low edge and +1 at the high one; and when slope_h is not NULL their d/dpsi, with the
 * edge's motion, in slope_h and slope_d.
 * The cubic Hermite interpolant on a cell from (f_C, d_C, f_C+1, d_C+1), d the slope
 * times the step, integrates over [C, C + u] (in steps) with weights
 *   w(u) = (u - u^3 + u^4/2, u^2 (1/2 - 2u/3 + u^2/4), u^3 (1 - u/2), u^3 (u/4 - 1/3)),
 * which are (1/2, 1/12, 1/2, -1/12) at u = 1, and interpolates at C + u with
 * w'(u) = (1 + u^2 (2u - 3), u (1 - u)^2, u^2 (3 - 2u), u^2 (u - 1)). Hermite, unlike a
 * cubic through four values, matches H's analytic slope: about 10x smaller error at the
 * same step, so H needs half the samples. */
static void edge_weights(const sy_perception_work_t *work, const window_t *win,
                         const grid_point_t *edge, float sign, float eh[2], float ed[2],
                         float *slope_h, float *slope_d)
{
    const grid_point_t p = *edge;
    const float step = work->step_rad;
    const float u = p.u, u2 = u * u, u3 = u2 * u;
    /* weights on (g_C, G_C, g_C+1, G_C+1) */
    const float c0 = sign * (u - u3 + 0.5f * u3 * u) - 0.5f;
    const float c1 = sign * (u2 * (0.5f - (2.0f / 3.0f) * u + 0.25f * u2) - (1.0f / 12.0f));
    const float c2 = sign * (u3 * (1.0f - 0.5f * u));
    const float c3 = sign * (u3 * (0.25f * u - (1.0f / 3.0f)));
    float a0 = 1.0f, b0 = 0.0f, a1 = 1.0f, b1 = 0.0f; /* binary */
    const int binary = work->quality == SY_QUALITY_BINARY;
    if (!binary) {
        int index = SY_TRIG_TABLE_SIZE / 2 + p.cell * work->table_stride; /* node C */
        index -= (index >= SY_TRIG_TABLE_SIZE) ? SY_TRIG_TABLE_SIZE : 0;
        int next = index + work->table_stride;
        next -= (next >= SY_TRIG_TABLE_SIZE) ? SY_TRIG_TABLE_SIZE : 0;
        const float cc = win->cos_psi, sc = win->sin_psi;
        a0 = (cc * sy_trig_table[index][0] + sc * sy_trig_table[index][1]) - work->cos_kappa;
        b0 = (sc * sy_trig_table[index][0] - cc * sy_trig_table[index][1]) * step;
        a1 = (cc * sy_trig_table[next][0] + sc * sy_trig_table[next][1]) - work->cos_kappa;
        b1 = (sc * sy_trig_table[next][0] - cc * sy_trig_table[next][1]) * step;
    }
    eh[0] = c0 * a0 + c1 * b0;
    eh[1] = c2 * a1 + c3 * b1;
    ed[0] = c1 * a0 * step;
    ed[1] = c3 * a1 * step;
    if (!slope_h) {
        return;
    }
    const float inv_step = (float)work->grid_nodes * (1.0f / SY_TWO_PI);
    const float motion = sign * inv_step; /* du/dpsi = 1 / step */
    const float l0 = motion * (1.0f + u2 * (2.0f * u - 3.0f));
    const float l1 = motion * (u * (1.0f - u) * (1.0f - u));
    const float l2 = motion * (u2 * (3.0f - 2.0f * u));
    const float l3 = motion * (u2 * (u - 1.0f));
    /* d/dpsi of the node coefficients (binary: 0) */
    const float da0 = binary ? 0.0f : -b0 * inv_step, da1 = binary ? 0.0f : -b1 * inv_step;
    const float db0 = binary ? 0.0f : (a0 + work->cos_kappa) * step;
    const float db1 = binary ? 0.0f : (a1 + work->cos_kappa) * step;
    slope_h[0] = (l0 * a0 + l1 * b0) + (c0 * da0 + c1 * db0);
    slope_h[1] = (l2 * a1 + l3 * b1) + (c2 * da1 + c3 * db1);
    slope_d[0] = (l1 * a0 + c1 * da0) * step;
    slope_d[1] = (l3 * a1 + c3 * da1) * step;
}

/* The weights of Gamma (slope = 0) or of dGamma/dpsi (slope = 1) for grid window `win`,
 * into work->weight (nodes first .. first + count - 1) and work->weight_d (D at the first
 * two and the last two of them). The value call also keeps the slope's edge terms in
 * work->edge_slope; the slope call takes them from there, so it must follow a value call
 * for a window with the same edge fractions. */
static void window_weights(sy_perception_work_t *work, const window_t *win, int slope)
{
    const int span = window_span(work, win);
    float *kept = work->edge_slope; /* H then D terms: low edge, then high edge */
    float eh_lo[2], eh_hi[2];
    if (!slope) {
        edge_weights(work, win, &win->lo, -1.0f, eh_lo, work->weight_d, kept, kept + 2);
        edge_weights(work, win, &win->hi, 1.0f, eh_hi, work->weight_d + 2, kept + 4, kept + 6);
    } else {
        eh_lo[0] = kept[0];
        eh_lo[1] = kept[1];
        eh_hi[0] = kept[4];
        eh_hi[1] = kept[5];
        memcpy(work->weight_d, kept + 2, 2 * sizeof kept[0]);
        memcpy(work->weight_d + 2, kept + 6, 2 * sizeof kept[0]);
    }
    float *wh = work->weight;
    work->weight_first = win->lo.cell;
    work->weight_count = span + 2;
    /* a_n = cos(theta_n - psi) - cos kappa and da_n/dpsi = sin(theta_n - psi) straight
     * from the table: psi is on it (binary: 1 and 0) */
    const int stride = work->table_stride;
    int index = win->lo.cell * stride - win->quanta; /* theta_A - psi */
    index += (index < 0) ? SY_TRIG_TABLE_SIZE : 0;
    const int binary = work->quality == SY_QUALITY_BINARY;
    const float gain = binary ? 0.0f : 1.0f;
    const float offset = slope ? 0.0f : binary ? 1.0f : -work->cos_kappa;
    const float *column = &sy_trig_table[0][slope ? 1 : 0];
    for (int n = 0; n <= span; n++) {
        wh[n] = gain * column[2 * index] + offset;
        index += stride;
        index -= (index >= SY_TRIG_TABLE_SIZE) ? SY_TRIG_TABLE_SIZE : 0;
    }
    wh[span + 1] = 0.0f;
    wh[0] += eh_lo[0];
    wh[1] += eh_lo[1];
    wh[span] += eh_hi[0];
    wh[span + 1] += eh_hi[1];
}

/* sum H_n (cos theta_n, sin theta_n, 1) over nodes first .. first + span. The last two
 * node ranges are kept in the workspace: a refinement brackets a maximum between two
 * grid points, whose windows differ by a node, and its trials fall on one of them. */
static SY_NOINLINE const float *interior_sums(sy_perception_work_t *work, int first, int span)
{
    for (int e = 0; e < 2; e++) {
        if (first == work->interior_first[e] && span == work->interior_span[e]) {
            return work->interior_sums[e];
        }
    }
    const int entry = work->interior_next;
    work->interior_next = 1 - entry;
    float *sums = work->interior_sums[entry];
    const int stride = work->table_stride;
    int index = SY_TRIG_TABLE_SIZE / 2 + first * stride; /* node first */
    index -= (index >= SY_TRIG_TABLE_SIZE) ? SY_TRIG_TABLE_SIZE : 0;
    const float *h = work->h + first, *end = h + span + 1;
    float c = 0.0f, s = 0.0f, total = 0.0f;
    do {
        const float value = *h++;
        c += value * sy_trig_table[index][0];
        s += value * sy_trig_table[index][1];
        total += value;
        index += stride;
        index -= (index >= SY_TRIG_TABLE_SIZE) ? SY_TRIG_TABLE_SIZE : 0;
    } while (h < end);
    sums[0] = c;
    sums[1] = s;
    sums[2] = total;
    work->interior_first[entry] = first;
    work->interior_span[entry] = span;
    return sums;
}

SY_INLINE float quality_scale_of(const sy_perception_work_t *work)
{
    return (work->quality == SY_QUALITY_BINARY) ? 1.0f : work->quality_scale;
}

/* The weighted sums, before the factor scale h, at the four windows starting at node
 * `first` and every `advance` nodes after it; four at once share the weight loads and,
 * at advance 1 (the default grids), the node loads too: window j + 1 takes window j's
 * next node, so a block of four weights needs seven node loads, not sixteen. Both loops
 * add the same products in the same order. Out of line, so the loops keep their
 * pointers in registers. */
static SY_NOINLINE void window_dot4(const sy_perception_work_t *work, int first, int advance,
                                    float out[4])
{
    const float *wd = work->weight_d;
    const int last = work->weight_count - 2;
    const float *wt = work->weight, *end = wt + last + 2;
    float s0, s1, s2, s3;
    if (advance == 1) { /* nodes first .. first + last + 4: see the periodic copies */
        const float *d = work->dh + first, *e = d + last;
        s0 = wd[0] * d[0] + wd[1] * d[1] + wd[2] * e[0] + wd[3] * e[1];
        s1 = wd[0] * d[1] + wd[1] * d[2] + wd[2] * e[1] + wd[3] * e[2];
        s2 = wd[0] * d[2] + wd[1] * d[3] + wd[2] * e[2] + wd[3] * e[3];
        s3 = wd[0] * d[3] + wd[1] * d[4] + wd[2] * e[3] + wd[3] * e[4];
        const float *h = work->h + first;
        for (int blocks = (last + 2) >> 2; blocks > 0; blocks--, wt += 4, h += 4) {
            const float h0 = h[0], h1 = h[1], h2 = h[2], h3 = h[3];
            const float h4 = h[4], h5 = h[5], h6 = h[6];
            s0 += wt[0] * h0;
            s1 += wt[0] * h1;
            s2 += wt[0] * h2;
            s3 += wt[0] * h3;
            s0 += wt[1] * h1;
            s1 += wt[1] * h2;
            s2 += wt[1] * h3;
            s3 += wt[1] * h4;
            s0 += wt[2] * h2;
            s1 += wt[2] * h3;
            s2 += wt[2] * h4;
            s3 += wt[2] * h5;
            s0 += wt[3] * h3;
            s1 += wt[3] * h4;
            s2 += wt[3] * h5;
            s3 += wt[3] * h6;
        }
        for (; wt < end; wt++, h++) {
            s0 += wt[0] * h[0];
            s1 += wt[0] * h[1];
            s2 += wt[0] * h[2];
            s3 += wt[0] * h[3];
        }
    } else {
        const int m = work->grid_nodes;
        int f1 = first + advance;
        f1 -= (f1 >= m) ? m : 0;
        int f2 = f1 + advance;
        f2 -= (f2 >= m) ? m : 0;
        int f3 = f2 + advance;
        f3 -= (f3 >= m) ? m : 0;
        const float *d0 = work->dh + first, *d1 = work->dh + f1;
        const float *d2 = work->dh + f2, *d3 = work->dh + f3;
        s0 = wd[0] * d0[0] + wd[1] * d0[1] + wd[2] * d0[last] + wd[3] * d0[last + 1];
        s1 = wd[0] * d1[0] + wd[1] * d1[1] + wd[2] * d1[last] + wd[3] * d1[last + 1];
        s2 = wd[0] * d2[0] + wd[1] * d2[1] + wd[2] * d2[last] + wd[3] * d2[last + 1];
        s3 = wd[0] * d3[0] + wd[1] * d3[1] + wd[2] * d3[last] + wd[3] * d3[last + 1];
        const float *h0 = work->h + first, *h1 = work->h + f1;
        const float *h2 = work->h + f2, *h3 = work->h + f3;
        do {
            const float weight = *wt++;
            s0 += weight * *h0++;
            s1 += weight * *h1++;
            s2 += weight * *h2++;
            s3 += weight * *h3++;
        } while (wt < end);
    }
    out[0] = s0;
    out[1] = s1;
    out[2] = s2;
    out[3] = s3;
}

/* The window around psi. */
SY_INLINE window_t window_around(const sy_perception_work_t *work, float psi_rad)
{
    const float psi = sy_wrap_pi(psi_rad); /* Gamma is 2 pi periodic; keeps locate() in range */
    window_t win;
    sy_sincos(psi, &win.cos_psi, &win.sin_psi);
    win.quanta = -1;
    win.lo = locate_angle(work, psi - work->half_fov_rad);
    win.hi = locate_angle(work, psi + work->half_fov_rad);
    return win;
}

/* Gamma (eq. ObjectiveFunction4) at any psi, and dGamma/dpsi in *slope unless NULL. */
static float objective_at(sy_perception_work_t *work, float psi_rad, float *slope)
{
    const window_t win = window_around(work, psi_rad);
    const int span = window_span(work, &win);
    const float *h = work->h + win.lo.cell, *d = work->dh + win.lo.cell;
    float value_edges = 0.0f, slope_edges = 0.0f;
    for (int e = 0; e < 2; e++) { /* the low edge's nodes A, A + 1, the high one's B, B + 1 */
        const int at = e ? span : 0;
        float eh[2], ed[2], sh[2], sd[2];
        edge_weights(work, &win, e ? &win.hi : &win.lo, e ? 1.0f : -1.0f, eh, ed, slope ? sh : 0,
                     sd);
        value_edges += (eh[0] * h[at] + eh[1] * h[at + 1]) + (ed[0] * d[at] + ed[1] * d[at + 1]);
        if (slope) {
            slope_edges +=
                (sh[0] * h[at] + sh[1] * h[at + 1]) + (sd[0] * d[at] + sd[1] * d[at + 1]);
        }
    }
    const float *sums = interior_sums(work, win.lo.cell, span);
    const float scale = quality_scale_of(work) * work->step_rad;
    float k[3];
    if (slope) {
        interior_coefficients(work, &win, 1, k);
        *slope = scale * (((k[0] * sums[0] + k[1] * sums[1]) + k[2] * sums[2]) + slope_edges);
    }
    interior_coefficients(work, &win, 0, k);
    return scale * (((k[0] * sums[0] + k[1] * sums[1]) + k[2] * sums[2]) + value_edges);
}

/* Far from a point's bearing, a node takes H_k and its slope from the Hermite cubic
 * through two nodes L steps apart (its midpoint), in blocks of 4 nodes: exact at the
 * block ends, then the middle node (L = 4) and the quarter nodes (L = 2), each exact
 * where it is near the bearing. H_k is analytic with its complex singularities near the
 * bearing only (where the radial quadratic's roots enter [0, rho]), so the cubic's error
 * is about (L / angle)^4 / 16 of the local H: at most 1.2 % for L = 2 beyond 3 steps and
 * 0.16 % for L = 4 beyond 10 steps, the thresholds used, where H is already small next
 * to its peak. psi_d accuracy is unchanged at the 0.5 deg target, Gamma stays within
 * 3e-5 on the 1 deg test grid (docs/perception.md, Accuracy). */
#define SY_FAR_STEPS_2 3  /* steps from the bearing beyond which L = 2 midpoints are used */
#define SY_FAR_STEPS_4 10 /* the same for L = 4 */

typedef struct {
    float h, dh; /* H_k and dH_k/dtheta at a node */
} h_sample_t;

/* Out of line: one copy of the kernel (528 B on the M4) keeps the sampling loop inside
 * the flash accelerator's 1 KB cache, at about 15 cycles per call. entry is the table
 * entry j * stride of node j: theta_j = -pi + j step, so its cos and sin are minus the
 * entry's. */
static SY_NOINLINE h_sample_t h_node(const h_terms_t *t, const float entry[2])
{
    const float c = -entry[0], s = -entry[1];
    h_sample_t v;
    h_term(t, c * t->cos_theta + s * t->sin_theta, s * t->cos_theta - c * t->sin_theta, &v.h,
           &v.dh);
    return v;
}

/* Steps between node j and the bearing (at `bearing` steps from node 0) around a turn
 * of `turn` steps. */
SY_INLINE float node_distance(int j, float bearing, float turn)
{
    const float distance = fabsf((float)j - bearing);
    return (distance > 0.5f * turn) ? turn - distance : distance;
}

/* The midpoint of the Hermite cubic through samples a and b `span` rad apart;
 * slope_scale is 1.5 / span. */
SY_INLINE h_sample_t hermite_mid(h_sample_t a, h_sample_t b, float span, float slope_scale)
{
    h_sample_t v;
    v.h = 0.5f * (a.h + b.h) + 0.125f * span * (a.dh - b.dh);
    v.dh = slope_scale * (b.h - a.h) - 0.25f * (a.dh + b.dh);
    return v;
}

/* Node j midway between samples a and b: their Hermite midpoint where the node is more
 * than far_steps H steps from the bearing (`distance` steps away), else exact. */
SY_INLINE h_sample_t h_mid(const h_terms_t *t, int j, int stride, float distance, h_sample_t a,
                           h_sample_t b, float span, float slope_scale, float far_steps)
{
    if (distance <= far_steps) {
        return h_node(t, sy_trig_table[j * stride]);
    }
    return hermite_mid(a, b, span, slope_scale);
}

/* Store a sample (the first point) or add it (the others). */
SY_INLINE void h_add(float *h, float *dh, int j, h_sample_t v, int add)
{
    h[j] = add ? h[j] + v.h : v.h;
    dh[j] = add ? dh[j] + v.dh : v.dh;
}

/* Point t's H and dH/dtheta at the M nodes, stored (add = 0: the first point) or added:
 * blocks of 4 nodes (2 if M is not a multiple of 4, 1 if M is odd) with exact ends. The
 * point's bearing is `bearing` H steps from node 0, in [0, M]. Inlined with `add`
 * constant: each copy has no per-node test of it. */
SY_INLINE void sample_point(const h_terms_t *t, float *h, float *dh, int m, int stride, float step,
                            float bearing, int add)
{
    const int block = (m % 4 == 0) ? 4 : (m % 2 == 0) ? 2 : 1;
    const float turn = (float)m;
    const float far2 = (float)SY_FAR_STEPS_2, far4 = (float)SY_FAR_STEPS_4;
    const float scale2 = 1.5f / (2.0f * step), scale4 = 1.5f / (4.0f * step);
    const h_sample_t first = h_node(t, sy_trig_table[0]);
    h_add(h, dh, 0, first, add);
    h_sample_t start = first;
    for (int b = 0; b < m; b += block) {
        const int wraps = b + block == m; /* the block ends on node 0 again */
        const h_sample_t end = wraps ? first : h_node(t, sy_trig_table[(b + block) * stride]);
        if (!wraps) {
            h_add(h, dh, b + block, end, add);
        }
        if (block == 4) {
            const float centre_distance = node_distance(b + 2, bearing, turn);
            const h_sample_t centre =
                h_mid(t, b + 2, stride, centre_distance, start, end, 4.0f * step, scale4, far4);
            h_add(h, dh, b + 2, centre, add);
            h_sample_t low, high;
            if (centre_distance <= far2 + 1.5f) { /* else both quarters are farther than far2 */
                low = h_mid(t, b + 1, stride, node_distance(b + 1, bearing, turn), start, centre,
                            2.0f * step, scale2, far2);
                high = h_mid(t, b + 3, stride, node_distance(b + 3, bearing, turn), centre, end,
                             2.0f * step, scale2, far2);
            } else {
                low = hermite_mid(start, centre, 2.0f * step, scale2);
                high = hermite_mid(centre, end, 2.0f * step, scale2);
            }
            h_add(h, dh, b + 1, low, add);
            h_add(h, dh, b + 3, high, add);
        } else if (block == 2) {
            h_add(h, dh, b + 1,
                  h_mid(t, b + 1, stride, node_distance(b + 1, bearing, turn), start, end,
                        2.0f * step, scale2, far2),
                  add);
        }
        start = end;
    }
}

/* ------------------------------------------------------- exploration term */

/* e_j finite and in [0, SY_EXPLORE_MAX]. */
static SY_NOINLINE sy_status_t check_explore(const float *explore_h)
{
    float sum = 0.0f;
    int bad = 0;
    for (int j = 0; j < SY_EXPLORE_BEARINGS; j++) {
        sum += explore_h[j] - explore_h[j];
        bad |= !(explore_h[j] >= 0.0f && explore_h[j] <= SY_EXPLORE_MAX);
    }
    if (!(sum == 0.0f)) {
        return SY_ERR_NONFINITE;
    }
    return bad ? SY_ERR_RANGE : SY_OK;
}

/* E and dE/dtheta at x = (theta + pi) / Delta bearings from -pi, x in [0, J). */
SY_INLINE void explore_at(const float *e, float x, float *value, float *slope)
{
    int j = (int)x;
    j = j < SY_EXPLORE_BEARINGS ? j : SY_EXPLORE_BEARINGS - 1;
    const float f = x - (float)j;
    const int next = (j + 1 < SY_EXPLORE_BEARINGS) ? j + 1 : 0;
    const float d = e[next] - e[j];
    *value = e[j] + d * (f * f * (3.0f - 2.0f * f));
    *slope = d * (6.0f * f * (1.0f - f)) * ((float)SY_EXPLORE_BEARINGS / SY_TWO_PI);
}

sy_status_t sy_explore_density(const float *explore_h, const float *theta_rad, int n, float *e,
                               float *de_dtheta)
{
    if (!explore_h || (n > 0 && (!theta_rad || !e))) {
        return SY_ERR_NULL;
    }
    if (n < 0) {
        return SY_ERR_COUNT;
    }
    sy_status_t status = check_explore(explore_h);
    if (status == SY_OK) {
        status = check_array(theta_rad, n, -SY_MAX_ABS_ANGLE_RAD, SY_MAX_ABS_ANGLE_RAD);
    }
    if (status != SY_OK) {
        return status;
    }
    for (int i = 0; i < n; i++) {
        float x = (sy_wrap_pi(theta_rad[i]) + SY_PI) * ((float)SY_EXPLORE_BEARINGS / SY_TWO_PI);
        x = x < 0.0f ? 0.0f : x;
        float value, slope;
        explore_at(explore_h, x, &value, &slope);
        e[i] = value;
        if (de_dtheta) {
            de_dtheta[i] = slope;
        }
    }
    return SY_OK;
}

SY_INLINE void periodic_copies(sy_perception_work_t *work)
{
    const int m = work->grid_nodes;
    /* Periodic copies, so a window's nodes are contiguous: node M + j is node j. A window
     * starts below node M and spans at most 2 sigma / step + 1 cells plus its last node
     * (one more for rounding); window_dot4 reads 3 nodes past the window. sigma < pi
     * keeps spans below M, so at most M + 5 copies (the arrays' 2 SY_MAX_GRID + 5). */
    const float spans = 2.0f * work->half_fov_rad / work->step_rad;
    const int copies = (spans < (float)m) ? (int)spans + 6 : m + 5;
    const int once = (copies < m) ? copies : m;
    memcpy(work->h + m, work->h, (size_t)once * sizeof work->h[0]);
    memcpy(work->dh + m, work->dh, (size_t)once * sizeof work->dh[0]);
    for (int j = m; j < copies; j++) { /* windows wider than the turn */
        work->h[m + j] = work->h[j - m];
        work->dh[m + j] = work->dh[j - m];
    }
}

/* Add E to the H samples of the grid's M nodes, then renew their periodic copies. */
static SY_NOINLINE void add_explore(sy_perception_work_t *work)
{
    const float *e = work->explore_h;
    const int m = work->grid_nodes;
    const int per_bearing = m / SY_EXPLORE_BEARINGS;
    if (per_bearing * SY_EXPLORE_BEARINGS == m) {
        /* H steps dividing 18 deg (9 deg: 2 nodes per bearing): node j k + i sits the
         * fraction f = i / k past bearing j, so the smoothstep weights repeat per bearing */
        float s[SY_MAX_GRID / SY_EXPLORE_BEARINGS], ds[SY_MAX_GRID / SY_EXPLORE_BEARINGS];
        const float inv_k = 1.0f / (float)per_bearing;
        const float slope_scale = (float)SY_EXPLORE_BEARINGS / SY_TWO_PI;
        for (int i = 0; i < per_bearing; i++) {
            const float f = (float)i * inv_k;
            s[i] = f * f * (3.0f - 2.0f * f);
            ds[i] = 6.0f * f * (1.0f - f);
        }
        float *h = work->h, *dh = work->dh;
        for (int j = 0; j < SY_EXPLORE_BEARINGS; j++) {
            const float base = e[j];
            const float d = e[j + 1 < SY_EXPLORE_BEARINGS ? j + 1 : 0] - base;
            for (int i = 0; i < per_bearing; i++) {
                h[i] += base + d * s[i];
                dh[i] += d * ds[i] * slope_scale; /* as explore_at rounds it */
            }
            h += per_bearing;
            dh += per_bearing;
        }
    } else {
        const float per_node = (float)SY_EXPLORE_BEARINGS / (float)m; /* bearings per node */
        for (int i = 0; i < m; i++) {
            float value, slope;
            explore_at(e, (float)i * per_node, &value, &slope);
            work->h[i] += value;
            work->dh[i] += slope;
        }
    }
    periodic_copies(work);
}

sy_status_t sy_objective_prepare(const sy_pois_t *pois, const sy_sensor_t *sensor,
                                 const sy_search_t *search, sy_perception_work_t *work)
{
    sy_status_t status = check_pois(pois);
    if (status == SY_OK) {
        status = check_sensor(sensor);
    }
    int search_stride = 0, stride = 0;
    if (status == SY_OK) {
        status = check_search(search, &search_stride, &stride);
    }
    if (status != SY_OK) {
        return status;
    }
    if (!work) {
        return SY_ERR_NULL;
    }
    const int m = SY_TRIG_TABLE_SIZE / stride;
    work->search_stride = search_stride;
    work->grid_nodes = m;
    work->table_stride = stride;
    work->inv_table_stride = 1.0f / (float)stride;
    work->step_rad = SY_TWO_PI / (float)m;
    work->half_fov_rad = sensor->half_fov_rad;
    const float kappa_half_versine = half_versine(sensor->kappa_rad);
    work->cos_kappa = 1.0f - 2.0f * kappa_half_versine;
    work->quality_scale = 0.5f / kappa_half_versine;
    work->quality = sensor->quality;
    work->interior_span[0] = work->interior_span[1] = -1; /* no interior sums kept */
    work->interior_next = 0;
    int sampled = 0; /* the first point stores its samples, the others add theirs */
    for (int k = 0; k < pois->count; k++) {
        if (pois->alpha[k] == 0.0f) {
            continue;
        }
        h_terms_t t;
        h_terms(pois, k, sensor->range_m, &t);
        const float bearing = (sy_wrap_pi(pois->theta_rad[k]) + SY_PI) / work->step_rad;
        if (sampled) {
            sample_point(&t, work->h, work->dh, m, stride, work->step_rad, bearing, 1);
        } else {
            sample_point(&t, work->h, work->dh, m, stride, work->step_rad, bearing, 0);
        }
        sampled = 1;
    }
    if (!sampled) {
        memset(work->h, 0, (size_t)m * sizeof work->h[0]);
        memset(work->dh, 0, (size_t)m * sizeof work->dh[0]);
    }
    periodic_copies(work);
    return SY_OK;
}

sy_status_t sy_objective_prepare_explore(const sy_pois_t *pois, const sy_sensor_t *sensor,
                                         const sy_search_t *search, const float *explore_h,
                                         sy_perception_work_t *work)
{
    if (!explore_h) {
        return SY_ERR_NULL;
    }
    sy_status_t status = check_explore(explore_h);
    if (status == SY_OK) {
        status = sy_objective_prepare(pois, sensor, search, work);
    }
    if (status == SY_OK) {
        work->explore_h = explore_h;
        add_explore(work);
        work->explore_h = NULL; /* the caller's array is not kept past the call */
    }
    return status;
}

sy_status_t sy_objective_eval(sy_perception_work_t *work, const float *psi_rad, int n, float *gamma)
{
    if (!work || !psi_rad || !gamma) {
        return SY_ERR_NULL;
    }
    if (n < 0) {
        return SY_ERR_COUNT;
    }
    if (work->grid_nodes < SY_MIN_GRID || work->grid_nodes > SY_MAX_GRID ||
        work->table_stride * work->grid_nodes != SY_TRIG_TABLE_SIZE) {
        return SY_ERR_RANGE; /* not prepared */
    }
    const sy_status_t status = check_array(psi_rad, n, -SY_MAX_ABS_ANGLE_RAD, SY_MAX_ABS_ANGLE_RAD);
    if (status != SY_OK) {
        return status;
    }
    for (int i = 0; i < n; i++) {
        gamma[i] = objective_at(work, psi_rad[i], 0);
    }
    return SY_OK;
}

/* ---- the yaw search ----------------------------------------------------------------- */

typedef struct {
    sy_perception_work_t *work;
    float penalty;
    float psi_prev;
    int evaluations;
} penalised_t;

/* Eq. ObjectiveFunction5 (wrapped angle difference), and its slope in *slope. */
static float gamma_bar(penalised_t *g, float psi, float *slope)
{
    g->evaluations++;
    float value = objective_at(g->work, psi, slope);
    if (g->penalty > 0.0f) {
        const float d = sy_wrap_pi(psi - g->psi_prev);
        value -= g->penalty * d * d;
        *slope -= 2.0f * g->penalty * d;
    }
    return value;
}

/* Root of the slope of Gamma-bar in [a, b] (slope(a) > 0 > slope(b), Gamma-bar(a) =
 * value_a) by the Illinois variant of regula falsi, with Gamma-bar there. Once the
 * step is below the tolerance the root is not evaluated: its value is the trapezoid
 * rule from the last point evaluated (the root's slope is 0), off by about the third
 * derivative times step^3 / 12, far below float32 rounding. */
typedef struct {
    float psi, value; /* a maximiser of Gamma-bar and Gamma-bar there */
} maximum_t;

static SY_NOINLINE maximum_t refine(penalised_t *g, float a, float value_a, float slope_a, float b,
                                    float slope_b)
{
    maximum_t found;
    const float tolerance = 5e-4f; /* rad: about 0.03 deg, far below the 0.5 deg target */
    float x = a, value_x = value_a, slope_x = slope_a; /* the last point evaluated */
    int side = 0;
    for (int iteration = 0; iteration < 10; iteration++) {
        const float next = (slope_a * b - slope_b * a) / (slope_a - slope_b);
        if (fabsf(next - x) < tolerance) {
            found.psi = next;
            found.value = value_x + 0.5f * slope_x * (next - x);
            return found;
        }
        x = next;
        value_x = gamma_bar(g, x, &slope_x);
        if (slope_x == 0.0f) {
            break;
        }
        if (slope_x > 0.0f) {
            a = x;
            slope_a = slope_x;
            slope_b *= (side == 1) ? 0.5f : 1.0f; /* Illinois: unstick the far end */
            side = 1;
        } else {
            b = x;
            slope_b = slope_x;
            slope_a *= (side == -1) ? 0.5f : 1.0f;
            side = -1;
        }
    }
    found.psi = x;
    found.value = value_x;
    return found;
}

/* Keep the best max_candidates grid local maxima in the workspace, best first. */
static int insert_candidate(sy_perception_work_t *work, int found, int capacity, int index,
                            float predicted)
{
    int slot;
    if (found < capacity) {
        slot = found++;
    } else if (predicted > work->candidate_value[found - 1]) {
        slot = found - 1;
    } else {
        return found;
    }
    while (slot > 0 && work->candidate_value[slot - 1] < predicted) {
        work->candidate_index[slot] = work->candidate_index[slot - 1];
        work->candidate_value[slot] = work->candidate_value[slot - 1];
        slot--;
    }
    work->candidate_index[slot] = index;
    work->candidate_value[slot] = predicted;
    return found;
}

/* Grid local maxima (right end of plateaus), ranked by their parabola vertex;
 * returns how many were kept. grid[steps] must repeat grid[0]. */
static SY_NOINLINE int find_candidates(sy_perception_work_t *work, int steps, int capacity)
{
    const float *grid = work->gamma_grid;
    int found = 0;
    float left = grid[steps - 1], centre = grid[0]; /* carried along: one load per point */
    const float *next = grid + 1, *end = grid + steps + 1;
    do {
        const float right = *next++;
        if (centre >= left && centre > right) {
            const float den = left - 2.0f * centre + right;
            const float shift = (den < 0.0f) ? 0.5f * (left - right) / den : 0.0f;
            found = insert_candidate(work, found, capacity, (int)(next - grid) - 2,
                                     centre - 0.25f * (left - right) * shift);
        }
        left = centre;
        centre = right;
    } while (next < end);
    if (found == 0) { /* flat everywhere: take the grid argmax */
        int best = 0;
        for (int i = 1; i < steps; i++) {
            best = (grid[i] > grid[best]) ? i : best;
        }
        work->candidate_index[0] = best;
        work->candidate_value[0] = grid[best];
        found = 1;
    }
    return found;
}

/* The window around the table angle psi = -pi + quanta table steps: its edges on
 * table quanta too, so their fractions are exact. */
static window_t grid_window(const sy_perception_work_t *work, int quanta)
{
    const float sigma_quanta = work->half_fov_rad * (1.0f / TABLE_STEP_RAD);
    const float sigma_whole = sy_floor(sigma_quanta);
    const int sigma_int = (int)sigma_whole;
    const float sigma_frac = sigma_quanta - sigma_whole;
    const int index = (quanta + SY_TRIG_TABLE_SIZE / 2) % SY_TRIG_TABLE_SIZE;
    window_t win;
    win.cos_psi = sy_trig_table[index][0];
    win.sin_psi = sy_trig_table[index][1];
    win.quanta = quanta;
    win.lo = (sigma_frac > 0.0f) ? locate(work, quanta - sigma_int - 1, 1.0f - sigma_frac)
                                 : locate(work, quanta - sigma_int, 0.0f);
    win.hi = locate(work, quanta + sigma_int, sigma_frac);
    return win;
}

/* Gamma-bar on the search grid; returns the largest Gamma (without penalty). Points r,
 * r + period, ... share their edges' fractions and offsets from psi, hence the window
 * weights: each repeat builds them once, and each point is then a dot product. */
static SY_NOINLINE float search_grid(penalised_t *g, int search_stride, int steps, float *grid)
{
    sy_perception_work_t *work = g->work;
    const int m = work->grid_nodes;
    int divisor = search_stride, rest = work->table_stride; /* gcd of the two strides */
    while (rest != 0) {
        const int next = divisor % rest;
        divisor = rest;
        rest = next;
    }
    const int period = work->table_stride / divisor;                 /* points per repeat */
    const int advance = period * search_stride / work->table_stride; /* cells per repeat */
    const float scale = quality_scale_of(work) * work->step_rad;
    const float step = SY_TWO_PI / (float)steps;
    float gamma_max = -INFINITY;
    for (int r = 0; r < period && r < steps; r++) {
        const window_t win = grid_window(work, r * search_stride);
        window_weights(work, &win, 0);
        work->weight_slope = 0;
        int first = work->weight_first;
        for (int i = r; i < steps; i += 4 * period) { /* points i, i + period, ... */
            float sums[4];
            window_dot4(work, first, advance, sums); /* past the last point: discarded */
            float *out = grid + i;
            if (i + 3 * period < steps) { /* all four points: written out */
                const float g0 = scale * sums[0], g1 = scale * sums[1];
                const float g2 = scale * sums[2], g3 = scale * sums[3];
                out[0] = g0;
                out[period] = g1;
                out[2 * period] = g2;
                out[3 * period] = g3;
                const float top01 = (g0 > g1) ? g0 : g1, top23 = (g2 > g3) ? g2 : g3;
                const float top = (top01 > top23) ? top01 : top23;
                gamma_max = (top > gamma_max) ? top : gamma_max;
            } else {
                for (int n = 0; i + n * period < steps; n++, out += period) {
                    const float gamma = scale * sums[n];
                    *out = gamma;
                    gamma_max = (gamma > gamma_max) ? gamma : gamma_max;
                }
            }
            first += 4 * advance;
            while (first >= m) {
                first -= m;
            }
        }
    }
    if (g->penalty > 0.0f) { /* eq. ObjectiveFunction5, in its own pass */
        for (int i = 0; i < steps; i++) {
            const float d = sy_wrap_pi(-SY_PI + (float)i * step - g->psi_prev);
            grid[i] -= g->penalty * d * d;
        }
    }
    grid[steps] = grid[0]; /* periodic copy for the candidate scan */
    g->evaluations += steps;
    return gamma_max;
}

typedef struct {
    float slope[3]; /* dGamma-bar/dpsi at grid points index - 1, index, index + 1 */
} grid_slopes_t;

/* Gamma's slopes at grid points index - 1, index, index + 1 when grid points share
 * their edge fractions (the search step a whole number of H steps): one set of slope
 * weights and one four-window pass. */
static SY_NOINLINE grid_slopes_t shared_grid_slopes(sy_perception_work_t *work, int index,
                                                    int steps, int search_stride)
{
    const window_t win = grid_window(work, ((index + steps - 1) % steps) * search_stride);
    if (!work->weight_slope) { /* grid windows share their weights from their first node */
        window_weights(work, &win, 1);
        work->weight_slope = 1;
    }
    float sums[4];
    window_dot4(work, win.lo.cell, search_stride / work->table_stride, sums);
    const float scale = quality_scale_of(work) * work->step_rad;
    const grid_slopes_t out = {{scale * sums[0], scale * sums[1], scale * sums[2]}};
    return out;
}

/* The slopes of Gamma-bar that bracket the maximum near grid point `index`: at index,
 * and at the neighbour on the side that slope points to (the other is 0). Shared edge
 * fractions give all three at once; otherwise each is a general evaluation. */
static SY_NOINLINE grid_slopes_t grid_slopes(penalised_t *g, int index, int steps,
                                             int search_stride)
{
    sy_perception_work_t *work = g->work;
    const int shared = search_stride % work->table_stride == 0;
    grid_slopes_t out = {{0.0f, 0.0f, 0.0f}};
    if (shared) {
        out = shared_grid_slopes(work, index, steps, search_stride);
        g->evaluations++;
    }
    const float step = SY_TWO_PI / (float)steps;
    for (int n = 1; n >= 0 && n <= 2;) { /* index, then the side its slope points to */
        const float psi = -SY_PI + (float)((index + n + steps - 1) % steps) * step;
        if (!shared) {
            objective_at(work, psi, &out.slope[n]);
            g->evaluations++;
        }
        if (g->penalty > 0.0f) {
            out.slope[n] -= 2.0f * g->penalty * sy_wrap_pi(psi - g->psi_prev);
        }
        if (n != 1 || out.slope[1] == 0.0f) {
            break;
        }
        n = (out.slope[1] > 0.0f) ? 2 : 0;
    }
    return out;
}

/* The search on a prepared workspace. Out of line, so its frame is not on the stack
 * while H is sampled. */
static SY_NOINLINE void search_yaw(sy_perception_work_t *work, const sy_search_t *search,
                                   float psi_prev_rad, sy_yaw_result_t *result)
{
    penalised_t g = {work, search->penalty, sy_wrap_pi(psi_prev_rad), 0};
    const int search_stride = work->search_stride;
    const int steps = SY_TRIG_TABLE_SIZE / search_stride;
    const float step = SY_TWO_PI / (float)steps;
    const float gamma_max = search_grid(&g, search_stride, steps, work->gamma_grid);

    const int found = find_candidates(work, steps, search->max_candidates);

    /* Each maximum lies within one grid step of its grid point: bracket it by the
     * sign of the slope there and refine on the slope. */
    float psi_best = 0.0f;
    float value_best = -INFINITY;
    for (int n = 0; n < found; n++) {
        if (work->candidate_value[n] < value_best - SY_CANDIDATE_MARGIN * fabsf(value_best)) {
            continue; /* cannot win: its grid parabola peaks far below the best */
        }
        const int index = work->candidate_index[n];
        const float psi = -SY_PI + (float)index * step;
        maximum_t top = {psi, work->gamma_grid[index]};
        const grid_slopes_t slopes = grid_slopes(&g, index, steps, search_stride);
        if (slopes.slope[1] > 0.0f && slopes.slope[2] < 0.0f) {
            top = refine(&g, psi, top.value, slopes.slope[1], psi + step, slopes.slope[2]);
        } else if (slopes.slope[1] < 0.0f && slopes.slope[0] > 0.0f) {
            const float value_before = work->gamma_grid[(index + steps - 1) % steps];
            top = refine(&g, psi - step, value_before, slopes.slope[0], psi, slopes.slope[1]);
        }
        if (top.value > value_best) {
            value_best = top.value;
            psi_best = top.psi;
        }
    }
    psi_best = sy_wrap_pi(psi_best);
    result->psi_d_rad = (psi_best <= -SY_PI) ? SY_PI : psi_best;
    result->gamma_bar = value_best;
    result->gamma_max = gamma_max;
    result->evaluations = g.evaluations;
}

/* sy_desired_yaw, inline in sy_perception_step too: one frame fewer on the deepest chain.
 * explore: the exploration values, or NULL (the paper's objective). */
SY_INLINE sy_status_t desired_yaw(const sy_pois_t *pois, const sy_sensor_t *sensor,
                                  const sy_search_t *search, const float *explore,
                                  float psi_prev_rad, sy_perception_work_t *work,
                                  sy_yaw_result_t *result)
{
    if (!result) {
        return SY_ERR_NULL;
    }
    sy_status_t status = check_scalar(psi_prev_rad, -SY_MAX_ABS_ANGLE_RAD, SY_MAX_ABS_ANGLE_RAD);
    if (status == SY_OK && pois && pois->count == 0 && !explore) { /* Gamma is 0: stay */
        status = check_sensor(sensor);
        int search_stride, h_stride;
        if (status == SY_OK) {
            status = check_search(search, &search_stride, &h_stride);
        }
        if (status == SY_OK) {
            float psi = sy_wrap_pi(psi_prev_rad);
            result->psi_d_rad = (psi <= -SY_PI) ? SY_PI : psi;
            result->gamma_bar = 0.0f;
            result->gamma_max = 0.0f;
            result->evaluations = 0;
        }
        return status;
    }
    if (status == SY_OK && explore) {
        status = check_explore(explore);
    }
    if (status == SY_OK && !work) {
        status = SY_ERR_NULL;
    }
    if (status == SY_OK) {
        work->explore_h = explore; /* read back after the call: no register kept across it */
        status = sy_objective_prepare(pois, sensor, search, work);
    }
    if (status == SY_OK && work->explore_h) {
        add_explore(work);
        work->explore_h = NULL; /* the caller's array is not kept past the call */
    }
    if (status == SY_OK) {
        search_yaw(work, search, psi_prev_rad, result);
    }
    return status;
}

sy_status_t sy_desired_yaw(const sy_pois_t *pois, const sy_sensor_t *sensor,
                           const sy_search_t *search, float psi_prev_rad,
                           sy_perception_work_t *work, sy_yaw_result_t *result)
{
    return desired_yaw(pois, sensor, search, NULL, psi_prev_rad, work, result);
}

sy_status_t sy_desired_yaw_explore(const sy_pois_t *pois, const sy_sensor_t *sensor,
                                   const sy_search_t *search, const float *explore_h,
                                   float psi_prev_rad, sy_perception_work_t *work,
                                   sy_yaw_result_t *result)
{
    return desired_yaw(pois, sensor, search, explore_h, psi_prev_rad, work, result);
}

/* alpha_k and beta_k of eqs. Peak and Dissipation from h_k and tau_k, r_k and theta_k
 * copied: the points of the search. A negative status, or the worse of the two clamps.
 * Its own frame, off the search's deepest chain. */
static SY_NOINLINE sy_status_t perception_points(const sy_perception_params_t *params,
                                                 const sy_perception_input_t *input,
                                                 sy_pois_t *pois)
{
    const int n = input->count;
    pois->count = n;
    for (int k = 0; k < n; k++) {
        pois->r_m[k] = input->r_m[k];
        pois->theta_rad[k] = input->theta_rad[k];
    }
    const sy_status_t peaks =
        sy_risk_peak(input->h, n, params->alpha_obs, params->gamma, pois->alpha);
    if (peaks < 0) {
        return peaks;
    }
    const sy_status_t confidences =
        sy_confidence(input->tau_s, n, params->beta_obs, params->lambda_per_s, pois->beta_per_m2);
    if (confidences < 0) {
        return confidences;
    }
    return (peaks != SY_OK) ? peaks : confidences;
}

sy_status_t sy_perception_step(const sy_perception_params_t *params,
                               const sy_perception_input_t *input, float psi_prev_rad,
                               sy_perception_work_t *work, sy_yaw_result_t *result)
{
    if (!params || !input || !work || !result) {
        return SY_ERR_NULL;
    }
    if (input->count < 0 || input->count > SY_MAX_POIS) {
        return SY_ERR_COUNT;
    }
    if (input->explore != 0 && input->explore != 1) {
        return SY_ERR_RANGE;
    }
    const sy_status_t clamps = perception_points(params, input, &work->pois);
    if (clamps < 0) {
        return clamps;
    }
    const sy_status_t search =
        desired_yaw(&work->pois, &params->sensor, &params->search,
                    input->explore ? input->explore_h : NULL, psi_prev_rad, work, result);
    return (search != SY_OK) ? search : clamps;
}
