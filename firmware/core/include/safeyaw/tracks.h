/* Obstacle-track table: detections in, predicted obstacles (and tau_k for
 * eq. Dissipation) out. World frame (z up), SI units, float32.
 *
 * Table: SY_MAX_OBSTACLES slots in a caller-owned sy_tracks_t. A slot is live
 * while valid != 0. An id has at most one slot. A detection of a new id takes
 * the first free slot; a slot is free when it is invalid or when its track is
 * expired (unseen longer than timeout_s at the update time). A full table
 * rejects the detection with SY_ERR_COUNT.
 *
 * Filter (params.filter): SY_TRACK_FILTER_ALPHA_BETA (the rules below) or
 * SY_TRACK_FILTER_KALMAN (after them). Per track, per axis; z = detected
 * position, t = detection time, dt = t - last_seen of the track, x, v = the
 * track's estimates.
 *
 * Alpha-beta:
 *  1. first sighting (new id, or an expired track of that id):
 *       x = z; v = measured velocity if supplied, else 0; sightings = 1.
 *  2. a detection with a measured velocity v_z (has_velocity != 0):
 *       x = z, v = v_z (a measured state overrides the estimate).
 *  3. otherwise, if dt < min_dt_s or dt = 0: x = x + gain_pos (z - x) ("same instant";
 *     v kept, the sighting is not counted for the velocity).
 *  4. otherwise, the second position-only sighting of a track that has no
 *     velocity yet (two-point start): v = (z - x) / dt, x = z.
 *  5. otherwise alpha-beta: x_p = x + v dt, e = z - x_p,
 *       x = x_p + gain_pos e, v = v + (gain_vel / dt) e.
 *  Afterwards |v| (3-D norm) is capped at max_speed_m_s by scaling
 *  (status SY_CLAMPED if |v| exceeded max_speed_m_s (1 + 8 FLT_EPSILON), so a
 *  velocity kept at the cap is not reported again), and each position component is clamped to
 *  [-SY_DISTANCE_MAX_M, SY_DISTANCE_MAX_M] (no status: only the filter's
 *  overshoot can reach past it). The radius is the latest detection's.
 *
 * Kalman (constant velocity with white acceleration noise, one filter per axis
 * on [x, v] with covariance P = [[pp, pv], [pv, vv]]; derivation in
 * docs/tracks.md; sigma_a = accel_std_m_s2, R = meas_std_m^2, V =
 * max_speed_m_s^2):
 *  1. first sighting: x = z, pp = R, pv = 0; v = measured velocity with vv = R
 *     (1/s^2) if supplied, else v = 0 with vv = V (any speed up to the cap).
 *  2. a detection with a measured velocity: x = z, v = v_z, P as in 1.
 *  3. otherwise predict over dt (dt = 0 when dt < max(min_dt_s,
 *     SY_TRACK_KALMAN_MIN_DT_S): an update without prediction): x_p = x + v dt, pp += 2 dt pv +
 * dt^2 vv + q11, pv += dt vv
 *     + q12, vv += q22 with q11 = sigma_a^2 dt^4 / 4, q12 = sigma_a^2 dt^3 / 2,
 *     q22 = sigma_a^2 dt^2 (the acceleration held over dt).
 *     Innovation e = z - x_p, S = pp + R, and the manoeuvre test: if dt > 0
 *     and the sum over the axes of e^2 / S exceeds gate_nis (a bounce, a turn:
 *     what constant velocity cannot explain), restart from the last two
 *     detections z' (at last_seen) and z: x = z, v = (z - z') / dt, pp = R,
 *     pv = R / dt, vv = 2 R / dt^2 (the two-point estimate's covariance).
 *     Otherwise update: K_p = pp / S, K_v = pv / S, x = x_p + K_p e, v += K_v e,
 *     vv -= K_v pv, pv *= R / S, pp *= R / S (= 1 - K_p; pp, vv floored at 0
 *     and |pv| <= sqrt(pp vv) against float32 rounding).
 *  The speed cap and the position clamp are those of the alpha-beta filter.
 *
 * Acceleration: none is estimated (constant-velocity model, as the
 * paper's obstacles); accel_m_s2 is 0 in the tracks and the prediction reports
 * 0, which the controller takes as such.
 *
 * Prediction at time t (sy_tracks_predict): tau = t - last_seen,
 * position x + v tau, velocity v (constant velocity while unseen), and with the
 * Kalman filter the predicted position variance pp + 2 tau pv + tau^2 vv +
 * sigma_a^2 tau^4 / 4 of axis x (the axes share one covariance: the same R, Q
 * and updates; sy_tracks_check tests it), 0 with the alpha-beta filter. Tracks with
 * tau > timeout_s are left out (and freed by the next sy_tracks_update). If
 * t < last_seen (a detection stamped after the controller read its clock),
 * that track is reported at its last sighting with tau = 0 and the status is
 * SY_CLAMPED.
 *
 * Time: every t_s is on one monotonic clock [s], in [0, SY_TRACK_TIME_MAX_S].
 * sy_tracks_update rejects (SY_ERR_RANGE) an update time before the latest
 * update time, a detection time after the update time, and a detection older
 * than the last sighting of its (unexpired) track. float32 seconds resolve
 * about 0.5 ms after 1 h and 8 ms after 1 day: restart the clock per flight.
 *
 * Errors (< 0) leave the table unchanged.
 */
#ifndef SAFEYAW_TRACKS_H
#define SAFEYAW_TRACKS_H

#include "safeyaw/config.h"
#include "safeyaw/status.h"

#define SY_TRACK_ID_MAX         65535  /* ids are 16-bit on the app channel */
#define SY_TRACK_TIME_MAX_S     1.0e6f /* largest time accepted [s] (about 11.6 days) */
#define SY_TRACK_SPEED_MAX_MPS  1e3f   /* largest measured speed or max_speed_m_s accepted [m/s] */
#define SY_TRACK_TIMEOUT_MAX_S  1e4f   /* largest timeout_s accepted [s] */
#define SY_TRACK_SPEED_MIN_MPS  1e-3f  /* smallest max_speed_m_s accepted [m/s] */
#define SY_TRACK_MEAS_STD_MIN_M 1e-4f  /* smallest meas_std_m accepted (R >= 1e-8 m^2) [m] */
#define SY_TRACK_KALMAN_MIN_DT_S                                                                   \
    1e-4f                            /* Kalman: shorter intervals update without a                 \
                                        prediction, whatever min_dt_s [s] */
#define SY_TRACK_ACCEL_MAX_MPS2 1e3f /* largest accel_std_m_s2 accepted [m/s^2] */
#define SY_TRACK_GATE_MAX       1e6f /* largest gate_nis accepted [-] */

/* SY_CDEF_BEGIN */
typedef enum {
    SY_TRACK_FILTER_ALPHA_BETA = 0, /* fixed-gain alpha-beta filter */
    SY_TRACK_FILTER_KALMAN = 1      /* constant-velocity Kalman filter with a manoeuvre test */
} sy_track_filter_t;

typedef struct {
    float
        timeout_s; /* tracks unseen longer than this are dropped, (0, SY_TRACK_TIMEOUT_MAX_S] [s] */
    float gain_pos;       /* alpha-beta position gain, (0, 1] [-] */
    float gain_vel;       /* alpha-beta velocity gain, [0, 4 - 2 gain_pos) (stable) [-] */
    float min_dt_s;       /* sightings closer than this do not update the velocity, [0, 1] [s] */
    float max_speed_m_s;  /* cap of the estimated speed |v|, [SY_TRACK_SPEED_MIN_MPS,
                             SY_TRACK_SPEED_MAX_MPS] [m/s] */
    int filter;           /* sy_track_filter_t */
    float accel_std_m_s2; /* Kalman: std of the obstacles' acceleration (process noise),
                             [0, SY_TRACK_ACCEL_MAX_MPS2] [m/s^2] */
    float meas_std_m;     /* Kalman: std of a detected position, [SY_TRACK_MEAS_STD_MIN_M, 1]
                             [m] */
    float gate_nis;       /* Kalman: manoeuvre test on the normalised innovation squared
                             (3 axes), (0, SY_TRACK_GATE_MAX] [-] */
} sy_tracks_params_t;

typedef struct {
    int id;                /* obstacle id, [0, SY_TRACK_ID_MAX] [-] */
    float position_m[3];   /* measured centre, |each| <= SY_DISTANCE_MAX_M [m] */
    float velocity_m_s[3]; /* measured velocity, used iff has_velocity != 0, |v| <=
                              SY_TRACK_SPEED_MAX_MPS [m/s] */
    int has_velocity;      /* 0: velocity_m_s ignored and estimated by the filter [-] */
    float radius_m;        /* obstacle radius, [0, SY_DISTANCE_MAX_M] [m] */
    float t_s;             /* time of the observation, [0, update time] [s] */
} sy_detection_t;

typedef struct {
    int valid;             /* 1: slot in use, 0: free [-] */
    int id;                /* obstacle id, [0, SY_TRACK_ID_MAX] [-] */
    int sightings;         /* detections that built the velocity estimate (saturates at 1000) [-] */
    int has_velocity;      /* 1: velocity_m_s is an estimate or a measurement, 0: still 0 [-] */
    float position_m[3];   /* position estimate at last_seen_s [m] */
    float velocity_m_s[3]; /* velocity estimate [m/s] */
    float accel_m_s2[3];   /* acceleration estimate, 0: none is estimated [m/s^2] */
    float radius_m;        /* latest detected radius [m] */
    float last_seen_s;     /* time of the latest detection [s] */
    float var_pos_m2[3];   /* Kalman: pp per axis, position variance at last_seen_s [m^2] */
    float cov_pos_vel_m2_s[3]; /* Kalman: pv per axis [m^2/s] */
    float var_vel_m2_s2[3];    /* Kalman: vv per axis, velocity variance [m^2/s^2] */
    int manoeuvres;            /* Kalman: detections that failed the manoeuvre test
                                  (saturates at 1000) [-] */
    float last_meas_m[3];      /* the latest detected position (the manoeuvre restart's
                                  first point) [m] */
} sy_track_t;

typedef struct {
    sy_tracks_params_t params;          /* copied by sy_tracks_init */
    int count;                          /* valid slots (expired ones included until freed) [-] */
    float now_s;                        /* latest update time, -1 before the first [s] */
    sy_track_t track[SY_MAX_OBSTACLES]; /* the slots */
} sy_tracks_t;

/* What the controller step consumes: the live tracks predicted to one time. */
typedef struct {
    int count;                               /* obstacles, [0, SY_MAX_OBSTACLES] [-] */
    int id[SY_MAX_OBSTACLES];                /* track ids [-] */
    float position_m[SY_MAX_OBSTACLES][3];   /* predicted centre r_c [m] */
    float velocity_m_s[SY_MAX_OBSTACLES][3]; /* predicted velocity v_c [m/s] */
    float accel_m_s2[SY_MAX_OBSTACLES][3];   /* acceleration a_c (0: none is estimated) [m/s^2] */
    float radius_m[SY_MAX_OBSTACLES];        /* obstacle radius [m] */
    float tau_s[SY_MAX_OBSTACLES]; /* tau_k: time since last seen, >= 0 (eq. Dissipation) [s] */
    float position_var_m2[SY_MAX_OBSTACLES]; /* variance of the predicted centre per axis
                                                at tau (Kalman; 0 for alpha-beta tracks),
                                                >= 0 [m^2] */
} sy_obstacle_set_t;

/* timeout 1.0 s, gain_pos 0.7, gain_vel 0.35 (about the critically damped
 * alpha^2 / (2 - alpha) = 0.377), min_dt 1 ms, max_speed 10 m/s (chosen
 * here: several times the paper's obstacle speeds), filter alpha-beta;
 * Kalman: accel_std 0.25 m/s^2, meas_std 0.02 m, gate_nis 11.34 (the reasons
 * are in docs/tracks.md). */
sy_tracks_params_t sy_tracks_params_default(void);
/* Empty table with a copy of the params. SY_ERR_NULL, SY_ERR_NONFINITE,
 * SY_ERR_RANGE (params outside the ranges above; table unchanged). */
sy_status_t sy_tracks_init(sy_tracks_t *tracks, const sy_tracks_params_t *params);
/* Feed one detection at update time t_s (filter above). SY_OK, SY_CLAMPED
 * (speed capped), or SY_ERR_NULL, SY_ERR_NONFINITE, SY_ERR_RANGE (bad id,
 * bounds or time order, see above), SY_ERR_COUNT (table full). Tracks
 * expired at t_s are freed on success. */
sy_status_t sy_tracks_update(sy_tracks_t *tracks, const sy_detection_t *detection, float t_s);
/* Live tracks predicted to t_s (see above), in slot order. SY_OK, SY_CLAMPED
 * (some t_s < last_seen), SY_ERR_NULL, SY_ERR_NONFINITE, SY_ERR_RANGE (t_s
 * outside [0, SY_TRACK_TIME_MAX_S] or the table is corrupt; out unchanged). */
sy_status_t sy_tracks_predict(const sy_tracks_t *tracks, float t_s, sy_obstacle_set_t *out);
/* Free the slot of id. Removing an absent id is SY_OK (idempotent);
 * SY_ERR_RANGE for an id outside [0, SY_TRACK_ID_MAX]. */
sy_status_t sy_tracks_remove(sy_tracks_t *tracks, int id);
/* Free every slot; params and now_s are kept. */
sy_status_t sy_tracks_clear(sy_tracks_t *tracks);
/* 1 if the table is consistent (params in range, count matches the valid
 * slots, ids unique and in range, values finite and within bounds), else 0.
 * For tests and the fuzzer; NULL gives 0. */
int sy_tracks_check(const sy_tracks_t *tracks);
/* SY_CDEF_END */

#endif /* SAFEYAW_TRACKS_H */
