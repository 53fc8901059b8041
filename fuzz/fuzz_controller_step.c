/* libFuzzer target: sy_controller_step, the full controller step.
 *
 * Build and run: `make fuzz`, or by hand from the repository root:
 *   clang -g -O1 -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=undefined \
 *       -Ifirmware/core/include -Ifirmware/core/src fuzz/fuzz_controller_step.c \
 *       firmware/core/src/[a-z]*.c -lm -o fuzz/build/fuzz_controller_step
 *
 * Input decoding. A plausible baseline is built first, so the deep stages
 * (perception search, active and infeasible QPs, mixer saturation) are reached:
 * default parameters with a fuzzed yaw method and filter switch, a UAV near
 * hover, a reference and up to 35 obstacles (count byte spans [-2, 37]) placed
 * around the UAV from fuzzed offsets. Floats are a mode byte plus payload
 * (fz_float): raw bit patterns (NaN, inf, huge), special values, or fixed-point
 * values in the field's range. Then up to 24 mutations each overwrite one
 * 32-bit word anywhere in the parameter, state or input struct (every field of
 * the three is a 4-byte float or int) with a fuzzed float or small integer, so
 * every field, count and enum is exercised, including invalid ones.
 *
 * Invariants (abort on violation): a negative status leaves *out and *state
 * byte-identical; otherwise the status is OK, QP_INFEASIBLE,
 * QP_ITERATION_LIMIT or CLAMPED and equals out->status; every float output is
 * finite; mu is inside the parameters' box; motor forces are in [0, f_max];
 * psi_d is in (-pi, pi]; q_d is a unit quaternion; the new state is finite and
 * holds mu and psi_d.
 */
#include <float.h>
#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "safeyaw/controller.h"

#include "fuzz_input.h"

/* Report the violated invariant (its line) and abort: libFuzzer saves the input. */
static void fz_fail_at(int line)
{
    fprintf(stderr, "%s:%d: invariant violated\n", __FILE__, line);
    abort();
}
#define fz_fail() fz_fail_at(__LINE__)

static int finite_n(const float *x, int n)
{
    for (int i = 0; i < n; i++) {
        if (!isfinite(x[i])) {
            return 0;
        }
    }
    return 1;
}

/* Overwrite one 32-bit word of one of the three structs. */
static void fz_mutate(fz_t *f, sy_controller_params_t *p, sy_controller_state_t *s,
                      sy_controller_input_t *in)
{
    const size_t np = sizeof *p / 4, ns = sizeof *s / 4, ni = sizeof *in / 4;
    const uint32_t pick = ((uint32_t)fz_u8(f) << 8) | fz_u8(f);
    const size_t idx = pick % (np + ns + ni);
    unsigned char *base;
    size_t word;
    if (idx < np) {
        base = (unsigned char *)p;
        word = idx;
    } else if (idx < np + ns) {
        base = (unsigned char *)s;
        word = idx - np;
    } else {
        base = (unsigned char *)in;
        word = idx - np - ns;
    }
    if (fz_u8(f) & 1) {
        const int32_t v = (int32_t)(fz_u8(f) % 44) - 4; /* counts, enums, flags */
        memcpy(base + 4 * word, &v, 4);
    } else {
        const float v = fz_float(f, 10.0f);
        memcpy(base + 4 * word, &v, 4);
    }
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    static sy_controller_params_t params;
    static sy_controller_state_t state, state_before;
    static sy_controller_work_t work;
    static sy_controller_input_t in;
    static sy_controller_output_t out, out_before;
    static int init;
    static sy_controller_params_t defaults;
    fz_t f = {data, size};

    if (!init) {
        defaults = sy_controller_params_default();
        init = 1;
    }
    params = defaults;
    params.yaw_method = fz_u8(&f) % 5;
    params.safety_filter = (fz_u8(&f) % 5) != 0;
    (void)sy_controller_state_init(&state, fz_float(&f, 3.0f));
    state.mu_prev_m_s2[0] = fz_float(&f, 5.0f);
    state.mu_prev_m_s2[1] = fz_float(&f, 5.0f);
    state.mu_prev_m_s2[2] = fz_float(&f, 5.0f);

    memset(&in, 0, sizeof in);
    in.t_s = fz_float(&f, 100.0f);
    in.q[0] = 1.0f;
    for (int j = 0; j < 3; j++) {
        in.r_m[j] = fz_float(&f, 3.0f);
        in.v_m_s[j] = fz_float(&f, 2.0f);
        in.q[j + 1] = fz_float(&f, 0.3f);
        in.w_rad_s[j] = fz_float(&f, 3.0f);
        in.r_d_m[j] = in.r_m[j] + fz_float(&f, 2.0f);
        in.v_d_m_s[j] = fz_float(&f, 2.0f);
        in.a_d_m_s2[j] = fz_float(&f, 3.0f);
    }
    in.has_yaw_d = fz_u8(&f) & 1;
    in.yaw_d_rad = fz_float(&f, 6.0f);
    in.obstacles.count = (int)(fz_u8(&f) % 40) - 2;
    const int n = in.obstacles.count < 0                  ? 0
                  : in.obstacles.count > SY_MAX_OBSTACLES ? SY_MAX_OBSTACLES
                                                          : in.obstacles.count;
    for (int k = 0; k < n; k++) {
        in.obstacles.id[k] = k;
        for (int j = 0; j < 3; j++) {
            in.obstacles.position_m[k][j] = in.r_m[j] + fz_float(&f, 2.0f);
            in.obstacles.velocity_m_s[k][j] = fz_float(&f, 2.0f);
            in.obstacles.accel_m_s2[k][j] = (k & 1) ? fz_float(&f, 1.0f) : 0.0f;
        }
        in.obstacles.radius_m[k] = fabsf(fz_float(&f, 0.3f));
        in.obstacles.tau_s[k] = fabsf(fz_float(&f, 3.0f));
        in.obstacles.position_var_m2[k] = (k % 3 == 0) ? fz_float(&f, 0.1f) : 0.0f;
    }
    params.cbf_sigma_k = (fz_u8(&f) & 1) ? fz_float(&f, 3.0f) : 0.0f;
    for (int m = fz_u8(&f) % 25; m > 0; m--) {
        fz_mutate(&f, &params, &state, &in);
    }
    if (f.n > 0) { /* read last, so the older corpus inputs decode as before */
        params.cbf_reversal = fz_u8(&f) & 1;
    }
    if (f.n > 0) { /* likewise: the floor barrier and its height */
        params.cbf_floor = fz_u8(&f) & 1;
        params.cbf_floor_m = fz_float(&f, 2.0f);
    }

    memset(&out, 0xA5, sizeof out);
    memcpy(&out_before, &out, sizeof out);
    memcpy(&state_before, &state, sizeof state);
    const sy_status_t status = sy_controller_step(&params, &state, &work, &in, &out);
    if (status < 0) {
        if (memcmp(&out, &out_before, sizeof out) != 0 ||
            memcmp(&state, &state_before, sizeof state) != 0) {
            fz_fail(); /* errors must leave outputs and state untouched */
        }
        return 0;
    }
    if (status != SY_OK && status != SY_QP_INFEASIBLE && status != SY_QP_ITERATION_LIMIT &&
        status != SY_CLAMPED) {
        fz_fail();
    }
    if (out.status != (int)status) {
        fz_fail();
    }
    if (!isfinite(out.thrust_n) || !finite_n(out.tau_n_m, 3) || !finite_n(out.motor_force_n, 4) ||
        !isfinite(out.thrust_cmd_n) || !finite_n(out.tau_cmd_n_m, 3) || !isfinite(out.psi_d_rad) ||
        !finite_n(out.mu_m_s2, 3) || !finite_n(out.mu_d_m_s2, 3) || !finite_n(out.q_d, 4)) {
        fz_fail();
    }
    {
        const sy_controller_diag_t *d = &out.diag;
        const float diag_floats[] = {
            d->delta,           d->cbf_relax,     d->clf_value, d->min_h_m_s2,
            d->min_h_prev_m_s2, d->min_barrier_m, d->gamma_max, d->dt_s};
        if (!finite_n(diag_floats, (int)(sizeof diag_floats / sizeof diag_floats[0])) ||
            !(d->delta >= 0.0f) || d->qp_iterations < 0 || d->n_active < 0 ||
            d->n_active > d->n_obstacles || d->n_obstacles != in.obstacles.count) {
            fz_fail();
        }
    }
    for (int j = 0; j < 3; j++) {
        if (!(out.mu_m_s2[j] >= params.mu_min_m_s2[j] && out.mu_m_s2[j] <= params.mu_max_m_s2[j])) {
            fz_fail(); /* outside the box */
        }
    }
    for (int i = 0; i < 4; i++) {
        if (!(out.motor_force_n[i] >= 0.0f && out.motor_force_n[i] <= params.mixer.thrust_max_n)) {
            fz_fail();
        }
    }
    if (!(out.psi_d_rad > -SY_PI && out.psi_d_rad <= SY_PI)) {
        fz_fail();
    }
    {
        const float q2 = out.q_d[0] * out.q_d[0] + out.q_d[1] * out.q_d[1] +
                         out.q_d[2] * out.q_d[2] + out.q_d[3] * out.q_d[3];
        if (!(fabsf(q2 - 1.0f) < 1e-4f)) {
            fz_fail();
        }
    }
    /* the shaped yaw: wrapped, in the state, and never faster than the old rate or W */
    if (!(out.psi_cmd_rad > -SY_PI && out.psi_cmd_rad <= SY_PI) ||
        state.psi_cmd_rad != out.psi_cmd_rad || state.yaw_rate_rad_s != out.yaw_rate_cmd_rad_s ||
        !(fabsf(out.yaw_rate_cmd_rad_s) <=
          fmaxf(fabsf(state_before.yaw_rate_rad_s), params.yaw_rate_max_rad_s) * 1.0001f)) {
        fz_fail();
    }
    if (params.yaw_method == SY_YAW_SAFETY_EXPLORE) { /* its confidences stay in [0, 1] */
        for (int j = 0; j < SY_EXPLORE_BEARINGS; j++) {
            if (!(state.explore_clear[j] >= 0.0f && state.explore_clear[j] <= 1.0f)) {
                fz_fail();
            }
        }
    } else if (memcmp(state.explore_clear, state_before.explore_clear,
                      sizeof state.explore_clear) != 0) {
        fz_fail(); /* the other methods neither read nor write them */
    }
    if (!finite_n(state.mu_prev_m_s2, 3) || !isfinite(state.psi_prev_rad) ||
        state.psi_prev_rad != out.psi_d_rad || state.t_prev_s != in.t_s ||
        memcmp(state.mu_prev_m_s2, out.mu_m_s2, sizeof state.mu_prev_m_s2) != 0) {
        fz_fail();
    }
    return 0;
}
