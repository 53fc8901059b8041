/* Bench entry points for the emulated cycle benchmark (see bench.h). */
#include "bench.h"

#include <math.h>

const uint32_t bench_abi[11] = {
    BENCH_ABI_MAGIC,
    BENCH_ABI_VERSION,
    SY_MAX_POIS,
    (uint32_t)sizeof(bench_perception_in_t),
    (uint32_t)sizeof(bench_perception_out_t),
    (uint32_t)sizeof(sy_qp_problem_t),
    (uint32_t)sizeof(sy_qp_result_t),
    SY_MAX_OBSTACLES,
    (uint32_t)sizeof(bench_controller_in_t),
    (uint32_t)sizeof(bench_controller_out_t),
    (uint32_t)sizeof(sy_controller_output_t),
};

bench_perception_in_t bench_perception_in;
bench_perception_out_t bench_perception_out;
bench_scalar_in_t bench_scalar_in;
float bench_scalar_out;

/* Core structs the timed call works on (SRAM, like the firmware's statics). */
static sy_perception_params_t bench_params;
static sy_perception_input_t bench_input;
static sy_perception_work_t bench_work;
static sy_yaw_result_t bench_result;

/* Empty call: the harness overhead (call and return) of every timed entry. */
void bench_nop(void)
{
}

void bench_perception_setup(void)
{
    const bench_perception_in_t *in = &bench_perception_in;
    bench_params = sy_perception_params_default();
    if (in->increment_rad > 0.0f) {
        bench_params.search.increment_rad = in->increment_rad;
    }
    if (in->h_step_rad > 0.0f) {
        bench_params.search.h_step_rad = in->h_step_rad;
    }
    int n = in->count;
    if (n < 0) {
        n = 0;
    } else if (n > SY_MAX_POIS) {
        n = SY_MAX_POIS;
    }
    bench_input.count = in->count;
    for (int i = 0; i < n; ++i) {
        bench_input.r_m[i] = in->r_m[i];
        bench_input.theta_rad[i] = in->theta_rad[i];
        bench_input.h[i] = in->h[i];
        bench_input.tau_s[i] = in->tau_s[i];
    }
    bench_perception_out.status = 0x7fffffff; /* "not run" */
}

/* Timed: one perception step on the prepared buffers. */
void bench_perception_step(void)
{
    bench_perception_out.status = (int32_t)sy_perception_step(
        &bench_params, &bench_input, bench_perception_in.psi_prev_rad, &bench_work, &bench_result);
}

void bench_perception_collect(void)
{
    bench_perception_out_t *out = &bench_perception_out;
    out->psi_d_rad = bench_result.psi_d_rad;
    out->gamma_bar = bench_result.gamma_bar;
    out->gamma_max = bench_result.gamma_max;
    out->evaluations = bench_result.evaluations;
    out->grid_nodes = bench_work.grid_nodes;
    out->increment_rad = bench_params.search.increment_rad;
    out->h_step_rad = bench_params.search.h_step_rad;
}

sy_qp_problem_t bench_qp_problem;
sy_qp_result_t bench_qp_result;
int32_t bench_qp_status;
static sy_qp_settings_t bench_qp_settings;
static sy_qp_work_t bench_qp_work;

void bench_qp_setup(void)
{
    bench_qp_settings = sy_qp_settings_default();
    bench_qp_status = 0x7fffffff; /* "not run" */
}

/* Timed: one solve of the CLF-CBF-QP in bench_qp_problem. */
void bench_qp_solve(void)
{
    bench_qp_status = (int32_t)sy_qp_solve(&bench_qp_problem, &bench_qp_settings, &bench_qp_work,
                                           &bench_qp_result);
}

bench_controller_in_t bench_controller_in;
bench_controller_out_t bench_controller_out;
sy_controller_output_t bench_controller_output;
static sy_controller_params_t bench_ctl_params;
static sy_controller_state_t bench_ctl_state;
static sy_controller_input_t bench_ctl_input;
static sy_controller_work_t bench_ctl_work;

static void bench_copy(float *dst, const float *src, int n)
{
    for (int i = 0; i < n; ++i) {
        dst[i] = src[i];
    }
}

void bench_controller_setup(void)
{
    const bench_controller_in_t *in = &bench_controller_in;
    sy_controller_input_t *c = &bench_ctl_input;
    bench_ctl_params = sy_controller_params_default();
    bench_ctl_params.yaw_method = (int)in->yaw_method;
    (void)sy_controller_state_init(&bench_ctl_state, in->psi_prev_rad);
    bench_copy(bench_ctl_state.mu_prev_m_s2, in->mu_prev_m_s2, 3);
    bench_ctl_state.t_prev_s = in->t_prev_s;
    bench_ctl_state.steps = in->t_prev_s >= 0.0f ? 1 : 0;
    c->t_s = in->t_s;
    bench_copy(c->r_m, in->r_m, 3);
    bench_copy(c->v_m_s, in->v_m_s, 3);
    bench_copy(c->q, in->q, 4);
    bench_copy(c->w_rad_s, in->w_rad_s, 3);
    bench_copy(c->r_d_m, in->r_d_m, 3);
    bench_copy(c->v_d_m_s, in->v_d_m_s, 3);
    bench_copy(c->a_d_m_s2, in->a_d_m_s2, 3);
    c->yaw_d_rad = in->yaw_d_rad;
    c->has_yaw_d = (int)in->has_yaw_d;
    int n = in->count;
    if (n < 0) {
        n = 0;
    } else if (n > SY_MAX_OBSTACLES) {
        n = SY_MAX_OBSTACLES;
    }
    c->obstacles.count = in->count; /* out-of-range counts reach the core's check */
    for (int k = 0; k < n; ++k) {
        c->obstacles.id[k] = k;
        bench_copy(c->obstacles.position_m[k], in->position_m[k], 3);
        bench_copy(c->obstacles.velocity_m_s[k], in->velocity_m_s[k], 3);
        for (int j = 0; j < 3; ++j) {
            c->obstacles.accel_m_s2[k][j] = 0.0f;
        }
        c->obstacles.radius_m[k] = in->radius_m[k];
        c->obstacles.tau_s[k] = in->tau_s[k];
    }
    bench_controller_out.status = 0x7fffffff; /* "not run" */
}

/* Timed: one whole controller step, then one store of its status and outputs. */
void bench_controller_step(void)
{
    const sy_controller_output_t *o = &bench_controller_output;
    bench_controller_out_t *out = &bench_controller_out;
    out->status = (int32_t)sy_controller_step(&bench_ctl_params, &bench_ctl_state, &bench_ctl_work,
                                              &bench_ctl_input, &bench_controller_output);
    out->psi_d_rad = o->psi_d_rad;
    out->mu_m_s2[0] = o->mu_m_s2[0];
    out->mu_m_s2[1] = o->mu_m_s2[1];
    out->mu_m_s2[2] = o->mu_m_s2[2];
    out->thrust_n = o->thrust_n;
    out->tau_n_m[0] = o->tau_n_m[0];
    out->tau_n_m[1] = o->tau_n_m[1];
    out->tau_n_m[2] = o->tau_n_m[2];
    out->qp_status = (int32_t)o->diag.qp_status;
    out->qp_iterations = (int32_t)o->diag.qp_iterations;
}

/* newlib per-call costs, for scale (DESIGN.md "C conventions"). */
void bench_logf(void)
{
    bench_scalar_out = logf(bench_scalar_in.x);
}

void bench_expf(void)
{
    bench_scalar_out = expf(bench_scalar_in.x);
}

void bench_atan2f(void)
{
    bench_scalar_out = atan2f(bench_scalar_in.y, bench_scalar_in.x);
}

void bench_sinf(void)
{
    bench_scalar_out = sinf(bench_scalar_in.x);
}

void bench_sqrtf(void)
{
    bench_scalar_out = sqrtf(bench_scalar_in.x);
}

void bench_fdiv(void)
{
    bench_scalar_out = bench_scalar_in.y / bench_scalar_in.x;
}

/* Tracks (see bench_tracks_in_t). */
bench_tracks_in_t bench_tracks_in;
int32_t bench_tracks_status;
static sy_tracks_t bench_tracks;
static sy_obstacle_set_t bench_tracks_set;
static sy_detection_t bench_tracks_next;

static sy_detection_t bench_tracks_detection(int id, const float p[3], const float v[3], float dt_s,
                                             float t_s)
{
    sy_detection_t d;
    d.id = id;
    for (int k = 0; k < 3; ++k) {
        d.position_m[k] = p[k] + v[k] * dt_s;
        d.velocity_m_s[k] = 0.0f;
    }
    d.has_velocity = 0;
    d.radius_m = 0.1f;
    d.t_s = t_s;
    return d;
}

void bench_tracks_setup(void)
{
    const bench_tracks_in_t *in = &bench_tracks_in;
    const float zero[3] = {0.0f, 0.0f, 0.0f};
    sy_tracks_params_t p = sy_tracks_params_default();
    p.timeout_s = 10.0f; /* no track expires during the bench */
    p.filter = in->filter;
    bench_tracks_status = (int32_t)sy_tracks_init(&bench_tracks, &p);
    /* every track at t = 0.875 s, then every track at 1 s (update times never go back) */
    for (int pass = 0; pass < 2; ++pass) {
        for (int i = 0; i < in->count && bench_tracks_status >= 0; ++i) {
            const float dt_s = pass == 0 ? -0.125f : 0.0f;
            const float t_s = pass == 0 ? 0.875f : 1.0f;
            sy_detection_t d =
                bench_tracks_detection(i, in->position_m[i], in->velocity_m_s[i], dt_s, t_s);
            bench_tracks_status = (int32_t)sy_tracks_update(&bench_tracks, &d, t_s);
        }
    }
    bench_tracks_next = bench_tracks_detection(in->count - 1, in->next_m, zero, 0.0f, 1.125f);
}

void bench_tracks_update(void)
{
    bench_tracks_status = (int32_t)sy_tracks_update(&bench_tracks, &bench_tracks_next, 1.125f);
}

void bench_tracks_predict(void)
{
    bench_tracks_status = (int32_t)sy_tracks_predict(&bench_tracks, 1.2f, &bench_tracks_set);
}
