/* safeyaw out-of-tree Crazyflie app: the firmware adapter of the portable core
 * (firmware/core). Paper: Bena, Zhao, Nguyen, "safety-aware perception"; the
 * controller step cites eqs. LQR, QPFilter, DesiredYaw, QuaternionError ...
 * AttitudeIO (see safeyaw/controller.h). No algorithm code lives here: this
 * file owns the statics, the unit/frame conversion, the two-task sharing and
 * the PARAM/LOG groups (at the bottom).
 *
 * Tasks:
 *  - stabilizer task (1 kHz, priority 5): controllerOutOfTree runs the full
 *    controller step every second tick (RATE_DO_EXECUTE(500, tick)) and writes
 *    controlModeForceTorque (thrustSi, torqueX/Y/Z) on EVERY tick.
 *  - app task (appMain, low priority): receives app-channel packets
 *    (appchannelReceiveDataPacket with a timeout), decodes and applies them
 *    with sy_protocol_handle (tracks update, replay rule), sends the ACK,
 *    optional telemetry, and computes the timing percentiles.
 *
 * Race-free sharing (the track table, the protocol state and the telemetry
 * snapshot): one FreeRTOS mutex, g_shared.lock.
 *  - The app task takes it (bounded wait) only around sy_protocol_handle or
 *    the telemetry copy: a few microseconds, no blocking call inside.
 *  - The stabilizer task takes it with ZERO timeout (xSemaphoreTake(lock, 0)
 *    never blocks). With the lock it predicts the tracks to the step time into
 *    its own obstacle set (g_ctl.input.obstacles) and stores the telemetry
 *    snapshot. If the app task holds the lock at that instant (it was
 *    preempted inside its short critical section), the step reuses the
 *    previous prediction (at most 2 ms old per miss) and counts a miss
 *    (log syApp.lockMiss). So the stabilizer never blocks and never reads a
 *    half-written track.
 * Params are written by the param task one aligned 32-bit word at a time
 * (atomic on the M4). The stabilizer never steps on the PARAM targets
 * directly: each tick it compares them with the active copy; on a change it
 * steps with the new set, and if the core rejects it (status < 0) it steps
 * again with the last good set, restores the PARAM targets from it and counts
 * a rejection (syApp.paramRej). So an out-of-range knob is refused, never
 * flown.
 *
 * Units and frames (state_t / sensorData_t are legacy):
 *  - position m, velocity m/s (world, z up): used as is;
 *  - attitude: state->attitudeQuaternion (x, y, z, w; body to world, the
 *    estimator's own quaternion) reordered to the core's [w, x, y, z]. The
 *    Euler state->attitude (deg, legacy pitch sign inverted) is only used for
 *    the yaw that seeds psi_prev (yaw has no sign flip), deg -> rad;
 *  - gyro deg/s (body) -> rad/s;
 *  - acc in g: the core's step takes no measured acceleration; the body z
 *    specific force sensors->acc.z is converted g -> m/s^2 only for the
 *    syApp.accZ log (a hover check: about +9.81).
 * Setpoint (commander, so the high-level commander's trajectories drive it):
 *  - mode.x/y/z modeAbs: r_d = setpoint position, v_d = setpoint velocity,
 *    a_d = setpoint acceleration;
 *  - modeVelocity on an axis: r_d = current position on it (no position
 *    error), v_d = setpoint velocity (rotated by the current yaw when
 *    velocity_body), a_d = 0;
 *  - mode.yaw modeAbs: the setpoint yaw goes to the core (SY_YAW_FIXED);
 *  - mode.z modeDisable (a thrust/attitude setpoint, including the commander's
 *    zero setpoint after a timeout and any zero-thrust setpoint), or x/y
 *    disabled: the motors stop (thrustSi = 0, torques 0) and the controller
 *    state is reset for the next take-off. This controller flies position or
 *    velocity setpoints only.
 * Core step errors (status < 0 with the good params, e.g. an estimator not
 * yet valid): the previous command is held for SY_APP_HOLD_STEPS steps, then
 * the motors stop until a step succeeds.
 *
 * Replay (hardware in the loop, hil/): REPLAY_STATE / REPLAY_STEP packets
 * (protocol.h) queue one replayed step in the shared protocol state. The
 * stabilizer runs it only while the motors are stopped (a zero-thrust or no
 * setpoint: the Crazyflie is on the ground), in its own 500 Hz slot: it takes
 * the step under the zero-timeout lock (sy_protocol_replay_input), runs
 * sy_controller_step with the staged params (as a flight step: a rejected
 * set is reverted) on its own replay state (g_replay,
 * fresh on the replay's first step) outside the lock, timed like a flight
 * step, and posts the result under the lock (retried on the next tick if the
 * lock was busy). The app task sends it as a REPLAY_RESULT and, while in
 * replay mode, waits 1 ms instead of 10 for packets so a step's round trip is
 * not padded by the receive timeout. A replay never moves the motors.
 */
#include <math.h>
#include <stdbool.h>
#include <stdint.h>
#include <string.h>

#include "FreeRTOS.h"
#include "semphr.h"
#include "task.h"

#include "app.h"
#include "app_channel.h"
#include "controller.h"
#include "log.h"
#include "param.h"
#include "stabilizer_types.h"
#include "stm32f4xx.h"
#include "usec_time.h"

#include "safeyaw/controller.h"
#include "safeyaw/protocol.h"
#include "safeyaw/tracks.h"

#define DEBUG_MODULE "SAFEYAW"
#include "debug.h"

#define SY_APP_RATE_HZ    500    /* controller step rate [Hz] */
#define SY_APP_HOLD_STEPS 25     /* steps a failed step holds the last command (50 ms) */
#define SY_APP_RX_WAIT_MS 10     /* appchannelReceiveDataPacket timeout [ms] */
#define SY_APP_LOCK_WAIT  M2T(5) /* app task's bound on the lock wait [ticks] */
#define SY_APP_WINDOW     256    /* timing window, steps (0.512 s at 500 Hz) */
#define SY_APP_STATS_MS   100    /* percentile refresh period [ms] */
#define SY_APP_DEG2RAD    0.017453292519943295f
#define SY_APP_G_M_S2     9.81f /* g for the acc log, as the core's thrust params */

/* ---- statics: the only instances (controllerLee's g_self pattern) ---- */

/* What the stabilizer owns (only the stabilizer task writes it, except the
 * PARAM targets `user`, written by the param task). */
typedef struct {
    sy_controller_params_t user;   /* PARAM targets */
    sy_controller_params_t active; /* last set the core accepted */
    sy_controller_state_t state;
    sy_controller_work_t work; /* scratch, ~14 kB */
    sy_controller_input_t input;
    sy_controller_output_t out;
    float last_thrust_n;
    float last_torque_n_m[3];
    int running;      /* 1 while flying a position/velocity setpoint */
    int fail_run;     /* consecutive failed steps */
    int params_ready; /* 1 once user/active hold the defaults */
} sy_app_ctl_t;

/* Shared between the app task and the stabilizer (under `lock`). */
typedef struct {
    SemaphoreHandle_t lock;
    StaticSemaphore_t lock_buffer;
    sy_tracks_t tracks;
    sy_protocol_state_t protocol;
    sy_msg_telemetry_t telemetry;         /* snapshot of the latest step */
    sy_msg_replay_result_t replay_result; /* posted by the stabilizer */
    int replay_result_ready;              /* 1 until the app task sent it */
    volatile int ready;
} sy_app_shared_t;

/* Diagnostics (read by the log task; every field is one aligned word). */
typedef struct {
    float psi_d_rad;
    float psi_cmd_rad; /* shaped yaw the attitude target uses [rad] */
    float gamma_max;
    float delta;
    float min_h_m_s2;
    float cbf_relax;
    float acc_z_m_s2; /* measured specific force z, body-ish [m/s^2] */
    int32_t qp_status;
    int32_t status; /* step return value */
    int32_t qp_iterations;
    int32_t n_tracks;
    uint32_t lock_miss;
    uint32_t param_rej;
    uint32_t step_err;
    uint32_t rx_ok;
    uint32_t rx_bad;
    uint32_t us;     /* compute time of the latest step [us] */
    uint32_t cycles; /* same in DWT cycles */
    uint32_t us_p50, us_p99, us_max;
    uint32_t cyc_p50, cyc_p99, cyc_max;
} sy_app_diag_t;

/* Timing window: written by the stabilizer (one word per sample), summarised
 * by the app task. A sample overwritten while the app copies only mixes two
 * valid samples into the statistics. */
typedef struct {
    uint32_t us[SY_APP_WINDOW];
    uint32_t cycles[SY_APP_WINDOW];
    volatile uint32_t count; /* samples written (wraps) */
    uint32_t scratch[SY_APP_WINDOW];
} sy_app_timing_t;

typedef struct {
    uint16_t telemetry_ms; /* telemetry period, 0 = off [ms] */
    float track_timeout_s; /* PARAM target of the tracks' timeout_s [s] */
} sy_app_cfg_t;

/* Replayed steps: only the stabilizer task touches this. The step's input
 * and output reuse g_ctl.input / g_ctl.out: a replay runs only while not
 * flying, when the flight path does not need them (it refills them). */
typedef struct {
    sy_controller_state_t state;
    sy_msg_replay_step_t step;
    sy_msg_replay_result_t result;
    int owed; /* 1: result computed, not yet posted to g_shared */
} sy_app_replay_t;

static sy_app_ctl_t g_ctl;
static sy_app_shared_t g_shared;
static sy_app_diag_t g_diag;
static sy_app_timing_t g_timing;
static sy_app_cfg_t g_cfg = {.telemetry_ms = 0, .track_timeout_s = 1.0f};
static sy_app_replay_t g_replay;

/* ---- helpers ---- */

static float nowSeconds(void)
{
    return (float)usecTimestamp() * 1e-6f;
}

static void cycleCounterEnable(void)
{
    CoreDebug->DEMCR |= CoreDebug_DEMCR_TRCENA_Msk;
    DWT->CTRL |= DWT_CTRL_CYCCNTENA_Msk;
}

/* Create the lock and the table once, from whichever task comes first. */
static void sharedInit(void)
{
    taskENTER_CRITICAL();
    if (!g_shared.ready) {
        sy_tracks_params_t tp = sy_tracks_params_default();
        (void)sy_tracks_init(&g_shared.tracks, &tp);
        g_cfg.track_timeout_s = tp.timeout_s;
        (void)sy_protocol_state_init(&g_shared.protocol);
        memset(&g_shared.telemetry, 0, sizeof(g_shared.telemetry));
        g_shared.lock = xSemaphoreCreateMutexStatic(&g_shared.lock_buffer);
        g_shared.ready = 1;
    }
    taskEXIT_CRITICAL();
}

static void resetControllerState(const state_t *state)
{
    float yaw = (state != 0) ? state->attitude.yaw * SY_APP_DEG2RAD : 0.0f;
    if (!isfinite(yaw) || fabsf(yaw) > SY_MAX_ABS_ANGLE_RAD) {
        yaw = 0.0f;
    }
    (void)sy_controller_state_init(&g_ctl.state, yaw);
    g_ctl.fail_run = 0;
}

static void stopMotors(control_t *control)
{
    control->thrustSi = 0.0f;
    control->torqueX = 0.0f;
    control->torqueY = 0.0f;
    control->torqueZ = 0.0f;
}

/* Fill the core's input from the firmware's state, sensors and setpoint.
 * Returns false for a setpoint this controller does not fly. */
static bool fillInput(sy_controller_input_t *in, const setpoint_t *sp, const sensorData_t *sensors,
                      const state_t *state, float t_s)
{
    if (sp->mode.z == modeDisable || sp->mode.x == modeDisable || sp->mode.y == modeDisable) {
        return false;
    }
    in->t_s = t_s;
    in->r_m[0] = state->position.x;
    in->r_m[1] = state->position.y;
    in->r_m[2] = state->position.z;
    in->v_m_s[0] = state->velocity.x;
    in->v_m_s[1] = state->velocity.y;
    in->v_m_s[2] = state->velocity.z;
    in->q[0] = state->attitudeQuaternion.w;
    in->q[1] = state->attitudeQuaternion.x;
    in->q[2] = state->attitudeQuaternion.y;
    in->q[3] = state->attitudeQuaternion.z;
    in->w_rad_s[0] = sensors->gyro.x * SY_APP_DEG2RAD;
    in->w_rad_s[1] = sensors->gyro.y * SY_APP_DEG2RAD;
    in->w_rad_s[2] = sensors->gyro.z * SY_APP_DEG2RAD;

    const stab_mode_t mode[3] = {sp->mode.x, sp->mode.y, sp->mode.z};
    const float pos_d[3] = {sp->position.x, sp->position.y, sp->position.z};
    const float acc_d[3] = {sp->acceleration.x, sp->acceleration.y, sp->acceleration.z};
    float vel_d[3] = {sp->velocity.x, sp->velocity.y, sp->velocity.z};
    if (sp->velocity_body) {
        /* body-yaw frame -> world: rotate by the current yaw */
        const float yaw = state->attitude.yaw * SY_APP_DEG2RAD;
        const float c = cosf(yaw), s = sinf(yaw);
        const float vx = vel_d[0], vy = vel_d[1];
        vel_d[0] = c * vx - s * vy;
        vel_d[1] = s * vx + c * vy;
    }
    for (int k = 0; k < 3; k++) {
        if (mode[k] == modeAbs) {
            in->r_d_m[k] = pos_d[k];
            in->v_d_m_s[k] = vel_d[k];
            in->a_d_m_s2[k] = acc_d[k];
        } else { /* modeVelocity */
            in->r_d_m[k] = in->r_m[k];
            in->v_d_m_s[k] = vel_d[k];
            in->a_d_m_s2[k] = 0.0f;
        }
    }
    if (sp->mode.yaw == modeAbs) {
        float yaw_d = sp->attitude.yaw * SY_APP_DEG2RAD;
        in->yaw_d_rad = isfinite(yaw_d) ? yaw_d : 0.0f;
        in->has_yaw_d = 1;
    } else {
        in->yaw_d_rad = 0.0f;
        in->has_yaw_d = 0;
    }
    return true;
}

static void recordTiming(uint32_t us, uint32_t cycles)
{
    uint32_t n = g_timing.count;
    g_timing.us[n % SY_APP_WINDOW] = us;
    g_timing.cycles[n % SY_APP_WINDOW] = cycles;
    g_timing.count = n + 1u;
    g_diag.us = us;
    g_diag.cycles = cycles;
}

/* One controller step with the staged params (stabilizer task only): a
 * changed PARAM set is tried first; if the core rejects it (on error it
 * leaves state and out untouched) the last good set redoes the step and the
 * PARAM targets are restored from it (syApp.paramRej). */
static sy_status_t stepStaged(sy_controller_state_t *state, const sy_controller_input_t *in,
                              sy_controller_output_t *out)
{
    sy_status_t s;
    if (memcmp(&g_ctl.user, &g_ctl.active, sizeof(g_ctl.user)) == 0) {
        return sy_controller_step(&g_ctl.active, state, &g_ctl.work, in, out);
    }
    s = sy_controller_step(&g_ctl.user, state, &g_ctl.work, in, out);
    if (s >= 0) {
        g_ctl.active = g_ctl.user;
        return s;
    }
    g_diag.param_rej++;
    g_ctl.user = g_ctl.active;
    return sy_controller_step(&g_ctl.active, state, &g_ctl.work, in, out);
}

/* Post an owed replay result (zero-timeout lock; retried next tick). */
static void replayPost(void)
{
    if (g_replay.owed && xSemaphoreTake(g_shared.lock, 0) == pdTRUE) {
        g_shared.replay_result = g_replay.result;
        g_shared.replay_result_ready = 1;
        xSemaphoreGive(g_shared.lock);
        g_replay.owed = 0;
    }
}

/* Run a pending replayed step (motors stopped; see the file header). */
static void replayTick(void)
{
    sy_status_t s;
    if (g_replay.owed) {
        replayPost();
        return;
    }
    if (xSemaphoreTake(g_shared.lock, 0) != pdTRUE) {
        return;
    }
    s = sy_protocol_replay_input(&g_shared.protocol, &g_shared.tracks, &g_ctl.input,
                                 &g_replay.step);
    xSemaphoreGive(g_shared.lock);
    if (s == SY_ERR_COUNT) {
        return; /* nothing pending */
    }
    memset(&g_replay.result, 0, sizeof(g_replay.result));
    g_replay.result.step = g_replay.step.step;
    if (s >= 0) {
        if (g_replay.step.flags & SY_REPLAY_FRESH) {
            (void)sy_controller_state_init(&g_replay.state, 0.0f);
        }
        const uint64_t us0 = usecTimestamp();
        const uint32_t cyc0 = DWT->CYCCNT;
        s = stepStaged(&g_replay.state, &g_ctl.input, &g_ctl.out);
        const uint32_t cycles = DWT->CYCCNT - cyc0;
        const uint64_t us = usecTimestamp() - us0;
        g_replay.result.compute_us = (us > 65535u) ? 65535 : (int)us;
        g_replay.result.cycles = cycles;
        if (s >= 0) {
            g_replay.result.qp_status = g_ctl.out.diag.qp_status;
            g_replay.result.psi_d_rad = g_ctl.out.psi_d_rad;
            memcpy(g_replay.result.mu_m_s2, g_ctl.out.mu_m_s2, sizeof(g_ctl.out.mu_m_s2));
        }
    }
    g_replay.result.status = (s < -128) ? -128 : (int)s;
    g_replay.owed = 1;
    replayPost();
}

/* ---- controller (stabilizer task) ---- */

void controllerOutOfTreeInit(void)
{
    sharedInit();
    cycleCounterEnable();
    if (!g_ctl.params_ready) {
        /* once: a controller switch (stabilizer.controller) re-runs this init
         * and must keep the user's tuned knobs */
        g_ctl.user = sy_controller_params_default();
        g_ctl.active = g_ctl.user;
        g_ctl.params_ready = 1;
    }
    memset(&g_ctl.input, 0, sizeof(g_ctl.input));
    resetControllerState(0);
    g_ctl.running = 0;
    g_ctl.last_thrust_n = 0.0f;
    memset(g_ctl.last_torque_n_m, 0, sizeof(g_ctl.last_torque_n_m));
}

bool controllerOutOfTreeTest(void)
{
    /* The defaults must pass the core's own checks: one hover step. */
    sy_controller_state_t st;
    if (sy_controller_state_init(&st, 0.0f) != SY_OK || !g_shared.ready) {
        return false;
    }
    memset(&g_ctl.input, 0, sizeof(g_ctl.input));
    g_ctl.input.q[0] = 1.0f;
    sy_status_t s = sy_controller_step(&g_ctl.active, &st, &g_ctl.work, &g_ctl.input, &g_ctl.out);
    return s >= 0;
}

void controllerOutOfTree(control_t *control, const setpoint_t *setpoint,
                         const sensorData_t *sensors, const state_t *state,
                         const stabilizerStep_t stabilizerStep)
{
    control->controlMode = controlModeForceTorque;
    if (!RATE_DO_EXECUTE(SY_APP_RATE_HZ, stabilizerStep)) {
        /* hold the 500 Hz command on the odd ticks; a zero-thrust setpoint
         * stops the motors at once */
        if (g_ctl.running && setpoint->mode.z != modeDisable) {
            control->thrustSi = g_ctl.last_thrust_n;
            control->torqueX = g_ctl.last_torque_n_m[0];
            control->torqueY = g_ctl.last_torque_n_m[1];
            control->torqueZ = g_ctl.last_torque_n_m[2];
        } else {
            stopMotors(control);
        }
        return;
    }

    g_diag.acc_z_m_s2 = (sensors->acc.z) * SY_APP_G_M_S2;
    const float t_s = nowSeconds();
    if (!g_shared.ready || !fillInput(&g_ctl.input, setpoint, sensors, state, t_s)) {
        /* zero-thrust / unsupported setpoint: motors off, fresh state */
        stopMotors(control);
        g_ctl.running = 0;
        g_ctl.last_thrust_n = 0.0f;
        memset(g_ctl.last_torque_n_m, 0, sizeof(g_ctl.last_torque_n_m));
        resetControllerState(state);
        if (g_shared.ready) {
            replayTick(); /* replayed steps only run with the motors stopped */
        }
        return;
    }

    const uint64_t us0 = usecTimestamp();
    const uint32_t cyc0 = DWT->CYCCNT;

    /* obstacles: zero-timeout lock, else the previous prediction */
    if (xSemaphoreTake(g_shared.lock, 0) == pdTRUE) {
        sy_obstacle_set_t *obs = &g_ctl.input.obstacles;
        if (sy_tracks_predict(&g_shared.tracks, t_s, obs) < 0) {
            obs->count = 0;
        }
        g_shared.telemetry.time_us = (uint32_t)us0;
        g_shared.telemetry.psi_d_rad = g_diag.psi_d_rad;
        g_shared.telemetry.gamma_max = g_diag.gamma_max;
        g_shared.telemetry.delta = g_diag.delta;
        g_shared.telemetry.min_h_m_s2 = g_diag.min_h_m_s2;
        g_shared.telemetry.qp_status = g_diag.qp_status;
        g_shared.telemetry.track_count = g_diag.n_tracks;
        g_shared.telemetry.compute_us = (g_diag.us > 65535u) ? 65535 : (int)g_diag.us;
        xSemaphoreGive(g_shared.lock);
    } else {
        g_diag.lock_miss++;
    }

    const sy_status_t s = stepStaged(&g_ctl.state, &g_ctl.input, &g_ctl.out);

    recordTiming((uint32_t)(usecTimestamp() - us0), DWT->CYCCNT - cyc0);
    g_diag.status = s;

    if (s >= 0) {
        const sy_controller_output_t *o = &g_ctl.out;
        g_ctl.running = 1;
        g_ctl.fail_run = 0;
        g_ctl.last_thrust_n = o->thrust_n;
        g_ctl.last_torque_n_m[0] = o->tau_n_m[0];
        g_ctl.last_torque_n_m[1] = o->tau_n_m[1];
        g_ctl.last_torque_n_m[2] = o->tau_n_m[2];
        g_diag.psi_d_rad = o->psi_d_rad;
        g_diag.psi_cmd_rad = o->psi_cmd_rad;
        g_diag.gamma_max = o->diag.gamma_max;
        g_diag.delta = o->diag.delta;
        g_diag.min_h_m_s2 = o->diag.min_h_m_s2;
        g_diag.cbf_relax = o->diag.cbf_relax;
        g_diag.qp_status = o->diag.qp_status;
        g_diag.qp_iterations = o->diag.qp_iterations;
        g_diag.n_tracks = o->diag.n_obstacles;
    } else {
        g_diag.step_err++;
        if (++g_ctl.fail_run > SY_APP_HOLD_STEPS) {
            g_ctl.running = 0;
            g_ctl.last_thrust_n = 0.0f;
            memset(g_ctl.last_torque_n_m, 0, sizeof(g_ctl.last_torque_n_m));
        }
    }
    control->thrustSi = g_ctl.last_thrust_n;
    control->torqueX = g_ctl.last_torque_n_m[0];
    control->torqueY = g_ctl.last_torque_n_m[1];
    control->torqueZ = g_ctl.last_torque_n_m[2];
}

/* ---- app task ---- */

static void sortU32(uint32_t *a, int n)
{
    for (int i = 1; i < n; i++) {
        uint32_t v = a[i];
        int j = i - 1;
        while (j >= 0 && a[j] > v) {
            a[j + 1] = a[j];
            j--;
        }
        a[j + 1] = v;
    }
}

/* p50, p99 and max of the latest min(count, SY_APP_WINDOW) samples. */
static void windowStats(const uint32_t *ring, uint32_t count, uint32_t *p50, uint32_t *p99,
                        uint32_t *max)
{
    int n = (count < SY_APP_WINDOW) ? (int)count : SY_APP_WINDOW;
    if (n == 0) {
        return;
    }
    memcpy(g_timing.scratch, ring, sizeof(uint32_t) * (size_t)n);
    sortU32(g_timing.scratch, n);
    *p50 = g_timing.scratch[(n - 1) / 2];
    *p99 = g_timing.scratch[((n - 1) * 99) / 100];
    *max = g_timing.scratch[n - 1];
}

/* Apply a changed syCtl.trkTimeout to the table (app task), or refuse it:
 * an invalid value is reverted and counted in syApp.paramRej. */
static void applyTrackTimeout(void)
{
    const float want = g_cfg.track_timeout_s;
    const float have = g_shared.tracks.params.timeout_s; /* only this task writes it */
    if (want == have) {
        return;
    }
    if (!(isfinite(want) && want > 0.0f && want <= SY_TRACK_TIMEOUT_MAX_S)) {
        g_cfg.track_timeout_s = have;
        g_diag.param_rej++;
        return;
    }
    if (xSemaphoreTake(g_shared.lock, SY_APP_LOCK_WAIT) == pdTRUE) {
        g_shared.tracks.params.timeout_s = want;
        xSemaphoreGive(g_shared.lock);
    }
}

/* Send a posted replay result, if any. */
static void sendReplayResult(int *reply_seq)
{
    sy_message_t msg;
    uint8_t buf[SY_APPCHANNEL_MTU];
    int len = 0;
    int ready = 0;
    memset(&msg, 0, sizeof(msg));
    if (xSemaphoreTake(g_shared.lock, SY_APP_LOCK_WAIT) != pdTRUE) {
        return;
    }
    if (g_shared.replay_result_ready) {
        msg.replay_result = g_shared.replay_result;
        g_shared.replay_result_ready = 0;
        ready = 1;
    }
    xSemaphoreGive(g_shared.lock);
    if (!ready) {
        return;
    }
    msg.type = SY_MSG_REPLAY_RESULT;
    msg.seq = *reply_seq;
    if (sy_protocol_encode(&msg, buf, (int)sizeof(buf), &len) == SY_OK) {
        (void)appchannelSendDataPacket(buf, (size_t)len);
        *reply_seq = (*reply_seq + 1) & 0xFFFF;
    }
}

static void sendTelemetry(int *reply_seq)
{
    sy_message_t msg;
    uint8_t buf[SY_APPCHANNEL_MTU];
    int len = 0;
    memset(&msg, 0, sizeof(msg));
    msg.type = SY_MSG_TELEMETRY;
    msg.seq = *reply_seq;
    if (xSemaphoreTake(g_shared.lock, SY_APP_LOCK_WAIT) != pdTRUE) {
        return;
    }
    msg.telemetry = g_shared.telemetry;
    xSemaphoreGive(g_shared.lock);
    if (sy_protocol_encode(&msg, buf, (int)sizeof(buf), &len) == SY_OK) {
        (void)appchannelSendDataPacket(buf, (size_t)len);
        *reply_seq = (*reply_seq + 1) & 0xFFFF;
    }
}

void appMain(void)
{
    uint8_t rx[SY_APPCHANNEL_MTU];
    uint8_t tx[SY_APPCHANNEL_MTU];
    sy_message_t ack;
    int reply_seq = 0;
    TickType_t last_stats = xTaskGetTickCount();
    TickType_t last_telemetry = last_stats;

    sharedInit();
    DEBUG_PRINT("safeyaw app ready (select with stabilizer.controller = 6)\n");

    while (1) {
        /* replay_mode is one aligned word: a stale read only delays the switch */
        const int wait_ms = g_shared.protocol.replay_mode ? 1 : SY_APP_RX_WAIT_MS;
        size_t n = appchannelReceiveDataPacket(rx, sizeof(rx), wait_ms);
        if (n > 0) {
            sy_status_t s = SY_ERR_PROTOCOL;
            memset(&ack, 0, sizeof(ack));
            if (xSemaphoreTake(g_shared.lock, SY_APP_LOCK_WAIT) == pdTRUE) {
                s = sy_protocol_handle(&g_shared.protocol, rx, (int)n, &g_shared.tracks,
                                       nowSeconds(), reply_seq, &ack);
                xSemaphoreGive(g_shared.lock);
            }
            if (s == SY_ERR_PROTOCOL) {
                g_diag.rx_bad++;
            } else {
                g_diag.rx_ok++;
            }
            int len = 0;
            if (ack.type == SY_MSG_ACK &&
                sy_protocol_encode(&ack, tx, (int)sizeof(tx), &len) == SY_OK) {
                (void)appchannelSendDataPacket(tx, (size_t)len); /* drops if the queue is full */
                reply_seq = (reply_seq + 1) & 0xFFFF;
            }
        }

        sendReplayResult(&reply_seq);
        applyTrackTimeout();
        const TickType_t now = xTaskGetTickCount();
        if (g_cfg.telemetry_ms > 0 && (now - last_telemetry) >= M2T(g_cfg.telemetry_ms)) {
            last_telemetry = now;
            sendTelemetry(&reply_seq);
        }
        if ((now - last_stats) >= M2T(SY_APP_STATS_MS)) {
            last_stats = now;
            const uint32_t count = g_timing.count;
            windowStats(g_timing.us, count, &g_diag.us_p50, &g_diag.us_p99, &g_diag.us_max);
            windowStats(g_timing.cycles, count, &g_diag.cyc_p50, &g_diag.cyc_p99, &g_diag.cyc_max);
        }
    }
}

/* ---- params and logs: group + name <= 24 characters (tests/test_app.py) ---- */

/* Yaw reference (safety-aware perception, Section III) and its baselines. */
PARAM_GROUP_START(syYaw)
/** @brief yaw method: 0 safety-aware, 1 fixed, 2 look-ahead, 3 nearest, 4 safety-aware-explore */
PARAM_ADD(PARAM_INT32, method, &g_ctl.user.yaw_method)
/** @brief alpha_obs: nominal risk peak height [density units] */
PARAM_ADD(PARAM_FLOAT, alphaObs, &g_ctl.user.perception.alpha_obs)
/** @brief gamma: risk decay rate (eq. Peak) [1/(m/s^2)] */
PARAM_ADD(PARAM_FLOAT, gamma, &g_ctl.user.perception.gamma)
/** @brief beta_obs: nominal dissipation (eq. Dissipation) [1/m^2] */
PARAM_ADD(PARAM_FLOAT, betaObs, &g_ctl.user.perception.beta_obs)
/** @brief lambda: confidence decay rate [1/s] */
PARAM_ADD(PARAM_FLOAT, lambda, &g_ctl.user.perception.lambda_per_s)
/** @brief sigma: camera FOV half-angle [rad] */
PARAM_ADD(PARAM_FLOAT, sigma, &g_ctl.user.perception.sensor.half_fov_rad)
/** @brief kappa: quality fall-off angle, >= sigma [rad] */
PARAM_ADD(PARAM_FLOAT, kappa, &g_ctl.user.perception.sensor.kappa_rad)
/** @brief rho: sensor range [m] */
PARAM_ADD(PARAM_FLOAT, rho, &g_ctl.user.perception.sensor.range_m)
/** @brief quality function: 0 cosine, 1 binary */
PARAM_ADD(PARAM_INT32, quality, &g_ctl.user.perception.sensor.quality)
/** @brief epsilon: yaw rate penalty weight [Gamma units/rad^2] */
PARAM_ADD(PARAM_FLOAT, epsilon, &g_ctl.user.perception.search.penalty)
/** @brief yaw search increment (0.5 deg multiple dividing 360 deg) [rad] */
PARAM_ADD(PARAM_FLOAT, increment, &g_ctl.user.perception.search.increment_rad)
/** @brief H(theta) sampling step [rad] */
PARAM_ADD(PARAM_FLOAT, hStep, &g_ctl.user.perception.search.h_step_rad)
/** @brief grid maxima refined per step */
PARAM_ADD(PARAM_INT32, maxCand, &g_ctl.user.perception.search.max_candidates)
/** @brief yaw of the fixed method without a setpoint yaw [rad] */
PARAM_ADD(PARAM_FLOAT, fixedYaw, &g_ctl.user.fixed_yaw_rad)
/** @brief look-ahead holds the yaw below this reference speed [m/s] */
PARAM_ADD(PARAM_FLOAT, laMinSpeed, &g_ctl.user.look_ahead_min_speed_m_s)
/** @brief yaw shaping (ours): 1 the attitude follows psi_cmd, 0 psi_d (the paper) */
PARAM_ADD(PARAM_INT32, shape, &g_ctl.user.yaw_shaping)
/** @brief yaw shaping rate limit, (0, 100] [rad/s] */
PARAM_ADD(PARAM_FLOAT, rateMax, &g_ctl.user.yaw_rate_max_rad_s)
/** @brief yaw shaping acceleration limit, (0, 1e4] [rad/s^2] */
PARAM_ADD(PARAM_FLOAT, accMax, &g_ctl.user.yaw_accel_max_rad_s2)
/** @brief method 4 (ours): speed bound of obstacles not yet seen, [0, 100] [m/s] */
PARAM_ADD(PARAM_FLOAT, exploreV, &g_ctl.user.explore_speed_m_s)
/** @brief method 4 (ours): radius of such an obstacle, [0, 10] [m] */
PARAM_ADD(PARAM_FLOAT, exploreR, &g_ctl.user.explore_radius_m)
PARAM_GROUP_STOP(syYaw)

/* Safety filter: CBF rows and the CLF-CBF-QP (eq. QPFilter). */
PARAM_GROUP_START(syQp)
/** @brief safety filter: 1 CLF-CBF-QP on, 0 off (mu = clipped mu_d) */
PARAM_ADD(PARAM_INT32, filter, &g_ctl.user.safety_filter)
/** @brief zeta of eq. CBF, >= 1 */
PARAM_ADD(PARAM_FLOAT, zeta, &g_ctl.user.cbf_zeta)
/** @brief omega_n of eq. CBF [rad/s] */
PARAM_ADD(PARAM_FLOAT, omegaN, &g_ctl.user.cbf_omega_n_rad_s)
/** @brief R_k = safetyFactor (radius_k + uavRadius) */
PARAM_ADD(PARAM_FLOAT, safetyFactor, &g_ctl.user.safety_factor)
/** @brief radius of the sphere enclosing the UAV [m] */
PARAM_ADD(PARAM_FLOAT, uavRadius, &g_ctl.user.uav_radius_m)
/** @brief H_qp diagonal x [1/(m/s^2)^2] */
PARAM_ADD(PARAM_FLOAT, hX, &g_ctl.user.h_diag[0])
/** @brief H_qp diagonal y [1/(m/s^2)^2] */
PARAM_ADD(PARAM_FLOAT, hY, &g_ctl.user.h_diag[1])
/** @brief H_qp diagonal z [1/(m/s^2)^2] */
PARAM_ADD(PARAM_FLOAT, hZ, &g_ctl.user.h_diag[2])
/** @brief xi: CLF slack weight [1/(V/s)^2] */
PARAM_ADD(PARAM_FLOAT, xi, &g_ctl.user.xi)
/** @brief CLF decay rate c [1/s] */
PARAM_ADD(PARAM_FLOAT, clfRate, &g_ctl.user.clf.rate_per_s)
/** @brief active-set iterations per phase */
PARAM_ADD(PARAM_INT32, maxIter, &g_ctl.user.qp.max_iter)
/** @brief box lower bound of mu, x/y [m/s^2] */
PARAM_ADD(PARAM_FLOAT, muMinX, &g_ctl.user.mu_min_m_s2[0])
PARAM_ADD(PARAM_FLOAT, muMinY, &g_ctl.user.mu_min_m_s2[1])
PARAM_ADD(PARAM_FLOAT, muMinZ, &g_ctl.user.mu_min_m_s2[2])
/** @brief box upper bound of mu [m/s^2] */
PARAM_ADD(PARAM_FLOAT, muMaxX, &g_ctl.user.mu_max_m_s2[0])
PARAM_ADD(PARAM_FLOAT, muMaxY, &g_ctl.user.mu_max_m_s2[1])
PARAM_ADD(PARAM_FLOAT, muMaxZ, &g_ctl.user.mu_max_m_s2[2])
PARAM_GROUP_STOP(syQp)

/* Vehicle and attitude law. */
PARAM_GROUP_START(syCtl)
/** @brief vehicle mass [kg] */
PARAM_ADD(PARAM_FLOAT, mass, &g_ctl.user.thrust.mass_kg)
/** @brief largest tilt [rad] */
PARAM_ADD(PARAM_FLOAT, tiltMax, &g_ctl.user.thrust.tilt_max_rad)
/** @brief k_q: quaternion error gain [1/s^2] */
PARAM_ADD(PARAM_FLOAT, kq, &g_ctl.user.attitude.k_q_per_s2)
/** @brief k_omega: rate error gain [1/s] */
PARAM_ADD(PARAM_FLOAT, kw, &g_ctl.user.attitude.k_w_per_s)
/** @brief app-channel telemetry period, 0 = off [ms] */
PARAM_ADD(PARAM_UINT16, telemMs, &g_cfg.telemetry_ms)
/** @brief obstacle tracks unseen longer than this are dropped, (0, 1e4] [s] */
PARAM_ADD(PARAM_FLOAT, trkTimeout, &g_cfg.track_timeout_s)
PARAM_GROUP_STOP(syCtl)

LOG_GROUP_START(syYaw)
/** @brief desired yaw psi_d [rad] */
LOG_ADD(LOG_FLOAT, psiD, &g_diag.psi_d_rad)
/** @brief shaped yaw psi_cmd the attitude target uses [rad] */
LOG_ADD(LOG_FLOAT, psiCmd, &g_diag.psi_cmd_rad)
/** @brief Gamma_max on the search grid */
LOG_ADD(LOG_FLOAT, gammaMax, &g_diag.gamma_max)
LOG_GROUP_STOP(syYaw)

LOG_GROUP_START(syQp)
/** @brief QP status (sy_status_t) */
LOG_ADD(LOG_INT32, status, &g_diag.qp_status)
/** @brief CLF slack delta [V/s] */
LOG_ADD(LOG_FLOAT, delta, &g_diag.delta)
/** @brief min_k h_k at the new mu [m/s^2] (FLT_MAX without obstacles) */
LOG_ADD(LOG_FLOAT, minH, &g_diag.min_h_m_s2)
/** @brief CBF relaxation of the infeasible fallback [m/s^2] */
LOG_ADD(LOG_FLOAT, relax, &g_diag.cbf_relax)
/** @brief active-set iterations */
LOG_ADD(LOG_INT32, iters, &g_diag.qp_iterations)
/** @brief tracks used by the step */
LOG_ADD(LOG_INT32, nTracks, &g_diag.n_tracks)
LOG_GROUP_STOP(syQp)

LOG_GROUP_START(syTime)
/** @brief compute time of the latest step [us] */
LOG_ADD(LOG_UINT32, us, &g_diag.us)
/** @brief p50 / p99 / max over the last 256 steps [us] */
LOG_ADD(LOG_UINT32, usP50, &g_diag.us_p50)
LOG_ADD(LOG_UINT32, usP99, &g_diag.us_p99)
LOG_ADD(LOG_UINT32, usMax, &g_diag.us_max)
/** @brief compute time of the latest step [DWT cycles, 168 MHz] */
LOG_ADD(LOG_UINT32, cyc, &g_diag.cycles)
/** @brief p50 / p99 / max over the last 256 steps [cycles] */
LOG_ADD(LOG_UINT32, cycP50, &g_diag.cyc_p50)
LOG_ADD(LOG_UINT32, cycP99, &g_diag.cyc_p99)
LOG_ADD(LOG_UINT32, cycMax, &g_diag.cyc_max)
LOG_GROUP_STOP(syTime)

LOG_GROUP_START(syApp)
/** @brief return value of the latest step (sy_status_t) */
LOG_ADD(LOG_INT32, status, &g_diag.status)
/** @brief failed steps (held or motors off) */
LOG_ADD(LOG_UINT32, stepErr, &g_diag.step_err)
/** @brief param sets the core rejected (reverted) */
LOG_ADD(LOG_UINT32, paramRej, &g_diag.param_rej)
/** @brief steps that reused the previous track prediction */
LOG_ADD(LOG_UINT32, lockMiss, &g_diag.lock_miss)
/** @brief app-channel packets accepted / rejected */
LOG_ADD(LOG_UINT32, rxOk, &g_diag.rx_ok)
LOG_ADD(LOG_UINT32, rxBad, &g_diag.rx_bad)
/** @brief measured specific force z [m/s^2] */
LOG_ADD(LOG_FLOAT, accZ, &g_diag.acc_z_m_s2)
LOG_GROUP_STOP(syApp)
