/* libFuzzer target: the perception entry points (perception.h) on arbitrary
 * sensors, searches, points and angles.
 *
 * Build and run: `make fuzz`, or by hand from the repository root:
 *   clang -g -O1 -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=undefined \
 *       -Ifirmware/core/include -Ifirmware/core/src fuzz/fuzz_perception.c \
 *       firmware/core/src/[a-z]*.c -lm -o fuzz/build/fuzz_perception
 *
 * Input decoding: the first byte picks the entry point (sy_risk_peak,
 * sy_confidence, sy_density, sy_quality, sy_radial_integral,
 * sy_objective_prepare + sy_objective_eval, sy_desired_yaw,
 * sy_perception_step). Floats are a mode byte plus payload (fz_float): raw bit
 * patterns (NaN, inf, huge), a table of special values, or fixed-point values
 * in the field's natural range. Angle steps are, with one mode bit, valid
 * 0.5 deg multiples, so the search itself runs. Counts span [-4, 35].
 *
 * Invariants (abort on violation): a negative status leaves every output
 * byte-identical; otherwise the status is OK or CLAMPED and every output is
 * finite: alpha, beta, phi >= 0, q in [0, 1], H and Gamma finite (H can
 * round to a few -1e-38 for denormal ranges), psi_d in (-pi, pi], evaluations
 * >= 0. Build with -DFZ_VERBOSE to print the decoded inputs of a crash file.
 */
#include <float.h>
#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "safeyaw/perception.h"

#include "fuzz_input.h"

/* Mostly a valid angle step (k * 0.5 deg, k dividing 720), else any float. */
static float fz_step(fz_t *f)
{
    static const int divisors[] = {2,  3,  4,  5,  6,  8,  9,  10, 12, 15, 16,
                                   18, 20, 24, 30, 36, 40, 45, 48, 60, 72, 90};
    const uint8_t m = fz_u8(f);
    if (m & 1) {
        return (float)divisors[(m >> 1) % 22] * (0.5f * SY_PI / 180.0f);
    }
    return fz_float(f, 0.5f);
}

static int fz_count(fz_t *f)
{
    return (int)(fz_u8(f) % 40) - 4;
}

static int fz_clip(int n, int cap)
{
    return n < 0 ? 0 : (n > cap ? cap : n);
}

/* Report the violated invariant (its line) and abort: libFuzzer saves the input. */
static int fz_which; /* entry point of the current input */

static void fz_fail_at(int line)
{
    fprintf(stderr, "%s:%d: invariant violated (entry point %d)\n", __FILE__, line, fz_which);
    abort();
}
#define fz_fail() fz_fail_at(__LINE__)

/* -DFZ_VERBOSE: print the decoded inputs (turns a crash file into a reproducer). */
#ifdef FZ_VERBOSE
static void fz_dump(const char *what, const float *x, int n)
{
    fprintf(stderr, "%s[%d] =", what, n);
    for (int i = 0; i < n; i++) {
        fprintf(stderr, " %a", (double)x[i]);
    }
    fprintf(stderr, "\n");
}
#define FZ_DUMP(what, x, n) fz_dump(what, x, n)
#else
#define FZ_DUMP(what, x, n) ((void)0)
#endif

static void fz_sensor(fz_t *f, sy_sensor_t *s)
{
    s->half_fov_rad = fz_float(f, 3.2f);
    s->kappa_rad = fz_float(f, 3.2f);
    if (fz_u8(f) & 1) { /* mostly kappa >= sigma > 0 */
        s->half_fov_rad = fabsf(s->half_fov_rad);
        s->kappa_rad = s->half_fov_rad + fabsf(s->kappa_rad);
    }
    s->range_m = fz_float(f, 10.0f);
    s->quality = (int)(fz_u8(f) % 3);
    FZ_DUMP("sensor sigma kappa rho", &s->half_fov_rad, 3);
    FZ_DUMP("sensor quality", (const float[]){(float)s->quality}, 1);
}

static void fz_search(fz_t *f, sy_search_t *s)
{
    s->increment_rad = fz_step(f);
    s->penalty = fz_float(f, 2.0f);
    s->h_step_rad = fz_step(f);
    s->max_candidates = (int)(fz_u8(f) % 12) - 1;
    FZ_DUMP("search increment penalty h_step", &s->increment_rad, 3);
    FZ_DUMP("search max_candidates", (const float[]){(float)s->max_candidates}, 1);
}

static void fz_pois(fz_t *f, sy_pois_t *p)
{
    p->count = fz_count(f);
    for (int k = 0; k < fz_clip(p->count, SY_MAX_POIS); k++) {
        p->r_m[k] = fz_float(f, 8.0f);
        p->theta_rad[k] = fz_float(f, 8.0f);
        p->alpha[k] = fz_float(f, 5.0f);
        p->beta_per_m2[k] = fz_float(f, 30.0f);
    }
    FZ_DUMP("pois r", p->r_m, fz_clip(p->count, SY_MAX_POIS));
    FZ_DUMP("pois theta", p->theta_rad, fz_clip(p->count, SY_MAX_POIS));
    FZ_DUMP("pois alpha", p->alpha, fz_clip(p->count, SY_MAX_POIS));
    FZ_DUMP("pois beta", p->beta_per_m2, fz_clip(p->count, SY_MAX_POIS));
}

static int all_finite(const float *x, int n, float lo)
{
    for (int i = 0; i < n; i++) {
        if (!isfinite(x[i]) || !(x[i] >= lo)) {
            return 0;
        }
    }
    return 1;
}

static void check_status(sy_status_t s)
{
    if (s != SY_OK && s != SY_CLAMPED) {
        fz_fail();
    }
}

/* Outputs of the array entry points: n values, sentinel-filled before the call. */
static float in_a[SY_MAX_POIS + 8], in_b[SY_MAX_POIS + 8], out[SY_MAX_POIS + 8];
static float out_before[SY_MAX_POIS + 8], out_slope[SY_MAX_POIS + 8];

static void check_array(sy_status_t s, int n, float lo, float hi)
{
    if (s < 0) {
        if (memcmp(out, out_before, sizeof out) != 0) {
            fz_fail();
        }
        return;
    }
    check_status(s);
    for (int i = 0; i < n; i++) {
        if (!isfinite(out[i]) || !(out[i] >= lo) || !(out[i] <= hi)) {
            fprintf(stderr, "status %d, output %d = %g outside [%g, %g]\n", (int)s, i,
                    (double)out[i], (double)lo, (double)hi);
            fz_fail();
        }
    }
}

static void check_yaw(sy_status_t s, const sy_yaw_result_t *r, const sy_yaw_result_t *before)
{
    if (s < 0) {
        if (memcmp(r, before, sizeof *r) != 0) {
            fz_fail();
        }
        return;
    }
    check_status(s);
    if (!isfinite(r->psi_d_rad) || !(r->psi_d_rad > -SY_PI) || !(r->psi_d_rad <= SY_PI) ||
        !isfinite(r->gamma_bar) || !isfinite(r->gamma_max) || r->evaluations < 0) {
        fprintf(stderr, "status %d, psi_d %g, gamma_bar %g, gamma_max %g, evaluations %d\n", (int)s,
                (double)r->psi_d_rad, (double)r->gamma_bar, (double)r->gamma_max, r->evaluations);
        fz_fail();
    }
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    static sy_perception_work_t work;
    static sy_pois_t pois;
    sy_sensor_t sensor;
    sy_search_t search;
    sy_yaw_result_t yaw, yaw_before;
    fz_t f = {data, size};
    const int which = fz_u8(&f) % 8;
    fz_which = which;
    const int n = fz_count(&f);
    const int nn = fz_clip(n, SY_MAX_POIS + 8);
    sy_status_t s;

    for (int i = 0; i < nn; i++) {
        in_a[i] = fz_float(&f, 8.0f);
        in_b[i] = fz_float(&f, 8.0f);
    }
    FZ_DUMP("in_a", in_a, nn);
    FZ_DUMP("in_b", in_b, nn);
    memset(out, 0x5A, sizeof out);
    memcpy(out_before, out, sizeof out);
    memset(&yaw, 0x5A, sizeof yaw);
    memcpy(&yaw_before, &yaw, sizeof yaw);

    switch (which) {
    case 0: {
        const float alpha_obs = fz_float(&f, 10.0f), gamma = fz_float(&f, 5.0f);
        s = sy_risk_peak(in_a, n, alpha_obs, gamma, out);
        check_array(s, nn, 0.0f, FLT_MAX);
        break;
    }
    case 1: {
        const float beta_obs = fz_float(&f, 30.0f), lambda = fz_float(&f, 5.0f);
        s = sy_confidence(in_a, n, beta_obs, lambda, out);
        check_array(s, nn, 0.0f, FLT_MAX);
        break;
    }
    case 2:
        fz_pois(&f, &pois);
        s = sy_density(&pois, in_a, in_b, n, out);
        check_array(s, nn, 0.0f, FLT_MAX);
        break;
    case 3:
        fz_sensor(&f, &sensor);
        s = sy_quality(&sensor, in_a, n, out);
        check_array(s, nn, 0.0f, 1.0f);
        break;
    case 4:
        fz_pois(&f, &pois);
        fz_sensor(&f, &sensor);
        s = sy_radial_integral(&pois, &sensor, in_a, n, out, out_slope);
        check_array(s, nn, -FLT_MAX, FLT_MAX); /* finite; H >= 0 up to rounding only */
        for (int i = 0; s >= 0 && i < nn; i++) {
            if (!isfinite(out_slope[i])) {
                fz_fail();
            }
        }
        break;
    case 5:
        fz_pois(&f, &pois);
        fz_sensor(&f, &sensor);
        fz_search(&f, &search);
        s = sy_objective_prepare(&pois, &sensor, &search, &work);
        if (s < 0) {
            break;
        }
        check_status(s);
        s = sy_objective_eval(&work, in_a, n, out);
        check_array(s, nn, -FLT_MAX, FLT_MAX);
        break;
    case 6: {
        fz_pois(&f, &pois);
        fz_sensor(&f, &sensor);
        fz_search(&f, &search);
        const float psi_prev = fz_float(&f, 60.0f);
        s = sy_desired_yaw(&pois, &sensor, &search, psi_prev, &work, &yaw);
        check_yaw(s, &yaw, &yaw_before);
        break;
    }
    default: {
        static sy_perception_input_t in;
        sy_perception_params_t params;
        params.alpha_obs = fz_float(&f, 10.0f);
        params.gamma = fz_float(&f, 5.0f);
        params.beta_obs = fz_float(&f, 30.0f);
        params.lambda_per_s = fz_float(&f, 5.0f);
        fz_sensor(&f, &params.sensor);
        fz_search(&f, &params.search);
        in.count = n;
        for (int k = 0; k < fz_clip(n, SY_MAX_POIS); k++) {
            in.r_m[k] = in_a[k];
            in.theta_rad[k] = in_b[k];
            in.h[k] = fz_float(&f, 30.0f);
            in.tau_s[k] = fz_float(&f, 5.0f);
        }
        in.explore = (int)(fz_u8(&f) % 3); /* 2: rejected */
        for (int j = 0; j < SY_EXPLORE_BEARINGS; j++) {
            in.explore_h[j] = fz_float(&f, 2.0f);
        }
        const float psi_prev = fz_float(&f, 60.0f);
        s = sy_perception_step(&params, &in, psi_prev, &work, &yaw);
        check_yaw(s, &yaw, &yaw_before);
        break;
    }
    }
    return 0;
}
