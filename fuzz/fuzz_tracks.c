/* libFuzzer target: detections -> sy_tracks_update / predict / remove / clear, with both
 * filters and fuzzed parameters.
 *
 * Build and run (from the repository root): make fuzz/build/fuzz_tracks, then
 *   fuzz/build/fuzz_tracks -max_total_time=60 CORPUS_DIR
 *
 * Input: one byte picks the parameters (default alpha-beta, default Kalman, or every
 * field read from the input, so out-of-range, NaN and extreme values reach
 * sy_tracks_init), then records [u8 op][payload]: update (id in [0, 40) so the table
 * fills up and ids repeat, position, optional velocity, radius, detection time and update
 * time as offsets from the latest update, with NaN, inf and huge values among them),
 * predict at an offset time, remove an id, clear. Invariants (abort on violation):
 *  - sy_tracks_init with bad parameters fails and leaves the table as it was;
 *  - after every successful call the table passes sy_tracks_check (finite estimates and
 *    covariances, non-negative variances, bounds, unique ids, count);
 *  - a rejected update (status < 0) leaves the table byte-identical;
 *  - a prediction is finite, within capacity, with 0 <= tau <= timeout.
 */
#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "fuzz_input.h"
#include "safeyaw/status.h"
#include "safeyaw/tracks.h"

static sy_tracks_t g_tracks;
static sy_tracks_t g_before;
static sy_obstacle_set_t g_set;

static void check_prediction(float t_s)
{
    sy_status_t st = sy_tracks_predict(&g_tracks, t_s, &g_set);
    if (st < 0) {
        return; /* a time outside the range: nothing to check */
    }
    FUZZ_CHECK(g_set.count >= 0 && g_set.count <= SY_MAX_OBSTACLES);
    FUZZ_CHECK(g_set.count <= g_tracks.count);
    for (int i = 0; i < g_set.count; ++i) {
        for (int k = 0; k < 3; ++k) {
            FUZZ_CHECK(isfinite(g_set.position_m[i][k]));
            FUZZ_CHECK(isfinite(g_set.velocity_m_s[i][k]));
            FUZZ_CHECK(isfinite(g_set.accel_m_s2[i][k]));
        }
        FUZZ_CHECK(isfinite(g_set.tau_s[i]) && g_set.tau_s[i] >= 0.0f);
        FUZZ_CHECK(g_set.tau_s[i] <= g_tracks.params.timeout_s);
    }
}

static sy_tracks_params_t read_params(fz_t *f)
{
    sy_tracks_params_t p = sy_tracks_params_default();
    const uint8_t mode = fz_u8(f) % 3;
    if (mode == 1) {
        p.filter = SY_TRACK_FILTER_KALMAN;
    } else if (mode == 2) {
        p.timeout_s = fz_float(f, 10.0f);
        p.gain_pos = fz_float(f, 1.0f);
        p.gain_vel = fz_float(f, 2.0f);
        p.min_dt_s = fz_float(f, 0.01f);
        p.max_speed_m_s = fz_float(f, 20.0f);
        p.filter = (int)(fz_u8(f) % 3) - (fz_u8(f) & 1);
        p.accel_std_m_s2 = fz_float(f, 5.0f);
        p.meas_std_m = fz_float(f, 0.5f);
        p.gate_nis = fz_float(f, 50.0f);
    }
    return p;
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    fz_t f = {data, size};
    sy_tracks_params_t good = sy_tracks_params_default();
    sy_tracks_params_t p = read_params(&f);
    FUZZ_CHECK(sy_tracks_init(&g_tracks, &good) == SY_OK);
    memcpy(&g_before, &g_tracks, sizeof g_tracks);
    if (sy_tracks_init(&g_tracks, &p) != SY_OK) {
        FUZZ_CHECK(memcmp(&g_before, &g_tracks, sizeof g_tracks) == 0);
        return 0;
    }
    FUZZ_CHECK(sy_tracks_check(&g_tracks));
    float now = 0.0f;
    for (int step = 0; step < 400 && f.n > 0; ++step) {
        const uint8_t op = fz_u8(&f) % 8;
        if (op < 5) { /* update */
            sy_detection_t d;
            d.id = (int)(fz_u8(&f) % 40);
            for (int k = 0; k < 3; ++k) {
                d.position_m[k] = fz_float(&f, 5.0f);
            }
            d.has_velocity = (fz_u8(&f) & 3) == 0;
            for (int k = 0; k < 3; ++k) {
                d.velocity_m_s[k] = fz_float(&f, 2.0f);
            }
            d.radius_m = fz_float(&f, 0.5f);
            const float t_new = now + fz_float(&f, 0.5f);
            d.t_s = t_new - fz_float(&f, 0.1f);
            memcpy(&g_before, &g_tracks, sizeof g_tracks);
            const sy_status_t st = sy_tracks_update(&g_tracks, &d, t_new);
            if (st < 0) {
                FUZZ_CHECK(memcmp(&g_before, &g_tracks, sizeof g_tracks) == 0);
            } else {
                FUZZ_CHECK(st == SY_OK || st == SY_CLAMPED);
                FUZZ_CHECK(sy_tracks_check(&g_tracks));
                now = t_new;
            }
        } else if (op == 5) {
            check_prediction(now + fz_float(&f, 4.0f));
        } else if (op == 6) {
            FUZZ_CHECK(sy_tracks_remove(&g_tracks, (int)(fz_u8(&f) % 40)) == SY_OK);
            FUZZ_CHECK(sy_tracks_check(&g_tracks));
        } else {
            FUZZ_CHECK(sy_tracks_clear(&g_tracks) == SY_OK);
            FUZZ_CHECK(sy_tracks_check(&g_tracks) && g_tracks.count == 0);
        }
    }
    return 0;
}
