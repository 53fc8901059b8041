/* White-box checks of the yaw search's internal paths (firmware/core/src/perception.c is
 * included, so its static functions are reachable; the Makefile links this test without
 * the separate perception object). Each fast path is checked against the general
 * evaluation objective_at, another formula of the same interpolant:
 *  - window_dot4's shared-node loop (windows one H step apart) and its strided loop,
 *    against objective_at's Gamma at the same grid angles;
 *  - the bracket slopes of shared_grid_slopes, also for a second candidate reusing the
 *    first one's slope weights, against objective_at's dGamma/dpsi;
 *  - the periodic copies of H that window_dot4 reads past the turn. */
#include "check.h"
#include "perception.c"

#include <stdint.h>

static uint32_t rng_state = 12345u;

static float uniform(float lo, float hi)
{
    rng_state = rng_state * 1664525u + 1013904223u;
    return lo + (hi - lo) * (float)(rng_state >> 8) * (1.0f / 16777216.0f);
}

static void random_problem(sy_pois_t *pois, sy_sensor_t *sensor)
{
    *sensor = sy_sensor_default();
    sensor->half_fov_rad = uniform(0.26f, 1.05f); /* 15-60 deg */
    sensor->kappa_rad = sensor->half_fov_rad + uniform(0.0f, 1.0f);
    sensor->quality = (uniform(0.0f, 1.0f) < 0.5f) ? SY_QUALITY_COSINE : SY_QUALITY_BINARY;
    pois->count = 1 + (int)uniform(0.0f, 8.0f);
    for (int k = 0; k < pois->count; k++) {
        pois->r_m[k] = uniform(0.2f, 6.0f);
        pois->theta_rad[k] = uniform(-3.1f, 3.1f);
        pois->alpha[k] = uniform(0.01f, 1.0f);
        pois->beta_per_m2[k] = uniform(0.5f, 30.0f);
    }
}

/* Largest |a - b| relative to the largest |b| over n values. */
static double relative_gap(const float *a, const float *b, int n)
{
    double gap = 0.0, scale = 1e-30;
    for (int i = 0; i < n; i++) {
        gap = fmax(gap, fabs((double)a[i] - (double)b[i]));
        scale = fmax(scale, fabs((double)b[i]));
    }
    return gap / scale;
}

static sy_perception_work_t work;

/* The search grid's Gamma against objective_at for one search increment and H step. */
static double grid_gap(float increment_deg, float h_step_deg)
{
    double worst = 0.0;
    for (int trial = 0; trial < 200; trial++) {
        sy_pois_t pois;
        sy_sensor_t sensor;
        random_problem(&pois, &sensor);
        sy_search_t search = sy_search_default();
        search.increment_rad = increment_deg * (SY_PI / 180.0f);
        search.h_step_rad = h_step_deg * (SY_PI / 180.0f);
        CHECK(sy_objective_prepare(&pois, &sensor, &search, &work) == SY_OK);
        const int steps = SY_TRIG_TABLE_SIZE / work.search_stride;
        penalised_t g = {&work, 0.0f, 0.0f, 0};
        search_grid(&g, work.search_stride, steps, work.gamma_grid);
        float expected[SY_MAX_SEARCH];
        for (int i = 0; i < steps; i++) {
            expected[i] = objective_at(&work, -SY_PI + (float)i * (SY_TWO_PI / (float)steps), 0);
        }
        worst = fmax(worst, relative_gap(work.gamma_grid, expected, steps));
    }
    return worst;
}

/* The bracket slopes at grid points index - 1, index, index + 1 against objective_at's,
 * for two candidates in a row (the second reuses the first's slope weights). */
static double slope_gap(void)
{
    double worst = 0.0;
    for (int trial = 0; trial < 200; trial++) {
        sy_pois_t pois;
        sy_sensor_t sensor;
        random_problem(&pois, &sensor);
        const sy_search_t search = sy_search_default(); /* 9 deg: shared edge fractions */
        CHECK(sy_objective_prepare(&pois, &sensor, &search, &work) == SY_OK);
        const int steps = SY_TRIG_TABLE_SIZE / work.search_stride;
        penalised_t g = {&work, 0.0f, 0.0f, 0};
        search_grid(&g, work.search_stride, steps, work.gamma_grid);
        CHECK(work.weight_slope == 0);
        for (int candidate = 0; candidate < 2; candidate++) {
            const int index = (int)uniform(0.0f, (float)steps);
            const grid_slopes_t got = shared_grid_slopes(&work, index, steps, work.search_stride);
            CHECK(work.weight_slope == 1);
            float expected[3];
            for (int n = 0; n < 3; n++) {
                const int point = (index + n + steps - 1) % steps;
                objective_at(&work, -SY_PI + (float)point * (SY_TWO_PI / (float)steps),
                             &expected[n]);
            }
            worst = fmax(worst, relative_gap(got.slope, expected, 3));
        }
    }
    return worst;
}

/* The periodic copies after sy_objective_prepare: node M + j repeats node j for as many
 * nodes as window_dot4 can read, also for a window of nearly the whole turn (sigma just
 * below pi) on the finest grid, where they fill the arrays to the last entry. */
static int copies_periodic(float sigma_rad, float h_step_deg)
{
    sy_pois_t pois;
    sy_sensor_t sensor;
    random_problem(&pois, &sensor);
    sensor.half_fov_rad = sigma_rad;
    sensor.kappa_rad = SY_PI;
    sy_search_t search = sy_search_default();
    search.h_step_rad = h_step_deg * (SY_PI / 180.0f);
    if (sy_objective_prepare(&pois, &sensor, &search, &work) != SY_OK) {
        return 0;
    }
    const int m = work.grid_nodes;
    const int reads = (int)(2.0f * sigma_rad / work.step_rad) + 6; /* window_dot4's reach */
    int periodic = m + reads <= (int)(sizeof work.h / sizeof work.h[0]);
    for (int j = 0; periodic && j < reads; j++) {
        periodic = work.h[m + j] == work.h[j % m] && work.dh[m + j] == work.dh[j % m];
    }
    return periodic;
}

int main(void)
{
    CHECK(copies_periodic(SY_PI - 1e-4f, 1.0f));
    CHECK(copies_periodic(SY_PI - 0.01f, 1.0f));
    CHECK(copies_periodic(SY_PI - 1e-4f, 9.0f));
    CHECK(copies_periodic(0.5f, 1.0f));

    /* advance 1 (shared-node loop): 9/9 deg, 3/9 deg (three repeats); strided: 18/9, 36/4.5 */
    const float configs[4][2] = {{9.0f, 9.0f}, {3.0f, 9.0f}, {18.0f, 9.0f}, {36.0f, 4.5f}};
    for (int c = 0; c < 4; c++) {
        const double gap = grid_gap(configs[c][0], configs[c][1]);
        printf("grid Gamma, increment %g deg, H step %g deg: max gap / max Gamma %.1e\n",
               (double)configs[c][0], (double)configs[c][1], gap);
        CHECK(gap <= 1e-5);
    }
    const double gap = slope_gap();
    printf("bracket slopes: max gap / max |slope| %.1e\n", gap);
    CHECK(gap <= 1e-4);
    return check_report("test_perception_internal");
}
