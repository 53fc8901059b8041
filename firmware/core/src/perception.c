/* Safety-aware perception: Section III of Bena, Zhao, Nguyen (see perception.h). */
#include "safeyaw/perception.h"

#include <math.h>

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

static sy_status_t check_scalar(float x, float lo, float hi)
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

static sy_status_t check_search(const sy_search_t *search)
{
    if (!search) {
        return SY_ERR_NULL;
    }
    if (!isfinite(search->increment_rad) || !isfinite(search->h_step_rad) ||
        !isfinite(search->penalty)) {
        return SY_ERR_NONFINITE;
    }
    if (!table_stride(search->increment_rad, SY_MIN_SEARCH, SY_MAX_SEARCH) ||
        !table_stride(search->h_step_rad, SY_MIN_GRID, SY_MAX_GRID) ||
        !finite_in(search->penalty, 0.0f, SY_RATE_MAX) || search->max_candidates < 1 ||
        search->max_candidates > SY_MAX_CANDIDATES) {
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
        .h_step_rad = 9.0f * (SY_PI / 180.0f), /* Hermite: psi_d within 0.5 deg (README) */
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

/* 1 / (1 - cos kappa) as 1 / (2 sin^2(kappa / 2)): no cancellation for small kappa. */
static float quality_scale(float kappa_rad)
{
    float c, s;
    sy_sincos(0.5f * kappa_rad, &c, &s);
    return 0.5f / (s * s);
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
    float g, y0, y1, e, x0, x1, a0, a1, a2, a3;
} h_terms_t;

static void h_terms(const sy_pois_t *pois, int k, float rho, h_terms_t *t)
{
    const float beta = pois->beta_per_m2[k], r = pois->r_m[k], alpha = pois->alpha[k];
    const float ck = beta * r * r + 1.0f;
    const float root = sqrtf(beta);
    sy_sincos(pois->theta_rad[k], &t->cos_theta, &t->sin_theta);
    t->g = beta * r * r;
    t->y0 = ck;
    t->y1 = beta * r * rho;
    t->e = rho * root;
    t->x0 = beta * rho * rho / ck;
    t->x1 = 2.0f * beta * r * rho / ck;
    t->a0 = alpha / (2.0f * beta);
    t->a1 = alpha * r / root;
    t->a2 = alpha * r * rho / ck;
    t->a3 = t->a1 * ck;
}

/* H_k and dH_k/dtheta at one node, in *h and *dh. One VSQRT and one VDIV per term: the atan2
 * quotient, 1/Q, 1/u and the log's reduced argument share one reciprocal. Its factors
 * are bounded: Q >= 1, |x| > e Q where x is a factor, the log's den in [1.7, 2.42],
 * its mantissa in (0.7, 1.42]. */
SY_INLINE void h_term(const h_terms_t *t, float c, float s, float *h, float *dh)
{
    const float q2 = 1.0f + t->g * (s * s); /* from sin: >= 1, no cancellation near c = 1 */
    const float q = sqrtf(q2);
    const float x = t->y0 - t->y1 * c;
    const float y = t->e * q;
    /* atan2(y, x) = base + atan(n / d), |n / d| <= 1: steep (|x| <= y) as pi/2 - atan(x / y) */
    const int steep = fabsf(x) <= y;
    const float n = steep ? -x : y;
    const float d = steep ? y : x;
    const float base = steep ? SY_HALF_PI : ((x > 0.0f) ? 0.0f : SY_PI);
    const sy_log1p_reduced_t log = sy_log1p_reduce(t->x0 - t->x1 * c);
    const float log_den = log.den * log.mant;
    const float qd = q * d;
    const float inv = 1.0f / (qd * log_den);
    const float inv_qd = log_den * inv;
    const float angle_q = (base + sy_atan_unit(n * q * inv_qd)) * (d * inv_qd);
    const float den_inv = qd * inv; /* 1 / (log.den mant) */
    const float log_u = log.offset + sy_two_atanh_small(log.num * (log.mant * den_inv));
    const float inv_u = log.den * den_inv * log.inv_pow2;
    const float inv_q = d * inv_qd;
    *h = t->a0 * log_u + t->a1 * c * angle_q;
    *dh = s * (inv_q * inv_q) * (t->a2 * x * inv_u - t->a3 * angle_q);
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
    p.u = ((float)(shifted - node * stride) + fraction) / (float)stride;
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

/* Cubic Hermite interpolation of a channel on cell [j, j + 1] from (f_j, d_j, f_j+1,
 * d_j+1), where d is the derivative times the H step. w[0..3](u) integrate the cubic
 * over [j, j + u] (in steps); at u = 1 they are (1/2, 1/12, 1/2, -1/12). l[0..3](u)
 * interpolate it at j + u (the slope of the integral). Hermite, unlike a cubic
 * through four values, matches H's analytic slope: about 10x smaller error at the same
 * step, so H needs half the samples. */
SY_INLINE void hermite_weights(float u, float w[4], float *l)
{
    const float u2 = u * u, u3 = u2 * u;
    w[0] = u - u3 + 0.5f * u3 * u;
    w[1] = u2 * (0.5f - (2.0f / 3.0f) * u + 0.25f * u2);
    w[2] = u3 * (1.0f - 0.5f * u);
    w[3] = u3 * (0.25f * u - (1.0f / 3.0f));
    if (l) {
        l[0] = 1.0f + u2 * (2.0f * u - 3.0f);
        l[1] = u * (1.0f - u) * (1.0f - u);
        l[2] = u2 * (3.0f - 2.0f * u);
        l[3] = u2 * (u - 1.0f);
    }
}

/* Gamma combines the channel integrals as scale (cos psi Wc + sin psi Ws - cos kappa W0)
 * (binary: W0), from Q(psi - theta) = scale (cos(psi - theta) - cos kappa). On a partial
 * cell, that combination of the channel interpolants depends on H and d alone: at node
 * n it has value a_n H_n and scaled slope b_n H_n + a_n d_n, with
 * a_n = cos(theta_n - psi) - cos kappa and b_n = -sin(theta_n - psi) times the step
 * (binary: 1 and 0). An edge so needs 4 weights k on (H_j, d_j, H_j+1, d_j+1), not 4 per
 * channel, and they depend on theta_j - psi only: the grid search computes them once
 * per repeat. */
typedef struct {
    int cell;   /* [0, M) */
    int turns;  /* whole turns below -pi */
    float k[4]; /* weights of the partial-cell integral on (H_j, d_j, H_j+1, d_j+1) */
} edge_t;

/* a_n and b_n / step (= sin(psi - theta_n); binary: 1 and 0) at nodes cell, cell + 1. */
SY_INLINE void node_coefficients(const sy_perception_work_t *work, int cell, float cos_psi,
                                 float sin_psi, float a[2], float b[2])
{
    int index = SY_TRIG_TABLE_SIZE / 2 + cell * work->table_stride; /* node angle */
    for (int n = 0; n < 2; n++) {
        if (index >= SY_TRIG_TABLE_SIZE) {
            index -= SY_TRIG_TABLE_SIZE;
        }
        a[n] = 1.0f;
        b[n] = 0.0f;
        if (work->quality != SY_QUALITY_BINARY) {
            const float c = sy_cos_table[index], s = sy_sin_table[index];
            a[n] = (cos_psi * c + sin_psi * s) - work->cos_kappa;
            b[n] = sin_psi * c - cos_psi * s;
        }
        index += work->table_stride;
    }
}

/* The edge at grid point p of the window around psi (cos_psi, sin_psi). */
SY_INLINE edge_t edge_at(const sy_perception_work_t *work, grid_point_t p, float cos_psi,
                         float sin_psi)
{
    const float step = work->step_rad;
    float w[4], a[2], b[2];
    hermite_weights(p.u, w, 0);
    node_coefficients(work, p.cell, cos_psi, sin_psi, a, b);
    edge_t e;
    e.cell = p.cell;
    e.turns = p.turns;
    for (int n = 0; n < 2; n++) {
        e.k[2 * n] = (w[2 * n] * a[n] + w[2 * n + 1] * (b[n] * step)) * step;
        e.k[2 * n + 1] = w[2 * n + 1] * a[n] * step;
    }
    return e;
}

/* The window integral of channel i (H, H cos, H sin) between the edge rows a and b.
 * Row j holds the integral from -pi to node j (columns 6-8, compensation in 9-11) and
 * row M the integral over a turn; offset[i], offset[3 + i] are the whole turns between
 * the edges times row M's. The large terms are combined first and the compensations
 * after, so the rounding error scales with the window, not with the whole turn: a
 * narrow camera needs that. */
SY_INLINE float rows_integral(const float *a, const float *b, const float offset[6], int i)
{
    const float big = (offset[i] - a[6 + i]) + b[6 + i];
    const float small = (offset[3 + i] - a[9 + i]) + b[9 + i];
    return big + small;
}

/* Partial-cell integral of Gamma's combination at an edge in row `row` (weights k). */
SY_INLINE float rows_part(const float *row, const float k[4])
{
    return k[0] * row[0] + k[1] * row[3] + k[2] * row[SY_NODE_COLUMNS] +
           k[3] * row[SY_NODE_COLUMNS + 3];
}

/* Gamma before the quality scale between edge rows a and b. */
SY_INLINE float rows_gamma(const sy_perception_work_t *work, const float *a, const float *b,
                           const float offset[6], const float k_lo[4], const float k_hi[4],
                           float cos_psi, float sin_psi, int binary)
{
    const float w0 = rows_integral(a, b, offset, 0);
    const float partial = rows_part(b, k_hi) - rows_part(a, k_lo);
    if (binary) {
        return w0 + partial;
    }
    const float wc = rows_integral(a, b, offset, 1);
    const float ws = rows_integral(a, b, offset, 2);
    return ((cos_psi * wc + sin_psi * ws) - work->cos_kappa * w0) + partial;
}

/* offset[6] for `turns` whole turns between the edges. */
SY_INLINE void turn_offsets(const sy_perception_work_t *work, int turns, float offset[6])
{
    const float *total = work->node[work->grid_nodes];
    for (int i = 0; i < 6; i++) {
        offset[i] = (float)turns * total[6 + i];
    }
}

/* d/dpsi of the partial-cell terms at the edge at p: the combination's value there
 * (interpolation weights l) plus the integral (weights w) of its d/dpsi, whose a_n, b_n
 * are -b_n / step and (a_n + cos kappa) step. */
static float edge_slope(const sy_perception_work_t *work, grid_point_t p, float cos_psi,
                        float sin_psi)
{
    const float (*f)[SY_NODE_COLUMNS] = work->node + p.cell;
    const float step = work->step_rad;
    const int binary = work->quality == SY_QUALITY_BINARY;
    float w[4], l[4], a[2], b[2];
    hermite_weights(p.u, w, l);
    node_coefficients(work, p.cell, cos_psi, sin_psi, a, b);
    float value = 0.0f, turning = 0.0f;
    for (int n = 0; n < 2; n++) {
        const float h = f[n][0], d = f[n][3];
        value += l[2 * n] * (a[n] * h) + l[2 * n + 1] * (b[n] * step * h + a[n] * d);
        if (!binary) { /* d/dpsi: a_n -> -b_n / step, b_n -> (a_n + cos kappa) step */
            turning += w[2 * n] * (-b[n] * h) +
                       w[2 * n + 1] * ((a[n] + work->cos_kappa) * step * h - b[n] * d);
        }
    }
    return value + turning * step;
}

/* The window edges around psi as grid points, with cos and sin of psi. */
typedef struct {
    grid_point_t lo, hi;
    float cos_psi, sin_psi;
} window_t;

SY_INLINE window_t window_around(const sy_perception_work_t *work, float psi_rad)
{
    const float psi = sy_wrap_pi(psi_rad); /* Gamma is 2 pi periodic; keeps locate() in range */
    window_t w;
    sy_sincos(psi, &w.cos_psi, &w.sin_psi);
    w.lo = locate_angle(work, psi - work->half_fov_rad);
    w.hi = locate_angle(work, psi + work->half_fov_rad);
    return w;
}

SY_INLINE float quality_scale_of(const sy_perception_work_t *work)
{
    return (work->quality == SY_QUALITY_BINARY) ? 1.0f : work->quality_scale;
}

/* Gamma (eq. ObjectiveFunction4) at any psi. */
static float objective_at(const sy_perception_work_t *work, float psi_rad)
{
    const window_t w = window_around(work, psi_rad);
    const edge_t lo = edge_at(work, w.lo, w.cos_psi, w.sin_psi);
    const edge_t hi = edge_at(work, w.hi, w.cos_psi, w.sin_psi);
    float offset[6];
    turn_offsets(work, hi.turns - lo.turns, offset);
    return quality_scale_of(work) * rows_gamma(work, work->node[lo.cell], work->node[hi.cell],
                                               offset, lo.k, hi.k, w.cos_psi, w.sin_psi,
                                               work->quality == SY_QUALITY_BINARY);
}

/* dGamma/dpsi at any psi: -sin psi Wc + cos psi Ws (binary: 0) plus the edge terms. */
static float objective_slope(const sy_perception_work_t *work, float psi_rad)
{
    const window_t w = window_around(work, psi_rad);
    float turning = 0.0f;
    if (work->quality != SY_QUALITY_BINARY) {
        float offset[6];
        turn_offsets(work, w.hi.turns - w.lo.turns, offset);
        const float *a = work->node[w.lo.cell], *b = work->node[w.hi.cell];
        turning =
            w.cos_psi * rows_integral(a, b, offset, 2) - w.sin_psi * rows_integral(a, b, offset, 1);
    }
    return quality_scale_of(work) * (turning + (edge_slope(work, w.hi, w.cos_psi, w.sin_psi) -
                                                edge_slope(work, w.lo, w.cos_psi, w.sin_psi)));
}

/* Far from a point's bearing, a node takes H_k and its slope from the Hermite cubic
 * through two nodes L steps apart (its midpoint), in blocks of 4 nodes: exact at the
 * block ends, then the middle node (L = 4) and the quarter nodes (L = 2), each exact
 * where it is near the bearing. H_k is analytic with its complex singularities near the
 * bearing only (where the radial quadratic's roots enter [0, rho]), so the cubic's error
 * is about (L / angle)^4 / 16 of the local H: 0.4 % for L = 2 beyond 4 steps and 0.08 %
 * for L = 4 beyond 12 steps, the thresholds used. psi_d accuracy is unchanged at the
 * 0.5 deg target, Gamma stays within 3e-5 on the 1 deg test grid (README, Accuracy). */
#define SY_FAR_STEPS_2 4  /* steps from the bearing beyond which L = 2 midpoints are used */
#define SY_FAR_STEPS_4 12 /* the same for L = 4 */

typedef struct {
    float h, dh; /* H_k and dH_k/dtheta at a node */
} h_sample_t;

/* Out of line: one copy of the kernel (528 B on the M4) keeps the sampling loop inside
 * the flash accelerator's 1 KB cache, at about 15 cycles per call. */
static SY_NOINLINE h_sample_t h_node(const h_terms_t *t, const float *row)
{
    const float c = row[1], s = row[2]; /* cos, sin of the node angle */
    h_sample_t v;
    h_term(t, c * t->cos_theta + s * t->sin_theta, s * t->cos_theta - c * t->sin_theta, &v.h,
           &v.dh);
    return v;
}

/* The node in row `row`, midway between samples a and b `span` rad apart: their Hermite
 * cubic's midpoint where the node is farther than far_cos from the bearing, else exact.
 * slope_scale is 1.5 / span. */
SY_INLINE h_sample_t h_mid(const h_terms_t *t, const float *row, h_sample_t a, h_sample_t b,
                           float span, float slope_scale, float far_cos)
{
    if (row[1] * t->cos_theta + row[2] * t->sin_theta >= far_cos) {
        return h_node(t, row);
    }
    h_sample_t v;
    v.h = 0.5f * (a.h + b.h) + 0.125f * span * (a.dh - b.dh);
    v.dh = slope_scale * (b.h - a.h) - 0.25f * (a.dh + b.dh);
    return v;
}

SY_INLINE void h_add(float *row, h_sample_t v)
{
    row[0] += v.h;
    row[3] += v.dh;
}

/* cos of the angle `steps` H steps from the bearing (-2: no node is that far). */
SY_INLINE float far_cos_of(int steps, int stride)
{
    const int index = steps * stride; /* the table is at 0.5 deg from 0 */
    return (index < SY_TRIG_TABLE_SIZE / 2) ? sy_cos_table[index] : -2.0f;
}

/* Add point t's H and dH/dtheta to the M node rows (columns 0 and 3): blocks of 4 nodes
 * (2 if M is not a multiple of 4, 1 if M is odd) with exact ends. */
static void sample_point(const h_terms_t *t, float (*f)[SY_NODE_COLUMNS], int m, int stride,
                         float step)
{
    const int block = (m % 4 == 0) ? 4 : (m % 2 == 0) ? 2 : 1;
    const float far2 = far_cos_of(SY_FAR_STEPS_2, stride);
    const float far4 = far_cos_of(SY_FAR_STEPS_4, stride);
    const float scale2 = 1.5f / (2.0f * step), scale4 = 1.5f / (4.0f * step);
    const h_sample_t first = h_node(t, f[0]);
    h_add(f[0], first);
    h_sample_t start = first;
    for (int b = 0; b < m; b += block) {
        const int wraps = b + block == m; /* the block ends on node 0 again */
        const h_sample_t end = wraps ? first : h_node(t, f[b + block]);
        if (!wraps) {
            h_add(f[b + block], end);
        }
        if (block == 4) {
            const h_sample_t centre = h_mid(t, f[b + 2], start, end, 4.0f * step, scale4, far4);
            h_add(f[b + 2], centre);
            h_add(f[b + 1], h_mid(t, f[b + 1], start, centre, 2.0f * step, scale2, far2));
            h_add(f[b + 3], h_mid(t, f[b + 3], centre, end, 2.0f * step, scale2, far2));
        } else if (block == 2) {
            h_add(f[b + 1], h_mid(t, f[b + 1], start, end, 2.0f * step, scale2, far2));
        }
        start = end;
    }
}

/* A node's row from (H, cos theta, sin theta, dH/dtheta) to the channels H, H cos,
 * H sin and their slopes times the step. */
SY_INLINE void node_channels(float *row, float step)
{
    const float h = row[0], c = row[1], s = row[2];
    const float dh = row[3] * step, h_step = h * step;
    row[1] = h * c;
    row[2] = h * s;
    row[3] = dh;
    row[4] = dh * c - h_step * s;
    row[5] = dh * s + h_step * c;
}

sy_status_t sy_objective_prepare(const sy_pois_t *pois, const sy_sensor_t *sensor,
                                 const sy_search_t *search, sy_perception_work_t *work)
{
    sy_status_t status = check_pois(pois);
    if (status == SY_OK) {
        status = check_sensor(sensor);
    }
    if (status == SY_OK) {
        status = check_search(search);
    }
    if (status != SY_OK) {
        return status;
    }
    if (!work) {
        return SY_ERR_NULL;
    }
    const int stride = table_stride(search->h_step_rad, SY_MIN_GRID, SY_MAX_GRID);
    const int m = SY_TRIG_TABLE_SIZE / stride;
    float sin_kappa;
    work->grid_nodes = m;
    work->table_stride = stride;
    work->step_rad = SY_TWO_PI / (float)m;
    work->half_fov_rad = sensor->half_fov_rad;
    sy_sincos(sensor->kappa_rad, &work->cos_kappa, &sin_kappa);
    work->quality_scale = quality_scale(sensor->kappa_rad);
    work->quality = sensor->quality;

    /* Columns 1 and 2 hold the node cosines and sines first, and are scaled by H last. */
    float (*f)[SY_NODE_COLUMNS] = work->node; /* f[j]: node j */
    int index = SY_TRIG_TABLE_SIZE / 2;       /* node 0 is theta = -pi */
    for (int j = 0; j < m; j++) {
        f[j][0] = 0.0f;
        f[j][1] = sy_cos_table[index];
        f[j][2] = sy_sin_table[index];
        f[j][3] = 0.0f;
        index += stride;
        if (index >= SY_TRIG_TABLE_SIZE) {
            index -= SY_TRIG_TABLE_SIZE;
        }
    }
    for (int k = 0; k < pois->count; k++) {
        if (pois->alpha[k] == 0.0f) {
            continue;
        }
        h_terms_t t;
        h_terms(pois, k, sensor->range_m, &t);
        sample_point(&t, f, m, stride, work->step_rad);
    }
    const float step = work->step_rad;
    for (int j = 0; j < m; j++) {
        node_channels(f[j], step);
    }
    for (int i = 0; i < 6; i++) {
        f[m][i] = f[0][i]; /* periodic copy of node 0 */
    }
    const float half = 0.5f * step, twelfth = step * (1.0f / 12.0f);
    for (int i = 0; i < 3; i++) {
        float sum = 0.0f, lost = 0.0f; /* Kahan summation: the integral is sum - lost */
        float value = f[0][i], slope = f[0][3 + i];
        f[0][6 + i] = 0.0f;
        f[0][9 + i] = 0.0f;
        float *row = f[1];
        const float *end = f[m + 1];
        do { /* each cell's Hermite integral, from w at u = 1 */
            const float next_value = row[i], next_slope = row[3 + i];
            const float term =
                (half * (value + next_value) + twelfth * (slope - next_slope)) - lost;
            const float next = sum + term;
            lost = (next - sum) - term;
            sum = next;
            row[6 + i] = sum;
            row[9 + i] = -lost;
            value = next_value;
            slope = next_slope;
            row += SY_NODE_COLUMNS;
        } while (row < end);
    }
    return SY_OK;
}

sy_status_t sy_objective_eval(const sy_perception_work_t *work, const float *psi_rad, int n,
                              float *gamma)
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
        gamma[i] = objective_at(work, psi_rad[i]);
    }
    return SY_OK;
}

/* ---- the yaw search ----------------------------------------------------------------- */

typedef struct {
    const sy_perception_work_t *work;
    float penalty;
    float psi_prev;
    int evaluations;
} penalised_t;

/* Eq. ObjectiveFunction5 (wrapped angle difference), and its slope. */
static float gamma_bar(penalised_t *g, float psi)
{
    const float d = sy_wrap_pi(psi - g->psi_prev);
    g->evaluations++;
    return objective_at(g->work, psi) - g->penalty * d * d;
}

static float gamma_bar_slope(penalised_t *g, float psi)
{
    const float d = sy_wrap_pi(psi - g->psi_prev);
    g->evaluations++;
    return objective_slope(g->work, psi) - 2.0f * g->penalty * d;
}

/* Root of the slope of Gamma-bar in [a, b] (slope(a) > 0 > slope(b)) by the Illinois
 * variant of regula falsi, on slopes alone. */
static float refine(penalised_t *g, float a, float slope_a, float b, float slope_b)
{
    const float tolerance = 5e-4f; /* rad: about 0.03 deg, far below the 0.5 deg target */
    float x = a;
    int side = 0;
    for (int iteration = 0; iteration < 10; iteration++) {
        const float next = (slope_a * b - slope_b * a) / (slope_a - slope_b);
        const float slope = gamma_bar_slope(g, next);
        const int converged = fabsf(next - x) < tolerance || slope == 0.0f;
        x = next;
        if (converged) {
            break;
        }
        if (slope > 0.0f) {
            a = x;
            slope_a = slope;
            slope_b *= (side == 1) ? 0.5f : 1.0f; /* Illinois: unstick the far end */
            side = 1;
        } else {
            b = x;
            slope_b = slope;
            slope_a *= (side == -1) ? 0.5f : 1.0f;
            side = -1;
        }
    }
    return x;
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
 * returns how many were kept. */
static SY_NOINLINE int find_candidates(sy_perception_work_t *work, int steps, int capacity)
{
    const float *grid = work->gamma_grid;
    int found = 0;
    int best_index = 0;
    float best = grid[0];
    float left = grid[steps - 1], centre = grid[0]; /* carried along: one load per point */
    for (int i = 0; i < steps; i++) {
        const float right = grid[(i + 1 == steps) ? 0 : i + 1];
        if (centre > best) {
            best = centre;
            best_index = i;
        }
        if (centre >= left && centre > right) {
            const float den = left - 2.0f * centre + right;
            const float shift = (den < 0.0f) ? 0.5f * (left - right) / den : 0.0f;
            found =
                insert_candidate(work, found, capacity, i, centre - 0.25f * (left - right) * shift);
        }
        left = centre;
        centre = right;
    }
    if (found == 0) { /* flat everywhere: take the grid argmax */
        work->candidate_index[0] = best_index;
        work->candidate_value[0] = grid[best_index];
        found = 1;
    }
    return found;
}

/* The grid points of one repeat: i = first, first + period, ... < steps, whose psi is
 * table entry `index` for the first and advances by index_step entries (the edges by
 * `cells`). `binary` is a constant at each call, so the loop is specialised per quality.
 * Writes Gamma to grid[i]; returns the largest. */
SY_INLINE float search_residue(const sy_perception_work_t *work, edge_t lo, edge_t hi, int first,
                               int period, int steps, int index, int index_step, int cells,
                               float *grid, int binary)
{
    const float scale = quality_scale_of(work);
    const float *begin = work->node[0], *end = work->node[work->grid_nodes];
    const int row_step = cells * SY_NODE_COLUMNS;
    const float *a = work->node[lo.cell], *b = work->node[hi.cell];
    int turns = hi.turns - lo.turns;
    float offset[6];
    turn_offsets(work, turns, offset);
    float gamma_max = -INFINITY;
    for (int i = first; i < steps; i += period) {
        const float gamma = scale * rows_gamma(work, a, b, offset, lo.k, hi.k, sy_cos_table[index],
                                               sy_sin_table[index], binary);
        grid[i] = gamma;
        gamma_max = (gamma > gamma_max) ? gamma : gamma_max;
        a += row_step;
        b += row_step;
        if (a >= end || b >= end) { /* an edge passes -pi: rare, so recompute the offsets */
            if (a >= end) {
                a -= end - begin;
                turns--;
            }
            if (b >= end) {
                b -= end - begin;
                turns++;
            }
            turn_offsets(work, turns, offset);
        }
        index += index_step;
        if (index >= SY_TRIG_TABLE_SIZE) {
            index -= SY_TRIG_TABLE_SIZE;
        }
    }
    return gamma_max;
}

/* Gamma-bar on the search grid; returns the largest Gamma (without penalty). Points r,
 * r + period, ... share their edges' fractions and offsets from psi, hence the edge
 * weights; each point then costs the node integrals and two 4-term edge parts. */
static SY_NOINLINE float search_grid(penalised_t *g, int search_stride, int steps, float *grid)
{
    const sy_perception_work_t *work = g->work;
    int divisor = search_stride, rest = work->table_stride; /* gcd of the two strides */
    while (rest != 0) {
        const int next = divisor % rest;
        divisor = rest;
        rest = next;
    }
    const int period = work->table_stride / divisor;                 /* points per repeat */
    const int advance = period * search_stride / work->table_stride; /* cells per repeat */
    const int index_step = period * search_stride;                   /* table entries */
    const float sigma_quanta = work->half_fov_rad * (1.0f / TABLE_STEP_RAD);
    const float sigma_whole = sy_floor(sigma_quanta);
    const int sigma_int = (int)sigma_whole;
    const float sigma_frac = sigma_quanta - sigma_whole;
    const float step = SY_TWO_PI / (float)steps;
    float gamma_max = -INFINITY;
    for (int r = 0; r < period && r < steps; r++) {
        const int quanta = r * search_stride; /* psi_r = -pi + quanta * 0.5 deg */
        int index = (quanta + SY_TRIG_TABLE_SIZE / 2) % SY_TRIG_TABLE_SIZE;
        const grid_point_t lo_point = (sigma_frac > 0.0f)
                                          ? locate(work, quanta - sigma_int - 1, 1.0f - sigma_frac)
                                          : locate(work, quanta - sigma_int, 0.0f);
        const edge_t lo = edge_at(work, lo_point, sy_cos_table[index], sy_sin_table[index]);
        const edge_t hi = edge_at(work, locate(work, quanta + sigma_int, sigma_frac),
                                  sy_cos_table[index], sy_sin_table[index]);
        const float top = (work->quality == SY_QUALITY_BINARY)
                              ? search_residue(work, lo, hi, r, period, steps, index, index_step,
                                               advance, grid, 1)
                              : search_residue(work, lo, hi, r, period, steps, index, index_step,
                                               advance, grid, 0);
        gamma_max = (top > gamma_max) ? top : gamma_max;
    }
    if (g->penalty > 0.0f) { /* eq. ObjectiveFunction5, in its own pass */
        for (int i = 0; i < steps; i++) {
            const float d = sy_wrap_pi(-SY_PI + (float)i * step - g->psi_prev);
            grid[i] -= g->penalty * d * d;
        }
    }
    g->evaluations += steps;
    return gamma_max;
}

sy_status_t sy_desired_yaw(const sy_pois_t *pois, const sy_sensor_t *sensor,
                           const sy_search_t *search, float psi_prev_rad,
                           sy_perception_work_t *work, sy_yaw_result_t *result)
{
    if (!result) {
        return SY_ERR_NULL;
    }
    sy_status_t status = check_scalar(psi_prev_rad, -SY_MAX_ABS_ANGLE_RAD, SY_MAX_ABS_ANGLE_RAD);
    if (status == SY_OK && pois && pois->count == 0) { /* Gamma is 0: stay */
        status = check_sensor(sensor);
        if (status == SY_OK) {
            status = check_search(search);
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
    if (status == SY_OK) {
        status = sy_objective_prepare(pois, sensor, search, work);
    }
    if (status != SY_OK) {
        return status;
    }
    penalised_t g = {work, search->penalty, sy_wrap_pi(psi_prev_rad), 0};
    const int search_stride = table_stride(search->increment_rad, SY_MIN_SEARCH, SY_MAX_SEARCH);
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
        float x = psi;
        float value = work->gamma_grid[index]; /* Gamma-bar there, from the grid */
        const float slope = gamma_bar_slope(&g, psi);
        if (slope > 0.0f) {
            const float slope_end = gamma_bar_slope(&g, psi + step);
            if (slope_end < 0.0f) {
                x = refine(&g, psi, slope, psi + step, slope_end);
            }
        } else if (slope < 0.0f) {
            const float slope_end = gamma_bar_slope(&g, psi - step);
            if (slope_end > 0.0f) {
                x = refine(&g, psi - step, slope_end, psi, slope);
            }
        }
        if (x != psi) {
            value = gamma_bar(&g, x);
        }
        if (value > value_best) {
            value_best = value;
            psi_best = x;
        }
    }
    psi_best = sy_wrap_pi(psi_best);
    result->psi_d_rad = (psi_best <= -SY_PI) ? SY_PI : psi_best;
    result->gamma_bar = value_best;
    result->gamma_max = gamma_max;
    result->evaluations = g.evaluations;
    return SY_OK;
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
    const int n = input->count;
    sy_pois_t *pois = &work->pois;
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
    const sy_status_t search =
        sy_desired_yaw(pois, &params->sensor, &params->search, psi_prev_rad, work, result);
    if (search != SY_OK) {
        return search;
    }
    return (peaks != SY_OK) ? peaks : confidences;
}
