/* Obstacle-track table (see safeyaw/tracks.h for the filter and the rules). */
#include "safeyaw/tracks.h"

#include <math.h>
#include <stddef.h>

#define SY_TRACKS_SIGHTINGS_MAX 1000

static int sy_tracks_finite3(const float v[3])
{
    return isfinite(v[0]) && isfinite(v[1]) && isfinite(v[2]);
}

static int sy_tracks_within3(const float v[3], float bound)
{
    return fabsf(v[0]) <= bound && fabsf(v[1]) <= bound && fabsf(v[2]) <= bound;
}

static float sy_tracks_norm3(const float v[3])
{
    return sqrtf(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
}

static sy_status_t sy_tracks_check_params(const sy_tracks_params_t *p)
{
    if (!isfinite(p->timeout_s) || !isfinite(p->gain_pos) || !isfinite(p->gain_vel) ||
        !isfinite(p->min_dt_s) || !isfinite(p->max_speed_m_s) || !isfinite(p->accel_std_m_s2) ||
        !isfinite(p->meas_std_m) || !isfinite(p->gate_nis)) {
        return SY_ERR_NONFINITE;
    }
    if (!(p->timeout_s > 0.0f && p->timeout_s <= SY_TRACK_TIMEOUT_MAX_S) ||
        !(p->gain_pos > 0.0f && p->gain_pos <= 1.0f) ||
        !(p->gain_vel >= 0.0f && p->gain_vel < 4.0f - 2.0f * p->gain_pos) ||
        !(p->min_dt_s >= 0.0f && p->min_dt_s <= 1.0f) ||
        !(p->max_speed_m_s >= SY_TRACK_SPEED_MIN_MPS &&
          p->max_speed_m_s <= SY_TRACK_SPEED_MAX_MPS) ||
        !(p->filter == SY_TRACK_FILTER_ALPHA_BETA || p->filter == SY_TRACK_FILTER_KALMAN) ||
        !(p->accel_std_m_s2 >= 0.0f && p->accel_std_m_s2 <= SY_TRACK_ACCEL_MAX_MPS2) ||
        !(p->meas_std_m >= SY_TRACK_MEAS_STD_MIN_M && p->meas_std_m <= 1.0f) ||
        !(p->gate_nis > 0.0f && p->gate_nis <= SY_TRACK_GATE_MAX)) {
        return SY_ERR_RANGE;
    }
    return SY_OK;
}

static int sy_tracks_time_ok(float t_s)
{
    return t_s >= 0.0f && t_s <= SY_TRACK_TIME_MAX_S;
}

sy_tracks_params_t sy_tracks_params_default(void)
{
    sy_tracks_params_t p;
    p.timeout_s = 1.0f;
    p.gain_pos = 0.7f;
    p.gain_vel = 0.35f;
    p.min_dt_s = 1.0e-3f;
    p.max_speed_m_s = 10.0f;
    p.filter = SY_TRACK_FILTER_KALMAN;
    p.accel_std_m_s2 = 0.25f;
    p.meas_std_m = 0.02f;
    p.gate_nis = 11.34f;
    return p;
}

sy_status_t sy_tracks_init(sy_tracks_t *tracks, const sy_tracks_params_t *params)
{
    sy_status_t st;
    int i;
    if (tracks == NULL || params == NULL) {
        return SY_ERR_NULL;
    }
    st = sy_tracks_check_params(params);
    if (st != SY_OK) {
        return st;
    }
    tracks->params = *params;
    tracks->count = 0;
    tracks->now_s = -1.0f;
    for (i = 0; i < SY_MAX_OBSTACLES; ++i) {
        sy_track_t *tr = &tracks->track[i];
        int k;
        tr->valid = 0;
        tr->id = 0;
        tr->sightings = 0;
        tr->has_velocity = 0;
        for (k = 0; k < 3; ++k) {
            tr->position_m[k] = 0.0f;
            tr->velocity_m_s[k] = 0.0f;
            tr->accel_m_s2[k] = 0.0f;
            tr->var_pos_m2[k] = 0.0f;
            tr->cov_pos_vel_m2_s[k] = 0.0f;
            tr->var_vel_m2_s2[k] = 0.0f;
            tr->last_meas_m[k] = 0.0f;
        }
        tr->radius_m = 0.0f;
        tr->last_seen_s = 0.0f;
        tr->manoeuvres = 0;
    }
    return SY_OK;
}

static int sy_tracks_expired(const sy_tracks_t *tracks, const sy_track_t *tr, float t_s)
{
    return t_s - tr->last_seen_s > tracks->params.timeout_s;
}

static sy_status_t sy_tracks_check_detection(const sy_detection_t *d, float t_s)
{
    if (!sy_tracks_finite3(d->position_m) || !isfinite(d->radius_m) || !isfinite(d->t_s) ||
        (d->has_velocity && !sy_tracks_finite3(d->velocity_m_s))) {
        return SY_ERR_NONFINITE;
    }
    if (d->id < 0 || d->id > SY_TRACK_ID_MAX ||
        !sy_tracks_within3(d->position_m, SY_DISTANCE_MAX_M) ||
        !(d->radius_m >= 0.0f && d->radius_m <= SY_DISTANCE_MAX_M) || !sy_tracks_time_ok(d->t_s) ||
        d->t_s > t_s) {
        return SY_ERR_RANGE;
    }
    if (d->has_velocity && !(sy_tracks_norm3(d->velocity_m_s) <= SY_TRACK_SPEED_MAX_MPS)) {
        return SY_ERR_RANGE;
    }
    return SY_OK;
}

/* Kalman rules 1 and 2 of tracks.h: the state from the detection alone. */
static void sy_tracks_kalman_start(const sy_tracks_params_t *p, sy_track_t *tr,
                                   const sy_detection_t *d)
{
    const float r = p->meas_std_m * p->meas_std_m;
    const float vv = d->has_velocity ? r : p->max_speed_m_s * p->max_speed_m_s;
    int k;
    for (k = 0; k < 3; ++k) {
        tr->position_m[k] = d->position_m[k];
        tr->velocity_m_s[k] = d->has_velocity ? d->velocity_m_s[k] : 0.0f;
        tr->accel_m_s2[k] = 0.0f;
        tr->var_pos_m2[k] = r;
        tr->cov_pos_vel_m2_s[k] = 0.0f;
        tr->var_vel_m2_s2[k] = vv;
    }
}

/* Kalman rule 3 of tracks.h: predict over dt, the manoeuvre test, the update (or the
 * two-point restart). */
static void sy_tracks_kalman_update(const sy_tracks_params_t *p, sy_track_t *tr,
                                    const sy_detection_t *d, float dt)
{
    const float r = p->meas_std_m * p->meas_std_m;
    const float a2 = p->accel_std_m_s2 * p->accel_std_m_s2;
    const float dt2 = dt * dt;
    float xp[3], e[3], pp[3], pv[3], vv[3];
    float nis = 0.0f;
    int k;
    for (k = 0; k < 3; ++k) {
        xp[k] = tr->position_m[k] + tr->velocity_m_s[k] * dt;
        e[k] = d->position_m[k] - xp[k];
        pp[k] = tr->var_pos_m2[k] + 2.0f * dt * tr->cov_pos_vel_m2_s[k] +
                dt2 * tr->var_vel_m2_s2[k] + 0.25f * a2 * dt2 * dt2;
        pv[k] = tr->cov_pos_vel_m2_s[k] + dt * tr->var_vel_m2_s2[k] + 0.5f * a2 * dt2 * dt;
        vv[k] = tr->var_vel_m2_s2[k] + a2 * dt2;
        nis += e[k] * e[k] / (pp[k] + r);
    }
    if (dt > 0.0f && !(nis <= p->gate_nis)) {
        /* a manoeuvre: restart from the last two detections */
        for (k = 0; k < 3; ++k) {
            tr->velocity_m_s[k] = (d->position_m[k] - tr->last_meas_m[k]) / dt;
            tr->position_m[k] = d->position_m[k];
            tr->var_pos_m2[k] = r;
            tr->cov_pos_vel_m2_s[k] = r / dt;
            tr->var_vel_m2_s2[k] = 2.0f * r / dt2;
        }
        if (tr->manoeuvres < SY_TRACKS_SIGHTINGS_MAX) {
            tr->manoeuvres++;
        }
        return;
    }
    for (k = 0; k < 3; ++k) {
        const float s = pp[k] + r;
        const float kp = pp[k] / s;
        const float kv = pv[k] / s;
        float npp, nvv, npv, lim;
        tr->position_m[k] = xp[k] + kp * e[k];
        tr->velocity_m_s[k] += kv * e[k];
        /* 1 - K_p as r / s: no cancellation when pp >> r (a new track) */
        nvv = vv[k] - kv * pv[k];
        npv = pv[k] * (r / s);
        npp = pp[k] * (r / s);
        npp = npp > 0.0f ? npp : 0.0f;
        nvv = nvv > 0.0f ? nvv : 0.0f;
        lim = sqrtf(npp * nvv);
        npv = npv > lim ? lim : (npv < -lim ? -lim : npv);
        tr->var_pos_m2[k] = npp;
        tr->cov_pos_vel_m2_s[k] = npv;
        tr->var_vel_m2_s2[k] = nvv;
    }
}

/* One more sighting of the track, saturating at SY_TRACKS_SIGHTINGS_MAX. */
static void sy_tracks_count_sighting(sy_track_t *tr)
{
    if (tr->sightings < SY_TRACKS_SIGHTINGS_MAX) {
        tr->sightings++;
    }
}

/* The Kalman filter's fix of slot tr: a new track or a detection carrying
 * velocity (re)starts it, any other detection updates it. */
static void sy_tracks_kalman_fix(const sy_tracks_params_t *p, sy_track_t *tr,
                                 const sy_detection_t *d, int is_new)
{
    if (is_new || d->has_velocity) {
        sy_tracks_kalman_start(p, tr, d);
        tr->has_velocity = d->has_velocity ? 1 : 0;
        if (is_new) {
            tr->sightings = 1;
            tr->manoeuvres = 0;
        } else {
            sy_tracks_count_sighting(tr);
        }
    } else {
        float dt = d->t_s - tr->last_seen_s;
        if (dt < p->min_dt_s || !(dt >= SY_TRACK_KALMAN_MIN_DT_S)) {
            dt = 0.0f;
        } else {
            tr->has_velocity = 1;
            sy_tracks_count_sighting(tr);
        }
        sy_tracks_kalman_update(p, tr, d, dt);
    }
}

/* The alpha-beta filter's fix of slot tr (rules 1-4 of tracks.h). */
static void sy_tracks_alpha_beta_fix(const sy_tracks_params_t *p, sy_track_t *tr,
                                     const sy_detection_t *d, int is_new)
{
    int k;
    if (is_new) {
        for (k = 0; k < 3; ++k) {
            tr->position_m[k] = d->position_m[k];
            tr->velocity_m_s[k] = d->has_velocity ? d->velocity_m_s[k] : 0.0f;
            tr->accel_m_s2[k] = 0.0f;
        }
        tr->has_velocity = d->has_velocity ? 1 : 0;
        tr->sightings = 1;
    } else if (d->has_velocity) {
        for (k = 0; k < 3; ++k) {
            tr->position_m[k] = d->position_m[k];
            tr->velocity_m_s[k] = d->velocity_m_s[k];
        }
        tr->has_velocity = 1;
        sy_tracks_count_sighting(tr);
    } else {
        float dt = d->t_s - tr->last_seen_s;
        if (dt < p->min_dt_s || !(dt > 0.0f)) {
            for (k = 0; k < 3; ++k) {
                tr->position_m[k] += p->gain_pos * (d->position_m[k] - tr->position_m[k]);
            }
        } else if (!tr->has_velocity) {
            for (k = 0; k < 3; ++k) {
                tr->velocity_m_s[k] = (d->position_m[k] - tr->position_m[k]) / dt;
                tr->position_m[k] = d->position_m[k];
            }
            tr->has_velocity = 1;
            sy_tracks_count_sighting(tr);
        } else {
            float gv = p->gain_vel / dt;
            for (k = 0; k < 3; ++k) {
                float xp = tr->position_m[k] + tr->velocity_m_s[k] * dt;
                float e = d->position_m[k] - xp;
                tr->position_m[k] = xp + p->gain_pos * e;
                tr->velocity_m_s[k] += gv * e;
            }
            sy_tracks_count_sighting(tr);
        }
    }
}

/* Apply the filter of tracks.h to slot tr (new says rule 1), then bound the
 * estimate and record the detection. */
static sy_status_t sy_tracks_filter(const sy_tracks_params_t *p, sy_track_t *tr,
                                    const sy_detection_t *d, int is_new)
{
    sy_status_t st = SY_OK;
    float speed;
    int k;
    if (p->filter == SY_TRACK_FILTER_KALMAN) {
        sy_tracks_kalman_fix(p, tr, d, is_new);
    } else {
        sy_tracks_alpha_beta_fix(p, tr, d, is_new);
    }
    speed = sy_tracks_norm3(tr->velocity_m_s);
    if (!(speed <= p->max_speed_m_s)) {
        /* speed > cap, or the division overflowed: scale (or zero) the velocity */
        float s = isfinite(speed) ? p->max_speed_m_s / speed : 0.0f;
        for (k = 0; k < 3; ++k) {
            tr->velocity_m_s[k] = isfinite(tr->velocity_m_s[k]) ? tr->velocity_m_s[k] * s : 0.0f;
        }
        /* a velocity kept at the cap may sit a few ulps above it: not a new clamp */
        if (!(speed <= p->max_speed_m_s * (1.0f + 8.0f * SY_EPS))) {
            st = SY_CLAMPED;
        }
    }
    /* the filter may move the estimate slightly past the position bound */
    for (k = 0; k < 3; ++k) {
        if (tr->position_m[k] > SY_DISTANCE_MAX_M) {
            tr->position_m[k] = SY_DISTANCE_MAX_M;
        } else if (tr->position_m[k] < -SY_DISTANCE_MAX_M) {
            tr->position_m[k] = -SY_DISTANCE_MAX_M;
        }
    }
    for (k = 0; k < 3; ++k) {
        tr->last_meas_m[k] = d->position_m[k];
    }
    tr->radius_m = d->radius_m;
    tr->last_seen_s = d->t_s;
    tr->id = d->id;
    tr->valid = 1;
    return st;
}

sy_status_t sy_tracks_update(sy_tracks_t *tracks, const sy_detection_t *detection, float t_s)
{
    sy_status_t st;
    int i, slot = -1, is_new = 1;
    if (tracks == NULL || detection == NULL) {
        return SY_ERR_NULL;
    }
    if (!isfinite(t_s)) {
        return SY_ERR_NONFINITE;
    }
    if (!sy_tracks_time_ok(t_s) || t_s < tracks->now_s) {
        return SY_ERR_RANGE;
    }
    st = sy_tracks_check_detection(detection, t_s);
    if (st != SY_OK) {
        return st;
    }
    /* the slot of this id, if any */
    for (i = 0; i < SY_MAX_OBSTACLES; ++i) {
        const sy_track_t *tr = &tracks->track[i];
        if (tr->valid && tr->id == detection->id) {
            slot = i;
            break;
        }
    }
    if (slot >= 0) {
        const sy_track_t *tr = &tracks->track[slot];
        if (!sy_tracks_expired(tracks, tr, t_s)) {
            if (detection->t_s < tr->last_seen_s) {
                return SY_ERR_RANGE; /* older than the track's last sighting */
            }
            is_new = 0;
        }
    } else {
        for (i = 0; i < SY_MAX_OBSTACLES; ++i) {
            const sy_track_t *tr = &tracks->track[i];
            if (!tr->valid || sy_tracks_expired(tracks, tr, t_s)) {
                slot = i;
                break;
            }
        }
        if (slot < 0) {
            return SY_ERR_COUNT;
        }
    }
    /* accepted: free expired tracks, then filter */
    tracks->now_s = t_s;
    for (i = 0; i < SY_MAX_OBSTACLES; ++i) {
        sy_track_t *tr = &tracks->track[i];
        if (i != slot && tr->valid && sy_tracks_expired(tracks, tr, t_s)) {
            tr->valid = 0;
        }
    }
    st = sy_tracks_filter(&tracks->params, &tracks->track[slot], detection, is_new);
    tracks->count = 0;
    for (i = 0; i < SY_MAX_OBSTACLES; ++i) {
        tracks->count += tracks->track[i].valid ? 1 : 0;
    }
    return st;
}

sy_status_t sy_tracks_predict(const sy_tracks_t *tracks, float t_s, sy_obstacle_set_t *out_set)
{
    sy_obstacle_set_t *restrict out = out_set; /* the caller's set is not the table */
    sy_status_t st = SY_OK;
    int i, n = 0;
    float quarter_a2, timeout_s;
    if (tracks == NULL || out == NULL) {
        return SY_ERR_NULL;
    }
    if (!isfinite(t_s)) {
        return SY_ERR_NONFINITE;
    }
    if (!sy_tracks_time_ok(t_s) || sy_tracks_check_params(&tracks->params) != SY_OK) {
        return SY_ERR_RANGE;
    }
    timeout_s = tracks->params.timeout_s;
    quarter_a2 = tracks->params.filter == SY_TRACK_FILTER_KALMAN
                     ? 0.25f * tracks->params.accel_std_m_s2 * tracks->params.accel_std_m_s2
                     : 0.0f;
    /* cheap corruption guard (sy_tracks_check is the full one): finite estimates. The
     * sum of the seven values the prediction reads is finite iff each is (a consistent
     * table bounds them by 1e3, so the sum cannot overflow; an inf or NaN makes it inf or
     * NaN, and so does an overflow of corrupt huge values), and z - z is 0 iff z is
     * finite (no fast-math: the expression is not folded away) */
    for (i = 0; i < SY_MAX_OBSTACLES; ++i) {
        const sy_track_t *tr = &tracks->track[i];
        if (tr->valid) {
            const float *p = tr->position_m, *v = tr->velocity_m_s;
            const float z = tr->radius_m + p[0] + p[1] + p[2] + v[0] + v[1] + v[2];
            if (z - z != 0.0f || !sy_tracks_time_ok(tr->last_seen_s)) {
                return SY_ERR_RANGE;
            }
        }
    }
    for (i = 0; i < SY_MAX_OBSTACLES; ++i) {
        const sy_track_t *tr = &tracks->track[i];
        float tau;
        if (!tr->valid) {
            continue;
        }
        tau = t_s - tr->last_seen_s;
        if (tau > timeout_s) {
            continue;
        }
        if (tau < 0.0f) {
            tau = 0.0f;
            st = SY_CLAMPED;
        }
        {
            /* Written out per axis: -Os keeps a 3-trip loop rolled, and its overhead is a
             * fifth of the prediction (out is restrict: its stores do not make the
             * compiler reload the track). No acceleration is estimated: 0. The axes
             * share the covariance; an alpha-beta table keeps it at 0 and has quarter_a2 = 0, so
             * its variance is 0. The floor keeps rounding's tiny negatives out and lets a
             * NaN (a corrupt covariance) through, for the controller's input check. */
            const float var =
                tr->var_pos_m2[0] + tau * (2.0f * tr->cov_pos_vel_m2_s[0] +
                                           tau * (tr->var_vel_m2_s2[0] + quarter_a2 * tau * tau));
            float *op = out->position_m[n], *ov = out->velocity_m_s[n], *oa = out->accel_m_s2[n];
            op[0] = tr->position_m[0] + tr->velocity_m_s[0] * tau;
            op[1] = tr->position_m[1] + tr->velocity_m_s[1] * tau;
            op[2] = tr->position_m[2] + tr->velocity_m_s[2] * tau;
            ov[0] = tr->velocity_m_s[0];
            ov[1] = tr->velocity_m_s[1];
            ov[2] = tr->velocity_m_s[2];
            oa[0] = 0.0f;
            oa[1] = 0.0f;
            oa[2] = 0.0f;
            out->id[n] = tr->id;
            out->radius_m[n] = tr->radius_m;
            out->tau_s[n] = tau;
            out->position_var_m2[n] = var < 0.0f ? 0.0f : var;
        }
        ++n;
    }
    out->count = n;
    return st;
}

sy_status_t sy_tracks_remove(sy_tracks_t *tracks, int id)
{
    int i;
    if (tracks == NULL) {
        return SY_ERR_NULL;
    }
    if (id < 0 || id > SY_TRACK_ID_MAX) {
        return SY_ERR_RANGE;
    }
    for (i = 0; i < SY_MAX_OBSTACLES; ++i) {
        sy_track_t *tr = &tracks->track[i];
        if (tr->valid && tr->id == id) {
            tr->valid = 0;
            tracks->count--;
            break;
        }
    }
    return SY_OK;
}

sy_status_t sy_tracks_clear(sy_tracks_t *tracks)
{
    int i;
    if (tracks == NULL) {
        return SY_ERR_NULL;
    }
    for (i = 0; i < SY_MAX_OBSTACLES; ++i) {
        tracks->track[i].valid = 0;
    }
    tracks->count = 0;
    return SY_OK;
}

int sy_tracks_check(const sy_tracks_t *tracks)
{
    int i, j, n = 0;
    if (tracks == NULL || sy_tracks_check_params(&tracks->params) != SY_OK) {
        return 0;
    }
    if (!isfinite(tracks->now_s) || !(tracks->now_s == -1.0f || sy_tracks_time_ok(tracks->now_s))) {
        return 0;
    }
    for (i = 0; i < SY_MAX_OBSTACLES; ++i) {
        const sy_track_t *tr = &tracks->track[i];
        if (tr->valid != 0 && tr->valid != 1) {
            return 0;
        }
        if (!tr->valid) {
            continue;
        }
        ++n;
        if (!sy_tracks_finite3(tr->var_pos_m2) || !sy_tracks_finite3(tr->cov_pos_vel_m2_s) ||
            !sy_tracks_finite3(tr->last_meas_m) ||
            !sy_tracks_within3(tr->last_meas_m, SY_DISTANCE_MAX_M) ||
            !sy_tracks_finite3(tr->var_vel_m2_s2) || tr->var_pos_m2[0] < 0.0f ||
            tr->var_pos_m2[1] < 0.0f || tr->var_pos_m2[2] < 0.0f || tr->var_vel_m2_s2[0] < 0.0f ||
            tr->var_vel_m2_s2[1] < 0.0f || tr->var_vel_m2_s2[2] < 0.0f) {
            return 0;
        }
        /* the axes share one covariance (the same R, Q and updates), which the
         * prediction's variance relies on */
        for (j = 1; j < 3; ++j) {
            if (tr->var_pos_m2[j] != tr->var_pos_m2[0] ||
                tr->cov_pos_vel_m2_s[j] != tr->cov_pos_vel_m2_s[0] ||
                tr->var_vel_m2_s2[j] != tr->var_vel_m2_s2[0]) {
                return 0;
            }
        }
        if (tr->id < 0 || tr->id > SY_TRACK_ID_MAX || !sy_tracks_finite3(tr->position_m) ||
            !sy_tracks_finite3(tr->velocity_m_s) || !sy_tracks_finite3(tr->accel_m_s2) ||
            !sy_tracks_within3(tr->position_m, SY_DISTANCE_MAX_M) ||
            !(sy_tracks_norm3(tr->velocity_m_s) <=
              tracks->params.max_speed_m_s * (1.0f + 8.0f * SY_EPS)) ||
            !(tr->radius_m >= 0.0f && tr->radius_m <= SY_DISTANCE_MAX_M) ||
            !sy_tracks_time_ok(tr->last_seen_s)) {
            return 0;
        }
        for (j = i + 1; j < SY_MAX_OBSTACLES; ++j) {
            if (tracks->track[j].valid && tracks->track[j].id == tr->id) {
                return 0;
            }
        }
    }
    return n == tracks->count;
}
