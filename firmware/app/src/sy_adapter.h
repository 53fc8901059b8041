/* The firmware-independent part of the Crazyflie app: one implementation that the
 * firmware (safeyaw_app.c, the thin glue) and the host's udp fake
 * (safeyaw.cf.fake, through cffi) both run.
 *
 * What it owns: the param staging (the PARAM targets `ctl.user` against the last set
 * the core accepted, `ctl.active`), the flown step (tracks predicted under a
 * non-blocking lock, sy_controller_step with the staged params, the hold of the last
 * command after a failed step), the diagnostics the LOG entries read, the timing
 * window and its percentiles, the app-channel handling (sy_protocol_handle and its
 * ACK), the TELEMETRY and REPLAY_RESULT framing, the replayed steps of hardware in the
 * loop and the tracks' timeout param. Where it runs (tasks, the lock primitive, the
 * clocks, the radio) is the platform's: the adapter calls only the four shim
 * functions below, and returns every packet to its caller to send.
 *
 * Sharing between the two firmware tasks: the stabilizer task calls
 * sy_adapter_fly / sy_adapter_idle (and sy_adapter_controller_init), the app task
 * everything under "app task". `tracks`, `protocol`, `telemetry` and the posted
 * replay result are shared and touched only under the shim lock. The stabilizer only
 * tries it (SY_SHIM_NO_WAIT): if the app task holds it, the step reuses the previous
 * prediction and counts diag.lock_miss. The rest is owned by one task; the LOG
 * entries read diag (aligned words) and the PARAM targets are written one aligned
 * word at a time by the param task.
 */
#ifndef SAFEYAW_SY_ADAPTER_H
#define SAFEYAW_SY_ADAPTER_H

#include <stdint.h>

#include "safeyaw/controller.h"
#include "safeyaw/protocol.h"
#include "safeyaw/tracks.h"

#define SY_ADAPTER_RATE_HZ    500   /* controller step rate [Hz] */
#define SY_ADAPTER_HOLD_STEPS 25    /* steps a failed step holds the last command (50 ms) */
#define SY_ADAPTER_WINDOW     256   /* timing window, steps (0.512 s at 500 Hz) */
#define SY_ADAPTER_STATS_MS   100   /* percentile refresh period [ms] */
#define SY_ADAPTER_G_M_S2     9.81f /* g for the acc log, as the core's thrust params */

/* SY_CDEF_BEGIN */
/* The platform's lock, clocks and state behind them (opaque to the adapter). */
typedef struct sy_shim sy_shim_t;

enum { SY_SHIM_NO_WAIT = 0, SY_SHIM_WAIT = 1 };

/* Diagnostics: what the LOG entries read (every field one aligned word). */
typedef struct {
    float psi_d_rad;   /* desired yaw of the latest good step [rad] */
    float psi_cmd_rad; /* shaped yaw the attitude target uses [rad] */
    float gamma_max;   /* Gamma_max on the search grid */
    float delta;       /* CLF slack [V/s] */
    float min_h_m_s2;  /* min_k h_k at the new mu [m/s^2] */
    float cbf_relax;   /* CBF relaxation of the infeasible fallback [m/s^2] */
    float acc_z_m_s2;  /* measured specific force z [m/s^2] */
    int32_t qp_status;
    int32_t status; /* return value of the latest step */
    int32_t qp_iterations;
    int32_t n_tracks;
    uint32_t lock_miss; /* steps that reused the previous prediction */
    uint32_t param_rej; /* param sets refused (reverted) */
    uint32_t step_err;  /* failed steps */
    uint32_t rx_ok;     /* app-channel packets accepted */
    uint32_t rx_bad;    /* app-channel packets rejected */
    uint32_t us;        /* compute time of the latest step [us] */
    uint32_t cycles;    /* same in the platform's cycle counter [cycles] */
    uint32_t us_p50, us_p99, us_max;
    uint32_t cyc_p50, cyc_p99, cyc_max;
} sy_adapter_diag_t;

/* What the stabilizer task owns (the PARAM targets `user` are written by the
 * param task). */
typedef struct {
    sy_controller_params_t user;   /* PARAM targets */
    sy_controller_params_t active; /* last set the core accepted */
    sy_controller_state_t state;
    sy_controller_work_t work; /* scratch */
    sy_controller_input_t input;
    sy_controller_output_t out;
    float thrust_n;      /* command of the latest good step, held [N] */
    float torque_n_m[3]; /* [N m] */
    int running;         /* 1 while flying a position/velocity setpoint */
    int fail_run;        /* consecutive failed steps */
} sy_adapter_ctl_t;

typedef struct {
    uint16_t telemetry_ms; /* telemetry period, 0 = off [ms] */
    float track_timeout_s; /* PARAM target of the tracks' timeout_s [s] */
} sy_adapter_cfg_t;

typedef struct {
    sy_shim_t *shim;
    sy_adapter_ctl_t ctl;
    sy_adapter_cfg_t cfg;
    sy_adapter_diag_t diag;
    /* shared, under the shim lock */
    sy_tracks_t tracks;
    sy_protocol_state_t protocol;
    sy_msg_telemetry_t telemetry;         /* snapshot taken by the latest step */
    sy_msg_replay_result_t replay_result; /* posted by the stabilizer */
    int replay_result_ready;              /* 1 until the app task framed it */
    /* timing window: written by the stabilizer, summarised by the app task */
    uint32_t timing_us[SY_ADAPTER_WINDOW];
    uint32_t timing_cycles[SY_ADAPTER_WINDOW];
    volatile uint32_t timing_count; /* samples written (wraps) */
    uint32_t timing_scratch[SY_ADAPTER_WINDOW];
    /* replayed steps: the stabilizer's own state, step and result */
    sy_controller_state_t replay_state;
    sy_msg_replay_step_t replay_step;
    sy_msg_replay_result_t replay_own;
    int replay_owed; /* 1: computed, not yet posted */
    int reply_seq;   /* sequence number of the next packet the app sends */
} sy_adapter_t;

/* The shim, defined once per platform (firmware: safeyaw_app.c; host:
 * firmware/app/host/sy_shim_host.c). lock returns 1 when taken: SY_SHIM_NO_WAIT
 * never blocks, SY_SHIM_WAIT waits a bounded time. time_us: the platform's
 * microsecond clock; cycles: its cycle counter (0 where there is none). */
int sy_shim_lock(sy_shim_t *shim, int wait);
void sy_shim_unlock(sy_shim_t *shim);
uint64_t sy_shim_time_us(sy_shim_t *shim);
uint32_t sy_shim_cycles(sy_shim_t *shim);

/* Everything to its boot value: default controller params (user = active), tracks
 * with their default params (cfg.track_timeout_s = their timeout), protocol state,
 * zero diagnostics and window, telemetry off. */
void sy_adapter_init(sy_adapter_t *a, sy_shim_t *shim);
/* controllerOutOfTreeInit: the input cleared, the state reset at yaw 0, not running
 * (the params stay, so a controller switch keeps the user's knobs). */
void sy_adapter_controller_init(sy_adapter_t *a);
/* controllerOutOfTreeTest: one hover step with the active params succeeds. */
int sy_adapter_controller_test(sy_adapter_t *a);
/* A fresh controller state at yaw_rad (0 when not finite or out of range). */
void sy_adapter_reset(sy_adapter_t *a, float yaw_rad);

/* ---- stabilizer task ---- */
/* One flown 500 Hz step: ctl.input holds the platform's state and setpoint at time
 * t_s (its obstacles are filled here). Command in ctl.thrust_n / ctl.torque_n_m. */
void sy_adapter_fly(sy_adapter_t *a, float t_s);
/* A tick with the motors stopped (no or zero-thrust setpoint): command 0, state reset
 * at yaw_rad, and a pending replayed step runs. */
void sy_adapter_idle(sy_adapter_t *a, float yaw_rad);

/* ---- app task ---- */
/* One received app-channel packet of n bytes at now_s: decoded and applied
 * (sy_protocol_handle), counted in rx_ok / rx_bad. Returns the ACK's length in tx
 * (cap >= SY_APPCHANNEL_MTU), 0 when there is none to send. */
int sy_adapter_receive(sy_adapter_t *a, const uint8_t *rx, int n, float now_s, uint8_t *tx,
                       int cap);
/* The posted REPLAY_RESULT framed into tx (its length), or 0. */
int sy_adapter_replay_packet(sy_adapter_t *a, uint8_t *tx, int cap);
/* The TELEMETRY packet of the latest step framed into tx (its length), or 0. */
int sy_adapter_telemetry_packet(sy_adapter_t *a, uint8_t *tx, int cap);
/* A changed cfg.track_timeout_s into the table; an invalid one is reverted and
 * counted in diag.param_rej. */
void sy_adapter_apply_track_timeout(sy_adapter_t *a);
/* p50 / p99 / max of the latest min(count, SY_ADAPTER_WINDOW) samples into diag. */
void sy_adapter_update_stats(sy_adapter_t *a);
/* SY_CDEF_END */

#endif /* SAFEYAW_SY_ADAPTER_H */
