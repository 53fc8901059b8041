/* The firmware-independent part of the app (see sy_adapter.h): plain C99 on the
 * core's API and the four shim calls, compiled into the Crazyflie app and into the
 * host's safeyaw._core for the udp fake. */
#include "sy_adapter.h"

#include <math.h>
#include <string.h>

static int clampCompute(uint64_t us)
{
    return (us > 65535u) ? 65535 : (int)us;
}

static void holdNothing(sy_adapter_ctl_t *ctl)
{
    ctl->thrust_n = 0.0f;
    memset(ctl->torque_n_m, 0, sizeof(ctl->torque_n_m));
}

void sy_adapter_init(sy_adapter_t *a, sy_shim_t *shim)
{
    memset(a, 0, sizeof(*a));
    a->shim = shim;
    sy_tracks_params_t tp = sy_tracks_params_default();
    (void)sy_tracks_init(&a->tracks, &tp);
    a->cfg.track_timeout_s = tp.timeout_s;
    a->cfg.telemetry_ms = 0;
    (void)sy_protocol_state_init(&a->protocol);
    a->ctl.user = sy_controller_params_default();
    a->ctl.active = a->ctl.user;
    sy_adapter_reset(a, 0.0f);
}

void sy_adapter_reset(sy_adapter_t *a, float yaw_rad)
{
    if (!isfinite(yaw_rad) || fabsf(yaw_rad) > SY_MAX_ABS_ANGLE_RAD) {
        yaw_rad = 0.0f;
    }
    (void)sy_controller_state_init(&a->ctl.state, yaw_rad);
    a->ctl.fail_run = 0;
}

void sy_adapter_controller_init(sy_adapter_t *a)
{
    memset(&a->ctl.input, 0, sizeof(a->ctl.input));
    sy_adapter_reset(a, 0.0f);
    a->ctl.running = 0;
    holdNothing(&a->ctl);
}

int sy_adapter_controller_test(sy_adapter_t *a)
{
    sy_controller_state_t st;
    if (sy_controller_state_init(&st, 0.0f) != SY_OK) {
        return 0;
    }
    memset(&a->ctl.input, 0, sizeof(a->ctl.input));
    a->ctl.input.q[0] = 1.0f;
    return sy_controller_step(&a->ctl.active, &st, &a->ctl.work, &a->ctl.input, &a->ctl.out) >= 0;
}

/* ---- stabilizer task ---- */

static void recordTiming(sy_adapter_t *a, uint32_t us, uint32_t cycles)
{
    const uint32_t n = a->timing_count;
    a->timing_us[n % SY_ADAPTER_WINDOW] = us;
    a->timing_cycles[n % SY_ADAPTER_WINDOW] = cycles;
    a->timing_count = n + 1u;
    a->diag.us = us;
    a->diag.cycles = cycles;
}

/* One step with the staged params: a changed PARAM set is tried first; if the core
 * rejects it (on error it leaves state and out untouched) the last good set redoes
 * the step and the PARAM targets are restored from it (diag.param_rej). */
static sy_status_t stepStaged(sy_adapter_t *a, sy_controller_state_t *state)
{
    sy_adapter_ctl_t *ctl = &a->ctl;
    if (memcmp(&ctl->user, &ctl->active, sizeof(ctl->user)) == 0) {
        return sy_controller_step(&ctl->active, state, &ctl->work, &ctl->input, &ctl->out);
    }
    const sy_status_t s = sy_controller_step(&ctl->user, state, &ctl->work, &ctl->input, &ctl->out);
    if (s >= 0) {
        ctl->active = ctl->user;
        return s;
    }
    a->diag.param_rej++;
    ctl->user = ctl->active;
    return sy_controller_step(&ctl->active, state, &ctl->work, &ctl->input, &ctl->out);
}

void sy_adapter_fly(sy_adapter_t *a, float t_s)
{
    sy_adapter_ctl_t *ctl = &a->ctl;
    sy_adapter_diag_t *d = &a->diag;
    const uint64_t us0 = sy_shim_time_us(a->shim);
    const uint32_t cyc0 = sy_shim_cycles(a->shim);
    ctl->input.t_s = t_s;

    /* obstacles: zero-timeout lock, else the previous prediction */
    if (sy_shim_lock(a->shim, SY_SHIM_NO_WAIT)) {
        sy_obstacle_set_t *obs = &ctl->input.obstacles;
        if (sy_tracks_predict(&a->tracks, t_s, obs) < 0) {
            obs->count = 0;
        }
        sy_msg_telemetry_t *tel = &a->telemetry;
        tel->time_us = (uint32_t)us0;
        tel->psi_d_rad = d->psi_d_rad;
        tel->gamma_max = d->gamma_max;
        tel->delta = d->delta;
        tel->min_h_m_s2 = d->min_h_m_s2;
        tel->qp_status = d->qp_status;
        tel->track_count = d->n_tracks;
        tel->compute_us = clampCompute(d->us);
        sy_shim_unlock(a->shim);
    } else {
        d->lock_miss++;
    }

    const sy_status_t s = stepStaged(a, &ctl->state);
    recordTiming(a, (uint32_t)(sy_shim_time_us(a->shim) - us0), sy_shim_cycles(a->shim) - cyc0);
    d->status = s;
    if (s >= 0) {
        const sy_controller_output_t *o = &ctl->out;
        ctl->running = 1;
        ctl->fail_run = 0;
        ctl->thrust_n = o->thrust_n;
        memcpy(ctl->torque_n_m, o->tau_n_m, sizeof(ctl->torque_n_m));
        d->psi_d_rad = o->psi_d_rad;
        d->psi_cmd_rad = o->psi_cmd_rad;
        d->gamma_max = o->diag.gamma_max;
        d->delta = o->diag.delta;
        d->min_h_m_s2 = o->diag.min_h_m_s2;
        d->cbf_relax = o->diag.cbf_relax;
        d->qp_status = o->diag.qp_status;
        d->qp_iterations = o->diag.qp_iterations;
        d->n_tracks = o->diag.n_obstacles;
    } else {
        d->step_err++;
        if (++ctl->fail_run > SY_ADAPTER_HOLD_STEPS) {
            ctl->running = 0;
            holdNothing(ctl);
        }
    }
}

/* Post an owed replay result (zero-timeout lock; retried on the next tick). */
static void replayPost(sy_adapter_t *a)
{
    if (a->replay_owed && sy_shim_lock(a->shim, SY_SHIM_NO_WAIT)) {
        a->replay_result = a->replay_own;
        a->replay_result_ready = 1;
        sy_shim_unlock(a->shim);
        a->replay_owed = 0;
    }
}

/* A pending replayed step, run on the adapter's own replay state with the staged
 * params, timed like a flight step; the input and output structs of the flight are
 * reused (not needed while the motors are stopped). */
static void replayTick(sy_adapter_t *a)
{
    sy_adapter_ctl_t *ctl = &a->ctl;
    if (a->replay_owed) {
        replayPost(a);
        return;
    }
    if (!sy_shim_lock(a->shim, SY_SHIM_NO_WAIT)) {
        return;
    }
    sy_status_t s =
        sy_protocol_replay_input(&a->protocol, &a->tracks, &ctl->input, &a->replay_step);
    sy_shim_unlock(a->shim);
    if (s == SY_ERR_COUNT) {
        return; /* nothing pending */
    }
    sy_msg_replay_result_t *r = &a->replay_own;
    memset(r, 0, sizeof(*r));
    r->step = a->replay_step.step;
    if (s >= 0) {
        if (a->replay_step.flags & SY_REPLAY_FRESH) {
            (void)sy_controller_state_init(&a->replay_state, 0.0f);
        }
        const uint64_t us0 = sy_shim_time_us(a->shim);
        const uint32_t cyc0 = sy_shim_cycles(a->shim);
        s = stepStaged(a, &a->replay_state);
        r->cycles = sy_shim_cycles(a->shim) - cyc0;
        r->compute_us = clampCompute(sy_shim_time_us(a->shim) - us0);
        if (s >= 0) {
            r->qp_status = ctl->out.diag.qp_status;
            r->psi_d_rad = ctl->out.psi_d_rad;
            memcpy(r->mu_m_s2, ctl->out.mu_m_s2, sizeof(r->mu_m_s2));
        }
    }
    r->status = (s < -128) ? -128 : (int)s;
    a->replay_owed = 1;
    replayPost(a);
}

void sy_adapter_idle(sy_adapter_t *a, float yaw_rad)
{
    a->ctl.running = 0;
    holdNothing(&a->ctl);
    sy_adapter_reset(a, yaw_rad);
    replayTick(a); /* replayed steps only run with the motors stopped */
}

/* ---- app task ---- */

/* msg framed into tx with the next reply sequence number; its length, or 0. */
static int frame(sy_adapter_t *a, sy_message_t *msg, uint8_t *tx, int cap)
{
    int len = 0;
    msg->seq = a->reply_seq;
    if (sy_protocol_encode(msg, tx, cap, &len) != SY_OK) {
        return 0;
    }
    a->reply_seq = (a->reply_seq + 1) & 0xFFFF;
    return len;
}

int sy_adapter_receive(sy_adapter_t *a, const uint8_t *rx, int n, float now_s, uint8_t *tx, int cap)
{
    sy_message_t ack;
    sy_status_t s = SY_ERR_PROTOCOL;
    memset(&ack, 0, sizeof(ack));
    if (sy_shim_lock(a->shim, SY_SHIM_WAIT)) {
        s = sy_protocol_handle(&a->protocol, rx, n, &a->tracks, now_s, a->reply_seq, &ack);
        sy_shim_unlock(a->shim);
    }
    if (s == SY_ERR_PROTOCOL) {
        a->diag.rx_bad++;
    } else {
        a->diag.rx_ok++;
    }
    return (ack.type == SY_MSG_ACK) ? frame(a, &ack, tx, cap) : 0;
}

int sy_adapter_replay_packet(sy_adapter_t *a, uint8_t *tx, int cap)
{
    sy_message_t msg;
    int ready = 0;
    memset(&msg, 0, sizeof(msg));
    if (!sy_shim_lock(a->shim, SY_SHIM_WAIT)) {
        return 0;
    }
    if (a->replay_result_ready) {
        msg.replay_result = a->replay_result;
        a->replay_result_ready = 0;
        ready = 1;
    }
    sy_shim_unlock(a->shim);
    if (!ready) {
        return 0;
    }
    msg.type = SY_MSG_REPLAY_RESULT;
    return frame(a, &msg, tx, cap);
}

int sy_adapter_telemetry_packet(sy_adapter_t *a, uint8_t *tx, int cap)
{
    sy_message_t msg;
    memset(&msg, 0, sizeof(msg));
    if (!sy_shim_lock(a->shim, SY_SHIM_WAIT)) {
        return 0;
    }
    msg.telemetry = a->telemetry;
    sy_shim_unlock(a->shim);
    msg.type = SY_MSG_TELEMETRY;
    return frame(a, &msg, tx, cap);
}

void sy_adapter_apply_track_timeout(sy_adapter_t *a)
{
    const float want = a->cfg.track_timeout_s;
    const float have = a->tracks.params.timeout_s; /* only this task writes it */
    if (want == have) {
        return;
    }
    if (!(isfinite(want) && want > 0.0f && want <= SY_TRACK_TIMEOUT_MAX_S)) {
        a->cfg.track_timeout_s = have;
        a->diag.param_rej++;
        return;
    }
    if (sy_shim_lock(a->shim, SY_SHIM_WAIT)) {
        a->tracks.params.timeout_s = want;
        sy_shim_unlock(a->shim);
    }
}

static void sortU32(uint32_t *v, int n)
{
    for (int i = 1; i < n; i++) {
        const uint32_t x = v[i];
        int j = i - 1;
        while (j >= 0 && v[j] > x) {
            v[j + 1] = v[j];
            j--;
        }
        v[j + 1] = x;
    }
}

static void windowStats(sy_adapter_t *a, const uint32_t *ring, uint32_t count, uint32_t *p50,
                        uint32_t *p99, uint32_t *max)
{
    const int n = (count < SY_ADAPTER_WINDOW) ? (int)count : SY_ADAPTER_WINDOW;
    if (n == 0) {
        return;
    }
    memcpy(a->timing_scratch, ring, sizeof(uint32_t) * (size_t)n);
    sortU32(a->timing_scratch, n);
    *p50 = a->timing_scratch[(n - 1) / 2];
    *p99 = a->timing_scratch[((n - 1) * 99) / 100];
    *max = a->timing_scratch[n - 1];
}

void sy_adapter_update_stats(sy_adapter_t *a)
{
    const uint32_t count = a->timing_count;
    sy_adapter_diag_t *d = &a->diag;
    windowStats(a, a->timing_us, count, &d->us_p50, &d->us_p99, &d->us_max);
    windowStats(a, a->timing_cycles, count, &d->cyc_p50, &d->cyc_p99, &d->cyc_max);
}
