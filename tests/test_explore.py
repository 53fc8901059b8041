"""The exploration term of ``safety-aware-explore`` (ours; docs/perception.md "Exploration").

References, each independent of the C core:
* the disc mass M against scipy's dblquad of the density over the disc;
* the smoothstep density E against its definition (partition of unity, C1 joins) and the
  C ``sy_explore_density`` against :mod:`safeyaw.reference.explore`;
* the window integral of E Q against scipy's adaptive quad;
* h_j of the hypothetical obstacle against the reference ``cbf_row`` of an explicit obstacle;
* the whole C step (method 4) against the float64 reference controller, psi_d judged by the
  reference objective (the C samples H on its grid);
* the scaling claim: a real obstacle riskier than any unseen one still wins the camera.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.integrate import dblquad, quad

import safeyaw.core.perception as cperc
from safeyaw.core._ffi import ffi, lib
from safeyaw.core.controller import controller_step as core_step
from safeyaw.params import PointsOfInterest, Sensor, YawSearch
from safeyaw.reference.controller import (
    ControllerParams,
    ControllerState,
    Obstacles,
    Setpoint,
    VehicleState,
    YawMethod,
    _perceive,
)
from safeyaw.reference.controller import controller_step as ref_step
from safeyaw.reference.explore import (
    EXPLORE_BEARINGS,
    bearings,
    explore_density,
    explore_mass,
    explore_objective,
    explore_values,
)
from safeyaw.reference.perception import objective
from safeyaw.reference.safety import CbfParams, cbf_row

SENSOR = Sensor(half_fov=math.radians(43.5), kappa=math.radians(45.0), range=1.5, quality="cosine")
EXPLORE = ControllerParams(yaw_method=YawMethod.SAFETY_EXPLORE)


def test_sizes_match_the_c_core():
    state = ffi.new("sy_controller_state_t *")
    assert len(state.explore_clear) == EXPLORE_BEARINGS == cperc.EXPLORE_BEARINGS
    assert len(ffi.new("sy_perception_input_t *").explore_h) == EXPLORE_BEARINGS


@pytest.mark.parametrize(("beta", "rho"), [(10.0, 1.5), (1.0, 3.0), (0.1, 0.5), (100.0, 1.0)])
def test_disc_mass_closed_form(beta, rho):
    # the disc |z| <= rho in polar coordinates, the unit peak at z_e = (rho, 0)
    def f(r, th):
        d2 = r * r - 2.0 * r * rho * math.cos(th) + rho * rho
        return r / (beta * d2 + 1.0)

    # quad over r split at the peak's radius, then over theta
    def ring(th):
        return quad(f, 0.0, rho, args=(th,), epsabs=1e-13, epsrel=1e-12, points=[rho])[0]

    numeric = quad(ring, -math.pi, math.pi, epsabs=1e-12, epsrel=1e-11, points=[0.0], limit=200)[0]
    assert explore_mass(beta, rho) == pytest.approx(numeric, rel=1e-8)
    # dblquad as a second, cruder check
    crude = dblquad(lambda r, th: f(r, th), -math.pi, math.pi, 0.0, rho, epsabs=1e-9)[0]
    assert explore_mass(beta, rho) == pytest.approx(crude, rel=1e-5)


def test_density_is_a_c1_partition_of_unity():
    th = np.linspace(-math.pi, math.pi, 2001)
    e, de = explore_density(th, np.ones(EXPLORE_BEARINGS))
    assert np.allclose(e, 1.0) and np.allclose(de, 0.0)
    rng = np.random.default_rng(1)
    vals = rng.uniform(0.0, 2.0, EXPLORE_BEARINGS)
    knots = bearings()
    e_k, _ = explore_density(knots, vals)
    assert np.allclose(e_k, vals)  # interpolates
    eps = 1e-7
    left, dl = explore_density(knots - eps, vals)
    right, dr = explore_density(knots + eps, vals)
    assert np.allclose(left, right, atol=1e-6) and np.allclose(dl, 0.0, atol=1e-5)
    assert np.allclose(dr, 0.0, atol=1e-5)  # the slope vanishes at each bearing: C1
    # slope against a central difference away from the knots
    mid = knots + 0.37 * 2 * math.pi / EXPLORE_BEARINGS
    e1, _ = explore_density(mid + 1e-6, vals)
    e0, _ = explore_density(mid - 1e-6, vals)
    _, dm = explore_density(mid, vals)
    assert np.allclose((e1 - e0) / 2e-6, dm, rtol=1e-6, atol=1e-7)


def test_c_density_matches_reference():
    rng = np.random.default_rng(2)
    vals = rng.uniform(0.0, 5.0, EXPLORE_BEARINGS)
    th = rng.uniform(-7.0, 7.0, 500)
    e_c, de_c = cperc.explore_density(th, vals)
    e_r, de_r = explore_density(th, vals)
    assert np.max(np.abs(e_c - e_r)) < 5e-6 * vals.max()
    assert np.max(np.abs(de_c - de_r)) < 5e-5 * vals.max()


@pytest.mark.parametrize("quality", ["cosine", "binary"])
def test_window_integral_against_quad(quality):
    sensor = Sensor(half_fov=0.6, kappa=0.8, range=1.5, quality=quality)
    vals = np.random.default_rng(3).uniform(0.0, 1.0, EXPLORE_BEARINGS)
    for psi in (-3.1, -1.0, 0.0, 0.3, 2.9):
        if quality == "cosine":
            k = math.cos(sensor.kappa)

            def q(d, k=k):
                return (math.cos(d) - k) / (1.0 - k)
        else:

            def q(d):
                return 1.0

        def f(t, psi=psi, q=q):
            return float(explore_density(t, vals)[0]) * q(psi - t)

        lo, hi = psi - sensor.half_fov, psi + sensor.half_fov
        numeric = quad(f, lo, hi, epsabs=1e-13, epsrel=1e-12, limit=200)[0]
        assert explore_objective(psi, vals, sensor) == pytest.approx(numeric, rel=1e-9)


def _values(clear, yaw, dt, v, mu, **kw):
    p = EXPLORE.perception
    args = dict(
        speed_m_s=0.5, radius_m=0.1, uav_radius_m=0.0685, safety_factor=1.5, zeta=1.0,
        omega_n_rad_s=2.0, alpha_obs=p.alpha_obs, gamma=p.gamma, beta_obs=p.beta_obs,
        sensor=SENSOR,
    )  # fmt: skip
    args.update(kw)
    return explore_values(clear, yaw, dt, v, mu, **args)


def test_h_is_eq_cbf_of_the_hypothetical_obstacle():
    v = np.array([0.7, -0.4, 0.2])
    mu = np.array([0.5, 0.3, -0.2])
    _, e = _values(np.zeros(EXPLORE_BEARINGS), 0.0, 0.0, v, mu)
    p = EXPLORE.perception
    scale = explore_mass(p.beta_obs, SENSOR.range) / (2.0 * SENSOR.half_fov)
    cbf = CbfParams(radius_m=1.5 * (0.1 + 0.0685), zeta=1.0, omega_n_rad_s=2.0)
    r = np.array([0.3, -0.2, 1.0])
    for j, th in enumerate(bearings()):
        u = np.array([math.cos(th), math.sin(th), 0.0])
        row = cbf_row(r, v, r + SENSOR.range * u, -0.5 * u, cbf, np.zeros(3), mu=mu)
        in_view = abs(math.remainder(th, 2 * math.pi)) <= SENSOR.half_fov
        expected = 0.0 if in_view else p.alpha_obs * math.exp(-p.gamma * row.h) * scale
        assert e[j] == pytest.approx(expected, rel=1e-12, abs=1e-300)


def test_confidence_decay_and_view():
    clear = np.full(EXPLORE_BEARINGS, 0.8)
    v = np.array([0.3, 0.4, 0.0])  # |v_xy| = 0.5
    c, e = _values(clear, 1.0, 0.1, v, np.zeros(3))
    in_view = (
        np.abs(np.remainder(bearings() - 1.0 + math.pi, 2 * math.pi) - math.pi) <= SENSOR.half_fov
    )
    assert in_view.sum() == 5  # 87 deg covers 5 bearings 18 deg apart here
    assert np.all(c[in_view] == 1.0) and np.all(e[in_view] == 0.0)
    decayed = 0.8 * math.exp(-0.1 * (0.5 + 0.5) / 1.5)
    assert np.allclose(c[~in_view], decayed, rtol=1e-14)
    assert np.all(e[~in_view] > 0.0)
    c0, _ = _values(clear, 1.0, 0.0, v, np.zeros(3))  # first step: no decay
    assert np.all(c0[~in_view] == 0.8)


def _random_state(rng):
    yaw = rng.uniform(-math.pi, math.pi)
    q = [math.cos(yaw / 2), 0.02, -0.03, math.sin(yaw / 2)]
    veh = VehicleState(r_m=[0.0, 0.0, 1.0], v_m_s=rng.normal(0.0, 0.6, 3) * [1, 1, 0.2], q=q)
    n = int(rng.integers(0, 4))
    ang = rng.uniform(-math.pi, math.pi, n)
    dist = rng.uniform(0.4, 2.5, n)
    pos = np.stack([dist * np.cos(ang), dist * np.sin(ang), 1.0 + rng.normal(0, 0.1, n)], 1)
    obs = Obstacles(
        position_m=pos.reshape(n, 3),
        velocity_m_s=rng.normal(0.0, 0.4, (n, 3)),
        radius_m=np.full(n, 0.1),
        tau_s=rng.uniform(0.0, 1.5, n),
    )
    state = ControllerState(
        psi_prev_rad=rng.uniform(-math.pi, math.pi),
        mu_prev_m_s2=rng.normal(0.0, 0.5, 3),
        explore_clear=rng.uniform(0.0, 1.0, EXPLORE_BEARINGS),
        t_prev_s=2.0,
    )
    sp = Setpoint(r_d_m=[0.1, 0.0, 1.0], v_d_m_s=[0.5, 0.0, 0.0])
    return veh, sp, obs, state


def test_core_step_matches_reference():
    rng = np.random.default_rng(14)
    worst = 0.0
    for _ in range(40):
        veh, sp, obs, state = _random_state(rng)
        c = core_step(veh, sp, obs, 2.002, state=state, params=EXPLORE)
        r = ref_step(veh, sp, obs, 2.002, state=state, params=EXPLORE)
        scale = max(float(np.max(r.explore_h)), 1e-30)
        assert np.max(np.abs(c.explore_h - r.explore_h)) <= 2e-5 * scale
        assert np.allclose(c.state.explore_clear, r.state.explore_clear, atol=2e-6)
        # psi_d: the reference objective at the C's choice is within the C grid's accuracy
        # (H sampled every 9 deg) of the reference optimum
        p = EXPLORE.perception
        pois = _pois(veh, obs, state, p)
        g_c = float(objective(c.psi_d_rad, pois, p.sensor, explore=r.explore_h))
        g_r = float(objective(r.psi_d_rad, pois, p.sensor, explore=r.explore_h))
        assert g_c >= g_r - 2e-3 * abs(g_r)
        worst = max(worst, (g_r - g_c) / abs(g_r))
        assert c.diag.gamma_max == pytest.approx(r.diag.gamma_max, rel=3e-3)
    assert worst < 2e-3


def _pois(veh, obs, state, p):
    """The safety-aware points of the step, from the reference's own stages."""
    from safeyaw.reference.perception import confidence, risk_peak

    cbf = CbfParams(radius_m=1.5 * (0.1 + 0.0685), zeta=1.0, omega_n_rad_s=2.0)
    h = np.array(
        [
            cbf_row(veh.r_m, veh.v_m_s, obs.position_m[k], obs.velocity_m_s[k], cbf,
                    np.zeros(3), mu=state.mu_prev_m_s2).h
            for k in range(obs.count)
        ]
    )  # fmt: skip
    d = obs.position_m - veh.r_m
    return PointsOfInterest(
        r=np.hypot(d[:, 0], d[:, 1]),
        theta=np.arctan2(d[:, 1], d[:, 0]),
        alpha=np.atleast_1d(risk_peak(h, p.alpha_obs, p.gamma)).astype(float),
        beta=np.atleast_1d(confidence(obs.tau_s, p.beta_obs, p.lambda_per_s)).astype(float),
    )


def test_desired_yaw_core_against_reference_on_a_fine_grid():
    """With H sampled every 1 deg the C search matches the reference closely."""
    rng = np.random.default_rng(5)
    search = YawSearch(increment=math.radians(3.0), h_step=math.radians(1.0))
    pois = PointsOfInterest(r=[0.9], theta=[0.4], alpha=[0.2], beta=[10.0])
    for _ in range(10):
        vals = rng.uniform(0.0, 0.05, EXPLORE_BEARINGS)
        psi_c, _ = cperc.desired_yaw(pois, SENSOR, search, 0.0, explore=vals)
        g_c = float(objective(psi_c, pois, SENSOR, explore=vals))
        from safeyaw.reference.perception import desired_yaw

        psi_r, g_r = desired_yaw(pois, SENSOR, search, 0.0, explore=vals)
        assert g_c >= g_r - 2e-5 * abs(g_r)
        g_grid = cperc.objective(np.array([psi_r]), pois, SENSOR, search, explore=vals)
        assert float(g_grid[0]) == pytest.approx(g_r, rel=2e-5)


def test_a_risky_real_obstacle_still_wins():
    """One stale sector around -2 rad (never seen), everything else seen just now, and a
    real obstacle at 1.2 m on bearing +2 rad. If it is riskier than an unseen obstacle at
    the range edge (h below h_edge), the camera stays on it; if it is far less risky, the
    camera turns to the stale sector."""
    stale = np.abs(np.remainder(bearings() + 2.0 + math.pi, 2 * math.pi) - math.pi) < 0.7
    clear = np.where(stale, 0.0, 1.0)
    _, e = _values(clear, 2.0, 0.0, np.zeros(3), np.zeros(3))
    assert np.all(e[~stale] == 0.0) and np.all(e[stale] > 0.0)
    p = replace(EXPLORE.perception, sensor=SENSOR)
    # eq. CBF of the hypothetical obstacle at hover: w^2 (rho - R) - 2 zeta w v_o
    h_edge = 4.0 * (1.5 - 1.5 * (0.1 + 0.0685)) - 2.0 * 2.0 * 0.5
    for h_real, target in ((h_edge - 1.0, 2.0), (h_edge + 6.0, -2.0)):
        psi, _, _ = _perceive(
            p, np.array([1.2]), np.array([2.0]), np.array([h_real]), np.array([0.0]), 2.0, e
        )
        assert abs(math.remainder(psi - target, 2 * math.pi)) < 0.4, (h_real, psi)


@pytest.mark.parametrize("step", [core_step, ref_step], ids=["core", "reference"])
def test_bad_exploration_input(step):
    with pytest.raises(ValueError, match="explore_speed_m_s"):
        ControllerParams(explore_speed_m_s=-1.0)
    with pytest.raises(ValueError, match="explore_radius_m"):
        ControllerParams(explore_radius_m=11.0)
    with pytest.raises(ValueError, match="explore_clear"):
        ControllerState(explore_clear=np.full(EXPLORE_BEARINGS, 1.5))
    with pytest.raises(ValueError, match="explore"):
        cperc.explore_density(0.0, np.full(EXPLORE_BEARINGS, -1.0))
    # a valid step keeps c_j in [0, 1] and e_j >= 0
    veh, sp, obs, state = _random_state(np.random.default_rng(9))
    out = step(veh, sp, obs, 2.002, state=state, params=EXPLORE)
    assert np.all((out.state.explore_clear >= 0) & (out.state.explore_clear <= 1))
    assert np.all(out.explore_h >= 0)


def test_c_rejects_bad_values():
    e = ffi.new("float[]", [0.0] * EXPLORE_BEARINGS)
    th = ffi.new("float[1]", [0.1])
    out = ffi.new("float[1]")
    e[3] = float("nan")
    assert lib.sy_explore_density(e, th, 1, out, out) == lib.SY_ERR_NONFINITE
    e[3] = -1.0
    assert lib.sy_explore_density(e, th, 1, out, out) == lib.SY_ERR_RANGE
    e[3] = 0.0
    assert lib.sy_explore_density(ffi.NULL, th, 1, out, out) == lib.SY_ERR_NULL
    assert lib.sy_explore_density(e, th, -1, out, out) == lib.SY_ERR_COUNT
    # the perception step rejects an explore flag that is not 0 or 1
    params = ffi.new("sy_perception_params_t *", lib.sy_perception_params_default())
    inp = ffi.new("sy_perception_input_t *")
    inp.explore = 2
    work = ffi.new("sy_perception_work_t *")
    res = ffi.new("sy_yaw_result_t *")
    assert lib.sy_perception_step(params, inp, 0.0, work, res) == lib.SY_ERR_RANGE
    inp.explore = 1
    inp.explore_h[0] = float("inf")
    assert lib.sy_perception_step(params, inp, 0.0, work, res) == lib.SY_ERR_NONFINITE


@pytest.mark.parametrize(
    ("value", "expected"), [(1.5, "SY_ERR_RANGE"), (math.nan, "SY_ERR_NONFINITE")]
)
def test_c_step_rejects_bad_confidences_and_keeps_state(value, expected):
    """Method 4 reads the state's c_j: a bad one is an error, state and output untouched
    (the other methods never read them)."""
    from safeyaw.core.controller import controller_params_to_c

    params = controller_params_to_c(EXPLORE)
    state = ffi.new("sy_controller_state_t *")
    assert lib.sy_controller_state_init(state, 0.3) == 0
    work = ffi.new("sy_controller_work_t *")
    inp = ffi.new("sy_controller_input_t *")
    inp.t_s = 1.0
    inp.r_m = [0.0, 0.0, 1.0]
    inp.q = [1.0, 0.0, 0.0, 0.0]
    out = ffi.new("sy_controller_output_t *")
    assert lib.sy_controller_step(params, state, work, inp, out) >= 0
    state.explore_clear[7] = value
    before_state, before_out = bytes(ffi.buffer(state)), bytes(ffi.buffer(out))
    assert lib.sy_controller_step(params, state, work, inp, out) == getattr(lib, expected)
    assert bytes(ffi.buffer(state)) == before_state and bytes(ffi.buffer(out)) == before_out
    params.yaw_method = 0  # safety-aware does not read them
    assert lib.sy_controller_step(params, state, work, inp, out) >= 0
