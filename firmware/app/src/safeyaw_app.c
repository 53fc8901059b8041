/* safeyaw out-of-tree Crazyflie app: the firmware glue of the adapter.
 * Paper: Bena, Zhao, Nguyen, "safety-aware perception"; the controller step cites
 * eqs. LQR, QPFilter, DesiredYaw, QuaternionError ... AttitudeIO (see
 * safeyaw/controller.h). The adapter's logic (param staging, the flown step, the
 * diagnostics, the timing window, the app-channel handling, telemetry and replay
 * framing) is sy_adapter.c, the same C the host's udp fake runs; this file is what
 * only the firmware has: the FreeRTOS lock and the clocks behind the adapter's shim,
 * the two tasks, the unit/frame conversion of the firmware's state, sensors and
 * setpoint, the app channel, and the PARAM/LOG groups (at the bottom).
 *
 * Tasks:
 *  - stabilizer task (1 kHz, priority 5): controllerOutOfTree runs the full
 *    controller step every second tick (RATE_DO_EXECUTE(500, tick),
 *    sy_adapter_fly) and writes controlModeForceTorque (thrustSi, torqueX/Y/Z) on
 *    EVERY tick.
 *  - app task (appMain, low priority): receives app-channel packets
 *    (appchannelReceiveDataPacket with a timeout) and hands them to
 *    sy_adapter_receive (tracks update, replay rule), sends the ACK, the replay
 *    results, optional telemetry, and refreshes the timing percentiles.
 *
 * Race-free sharing (the track table, the protocol state, the telemetry snapshot and
 * the posted replay result): one FreeRTOS mutex behind sy_shim_lock. The app task
 * takes it with a bounded wait (SY_APP_LOCK_WAIT) only around short, non-blocking
 * sections; the stabilizer task takes it with ZERO timeout (xSemaphoreTake(lock, 0)
 * never blocks): if the app task holds it at that instant, the step reuses the
 * previous prediction (at most 2 ms old per miss) and counts a miss (log
 * syApp.lockMiss). So the stabilizer never blocks and never reads a half-written
 * track. Params are written by the param task one aligned 32-bit word at a time
 * (atomic on the M4) into the staged copy g_app.ctl.user; each step compares it with
 * the active copy, tries a changed set, and a set the core rejects (status < 0) is
 * reverted and counted (syApp.paramRej): an out-of-range knob is refused, never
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
 *    state is reset for the next take-off (sy_adapter_idle). This controller
 *    flies position or velocity setpoints only.
 * Core step errors (status < 0 with the good params, e.g. an estimator not
 * yet valid): the previous command is held for SY_ADAPTER_HOLD_STEPS steps, then
 * the motors stop until a step succeeds.
 *
 * Replay (hardware in the loop, hil/): REPLAY_STATE / REPLAY_STEP packets
 * (protocol.h) queue one replayed step in the shared protocol state. It runs only
 * while the motors are stopped (a zero-thrust or no setpoint: the Crazyflie is on
 * the ground), in the stabilizer's own 500 Hz slot (sy_adapter_idle), on a separate
 * replay state with the staged params, timed like a flight step, and its result is
 * posted under the lock (retried on the next tick if the lock was busy). The app
 * task sends it as a REPLAY_RESULT and, while in replay mode, waits 1 ms instead of
 * 10 for packets so a step's round trip is not padded by the receive timeout. A
 * replay never moves the motors.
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

#include "sy_adapter.h"

#define DEBUG_MODULE "SAFEYAW"
#include "debug.h"

#define SY_APP_RATE_HZ    SY_ADAPTER_RATE_HZ /* controller step rate [Hz] */
#define SY_APP_RX_WAIT_MS 10                 /* appchannelReceiveDataPacket timeout [ms] */
#define SY_APP_LOCK_WAIT  M2T(5)             /* app task's bound on the lock wait [ticks] */
#define SY_APP_DEG2RAD    0.017453292519943295f

/* ---- statics: the only instances (controllerLee's g_self pattern) ---- */

/* The shim's state: the mutex shared by the two tasks. */
struct sy_shim {
    SemaphoreHandle_t lock;
    StaticSemaphore_t lock_buffer;
};

static struct sy_shim g_shim;
static sy_adapter_t g_app;   /* the adapter: params, state, tracks, diagnostics */
static volatile int g_ready; /* 1 once g_app and the lock exist */

/* ---- the adapter's shim ---- */

int sy_shim_lock(sy_shim_t *shim, int wait)
{
    return xSemaphoreTake(shim->lock, wait ? SY_APP_LOCK_WAIT : 0) == pdTRUE;
}

void sy_shim_unlock(sy_shim_t *shim)
{
    xSemaphoreGive(shim->lock);
}

uint64_t sy_shim_time_us(sy_shim_t *shim)
{
    (void)shim;
    return usecTimestamp();
}

uint32_t sy_shim_cycles(sy_shim_t *shim)
{
    (void)shim;
    return DWT->CYCCNT;
}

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

/* Create the lock and the adapter once, from whichever task comes first. */
static void sharedInit(void)
{
    taskENTER_CRITICAL();
    if (!g_ready) {
        g_shim.lock = xSemaphoreCreateMutexStatic(&g_shim.lock_buffer);
        sy_adapter_init(&g_app, &g_shim);
        g_ready = 1;
    }
    taskEXIT_CRITICAL();
}

static float stateYaw(const state_t *state)
{
    return state->attitude.yaw * SY_APP_DEG2RAD;
}

static void writeCommand(control_t *control)
{
    control->thrustSi = g_app.ctl.thrust_n;
    control->torqueX = g_app.ctl.torque_n_m[0];
    control->torqueY = g_app.ctl.torque_n_m[1];
    control->torqueZ = g_app.ctl.torque_n_m[2];
}

static void stopMotors(control_t *control)
{
    control->thrustSi = 0.0f;
    control->torqueX = 0.0f;
    control->torqueY = 0.0f;
    control->torqueZ = 0.0f;
}

/* Fill the core's input from the firmware's state, sensors and setpoint (not its
 * time or obstacles: sy_adapter_fly sets them). Returns false for a setpoint this
 * controller does not fly. */
static bool fillInput(sy_controller_input_t *in, const setpoint_t *sp, const sensorData_t *sensors,
                      const state_t *state)
{
    if (sp->mode.z == modeDisable || sp->mode.x == modeDisable || sp->mode.y == modeDisable) {
        return false;
    }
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
        const float yaw = stateYaw(state);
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

/* ---- controller (stabilizer task) ---- */

void controllerOutOfTreeInit(void)
{
    sharedInit();
    cycleCounterEnable();
    /* a controller switch (stabilizer.controller) re-runs this: the params stay */
    sy_adapter_controller_init(&g_app);
}

bool controllerOutOfTreeTest(void)
{
    /* The defaults must pass the core's own checks: one hover step. */
    return g_ready && sy_adapter_controller_test(&g_app);
}

void controllerOutOfTree(control_t *control, const setpoint_t *setpoint,
                         const sensorData_t *sensors, const state_t *state,
                         const stabilizerStep_t stabilizerStep)
{
    control->controlMode = controlModeForceTorque;
    if (!RATE_DO_EXECUTE(SY_APP_RATE_HZ, stabilizerStep)) {
        /* hold the 500 Hz command on the odd ticks; a zero-thrust setpoint
         * stops the motors at once */
        if (g_ready && g_app.ctl.running && setpoint->mode.z != modeDisable) {
            writeCommand(control);
        } else {
            stopMotors(control);
        }
        return;
    }
    if (!g_ready) {
        stopMotors(control);
        return;
    }
    g_app.diag.acc_z_m_s2 = (sensors->acc.z) * SY_ADAPTER_G_M_S2;
    const float t_s = nowSeconds();
    if (!fillInput(&g_app.ctl.input, setpoint, sensors, state)) {
        /* zero-thrust / unsupported setpoint: motors off, fresh state, replay */
        sy_adapter_idle(&g_app, stateYaw(state));
        stopMotors(control);
        return;
    }
    sy_adapter_fly(&g_app, t_s);
    writeCommand(control);
}

/* ---- app task ---- */

static void sendPacket(uint8_t *buf, int len)
{
    if (len > 0) {
        (void)appchannelSendDataPacket(buf, (size_t)len); /* drops if the queue is full */
    }
}

void appMain(void)
{
    uint8_t rx[SY_APPCHANNEL_MTU];
    uint8_t tx[SY_APPCHANNEL_MTU];
    TickType_t last_stats = xTaskGetTickCount();
    TickType_t last_telemetry = last_stats;

    sharedInit();
    DEBUG_PRINT("safeyaw app ready (select with stabilizer.controller = 6)\n");

    while (1) {
        /* replay_mode is one aligned word: a stale read only delays the switch */
        const int wait_ms = g_app.protocol.replay_mode ? 1 : SY_APP_RX_WAIT_MS;
        size_t n = appchannelReceiveDataPacket(rx, sizeof(rx), wait_ms);
        if (n > 0) {
            sendPacket(tx,
                       sy_adapter_receive(&g_app, rx, (int)n, nowSeconds(), tx, (int)sizeof(tx)));
        }
        sendPacket(tx, sy_adapter_replay_packet(&g_app, tx, (int)sizeof(tx)));
        sy_adapter_apply_track_timeout(&g_app);
        const TickType_t now = xTaskGetTickCount();
        if (g_app.cfg.telemetry_ms > 0 && (now - last_telemetry) >= M2T(g_app.cfg.telemetry_ms)) {
            last_telemetry = now;
            sendPacket(tx, sy_adapter_telemetry_packet(&g_app, tx, (int)sizeof(tx)));
        }
        if ((now - last_stats) >= M2T(SY_ADAPTER_STATS_MS)) {
            last_stats = now;
            sy_adapter_update_stats(&g_app);
        }
    }
}

/* ---- params and logs: group + name <= 24 characters (tests/test_app.py) ---- */

/* Yaw reference (safety-aware perception, Section III) and its baselines. */
PARAM_GROUP_START(syYaw)
/** @brief yaw method: 0 safety-aware, 1 fixed, 2 look-ahead, 3 nearest, 4 safety-aware-explore */
PARAM_ADD(PARAM_INT32, method, &g_app.ctl.user.yaw_method)
/** @brief alpha_obs: nominal risk peak height [density units] */
PARAM_ADD(PARAM_FLOAT, alphaObs, &g_app.ctl.user.perception.alpha_obs)
/** @brief gamma: risk decay rate (eq. Peak) [1/(m/s^2)] */
PARAM_ADD(PARAM_FLOAT, gamma, &g_app.ctl.user.perception.gamma)
/** @brief beta_obs: nominal dissipation (eq. Dissipation) [1/m^2] */
PARAM_ADD(PARAM_FLOAT, betaObs, &g_app.ctl.user.perception.beta_obs)
/** @brief lambda: confidence decay rate [1/s] */
PARAM_ADD(PARAM_FLOAT, lambda, &g_app.ctl.user.perception.lambda_per_s)
/** @brief sigma: camera FOV half-angle [rad] */
PARAM_ADD(PARAM_FLOAT, sigma, &g_app.ctl.user.perception.sensor.half_fov_rad)
/** @brief kappa: quality fall-off angle, >= sigma [rad] */
PARAM_ADD(PARAM_FLOAT, kappa, &g_app.ctl.user.perception.sensor.kappa_rad)
/** @brief rho: sensor range [m] */
PARAM_ADD(PARAM_FLOAT, rho, &g_app.ctl.user.perception.sensor.range_m)
/** @brief quality function: 0 cosine, 1 binary */
PARAM_ADD(PARAM_INT32, quality, &g_app.ctl.user.perception.sensor.quality)
/** @brief epsilon: yaw rate penalty weight [Gamma units/rad^2] */
PARAM_ADD(PARAM_FLOAT, epsilon, &g_app.ctl.user.perception.search.penalty)
/** @brief yaw search increment (0.5 deg multiple dividing 360 deg) [rad] */
PARAM_ADD(PARAM_FLOAT, increment, &g_app.ctl.user.perception.search.increment_rad)
/** @brief H(theta) sampling step [rad] */
PARAM_ADD(PARAM_FLOAT, hStep, &g_app.ctl.user.perception.search.h_step_rad)
/** @brief grid maxima refined per step */
PARAM_ADD(PARAM_INT32, maxCand, &g_app.ctl.user.perception.search.max_candidates)
/** @brief yaw of the fixed method without a setpoint yaw [rad] */
PARAM_ADD(PARAM_FLOAT, fixedYaw, &g_app.ctl.user.fixed_yaw_rad)
/** @brief look-ahead holds the yaw below this reference speed [m/s] */
PARAM_ADD(PARAM_FLOAT, laMinSpeed, &g_app.ctl.user.look_ahead_min_speed_m_s)
/** @brief yaw shaping (ours): 1 the attitude follows psi_cmd, 0 psi_d (the paper) */
PARAM_ADD(PARAM_INT32, shape, &g_app.ctl.user.yaw_shaping)
/** @brief yaw shaping rate limit, (0, 100] [rad/s] */
PARAM_ADD(PARAM_FLOAT, rateMax, &g_app.ctl.user.yaw_rate_max_rad_s)
/** @brief yaw shaping acceleration limit, (0, 1e4] [rad/s^2] */
PARAM_ADD(PARAM_FLOAT, accMax, &g_app.ctl.user.yaw_accel_max_rad_s2)
/** @brief method 4 (ours): speed bound of obstacles not yet seen, [0, 100] [m/s] */
PARAM_ADD(PARAM_FLOAT, exploreV, &g_app.ctl.user.explore_speed_m_s)
/** @brief method 4 (ours): radius of such an obstacle, [0, 10] [m] */
PARAM_ADD(PARAM_FLOAT, exploreR, &g_app.ctl.user.explore_radius_m)
PARAM_GROUP_STOP(syYaw)

/* Safety filter: CBF rows and the CLF-CBF-QP (eq. QPFilter). */
PARAM_GROUP_START(syQp)
/** @brief safety filter: 1 CLF-CBF-QP on, 0 off (mu = clipped mu_d) */
PARAM_ADD(PARAM_INT32, filter, &g_app.ctl.user.safety_filter)
/** @brief zeta of eq. CBF, >= 1 */
PARAM_ADD(PARAM_FLOAT, zeta, &g_app.ctl.user.cbf_zeta)
/** @brief omega_n of eq. CBF [rad/s] */
PARAM_ADD(PARAM_FLOAT, omegaN, &g_app.ctl.user.cbf_omega_n_rad_s)
/** @brief ours: 1 barriers assume an obstacle may reverse unseen, 0 the paper's CBF */
PARAM_ADD(PARAM_INT32, reversal, &g_app.ctl.user.cbf_reversal)
/** @brief ours: 1 the floor barrier bounds mu_z from below (never past the nominal), 0 off */
PARAM_ADD(PARAM_INT32, floor, &g_app.ctl.user.cbf_floor)
/** @brief the floor barrier's height [m] */
PARAM_ADD(PARAM_FLOAT, floorZ, &g_app.ctl.user.cbf_floor_m)
/** @brief R_k = safetyFactor (radius_k + uavRadius) */
PARAM_ADD(PARAM_FLOAT, safetyFactor, &g_app.ctl.user.safety_factor)
/** @brief radius of the sphere enclosing the UAV [m] */
PARAM_ADD(PARAM_FLOAT, uavRadius, &g_app.ctl.user.uav_radius_m)
/** @brief H_qp diagonal x [1/(m/s^2)^2] */
PARAM_ADD(PARAM_FLOAT, hX, &g_app.ctl.user.h_diag[0])
/** @brief H_qp diagonal y [1/(m/s^2)^2] */
PARAM_ADD(PARAM_FLOAT, hY, &g_app.ctl.user.h_diag[1])
/** @brief H_qp diagonal z [1/(m/s^2)^2] */
PARAM_ADD(PARAM_FLOAT, hZ, &g_app.ctl.user.h_diag[2])
/** @brief xi: CLF slack weight [1/(V/s)^2] */
PARAM_ADD(PARAM_FLOAT, xi, &g_app.ctl.user.xi)
/** @brief CLF decay rate c [1/s] */
PARAM_ADD(PARAM_FLOAT, clfRate, &g_app.ctl.user.clf.rate_per_s)
/** @brief active-set iterations per phase */
PARAM_ADD(PARAM_INT32, maxIter, &g_app.ctl.user.qp.max_iter)
/** @brief box lower bound of mu, x/y [m/s^2] */
PARAM_ADD(PARAM_FLOAT, muMinX, &g_app.ctl.user.mu_min_m_s2[0])
PARAM_ADD(PARAM_FLOAT, muMinY, &g_app.ctl.user.mu_min_m_s2[1])
PARAM_ADD(PARAM_FLOAT, muMinZ, &g_app.ctl.user.mu_min_m_s2[2])
/** @brief box upper bound of mu [m/s^2] */
PARAM_ADD(PARAM_FLOAT, muMaxX, &g_app.ctl.user.mu_max_m_s2[0])
PARAM_ADD(PARAM_FLOAT, muMaxY, &g_app.ctl.user.mu_max_m_s2[1])
PARAM_ADD(PARAM_FLOAT, muMaxZ, &g_app.ctl.user.mu_max_m_s2[2])
PARAM_GROUP_STOP(syQp)

/* Vehicle and attitude law. */
PARAM_GROUP_START(syCtl)
/** @brief vehicle mass [kg] */
PARAM_ADD(PARAM_FLOAT, mass, &g_app.ctl.user.thrust.mass_kg)
/** @brief largest tilt [rad] */
PARAM_ADD(PARAM_FLOAT, tiltMax, &g_app.ctl.user.thrust.tilt_max_rad)
/** @brief k_q: roll/pitch quaternion error gain [1/s^2] */
PARAM_ADD(PARAM_FLOAT, kq, &g_app.ctl.user.attitude.k_q_per_s2)
/** @brief k_omega: roll/pitch rate error gain [1/s] */
PARAM_ADD(PARAM_FLOAT, kw, &g_app.ctl.user.attitude.k_w_per_s)
/** @brief k_q of the yaw axis [1/s^2] */
PARAM_ADD(PARAM_FLOAT, kqYaw, &g_app.ctl.user.attitude.k_q_yaw_per_s2)
/** @brief k_omega of the yaw axis [1/s] */
PARAM_ADD(PARAM_FLOAT, kwYaw, &g_app.ctl.user.attitude.k_w_yaw_per_s)
/** @brief app-channel telemetry period, 0 = off [ms] */
PARAM_ADD(PARAM_UINT16, telemMs, &g_app.cfg.telemetry_ms)
/** @brief obstacle tracks unseen longer than this are dropped, (0, 1e4] [s] */
PARAM_ADD(PARAM_FLOAT, trkTimeout, &g_app.cfg.track_timeout_s)
PARAM_GROUP_STOP(syCtl)

LOG_GROUP_START(syYaw)
/** @brief desired yaw psi_d [rad] */
LOG_ADD(LOG_FLOAT, psiD, &g_app.diag.psi_d_rad)
/** @brief shaped yaw psi_cmd the attitude target uses [rad] */
LOG_ADD(LOG_FLOAT, psiCmd, &g_app.diag.psi_cmd_rad)
/** @brief Gamma_max on the search grid */
LOG_ADD(LOG_FLOAT, gammaMax, &g_app.diag.gamma_max)
LOG_GROUP_STOP(syYaw)

LOG_GROUP_START(syQp)
/** @brief QP status (sy_status_t) */
LOG_ADD(LOG_INT32, status, &g_app.diag.qp_status)
/** @brief CLF slack delta [V/s] */
LOG_ADD(LOG_FLOAT, delta, &g_app.diag.delta)
/** @brief min_k h_k at the new mu [m/s^2] (FLT_MAX without obstacles) */
LOG_ADD(LOG_FLOAT, minH, &g_app.diag.min_h_m_s2)
/** @brief CBF relaxation of the infeasible fallback [m/s^2] */
LOG_ADD(LOG_FLOAT, relax, &g_app.diag.cbf_relax)
/** @brief active-set iterations */
LOG_ADD(LOG_INT32, iters, &g_app.diag.qp_iterations)
/** @brief tracks used by the step */
LOG_ADD(LOG_INT32, nTracks, &g_app.diag.n_tracks)
LOG_GROUP_STOP(syQp)

LOG_GROUP_START(syTime)
/** @brief compute time of the latest step [us] */
LOG_ADD(LOG_UINT32, us, &g_app.diag.us)
/** @brief p50 / p99 / max over the last 256 steps [us] */
LOG_ADD(LOG_UINT32, usP50, &g_app.diag.us_p50)
LOG_ADD(LOG_UINT32, usP99, &g_app.diag.us_p99)
LOG_ADD(LOG_UINT32, usMax, &g_app.diag.us_max)
/** @brief compute time of the latest step [DWT cycles, 168 MHz] */
LOG_ADD(LOG_UINT32, cyc, &g_app.diag.cycles)
/** @brief p50 / p99 / max over the last 256 steps [cycles] */
LOG_ADD(LOG_UINT32, cycP50, &g_app.diag.cyc_p50)
LOG_ADD(LOG_UINT32, cycP99, &g_app.diag.cyc_p99)
LOG_ADD(LOG_UINT32, cycMax, &g_app.diag.cyc_max)
LOG_GROUP_STOP(syTime)

LOG_GROUP_START(syApp)
/** @brief return value of the latest step (sy_status_t) */
LOG_ADD(LOG_INT32, status, &g_app.diag.status)
/** @brief failed steps (held or motors off) */
LOG_ADD(LOG_UINT32, stepErr, &g_app.diag.step_err)
/** @brief param sets the core rejected (reverted) */
LOG_ADD(LOG_UINT32, paramRej, &g_app.diag.param_rej)
/** @brief steps that reused the previous track prediction */
LOG_ADD(LOG_UINT32, lockMiss, &g_app.diag.lock_miss)
/** @brief app-channel packets accepted / rejected */
LOG_ADD(LOG_UINT32, rxOk, &g_app.diag.rx_ok)
LOG_ADD(LOG_UINT32, rxBad, &g_app.diag.rx_bad)
/** @brief measured specific force z [m/s^2] */
LOG_ADD(LOG_FLOAT, accZ, &g_app.diag.acc_z_m_s2)
LOG_GROUP_STOP(syApp)
