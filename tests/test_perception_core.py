"""The float32 C core (safeyaw.core) against independent references.

References: the float64 NumPy reference written from the paper (safeyaw.reference, itself
checked against scipy quadrature in test_reference_quadrature.py) and the dense-scan oracle
(tests/oracles.py: 0.05 deg scan of the reference Gamma-bar plus a bounded polish).
"""

from __future__ import annotations

import inspect
import math

import numpy as np
import pytest

import safeyaw.core as core
import safeyaw.reference as ref
from perception_configs import angle_error, flight_config, peak_width, wide_config
from perception_sweeps import optimality_chunk, run_chunks, yaw_agreement_chunk
from safeyaw import PointsOfInterest, Sensor, YawSearch

PERCEPTION = ["risk_peak", "confidence", "density", "quality", "radial_integral", "objective"]
PERCEPTION += ["desired_yaw"]
FINE = YawSearch(h_step=math.radians(1.0))


@pytest.mark.parametrize("name", PERCEPTION)
def test_same_signature_in_both_backends(name):
    """Contract: safeyaw.core and safeyaw.reference take the same parameters (names, kinds,
    defaults) in the same order."""

    def shape(fn):
        return [(p.name, p.kind, p.default) for p in inspect.signature(fn).parameters.values()]

    assert shape(getattr(core, name)) == shape(getattr(ref, name))


def _resolved_wide_config(rng, h_step):
    """wide_config with each beta_k capped so its peak spans >= 3 H steps."""
    pois, sensor = wide_config(rng)
    target = 3.0 * h_step
    r_e = np.minimum(pois.r, sensor.range)
    gap = np.maximum(pois.r - sensor.range, 0.0)
    excess = pois.r * r_e * target**2 - gap**2
    beta_max = np.where(excess > 0, 1.0 / np.maximum(excess, 1e-300), 1e3).clip(2e-3, 1e3)
    beta = np.exp(rng.uniform(np.log(1e-3), np.log(beta_max)))
    pois = PointsOfInterest(pois.r, pois.theta, pois.alpha, beta)
    assert np.all(peak_width(pois, sensor) >= target * (1 - 1e-9))
    return pois, sensor


@pytest.mark.slow
def test_gamma_matches_reference_on_10000_resolved_configurations():
    """|Gamma_C - Gamma_ref| <= 1e-4 max Gamma_ref on 10,000 configurations with the
    quadrature test's ranges, when the 1 deg H grid resolves every peak (>= 3 steps)."""
    rng = np.random.default_rng(20261214)
    worst = 0.0
    for _ in range(10_000):
        pois, sensor = _resolved_wide_config(rng, FINE.h_step)
        psi = rng.uniform(-math.pi, math.pi, 16)
        g_ref = ref.objective(psi, pois, sensor)
        g_c = core.objective(psi, pois, sensor, FINE)
        scale = float(np.max(ref.objective(np.linspace(-math.pi, math.pi, 24), pois, sensor)))
        scale = max(scale, float(np.max(g_ref)))
        if scale == 0.0:
            assert np.all(g_c == 0.0)
            continue
        worst = max(worst, float(np.max(np.abs(g_c - g_ref))) / scale)
    print(f"max |Gamma_C - Gamma_ref| / max Gamma_ref = {worst:.2e}")
    assert worst <= 1e-4


@pytest.mark.slow
def test_gamma_at_the_flight_step_is_close_to_the_reference():
    """At the default H step (9 deg) the C Gamma stays within 10 % of max Gamma_ref on the
    flight population (measured 8.2e-2). The worst cases are obstacles just beyond the
    range with beta near 30/m^2, whose H peak is about 2 deg wide: no 9 deg grid resolves
    it. The optimality test shows psi_d is far more accurate than that."""
    rng = np.random.default_rng(7)
    worst = 0.0
    for _ in range(2_000):
        pois, sensor, _, _ = flight_config(rng)
        psi = np.linspace(-math.pi, math.pi, 40, endpoint=False)
        g_ref = ref.objective(psi, pois, sensor)
        worst = max(
            worst,
            float(np.max(np.abs(core.objective(psi, pois, sensor) - g_ref)))
            / max(float(np.max(g_ref)), 1e-300),
        )
    print(f"default h_step {math.degrees(YawSearch().h_step):g} deg: max rel error {worst:.2e}")
    assert worst <= 1e-1


def test_radial_integral_matches_reference():
    """H from the C core (fast log/atan2 in float32) against the float64 closed form, on the
    quadrature test's ranges (measured: about 5e-6)."""
    rng = np.random.default_rng(3)
    worst = 0.0
    inside = 0
    for _ in range(2_000):
        pois, sensor = wide_config(rng)
        theta = rng.uniform(-math.pi, math.pi, 8)
        h_ref = ref.radial_integral(theta, pois, sensor)
        if np.max(h_ref) == 0.0:
            continue
        err = np.max(np.abs(core.radial_integral(theta, pois, sensor) - h_ref)) / np.max(h_ref)
        worst = max(worst, float(err))
        inside += int(np.any(pois.r < sensor.range))
    print(f"max |H_C - H_ref| / max H_ref = {worst:.2e}; {inside} configs with r_k < rho")
    assert worst <= 2e-5
    assert inside > 500


@pytest.mark.slow
def test_radial_slope_matches_finite_differences_of_the_reference():
    """dH/dtheta from the C core (what the Hermite H grid samples) against a fourth-order
    central difference (step 1e-3 rad, truncation about 1e-6 relative) of the float64
    reference H, on the flight population; error relative to max |dH_ref| + max H_ref."""
    from safeyaw.core._ffi import ffi, lib
    from safeyaw.core.perception import pois_to_c, sensor_to_c

    rng = np.random.default_rng(5)
    worst = 0.0
    step = 1e-3
    for _ in range(1_000):
        pois, sensor, _, _ = flight_config(rng)
        theta = rng.uniform(-math.pi, math.pi, 16)
        h = ffi.new("float[16]")
        slope = ffi.new("float[16]")
        values = ffi.new("float[16]", theta.tolist())
        status = lib.sy_radial_integral(pois_to_c(pois), sensor_to_c(sensor), values, 16, h, slope)
        assert status == lib.SY_OK

        h_ref = [ref.radial_integral(theta + k * step, pois, sensor) for k in (-2, -1, 0, 1, 2)]
        fd = (8.0 * (h_ref[3] - h_ref[1]) - (h_ref[4] - h_ref[0])) / (12.0 * step)
        scale = float(np.max(np.abs(fd)) + np.max(h_ref[2]))
        worst = max(worst, float(np.max(np.abs(np.array(ffi.unpack(slope, 16)) - fd))) / scale)
    print(f"max |dH_C - dH_fd| / (max |dH| + max H) = {worst:.2e}")
    assert worst <= 1e-4


def test_desired_yaw_matches_reference_when_unambiguous():
    """psi_d(C) within 0.1 deg of psi_d(reference) whenever the best local maximum of
    Gamma-bar beats the runner-up by more than 1 % (margin from a 1 deg oracle scan), on
    2,000 flight configurations, with the C core sampling H at 1 deg (equivalence of the
    maths; the flight grid is judged against the true maximiser below)."""
    errors = np.array(run_chunks(yaw_agreement_chunk, 11, chunks=8, per_chunk=250))
    print(
        f"{errors.size} unambiguous of 2000: |psi_C - psi_ref| deg: median {np.median(errors):.4f}"
        f" p99 {np.percentile(errors, 99):.4f} max {errors.max():.4f}"
    )
    assert errors.size > 1000
    assert errors.max() <= 0.1


def test_finer_search_grid_converges_to_the_same_maximisers():
    """Self-consistency of the search paths: a 3 deg search on the default 9 deg H grid
    puts two of every three grid points between H nodes (several weight sets per turn,
    the bracket slopes each from their own window), yet refines to the same root of the
    same interpolated Gamma-bar as the 9 deg search (one weight set) whenever both find
    the same peak; where they differ, the finer grid's value is at least as good. On 400
    flight configurations (both qualities)."""
    rng = np.random.default_rng(2027)
    fine = math.radians(3.0)
    same = 0
    for _ in range(400):
        pois, sensor, search, psi_prev = flight_config(rng, max_points=12)
        psi_9, value_9 = core.desired_yaw(pois, sensor, search, psi_prev)
        finer = YawSearch(increment=fine, penalty=search.penalty, h_step=search.h_step)
        psi_3, value_3 = core.desired_yaw(pois, sensor, finer, psi_prev)
        if math.degrees(angle_error(psi_3, psi_9)) <= 0.01:
            same += 1
            assert value_3 == pytest.approx(value_9, rel=1e-5, abs=1e-30)
        else:
            assert value_3 >= value_9 - 1e-5 * abs(value_9), (psi_9, psi_3, value_9, value_3)
    print(f"3 deg and 9 deg searches agree within 0.01 deg on {same} of 400")
    assert same >= 360


@pytest.mark.parametrize(("increment_deg", "h_step_deg"), [(9, 9), (3, 9), (18, 9), (36, 4.5)])
def test_grid_search_values_match_the_general_evaluation(increment_deg, h_step_deg):
    """The search grid's Gamma (window_dot4: its shared-node loop when grid points are one
    H step apart, its strided loop when they are several apart) against Gamma from the
    general evaluation at the same angles (edge weights and interior sums, another
    formula of the same interpolant): the grid maximum the search reports agrees within
    1e-5 of it, on 300 flight configurations without rate penalty."""
    from safeyaw.core._ffi import ffi, lib
    from safeyaw.core.perception import pois_to_c, search_to_c, sensor_to_c

    rng = np.random.default_rng(int(10 * increment_deg + h_step_deg))
    search = YawSearch(increment=math.radians(increment_deg), h_step=math.radians(h_step_deg))
    grid = -math.pi + math.radians(increment_deg) * np.arange(round(360 / increment_deg))
    worst = 0.0
    for _ in range(300):
        pois, sensor, _, psi_prev = flight_config(rng)
        work = ffi.new("sy_perception_work_t *")
        result = ffi.new("sy_yaw_result_t *")
        status = lib.sy_desired_yaw(
            pois_to_c(pois), sensor_to_c(sensor), search_to_c(search), psi_prev, work, result
        )
        assert status == 0
        expected = np.max(core.objective(grid, pois, sensor, search))
        worst = max(worst, abs(result.gamma_max - expected) / expected)
    print(f"increment {increment_deg} deg, H step {h_step_deg} deg: max rel diff {worst:.1e}")
    assert worst <= 1e-5


@pytest.mark.slow
def test_search_optimality_against_dense_scan():
    """At the default search (9 deg increment, default H step) psi_d is within 0.5 deg of
    the true global maximiser (0.05 deg scan of the reference plus polish) for >= 99 % of
    unambiguous configurations, and never on a lesser local maximum (its reference value
    beats the runner-up, which is >= 1 % below the best)."""
    rows = run_chunks(optimality_chunk, 2026, chunks=8, per_chunk=75)
    errors = np.array([e for e, _ in rows])
    within = float(np.mean(errors <= 0.5))
    print(
        f"{errors.size} unambiguous of 600: error deg median {np.median(errors):.4f}, "
        f"p90 {np.percentile(errors, 90):.4f}, p99 {np.percentile(errors, 99):.4f}, "
        f"max {errors.max():.4f}; within 0.5 deg: {100 * within:.1f} %"
    )
    assert all(beats for _, beats in rows)
    assert errors.size >= 300
    assert within >= 0.99


def test_no_points_keeps_previous_yaw():
    sensor = Sensor(0.5, 0.7, 3.0)
    empty = PointsOfInterest([], [], [], [])
    psi, value = core.desired_yaw(empty, sensor, YawSearch(), 3.0)
    assert psi == pytest.approx(3.0, abs=1e-6) and value == 0.0
    assert core.desired_yaw(empty, sensor, YawSearch(), -math.pi)[0] == pytest.approx(math.pi)


@pytest.mark.parametrize("zero_alpha", ["none", "first", "all"])
def test_objective_does_not_depend_on_prior_workspace_contents(zero_alpha):
    """sy_objective_prepare overwrites every H sample it later reads: a workspace filled
    with NaN bit patterns (and one left over from another problem) gives the same Gamma,
    bit for bit, as a zeroed one; also when the first points have alpha = 0 (the first
    point sampled stores its samples, the others add) and when every point does (Gamma
    is 0). Both H grids that split into blocks of 4 and of 2 nodes."""
    from safeyaw.core._ffi import ffi, lib
    from safeyaw.core.perception import pois_to_c, search_to_c, sensor_to_c

    rng = np.random.default_rng(31)
    psi = np.linspace(-3.1, 3.1, 61).astype(np.float32)
    for h_step in (9.0, 12.0):  # 40 nodes (blocks of 4), 30 nodes (blocks of 2)
        search = YawSearch(h_step=math.radians(h_step))
        for _ in range(20):
            pois, sensor, _, _ = flight_config(rng, max_points=6)
            alpha = np.array(pois.alpha)
            alpha[: {"none": 0, "first": 2, "all": len(alpha)}[zero_alpha]] = 0.0
            pois = PointsOfInterest(pois.r, pois.theta, alpha, pois.beta)
            results = []
            for fill in (b"\x00", b"\xff", None):
                work = ffi.new("sy_perception_work_t *")
                if fill is not None:
                    ffi.memmove(work, fill * ffi.sizeof(work[0]), ffi.sizeof(work[0]))
                else:  # left over from another problem
                    other, other_sensor, _, _ = flight_config(rng, max_points=6)
                    lib.sy_objective_prepare(
                        pois_to_c(other), sensor_to_c(other_sensor), search_to_c(search), work
                    )
                c_pois, c_sensor, c_search = (
                    pois_to_c(pois),
                    sensor_to_c(sensor),
                    search_to_c(search),
                )
                assert lib.sy_objective_prepare(c_pois, c_sensor, c_search, work) == 0
                gamma = np.empty_like(psi)
                buf_in = ffi.cast("float *", ffi.from_buffer(psi))
                buf_out = ffi.cast("float *", ffi.from_buffer(gamma))
                assert lib.sy_objective_eval(work, buf_in, len(psi), buf_out) == 0
                results.append(gamma)
            assert np.all(np.isfinite(results[0]))
            assert all(np.array_equal(results[0], r) for r in results[1:])
            if zero_alpha == "all":
                assert np.all(results[0] == 0.0)


def test_penalty_is_wrapped_across_pi():
    """A peak just past -pi seen from psi_prev just below +pi is 2 deg away, not 358."""
    sensor = Sensor(math.radians(30), math.radians(40), 3.0)
    pois = PointsOfInterest([1.0, 1.0], [-math.pi + 0.02, 0.0], [1.0, 1.0], [10.0, 10.0])
    search = YawSearch(penalty=0.05)
    psi, _ = core.desired_yaw(pois, sensor, search, math.pi - 0.01)
    assert angle_error(psi, -math.pi + 0.02) < math.radians(1.0)


def test_risk_peak_and_confidence_match_reference():
    h = np.linspace(-5, 40, 101)
    tau = np.linspace(0, 10, 101)
    np.testing.assert_allclose(core.risk_peak(h, 2.0, 0.3), ref.risk_peak(h, 2.0, 0.3), rtol=3e-6)
    np.testing.assert_allclose(
        core.confidence(tau, 10.0, 0.5), ref.confidence(tau, 10.0, 0.5), rtol=3e-6
    )


def test_density_and_quality_match_reference():
    rng = np.random.default_rng(5)
    for _ in range(200):
        pois, sensor = wide_config(rng, max_points=8)
        r = rng.uniform(0, 2 * sensor.range, 50)
        theta = rng.uniform(-math.pi, math.pi, 50)
        np.testing.assert_allclose(
            core.density(r, theta, pois),
            ref.density(r, theta, pois),
            rtol=2e-5,
            atol=2e-6 * float(np.max(pois.alpha)),
        )
        delta = rng.uniform(-4, 4, 50)
        np.testing.assert_allclose(
            core.quality(delta, sensor), ref.quality(delta, sensor), rtol=0, atol=2e-6
        )


def test_risk_peak_clamps_and_reports():
    """Eq. Peak is clamped at exp(20) so alpha stays finite; the status says so."""
    lib, ffi = core.lib, core.ffi
    h = ffi.new("float[2]", [-1e6, 1.0])
    out = ffi.new("float[2]")
    assert lib.sy_risk_peak(h, 2, 1.0, 1.0, out) == lib.SY_CLAMPED
    assert out[0] == pytest.approx(math.exp(20), rel=1e-6)
    assert out[1] == pytest.approx(math.exp(-1), rel=1e-6)
