/* C unit tests of safety.c (CBF/CLF rows) and control.c (laws, mixer). */
#include <math.h>
#include <stddef.h>

#include "check.h"
#include "safeyaw/control.h"
#include "safeyaw/safety.h"
#include "safeyaw/vec3.h"

static void test_vec3(void)
{
    sy_v3_t a = sy_v3(1.0f, 2.0f, 3.0f), b = sy_v3(-2.0f, 0.5f, 4.0f);
    sy_v3_t c = sy_v3_cross(a, b);
    CHECK_NEAR(sy_v3_dot(c, a), 0.0f, 1e-5);
    CHECK_NEAR(sy_v3_dot(c, b), 0.0f, 1e-5);
    CHECK_NEAR(sy_v3_norm(sy_v3(3.0f, 4.0f, 12.0f)), 13.0f, 1e-5);
    CHECK(sy_v3_isfinite(a));
    CHECK(!sy_v3_isfinite(sy_v3(0.0f, NAN, 0.0f)));
}

static void test_cbf_row(void)
{
    sy_cbf_params_t p = sy_cbf_params_default();
    const float r[3] = {0.0f, 0.0f, 0.0f}, v[3] = {1.0f, 0.0f, 0.0f};
    const float rc[3] = {2.0f, 0.0f, 0.0f}, vc[3] = {0.0f, 0.0f, 0.0f};
    const float mu[3] = {0.5f, 0.0f, 0.0f};
    sy_cbf_row_t row;
    float h = 0.0f;

    p.radius_m = 0.15f;
    p.zeta = 1.0f;
    p.omega_n_rad_s = 2.0f;
    CHECK(sy_cbf_row(&p, r, v, rc, vc, NULL, &row) == SY_OK);
    CHECK_NEAR(row.a[0], 1.0f, 1e-6);
    CHECK_NEAR(row.barrier_m, 1.85f, 1e-6);
    CHECK_NEAR(row.barrier_rate_m_s, -1.0f, 1e-6);
    CHECK_NEAR(row.b, -4.0f + 4.0f * 1.85f, 1e-5);
    CHECK(sy_cbf_eval(&row, mu, &h) == SY_OK);
    CHECK_NEAR(h, -0.5f - 4.0f + 4.0f * 1.85f, 1e-5);

    /* a sideways relative velocity adds the curvature |w_perp|^2 / n */
    {
        const float vs[3] = {0.0f, 1.0f, 0.0f};
        CHECK(sy_cbf_row(&p, r, vs, rc, vc, NULL, &row) == SY_OK);
        CHECK_NEAR(row.barrier_rate_m_s, 0.0f, 1e-6);
        CHECK_NEAR(row.b, 0.5f + 4.0f * 1.85f, 1e-5);
    }
    /* degenerate: UAV at the centre */
    CHECK(sy_cbf_row(&p, r, v, r, vc, NULL, &row) == SY_CLAMPED);
    CHECK(row.a[2] == -1.0f && isfinite(row.b));
    /* errors */
    CHECK(sy_cbf_row(NULL, r, v, rc, vc, NULL, &row) == SY_ERR_NULL);
    p.zeta = 0.99f;
    CHECK(sy_cbf_row(&p, r, v, rc, vc, NULL, &row) == SY_ERR_RANGE);
    p.zeta = 1.0f;
    p.omega_n_rad_s = 0.0f;
    CHECK(sy_cbf_row(&p, r, v, rc, vc, NULL, &row) == SY_ERR_RANGE);
    p.omega_n_rad_s = INFINITY;
    CHECK(sy_cbf_row(&p, r, v, rc, vc, NULL, &row) == SY_ERR_NONFINITE);
    CHECK(sy_cbf_eval(&row, NULL, &h) == SY_ERR_NULL);
}

static void test_clf_row(void)
{
    sy_clf_params_t p = sy_clf_params_default();
    sy_ctl_position_params_t k = sy_ctl_position_params_default();
    const float r[3] = {0.3f, -0.2f, 1.0f}, v[3] = {0.1f, 0.4f, -0.3f};
    const float rd[3] = {1.0f, 0.5f, 1.2f}, vd[3] = {0.0f, 0.2f, 0.0f};
    const float ad[3] = {0.1f, 0.0f, -0.2f};
    float mu_d[3];
    sy_clf_row_t row;

    CHECK(p.rate_per_s > 1.69f && p.rate_per_s < 1.70f); /* 1.6906 for the defaults */
    CHECK(sy_clf_row(&p, r, v, rd, vd, ad, &row) == SY_OK);
    CHECK(row.value > 0.0f);
    CHECK(sy_ctl_position(&k, r, v, rd, vd, ad, mu_d) == SY_OK);
    /* the nominal LQR input meets the CLF row with the default rate */
    CHECK(row.a[0] * mu_d[0] + row.a[1] * mu_d[1] + row.a[2] * mu_d[2] <= row.b + 1e-4f);
    p.rate_per_s = -1.0f;
    CHECK(sy_clf_row(&p, r, v, rd, vd, ad, &row) == SY_ERR_RANGE);
    p.rate_per_s = 1.0f;
    p.p[2][2] = 0.0f;
    CHECK(sy_clf_row(&p, r, v, rd, vd, ad, &row) == SY_ERR_RANGE);
}

/* P and J: the bit-for-bit symmetric fast path and the general check. */
static void test_symmetric_checks(void)
{
    const sy_clf_params_t p0 = sy_clf_params_default();
    const sy_ctl_attitude_params_t a0 = sy_ctl_attitude_params_default();
    const float r[3] = {0.3f, -0.2f, 1.0f}, v[3] = {0.1f, 0.4f, -0.3f};
    const float rd[3] = {1.0f, 0.5f, 1.2f}, vd[3] = {0.0f, 0.2f, 0.0f};
    const float q[4] = {1.0f, 0.0f, 0.0f, 0.0f}, w[3] = {0.0f, 0.0f, 0.0f};
    sy_clf_params_t p = p0;
    sy_ctl_attitude_params_t a = a0;
    sy_clf_row_t row;
    sy_ctl_attitude_out_t out;

    CHECK(sy_clf_row(&p, r, v, rd, vd, NULL, &row) == SY_OK);
    p.p[3][0] *= 1.0f + 4.0e-6f; /* asymmetric, within 1e-5 of the largest entry (16) */
    CHECK(sy_clf_row(&p, r, v, rd, vd, NULL, &row) == SY_OK);
    p.p[3][0] = p0.p[3][0] + 2.0e-4f; /* beyond it */
    CHECK(sy_clf_row(&p, r, v, rd, vd, NULL, &row) == SY_ERR_RANGE);
    p = p0;
    p.p[1][5] = -0.0f; /* +0 below: equal values, other bits (the general check) */
    CHECK(sy_clf_row(&p, r, v, rd, vd, NULL, &row) == SY_OK);
    p.p[5][1] = NAN; /* lower triangle only */
    CHECK(sy_clf_row(&p, r, v, rd, vd, NULL, &row) == SY_ERR_NONFINITE);
    p = p0;
    p.p[2][5] = INFINITY; /* upper triangle */
    CHECK(sy_clf_row(&p, r, v, rd, vd, NULL, &row) == SY_ERR_NONFINITE);
    p = p0;
    p.p[5][5] = -1.0f;
    CHECK(sy_clf_row(&p, r, v, rd, vd, NULL, &row) == SY_ERR_RANGE);

    CHECK(sy_ctl_attitude(&a, q, w, q, NULL, NULL, &out) == SY_OK);
    a.inertia_kg_m2[2][0] = 1.0e-10f; /* 3e-6 of J_zz: within the tolerance */
    CHECK(sy_ctl_attitude(&a, q, w, q, NULL, NULL, &out) == SY_OK);
    a.inertia_kg_m2[2][0] = 1.0e-9f;
    CHECK(sy_ctl_attitude(&a, q, w, q, NULL, NULL, &out) == SY_ERR_RANGE);
    a.inertia_kg_m2[2][0] = NAN;
    CHECK(sy_ctl_attitude(&a, q, w, q, NULL, NULL, &out) == SY_ERR_NONFINITE);
}

static void test_lqr(void)
{
    float k[3][6], p[6][6], rate;
    CHECK(sy_ctl_lqr_gains(16.0f, 8.0f, 1.0f, k, p, &rate) == SY_OK);
    CHECK_NEAR(k[0][0], 4.0f, 1e-6);
    CHECK_NEAR(k[1][4], 4.0f, 1e-6);
    CHECK_NEAR(k[0][1], 0.0f, 0.0);
    CHECK_NEAR(p[0][0], 16.0f, 1e-5);
    CHECK_NEAR(p[0][3], 4.0f, 1e-6);
    CHECK_NEAR(p[3][3], 4.0f, 1e-6);
    CHECK_NEAR(rate, 1.6905989f, 1e-5);
    CHECK(sy_ctl_lqr_gains(1.0f, -1.0f, 1.0f, k, p, &rate) == SY_ERR_RANGE);
}

static void test_attitude_target(void)
{
    sy_ctl_thrust_params_t p = sy_ctl_thrust_params_default();
    sy_ctl_attitude_target_t t;
    const float hover[3] = {0.0f, 0.0f, 0.0f};
    const float fall[3] = {0.0f, 0.0f, -9.81f};
    const float side[3] = {50.0f, 0.0f, -9.81f};

    CHECK(sy_ctl_attitude_target(&p, hover, 0.0f, &t) == SY_OK);
    CHECK_NEAR(t.thrust_n, 0.029f * 9.81f, 1e-6);
    CHECK_NEAR(t.q_d[0], 1.0f, 1e-6);
    CHECK(sy_ctl_attitude_target(&p, fall, 1.0f, &t) == SY_CLAMPED);
    CHECK_NEAR(t.thrust_n, p.min_vertical_force_n, 1e-7);
    CHECK_NEAR(t.q_d[0], cosf(0.5f), 1e-6);
    CHECK_NEAR(t.q_d[3], sinf(0.5f), 1e-6);
    CHECK(sy_ctl_attitude_target(&p, side, 0.0f, &t) == SY_CLAMPED);
    /* 45 deg tilt about body y (pitch forward): q = [cos 22.5, 0, sin 22.5, 0] */
    CHECK_NEAR(t.q_d[0], cosf(0.3926991f), 1e-6);
    CHECK_NEAR(t.q_d[2], sinf(0.3926991f), 1e-6);
    CHECK_NEAR(t.force_n[0], t.force_n[2], 1e-7);
    p.mass_kg = 0.0f;
    CHECK(sy_ctl_attitude_target(&p, hover, 0.0f, &t) == SY_ERR_RANGE);
}

static void test_attitude(void)
{
    sy_ctl_attitude_params_t p = sy_ctl_attitude_params_default();
    sy_ctl_attitude_out_t out;
    const float q[4] = {1.0f, 0.0f, 0.0f, 0.0f};
    /* 200 deg about z: the short way is -160 deg, so nu_z < 0 */
    const float qd[4] = {cosf(1.7453293f), 0.0f, 0.0f, sinf(1.7453293f)};
    const float w[3] = {0.0f, 0.0f, 0.0f};
    const float bad[4] = {0.0f, 0.0f, 0.0f, 0.0f};

    CHECK(sy_ctl_attitude(&p, q, w, qd, NULL, NULL, &out) == SY_OK);
    CHECK(out.nu_rad_s2[2] < 0.0f);
    CHECK_NEAR(out.nu_rad_s2[2], -800.0f * sinf(1.3962634f), 1e-2);
    CHECK(sy_ctl_attitude(&p, q, w, bad, NULL, NULL, &out) == SY_ERR_RANGE);
    CHECK(sy_ctl_attitude(&p, q, NULL, qd, NULL, NULL, &out) == SY_ERR_NULL);
}

static void test_mix(void)
{
    sy_ctl_mixer_params_t p = sy_ctl_mixer_params_default();
    sy_ctl_mix_out_t out;
    const float tau0[3] = {0.0f, 0.0f, 0.0f};
    const float tau1[3] = {2.0e-4f, -1.0e-4f, 5.0e-5f};
    const float tau_big[3] = {1.0e-2f, 1.0e-2f, 1.0e-2f};
    int i;

    CHECK(sy_ctl_mix(&p, 0.28f, tau0, &out) == SY_OK);
    for (i = 0; i < 4; i++) {
        CHECK_NEAR(out.force_n[i], 0.07f, 1e-7);
    }
    CHECK(sy_ctl_mix(&p, 0.28f, tau1, &out) == SY_OK);
    CHECK_NEAR(out.thrust_n, 0.28f, 1e-6);
    CHECK_NEAR(out.tau_n_m[0], tau1[0], 1e-8);
    CHECK_NEAR(out.tau_n_m[1], tau1[1], 1e-8);
    CHECK_NEAR(out.tau_n_m[2], tau1[2], 1e-8);
    CHECK(sy_ctl_mix(&p, 10.0f, tau_big, &out) == SY_CLAMPED);
    CHECK(out.flags & SY_MIX_THRUST_CLAMPED);
    CHECK(out.flags & SY_MIX_ROLL_PITCH_SCALED);
    for (i = 0; i < 4; i++) {
        CHECK(out.force_n[i] >= 0.0f && out.force_n[i] <= p.thrust_max_n);
    }
    CHECK_NEAR(out.tau_n_m[0], out.tau_n_m[1], 1e-8); /* roll:pitch ratio kept */
    CHECK(sy_ctl_mix(&p, 0.0f, tau1, &out) == SY_CLAMPED);
    CHECK(out.flags == (SY_MIX_TORQUE_SCALED | SY_MIX_YAW_SCALED));
    CHECK_NEAR(out.force_n[0] + out.force_n[1] + out.force_n[2] + out.force_n[3], 0.0f, 0.0);
    CHECK(sy_ctl_mix(&p, NAN, tau1, &out) == SY_ERR_NONFINITE);
    p.arm_m = -1.0f;
    CHECK(sy_ctl_mix(&p, 0.2f, tau1, &out) == SY_ERR_RANGE);
}

int main(void)
{
    test_vec3();
    test_cbf_row();
    test_clf_row();
    test_symmetric_checks();
    test_lqr();
    test_attitude_target();
    test_attitude();
    test_mix();
    return check_report("test_control");
}
