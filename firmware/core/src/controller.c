/* One full controller step: CBF rows, yaw reference, LQR, CLF-CBF-QP,
 * attitude and mixer (eqs. CBF, Peak ... DesiredYaw, LQR, QPFilter,
 * QuaternionError ... AttitudeIO). The order and the rules are written out in
 * controller.h.
 *
 * Stack: the step is split into stages that run one after the other, each a
 * separate (never inlined) function, so the deepest chain is the dispatcher
 * plus one stage plus that stage's callees (the perception search is the
 * deepest). All arrays live in sy_controller_work_t. */
#include "safeyaw/controller.h"

#include <math.h>
#include <stddef.h>

#include "control_internal.h"
#include "fastmath.h"
#include "safety_internal.h"
#include "safeyaw/vec3.h"
#include "trig_table.h"

_Static_assert(sizeof(sy_controller_work_t) <= SY_CONTROLLER_WORK_BUDGET_BYTES,
               "sy_controller_work_t outgrew its budget (controller.h)");
_Static_assert(SY_TRIG_TABLE_SIZE % SY_EXPLORE_BEARINGS == 0,
               "exploration bearings must fall on the trig table");

#define SY_CTRL_STEPS_MAX (1 << 30)

/* ------------------------------------------------------------------ helpers */

/* (x - x) summed over a 3-vector: 0 if every entry is finite, else NaN. Sums
 * of these replace a test and a branch per value in the input checks. */
SY_INLINE float sy_step_nan3(const float *x)
{
    return (x[0] - x[0]) + (x[1] - x[1]) + (x[2] - x[2]);
}

/* Severity order of the degraded statuses: the more severe one wins. */
SY_INLINE int sy_step_rank(sy_status_t s)
{
    switch (s) {
    case SY_OK: return 0;
    case SY_QP_INFEASIBLE: return 3;
    case SY_QP_ITERATION_LIMIT: return 2;
    default: return 1;
    }
}

SY_INLINE sy_status_t sy_step_worse(sy_status_t a, sy_status_t b)
{
    return sy_step_rank(b) > sy_step_rank(a) ? b : a;
}

/* Wrap an angle with |angle| <= SY_MAX_ABS_ANGLE_RAD into (-pi, pi]. */
static float sy_step_wrap(float angle)
{
    float w = sy_wrap_pi(angle);
    if (w <= -SY_PI) {
        w = SY_PI;
    }
    if (w > SY_PI) {
        w = SY_PI;
    }
    return w;
}

/* ----------------------------------------------------------------- defaults */

sy_controller_params_t sy_controller_params_default(void)
{
    sy_controller_params_t p;
    const sy_cbf_params_t cbf = sy_cbf_params_default();
    int i;

    p.position = sy_ctl_position_params_default(); /* [1/s^2 | 1/s] control.h */
    p.clf = sy_clf_params_default();               /* [P units, 1/s] safety.h */
    p.cbf_zeta = cbf.zeta;                         /* [-] safety.h: critically damped */
    p.cbf_omega_n_rad_s = cbf.omega_n_rad_s;       /* [rad/s] safety.h, chosen there */
    p.safety_factor = 1.5f;                        /* [-] paper Sec. IV */
    p.uav_radius_m = 0.0685f;  /* [m] arm 0.046 + 45 mm prop / 2, as sim/crazyflie.py */
    p.cbf_sigma_k = 0.0f;      /* [-] off: the paper's CBF */
    p.cbf_reversal = 1;        /* ours: on (controller.h; docs/tracks.md) */
    p.cbf_margin_max_m = 0.3f; /* [m] about R of the study's obstacles (1.5 (0.1 + 0.0685)) */
    p.cbf_floor = 1;           /* ours: on (controller.h; docs/controller.md) */
    p.cbf_floor_m = 0.3f;      /* [m] chosen here: above the ground effect (docs/controller.md) */
    for (i = 0; i < 3; i++) {
        p.mu_min_m_s2[i] = -3.0f; /* [m/s^2] chosen here (controller.h) */
        p.mu_max_m_s2[i] = 3.0f;  /* [m/s^2] chosen here */
        p.h_diag[i] = 1.0f;       /* [1/(m/s^2)^2] chosen here: isotropic */
    }
    p.mu_max_m_s2[2] = 2.0f;         /* [m/s^2] chosen here: climb limit (controller.h) */
    p.xi = 0.01f;                    /* [1/(V/s)^2] chosen here (controller.h) */
    p.qp = sy_qp_settings_default(); /* qp.h */
    p.safety_filter = 1;             /* on */
    p.perception = sy_perception_params_default(); /* perception.h */
    p.yaw_method = SY_YAW_SAFETY_AWARE;            /* the paper's method */
    p.fixed_yaw_rad = 0.0f;                        /* [rad] */
    p.look_ahead_min_speed_m_s = 0.05f;            /* [m/s] chosen here */
    p.yaw_shaping = 1;                             /* ours: on (controller.h 4b) */
    p.yaw_rate_max_rad_s = 2.5f;    /* [rad/s] ramp lag 2 k_w W / k_q = 0.25 rad (controller.h) */
    p.yaw_accel_max_rad_s2 = 23.0f; /* [rad/s^2] half the hover yaw torque / J_zz */
    p.explore_speed_m_s = 0.5f;     /* [m/s] walking pace, the study's obstacles (perception.md) */
    p.explore_radius_m = 0.1f;      /* [m] the paper's obstacle radius (Sec. IV) */
    p.thrust = sy_ctl_thrust_params_default();     /* control.h */
    p.attitude = sy_ctl_attitude_params_default(); /* control.h */
    p.mixer = sy_ctl_mixer_params_default();       /* control.h */
    return p;
}

sy_status_t sy_controller_state_init(sy_controller_state_t *state, float psi0_rad)
{
    if (state == NULL) {
        return SY_ERR_NULL;
    }
    if (!isfinite(psi0_rad)) {
        return SY_ERR_NONFINITE;
    }
    if (!(fabsf(psi0_rad) <= SY_MAX_ABS_ANGLE_RAD)) {
        return SY_ERR_RANGE;
    }
    state->mu_prev_m_s2[0] = 0.0f;
    state->mu_prev_m_s2[1] = 0.0f;
    state->mu_prev_m_s2[2] = 0.0f;
    state->psi_prev_rad = sy_step_wrap(psi0_rad);
    state->psi_cmd_rad = state->psi_prev_rad;
    state->yaw_rate_rad_s = 0.0f;
    for (int j = 0; j < SY_EXPLORE_BEARINGS; j++) {
        state->explore_clear[j] = 0.0f; /* nothing seen yet */
    }
    state->t_prev_s = -1.0f;
    state->steps = 0;
    return SY_OK;
}

/* --------------------------------------------------------------- validation */

/* The parameter checks of every stage, once per step, so that the stages run
 * their unchecked cores (safety_internal.h, control_internal.h). The first
 * error in stage order wins. */
static sy_status_t sy_step_check_stage_params(const sy_controller_params_t *p)
{
    sy_cbf_params_t cbf;
    sy_status_t s;

    cbf.radius_m = 0.0f; /* R_k >= 0 and finite by the bounds of its factors */
    cbf.zeta = p->cbf_zeta;
    cbf.omega_n_rad_s = p->cbf_omega_n_rad_s;
    cbf.reversal = p->cbf_reversal; /* 0 or 1, checked with the barrier's params */
    s = sy_cbf_params_check(&cbf);
    if (s == SY_OK) {
        s = sy_ctl_position_params_check(&p->position);
    }
    if (s == SY_OK) {
        s = sy_clf_params_check(&p->clf);
    }
    if (s == SY_OK) {
        s = sy_ctl_thrust_params_check(&p->thrust);
    }
    if (s == SY_OK) {
        s = sy_ctl_attitude_params_check(&p->attitude);
    }
    if (s == SY_OK) {
        s = sy_ctl_mixer_params_check(&p->mixer);
    }
    return s;
}

static SY_NOINLINE sy_status_t sy_step_check_params(const sy_controller_params_t *p)
{
    int i;

    if (!(sy_nan_unless_finite(p->safety_factor) + sy_nan_unless_finite(p->uav_radius_m) +
              sy_nan_unless_finite(p->cbf_sigma_k) + sy_nan_unless_finite(p->cbf_margin_max_m) +
              sy_nan_unless_finite(p->cbf_floor_m) + sy_nan_unless_finite(p->fixed_yaw_rad) +
              sy_nan_unless_finite(p->look_ahead_min_speed_m_s) +
              sy_nan_unless_finite(p->yaw_rate_max_rad_s) +
              sy_nan_unless_finite(p->yaw_accel_max_rad_s2) +
              sy_nan_unless_finite(p->explore_speed_m_s) +
              sy_nan_unless_finite(p->explore_radius_m) + sy_step_nan3(p->mu_min_m_s2) +
              sy_step_nan3(p->mu_max_m_s2) ==
          0.0f)) {
        return SY_ERR_NONFINITE;
    }
    if (p->yaw_method < SY_YAW_SAFETY_AWARE || p->yaw_method > SY_YAW_SAFETY_EXPLORE ||
        (p->safety_filter != 0 && p->safety_filter != 1) ||
        (p->yaw_shaping != 0 && p->yaw_shaping != 1) || (p->cbf_floor != 0 && p->cbf_floor != 1)) {
        return SY_ERR_RANGE;
    }
    if (!(p->safety_factor >= 1.0f && p->safety_factor <= 100.0f) ||
        !(p->uav_radius_m >= 0.0f && p->uav_radius_m <= 10.0f) ||
        !(p->cbf_sigma_k >= 0.0f && p->cbf_sigma_k <= 10.0f) ||
        !(p->cbf_margin_max_m >= 0.0f && p->cbf_margin_max_m <= 10.0f) ||
        !(fabsf(p->cbf_floor_m) <= SY_DISTANCE_MAX_M) ||
        !(fabsf(p->fixed_yaw_rad) <= SY_MAX_ABS_ANGLE_RAD) ||
        !(p->look_ahead_min_speed_m_s > 0.0f && p->look_ahead_min_speed_m_s <= 1.0e3f) ||
        !(p->yaw_rate_max_rad_s > 0.0f && p->yaw_rate_max_rad_s <= 100.0f) ||
        !(p->yaw_accel_max_rad_s2 > 0.0f && p->yaw_accel_max_rad_s2 <= 1.0e4f) ||
        !(p->explore_speed_m_s >= 0.0f && p->explore_speed_m_s <= 100.0f) ||
        !(p->explore_radius_m >= 0.0f && p->explore_radius_m <= 10.0f)) {
        return SY_ERR_RANGE;
    }
    /* The box is checked here too: the filter-off path does not call the QP.
     * -M <= mu_min <= mu_max <= M is |mu_min|, |mu_max| <= M with min <= max. */
    SY_UNROLL(3)
    for (i = 0; i < 3; i++) {
        if (!(p->mu_min_m_s2[i] <= p->mu_max_m_s2[i]) || !(p->mu_min_m_s2[i] >= -SY_QP_MAX_ABS) ||
            !(p->mu_max_m_s2[i] <= SY_QP_MAX_ABS)) {
            return SY_ERR_RANGE;
        }
    }
    return sy_step_check_stage_params(p);
}

static SY_NOINLINE sy_status_t sy_step_check_inputs(const sy_controller_state_t *state,
                                                    const sy_controller_input_t *in)
{
    const sy_obstacle_set_t *set = &in->obstacles;

    if (!(sy_step_nan3(state->mu_prev_m_s2) + (state->psi_prev_rad - state->psi_prev_rad) +
              (state->psi_cmd_rad - state->psi_cmd_rad) +
              (state->yaw_rate_rad_s - state->yaw_rate_rad_s) +
              (state->t_prev_s - state->t_prev_s) ==
          0.0f)) {
        return SY_ERR_NONFINITE;
    }
    if (!(fabsf(state->psi_prev_rad) <= SY_MAX_ABS_ANGLE_RAD) ||
        !(fabsf(state->psi_cmd_rad) <= SY_MAX_ABS_ANGLE_RAD) ||
        !(fabsf(state->yaw_rate_rad_s) <= SY_YAW_RATE_STATE_MAX) ||
        !(fabsf(state->mu_prev_m_s2[0]) <= SY_QP_MAX_ABS) ||
        !(fabsf(state->mu_prev_m_s2[1]) <= SY_QP_MAX_ABS) ||
        !(fabsf(state->mu_prev_m_s2[2]) <= SY_QP_MAX_ABS)) {
        return SY_ERR_RANGE;
    }
    if (!((in->t_s - in->t_s) + sy_step_nan3(in->r_m) + sy_step_nan3(in->v_m_s) +
              sy_step_nan3(in->q) + (in->q[3] - in->q[3]) + sy_step_nan3(in->w_rad_s) +
              sy_step_nan3(in->r_d_m) + sy_step_nan3(in->v_d_m_s) + sy_step_nan3(in->a_d_m_s2) +
              (in->yaw_d_rad - in->yaw_d_rad) ==
          0.0f)) {
        return SY_ERR_NONFINITE;
    }
    if (!(in->t_s >= 0.0f && in->t_s <= SY_TRACK_TIME_MAX_S) ||
        (in->has_yaw_d != 0 && in->has_yaw_d != 1) ||
        !(fabsf(in->yaw_d_rad) <= SY_MAX_ABS_ANGLE_RAD)) {
        return SY_ERR_RANGE;
    }
    if (set->count < 0 || set->count > SY_MAX_OBSTACLES) {
        return SY_ERR_COUNT;
    }
    return SY_OK; /* each obstacle is checked in sy_step_rows, with its row */
}

/* The input checks of obstacle k. Fused into the row loop, which loads the
 * same values right after. */
SY_INLINE sy_status_t sy_step_check_obstacle(const sy_obstacle_set_t *set, int k)
{
    if (!(sy_step_nan3(set->position_m[k]) + sy_step_nan3(set->velocity_m_s[k]) +
              sy_step_nan3(set->accel_m_s2[k]) + (set->radius_m[k] - set->radius_m[k]) +
              (set->tau_s[k] - set->tau_s[k]) +
              (set->position_var_m2[k] - set->position_var_m2[k]) ==
          0.0f)) {
        return SY_ERR_NONFINITE;
    }
    if (!(set->radius_m[k] >= 0.0f && set->radius_m[k] <= SY_DISTANCE_MAX_M) ||
        !(set->tau_s[k] >= 0.0f) || !(set->position_var_m2[k] >= 0.0f)) {
        return SY_ERR_RANGE;
    }
    return SY_OK;
}

/* A row error at obstacle from - 1 is returned only if obstacles from .. N - 1
 * pass their input checks: the same first error as checking all inputs
 * before any row. */
static sy_status_t sy_step_rows_error(const sy_obstacle_set_t *set, int from, sy_status_t error)
{
    sy_status_t s;
    int k;

    for (k = from; k < set->count; k++) {
        s = sy_step_check_obstacle(set, k);
        if (s != SY_OK) {
            return s;
        }
    }
    return error;
}

/* ------------------------------------------------ stage 1-3: rows, h, pois */

static SY_NOINLINE sy_status_t sy_step_rows(const sy_controller_params_t *p,
                                            const sy_controller_state_t *state,
                                            sy_controller_work_t *work,
                                            const sy_controller_input_t *in)
{
    const sy_obstacle_set_t *set = &in->obstacles;
    sy_perception_input_t *pin = &work->perception_in;
    sy_qp_problem_t *qp = &work->qp_problem;
    sy_cbf_params_t cbf;
    sy_status_t status = SY_OK, s;
    int k;
    /* local copies, kept in registers across the loop's stores, which the
     * compiler cannot prove do not alias the inputs; restrict-qualified
     * pointers instead cost 311 cycles more at N = 20 (safeyaw bench m4) */
    const float r[3] = {in->r_m[0], in->r_m[1], in->r_m[2]};
    const float v[3] = {in->v_m_s[0], in->v_m_s[1], in->v_m_s[2]};
    const float mu[3] = {state->mu_prev_m_s2[0], state->mu_prev_m_s2[1], state->mu_prev_m_s2[2]};

    cbf.zeta = p->cbf_zeta;
    cbf.omega_n_rad_s = p->cbf_omega_n_rad_s;
    cbf.reversal = p->cbf_reversal; /* 0 or 1, checked with the barrier's params */
    pin->count = set->count;
    pin->explore = p->yaw_method == SY_YAW_SAFETY_EXPLORE;
    qp->n_cbf = set->count;
    for (k = 0; k < set->count; k++) {
        const float dx = set->position_m[k][0] - r[0];
        const float dy = set->position_m[k][1] - r[1];
        float range, h;

        const sy_cbf_row_t *row = &work->rows[k];

        s = sy_step_check_obstacle(set, k);
        if (s != SY_OK) {
            return s;
        }
        cbf.radius_m = p->safety_factor * (set->radius_m[k] + p->uav_radius_m);
        if (p->cbf_sigma_k > 0.0f || p->cbf_reversal) {
            /* ours: the track's uncertainty widens its barrier, bounded; a
             * non-finite margin (overflow from huge finite inputs) takes the bound */
            float margin = 0.0f;
            if (p->cbf_sigma_k > 0.0f && set->position_var_m2[k] > 0.0f) {
                margin = p->cbf_sigma_k * sqrtf(set->position_var_m2[k]);
            }
            if (p->cbf_reversal) {
                const float *vk = set->velocity_m_s[k];
                margin +=
                    2.0f * set->tau_s[k] * sqrtf(vk[0] * vk[0] + vk[1] * vk[1] + vk[2] * vk[2]);
            }
            cbf.radius_m += margin < p->cbf_margin_max_m ? margin : p->cbf_margin_max_m;
        }
        s = sy_cbf_row_core(&cbf, r, v, set->position_m[k], set->velocity_m_s[k],
                            set->accel_m_s2[k], &work->rows[k]);
        if (s < 0) {
            return sy_step_rows_error(set, k + 1, s);
        }
        if (s != SY_OK) {
            work->flags |= SY_CONTROLLER_CBF_DEGENERATE;
            status = sy_step_worse(status, s);
        }
        /* the QP's row k, written here while it is in registers */
        qp->a_cbf[k][0] = row->a[0];
        qp->a_cbf[k][1] = row->a[1];
        qp->a_cbf[k][2] = row->a[2];
        qp->b_cbf[k] = row->b;
        /* h_k(mu_prev) (sy_cbf_eval on checked values) */
        h = row->b - (row->a[0] * mu[0] + row->a[1] * mu[1] + row->a[2] * mu[2]);
        range = sqrtf(dx * dx + dy * dy);
        if (!(sy_nan_unless_finite(h) + sy_nan_unless_finite(range) == 0.0f)) {
            return sy_step_rows_error(set, k + 1, SY_ERR_NONFINITE);
        }
        work->h_prev[k] = h;
        if (range > SY_DISTANCE_MAX_M) {
            range = SY_DISTANCE_MAX_M;
            work->flags |= SY_CONTROLLER_PERCEPTION_CLAMPED;
            status = sy_step_worse(status, SY_CLAMPED);
        }
        pin->r_m[k] = range;
        pin->theta_rad[k] = sy_atan2_fast(dy, dx);
        pin->h[k] = h;
        pin->tau_s[k] = set->tau_s[k];
    }
    return status;
}

/* ------------------------------------------------------------- stage 4: yaw */

/* Step 3b (controller.h): the clear-bearing confidences c_j and the
 * exploration values e_j. The perception parameters are checked by the search
 * that follows; a bad rho or sigma there fails the step before anything of
 * this stage is committed. */
/* Returns 1 if the step must stop (an error, kept in work->status). */
static SY_NOINLINE int sy_step_explore(const sy_controller_params_t *p,
                                       const sy_controller_state_t *state,
                                       sy_controller_work_t *work, const sy_controller_input_t *in)
{
    const sy_perception_params_t *pp = &p->perception;
    const float rho = pp->sensor.range_m, sigma = pp->sensor.half_fov_rad;
    const float w = p->cbf_omega_n_rad_s, zeta_w2 = 2.0f * p->cbf_zeta * p->cbf_omega_n_rad_s;
    const float v_o = p->explore_speed_m_s;
    const float radius = p->safety_factor * (p->explore_radius_m + p->uav_radius_m);
    const float vx = in->v_m_s[0], vy = in->v_m_s[1], vz = in->v_m_s[2];
    const float mx = state->mu_prev_m_s2[0], my = state->mu_prev_m_s2[1];
    const float inv_rho = 1.0f / rho;
    const float base =
        w * w * (rho - radius) - zeta_w2 * v_o + (vx * vx + vy * vy + vz * vz) * inv_rho;
    const float qw = in->q[0], qx = in->q[1], qy = in->q[2], qz = in->q[3];
    /* body x's heading; |q|^2 cancels in the ratio */
    const float yaw =
        sy_atan2_fast(2.0f * (qw * qz + qx * qy), qw * qw + qx * qx - qy * qy - qz * qz);
    const float dt =
        state->t_prev_s >= 0.0f && in->t_s > state->t_prev_s ? in->t_s - state->t_prev_s : 0.0f;
    /* alpha_obs (pi / beta_obs) ln((1 + sqrt(1 + 4 beta rho^2)) / 2) / (2 sigma) */
    const float root = sqrtf(1.0f + 4.0f * pp->beta_obs * rho * rho);
    const float scale = pp->alpha_obs * (SY_PI / pp->beta_obs) *
                        sy_log1p_fast(0.5f * (root - 1.0f)) / (2.0f * sigma);
    const int stride = SY_TRIG_TABLE_SIZE / SY_EXPLORE_BEARINGS;
    const float gamma = pp->gamma;
    float nan = 0.0f;
    int bad = 0;

    /* the seen disc and the obstacles move apart at most at v_o + |v_xy|; the exponent is
     * <= 0 for any valid sensor, and kept so (sy_exp_fast's domain) for one the
     * perception stage will refuse (a range <= 0 makes inv_rho negative or infinite) */
    float decay_x = -dt * (v_o + sqrtf(vx * vx + vy * vy)) * inv_rho;
    decay_x = decay_x < 0.0f ? decay_x : 0.0f;
    const float decay = sy_exp_fast(decay_x);
    /* the state's confidences (only this method reads them) */
    for (int j = 0; j < SY_EXPLORE_BEARINGS; j++) {
        nan += state->explore_clear[j] - state->explore_clear[j];
        bad |= !(state->explore_clear[j] >= 0.0f && state->explore_clear[j] <= 1.0f);
    }
    if (!(nan == 0.0f) || bad) {
        work->status = !(nan == 0.0f) ? SY_ERR_NONFINITE : SY_ERR_RANGE;
        return 1;
    }

    for (int j = 0; j < SY_EXPLORE_BEARINGS; j++) {
        /* theta_j = -pi + j 2 pi / J is table entry (J / 2 + j) stride mod the table */
        const int entry = (j < SY_EXPLORE_BEARINGS / 2 ? j + SY_EXPLORE_BEARINGS / 2
                                                       : j - SY_EXPLORE_BEARINGS / 2) *
                          stride;
        const float *u = sy_trig_table[entry];
        const float theta = -SY_PI + (float)j * (SY_TWO_PI / (float)SY_EXPLORE_BEARINGS);
        float off = theta - yaw;
        off = off > SY_PI ? off - SY_TWO_PI : off;
        off = off <= -SY_PI ? off + SY_TWO_PI : off;
        const float clear = fabsf(off) <= sigma ? 1.0f : state->explore_clear[j] * decay;
        float value = 0.0f;
        if (clear < 1.0f) { /* in view: seen clear now, no exploration value */
            const float vu = vx * u[0] + vy * u[1];
            const float h = base - zeta_w2 * vu - vu * vu * inv_rho - (mx * u[0] + my * u[1]);
            float x = -gamma * h;
            x = x < SY_RISK_EXP_MAX ? x : SY_RISK_EXP_MAX;
            value = (1.0f - clear) * scale * sy_exp_fast(x);
        }
        work->explore_clear[j] = clear;
        work->perception_in.explore_h[j] = value;
    }
    work->flags |= SY_CONTROLLER_EXPLORED;
    return 0;
}

/* The safety-aware search alone: the deepest call chain of the step, kept in
 * a stage of its own with a minimal frame. */
static SY_NOINLINE sy_status_t sy_step_perceive(const sy_controller_params_t *p, float psi_prev,
                                                sy_controller_work_t *work)
{
    return sy_perception_step(&p->perception, &work->perception_in, psi_prev, &work->perception,
                              &work->yaw);
}

static SY_NOINLINE sy_status_t sy_step_yaw(const sy_controller_params_t *p,
                                           const sy_controller_state_t *state,
                                           sy_controller_work_t *work,
                                           const sy_controller_input_t *in)
{
    const sy_obstacle_set_t *set = &in->obstacles;
    float psi = state->psi_prev_rad;
    int k, best;

    switch (p->yaw_method) { /* the baselines; safety-aware is sy_step_perceive */
    case SY_YAW_FIXED: psi = in->has_yaw_d ? in->yaw_d_rad : p->fixed_yaw_rad; break;
    case SY_YAW_LOOK_AHEAD: {
        const float vx = in->v_d_m_s[0], vy = in->v_d_m_s[1];
        if (sqrtf(vx * vx + vy * vy) >= p->look_ahead_min_speed_m_s) {
            psi = sy_atan2_fast(vy, vx);
        } else {
            work->flags |= SY_CONTROLLER_YAW_HELD;
        }
        break;
    }
    default: /* SY_YAW_NEAREST */
        best = -1;
        for (k = 0; k < set->count; k++) {
            if (best < 0 || work->rows[k].barrier_m < work->rows[best].barrier_m) {
                best = k;
            }
        }
        if (best >= 0 && work->perception_in.r_m[best] >= SY_CONTROLLER_MIN_BEARING_M) {
            psi = work->perception_in.theta_rad[best];
        } else {
            work->flags |= SY_CONTROLLER_YAW_HELD;
        }
        break;
    }
    work->psi_d = sy_step_wrap(psi);
    work->yaw.psi_d_rad = work->psi_d;
    work->yaw.gamma_bar = 0.0f;
    work->yaw.gamma_max = 0.0f;
    work->yaw.evaluations = 0;
    return SY_OK;
}

/* ----------------------------------------------- stage 4b: yaw shaping */

/* psi_cmd and its rate after one step towards psi_d (controller.h 4b). */
static SY_NOINLINE void sy_step_shape_yaw(const sy_controller_params_t *p,
                                          const sy_controller_state_t *state,
                                          sy_controller_work_t *work, float t_s)
{
    const float a = p->yaw_accel_max_rad_s2;
    float dt = state->t_prev_s >= 0.0f ? t_s - state->t_prev_s : 0.0f;
    float e, e_abs, goal, stop, dw, rate;

    if (p->yaw_shaping == 0) {
        work->psi_cmd = work->psi_d;
        work->yaw_rate = 0.0f;
        return;
    }
    if (!(dt > 0.0f)) {
        work->psi_cmd = sy_step_wrap(state->psi_cmd_rad);
        work->yaw_rate = state->yaw_rate_rad_s;
        return;
    }
    dt = dt < SY_YAW_SHAPING_DT_MAX_S ? dt : SY_YAW_SHAPING_DT_MAX_S;
    e = sy_step_wrap(work->psi_d - state->psi_cmd_rad);
    e_abs = fabsf(e);
    stop = sqrtf(0.25f * a * a * dt * dt + 2.0f * a * e_abs) - 0.5f * a * dt;
    stop = stop > 0.0f ? stop : 0.0f; /* (A dt / 2)^2 may underflow: never below 0 */
    goal = p->yaw_rate_max_rad_s;
    goal = stop < goal ? stop : goal;
    goal = e_abs / dt < goal ? e_abs / dt : goal;
    goal = e < 0.0f ? -goal : goal;
    dw = goal - state->yaw_rate_rad_s;
    dw = dw > a * dt ? a * dt : dw;
    dw = dw < -a * dt ? -a * dt : dw;
    rate = state->yaw_rate_rad_s + dw;
    work->yaw_rate = rate;
    work->psi_cmd = sy_step_wrap(state->psi_cmd_rad + rate * dt);
}

/* ------------------------------------------ stage 5: LQR, CLF row and QP */

static SY_NOINLINE sy_status_t sy_step_filter(const sy_controller_params_t *p,
                                              sy_controller_work_t *work,
                                              const sy_controller_input_t *in)
{
    sy_qp_problem_t *qp = &work->qp_problem;
    float e[6];
    sy_status_t s;
    int i;

    sy_ctl_tracking_error(in->r_m, in->v_m_s, in->r_d_m, in->v_d_m_s, e);
    s = sy_ctl_position_core(&p->position, e, in->a_d_m_s2, work->mu_d);
    if (s < 0) {
        return s;
    }
    s = sy_clf_row_core(&p->clf, e, in->a_d_m_s2, &work->clf);
    if (s < 0) {
        return s;
    }
    if (p->safety_filter == 0) {
        float excess;
        s = SY_OK;
        work->flags |= SY_CONTROLLER_FILTER_OFF;
        SY_UNROLL(3)
        for (i = 0; i < 3; i++) {
            float m = work->mu_d[i];
            if (m < p->mu_min_m_s2[i]) {
                m = p->mu_min_m_s2[i];
            }
            if (m > p->mu_max_m_s2[i]) {
                m = p->mu_max_m_s2[i];
            }
            if (m != work->mu_d[i]) {
                work->flags |= SY_CONTROLLER_MU_CLIPPED;
                s = SY_CLAMPED;
            }
            work->mu[i] = m;
        }
        excess = work->clf.a[0] * work->mu[0] + work->clf.a[1] * work->mu[1] +
                 work->clf.a[2] * work->mu[2] - work->clf.b;
        work->delta = excess > 0.0f ? excess : 0.0f;
        if (!isfinite(work->delta)) {
            return SY_ERR_NONFINITE;
        }
        return s;
    }
    /* n_cbf, a_cbf and b_cbf are filled by sy_step_rows */
    SY_UNROLL(3)
    for (i = 0; i < 3; i++) {
        qp->a_clf[i] = work->clf.a[i];
        qp->mu_d[i] = work->mu_d[i];
        qp->mu_min[i] = p->mu_min_m_s2[i];
        qp->mu_max[i] = p->mu_max_m_s2[i];
        qp->h_diag[i] = p->h_diag[i];
    }
    qp->b_clf = work->clf.b;
    qp->xi = p->xi;
    if (p->cbf_floor) {
        /* eq. CBF on B = z - z_floor (B'' = mu_z): mu_z >= -(2 zeta omega_n v_z + omega_n^2 B),
         * never above mu_d,z (a landing's own descent stays allowed) nor the box's top */
        const float k1 = 2.0f * p->cbf_zeta * p->cbf_omega_n_rad_s;
        const float k0 = p->cbf_omega_n_rad_s * p->cbf_omega_n_rad_s;
        float lo = -(k1 * in->v_m_s[2] + k0 * (in->r_m[2] - p->cbf_floor_m));
        lo = lo < work->mu_d[2] ? lo : work->mu_d[2];
        lo = lo < qp->mu_max[2] ? lo : qp->mu_max[2];
        qp->mu_min[2] = lo > qp->mu_min[2] ? lo : qp->mu_min[2];
    }
    s = sy_qp_solve(qp, &p->qp, &work->qp, &work->qp_result);
    if (s < 0) {
        return s;
    }
    SY_UNROLL(3)
    for (i = 0; i < 3; i++) {
        work->mu[i] = work->qp_result.mu[i];
    }
    work->delta = work->qp_result.delta;
    return s;
}

/* ---------------------------------------- stage 6: attitude and the mixer */

static SY_NOINLINE sy_status_t sy_step_actuate(const sy_controller_params_t *p,
                                               sy_controller_work_t *work,
                                               const sy_controller_input_t *in)
{
    sy_status_t status = SY_OK, s;

    static const float zero[3] = {0.0f, 0.0f, 0.0f};

    /* mu is finite (QP output or clipped mu_d), psi_cmd wrapped to (-pi, pi]. */
    s = sy_ctl_attitude_target_core(&p->thrust, work->mu, work->psi_cmd, &work->target);
    if (s < 0) {
        return s;
    }
    if (s != SY_OK) {
        work->flags |= SY_CONTROLLER_ATTITUDE_CLAMPED;
        status = sy_step_worse(status, s);
    }
    s = sy_ctl_attitude_core(&p->attitude, in->q, in->w_rad_s, work->target.q_d, zero, zero,
                             &work->attitude);
    if (s < 0) {
        return s;
    }
    status = sy_step_worse(status, s);
    s = sy_ctl_mix_core(&p->mixer, work->target.thrust_n, work->attitude.tau_n_m, &work->mix);
    if (s < 0) {
        return s;
    }
    if (s != SY_OK) {
        work->flags |= SY_CONTROLLER_MIX_SATURATED;
        status = sy_step_worse(status, s);
    }
    return status;
}

/* ---------------------------------------------------------------- commit */

/* min_k h_k at the new mu, min h_k at mu_prev and min B_k. */
SY_INLINE void sy_step_minima(const sy_controller_work_t *work, int n, sy_controller_diag_t *diag)
{
    float h_min = SY_CONTROLLER_NO_OBSTACLE, hp_min = SY_CONTROLLER_NO_OBSTACLE;
    float b_min = SY_CONTROLLER_NO_OBSTACLE;
    int k;

    for (k = 0; k < n; k++) {
        const sy_cbf_row_t *row = &work->rows[k];
        const float h =
            row->b - (row->a[0] * work->mu[0] + row->a[1] * work->mu[1] + row->a[2] * work->mu[2]);
        h_min = h < h_min ? h : h_min;
        hp_min = work->h_prev[k] < hp_min ? work->h_prev[k] : hp_min;
        b_min = row->barrier_m < b_min ? row->barrier_m : b_min;
    }
    diag->min_h_m_s2 = h_min;
    diag->min_h_prev_m_s2 = hp_min;
    diag->min_barrier_m = b_min;
}

static SY_NOINLINE void sy_step_commit(sy_controller_state_t *state,
                                       const sy_controller_work_t *work,
                                       const sy_controller_input_t *in, sy_controller_output_t *out)
{
    sy_controller_diag_t *diag = &out->diag;
    const int filtered = (work->flags & SY_CONTROLLER_FILTER_OFF) == 0;
    int i;

    out->thrust_n = work->mix.thrust_n;
    out->thrust_cmd_n = work->target.thrust_n;
    SY_UNROLL(3)
    for (i = 0; i < 3; i++) {
        out->tau_n_m[i] = work->mix.tau_n_m[i];
        out->tau_cmd_n_m[i] = work->attitude.tau_n_m[i];
        out->mu_m_s2[i] = work->mu[i];
        out->mu_d_m_s2[i] = work->mu_d[i];
    }
    SY_UNROLL(4)
    for (i = 0; i < 4; i++) {
        out->motor_force_n[i] = work->mix.force_n[i];
        out->q_d[i] = work->target.q_d[i];
    }
    out->psi_d_rad = work->psi_d;
    out->psi_cmd_rad = work->psi_cmd;
    out->yaw_rate_cmd_rad_s = work->yaw_rate;

    diag->qp_status = filtered ? work->qp_result.status : SY_OK;
    diag->qp_phase = filtered ? work->qp_result.phase : 0;
    diag->qp_iterations = filtered ? work->qp_result.iterations : 0;
    diag->n_active = filtered ? work->qp_result.n_active_cbf : 0;
    diag->clf_active = filtered ? work->qp_result.clf_active : 0;
    diag->cbf_relax = filtered ? work->qp_result.cbf_relax : 0.0f;
    diag->n_obstacles = in->obstacles.count;
    diag->delta = work->delta;
    diag->clf_value = work->clf.value;
    sy_step_minima(work, in->obstacles.count, diag);
    diag->gamma_max = work->yaw.gamma_max;
    diag->perception_status = work->perception_status;
    diag->perception_evaluations = work->yaw.evaluations;
    diag->mix_flags = work->mix.flags;
    diag->flags = work->flags;
    diag->dt_s = state->t_prev_s >= 0.0f ? in->t_s - state->t_prev_s : 0.0f;
    out->status = work->status;

    SY_UNROLL(3)
    for (i = 0; i < 3; i++) {
        state->mu_prev_m_s2[i] = work->mu[i];
    }
    state->psi_prev_rad = work->psi_d;
    state->psi_cmd_rad = work->psi_cmd;
    state->yaw_rate_rad_s = work->yaw_rate;
    if ((work->flags & SY_CONTROLLER_EXPLORED) != 0) {
        for (i = 0; i < SY_EXPLORE_BEARINGS; i++) {
            state->explore_clear[i] = work->explore_clear[i];
        }
    }
    state->t_prev_s = in->t_s;
    if (state->steps < SY_CTRL_STEPS_MAX) {
        state->steps++;
    }
}

/* -------------------------------------------------------------- the step */

/* Stage helpers for the dispatcher: fold a stage status into work->status;
 * 1 if the step must stop (negative status, kept in work->status). */
SY_INLINE int sy_step_fold(sy_controller_work_t *work, sy_status_t s)
{
    if (s < 0) {
        work->status = s;
        return 1;
    }
    work->status = sy_step_worse(work->status, s);
    return 0;
}

/* After the yaw stage: flags, psi_d, and the status folded in. */
static SY_NOINLINE int sy_step_yaw_done(const sy_controller_params_t *params,
                                        sy_controller_work_t *work, sy_status_t s)
{
    if ((params->yaw_method == SY_YAW_SAFETY_AWARE ||
         params->yaw_method == SY_YAW_SAFETY_EXPLORE) &&
        s >= 0) {
        /* Defensive: a non-finite or out-of-range yaw from the search is an
         * error here, never wrapped (the wrap would be undefined) or flown. */
        if (!(sy_nan_unless_finite(work->yaw.psi_d_rad) +
                  sy_nan_unless_finite(work->yaw.gamma_max) ==
              0.0f)) {
            s = SY_ERR_NONFINITE;
        } else if (!(fabsf(work->yaw.psi_d_rad) <= SY_MAX_ABS_ANGLE_RAD)) {
            s = SY_ERR_RANGE;
        } else {
            if (s != SY_OK) {
                work->flags |= SY_CONTROLLER_PERCEPTION_CLAMPED;
            }
            work->psi_d = sy_step_wrap(work->yaw.psi_d_rad);
        }
    }
    work->perception_status = s;
    return sy_step_fold(work, s);
}

/* The dispatcher keeps only its five pointers live: its frame plus the
 * perception chain is the worst stack of the step. */
sy_status_t sy_controller_step(const sy_controller_params_t *params, sy_controller_state_t *state,
                               sy_controller_work_t *work, const sy_controller_input_t *in,
                               sy_controller_output_t *out)
{
    sy_status_t status;

    if (params == NULL || state == NULL || work == NULL || in == NULL || out == NULL) {
        return SY_ERR_NULL;
    }
    status = sy_step_check_params(params);
    if (status == SY_OK) {
        status = sy_step_check_inputs(state, in);
    }
    if (status != SY_OK) {
        return status;
    }
    work->flags = 0;
    work->status = SY_OK;
    if (sy_step_fold(work, sy_step_rows(params, state, work, in)) ||
        (params->yaw_method == SY_YAW_SAFETY_EXPLORE && sy_step_explore(params, state, work, in)) ||
        sy_step_yaw_done(params, work,
                         params->yaw_method == SY_YAW_SAFETY_AWARE ||
                                 params->yaw_method == SY_YAW_SAFETY_EXPLORE
                             ? sy_step_perceive(params, state->psi_prev_rad, work)
                             : sy_step_yaw(params, state, work, in)) ||
        (sy_step_shape_yaw(params, state, work, in->t_s), 0) ||
        sy_step_fold(work, sy_step_filter(params, work, in)) ||
        sy_step_fold(work, sy_step_actuate(params, work, in))) {
        return work->status;
    }
    sy_step_commit(state, work, in, out);
    return out->status;
}
