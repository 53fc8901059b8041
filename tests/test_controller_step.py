"""The full controller step (``sy_controller_step``): C core against the float64 reference,
what each yaw method does, the filter-off rule, and bad inputs.

Error metric (C vs reference). Inputs are rounded to float32 first and fed to both backends,
so only the arithmetic differs. Each output's error is the max-abs difference divided by the
natural scale of that output:

* mu, mu_d: ``max(|mu_ref|_inf, 1 m/s^2)`` (the box is +-5 m/s^2);
* thrust (commanded and achieved): ``max(T_ref, m g)``;
* torques before the mixer: ``|J| (k_q max(|n_e|, 0.01) + k_w |w|) + |J| |w|^2``, the sum of
  the magnitudes of the terms of eqs. AttitudeController and AttitudeIO (|n_e| floored at
  0.01, about a 1 deg error, so a perfectly aligned vehicle is not divided by zero);
* motor forces: f_max; q_d and the baselines' psi_d: absolute (they are O(1)).

"Well-conditioned" means the reference QP is feasible: then every error must be <= 1e-5.
Infeasible problems go through the fallback's phase 1, whose lift T = 10 (1 + R) (qp.h)
squeezes the float32 resolution of mu, so there the statuses must match and the errors
must stay <= 1e-2. The safety-aware psi_d is compared only when the perception problem is
unambiguous (see ``test_safety_aware_matches_reference``).
"""

from __future__ import annotations

import inspect
import math
from dataclasses import replace

import numpy as np
import pytest

import safeyaw.core as core
import safeyaw.reference as ref
from safeyaw.core._ffi import ffi, lib
from safeyaw.core.controller import Controller, controller_params_to_c
from safeyaw.core.tracks import Tracks
from safeyaw.errors import SafeyawError, Status
from safeyaw.params import PointsOfInterest
from safeyaw.reference.controller import (
    ControllerFlag,
    ControllerParams,
    ControllerState,
    Obstacles,
    PerceptionParams,
    Setpoint,
    VehicleState,
    YawMethod,
)
from safeyaw.reference.perception import objective

TOL = 1e-5
TOL_INFEASIBLE = 1e-2
BACKENDS = [pytest.param(ref, id="reference"), pytest.param(core, id="core")]


def f32(x):
    return np.asarray(x, dtype=np.float32).astype(float)


def quat_mul(a, b):
    aw, av = a[0], a[1:]
    bw, bv = b[0], b[1:]
    return np.r_[aw * bw - av @ bv, aw * bv + bw * av + np.cross(av, bv)]


def random_case(rng, n_max=10, d_min=0.25):
    """UAV near hover with a random heading, a nearby reference, up to n_max obstacles
    within 3 m (mostly at the UAV's altitude), a random previous mu and psi."""
    r = np.r_[rng.uniform(-2, 2, 2), rng.uniform(0.5, 1.5)]
    yaw = rng.uniform(-math.pi, math.pi)
    tilt = np.r_[1.0, rng.normal(0, 0.1, 3)]
    q = quat_mul(np.r_[math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)], tilt / np.linalg.norm(tilt))
    vehicle = VehicleState(
        r_m=f32(r), v_m_s=f32(rng.normal(0, 0.5, 3)), q=f32(q), w_rad_s=f32(rng.normal(0, 0.5, 3))
    )
    setpoint = Setpoint(
        r_d_m=f32(r + rng.normal(0, 0.3, 3)),
        v_d_m_s=f32(rng.normal(0, 0.5, 3)),
        a_d_m_s2=f32(rng.normal(0, 0.5, 3)),
        yaw_d_rad=float(f32(rng.uniform(-4, 4))) if rng.random() < 0.5 else None,
    )
    n = int(rng.integers(0, n_max + 1))
    d = rng.uniform(d_min, 3.0, n)
    az = rng.uniform(-math.pi, math.pi, n)
    el = rng.normal(0, 0.2, n)
    pos = (
        vehicle.r_m
        + np.c_[d * np.cos(az) * np.cos(el), d * np.sin(az) * np.cos(el), d * np.sin(el)]
    )
    obstacles = Obstacles(
        position_m=f32(pos),
        velocity_m_s=f32(rng.normal(0, 0.5, (n, 3))),
        radius_m=f32(rng.uniform(0.05, 0.2, n)),
        tau_s=f32(rng.uniform(0, 2, n)),
        accel_m_s2=f32(rng.normal(0, 0.2, (n, 3)) * (rng.random() < 0.5)),
    )
    state = ControllerState(
        mu_prev_m_s2=f32(rng.uniform(-3, 3, 3)), psi_prev_rad=float(f32(rng.uniform(-3, 3)))
    )
    return vehicle, setpoint, obstacles, state


def errors(c, r, vehicle, params):
    """Scaled errors of every output (metric in the module docstring)."""
    j = float(np.max(np.abs(params.attitude.inertia_kg_m2)))
    q_e = ref.quaternion_error(vehicle.q, r.q_d)
    w = float(np.max(np.abs(vehicle.w_rad_s)))
    tau_scale = (
        j
        * (
            max(params.attitude.k_q_per_s2, params.attitude.k_q_yaw_per_s2)
            * max(float(np.max(np.abs(q_e[1:]))), 0.01)
            + max(params.attitude.k_w_per_s, params.attitude.k_w_yaw_per_s) * w
        )
        + j * w * w
    )
    mg = params.thrust.mass_kg * params.thrust.gravity_m_s2

    def d(a, b):
        return float(np.max(np.abs(np.asarray(a, float) - np.asarray(b, float))))

    return {
        "mu": d(c.mu_m_s2, r.mu_m_s2) / max(float(np.max(np.abs(r.mu_m_s2))), 1.0),
        "mu_d": d(c.mu_d_m_s2, r.mu_d_m_s2) / max(float(np.max(np.abs(r.mu_d_m_s2))), 1.0),
        "thrust_cmd": d(c.thrust_cmd_n, r.thrust_cmd_n) / max(r.thrust_cmd_n, mg),
        "thrust": d(c.thrust_n, r.thrust_n) / max(r.thrust_cmd_n, mg),
        "tau_cmd": d(c.tau_cmd_n_m, r.tau_cmd_n_m) / tau_scale,
        "motors": d(c.motor_force_n, r.motor_force_n) / params.mixer.thrust_max_n,
        "q_d": d(c.q_d, r.q_d),
    }


def test_same_signature():
    assert inspect.signature(core.controller_step) == inspect.signature(ref.controller_step)


def test_c_matches_reference_for_the_baselines():
    """1500 random steps with the fixed, look-ahead and nearest-obstacle methods, filter on
    (90 %) or off: every output within 1e-5 of the reference where the QP is feasible."""
    rng = np.random.default_rng(20261214)
    worst = {"feasible": {}, "infeasible": {}}
    counts = {"feasible": 0, "infeasible": 0, "active": 0}
    for i in range(1500):
        vehicle, setpoint, obstacles, state = random_case(rng)
        params = ControllerParams(
            yaw_method=YawMethod(1 + i % 3), safety_filter=bool(rng.random() < 0.9)
        )
        r = ref.controller_step(vehicle, setpoint, obstacles, 0.5, state, params)
        c = core.controller_step(vehicle, setpoint, obstacles, 0.5, state, params)
        assert c.status == r.status, i
        assert c.diag.qp_status == r.diag.qp_status, i
        assert c.diag.flags == r.diag.flags, i
        assert c.diag.n_obstacles == r.diag.n_obstacles == obstacles.count
        assert abs(c.psi_d_rad - r.psi_d_rad) <= TOL, i
        kind = "infeasible" if r.diag.qp_status == Status.QP_INFEASIBLE else "feasible"
        counts[kind] += 1
        counts["active"] += r.diag.n_active > 0
        for name, e in errors(c, r, vehicle, params).items():
            worst[kind][name] = max(worst[kind].get(name, 0.0), e)
            assert e <= (TOL if kind == "feasible" else TOL_INFEASIBLE), (i, name, e)
        for name in ("min_h_m_s2", "min_h_prev_m_s2", "min_barrier_m", "delta", "clf_value"):
            a, b = getattr(c.diag, name), getattr(r.diag, name)
            assert abs(a - b) <= (TOL_INFEASIBLE if kind == "infeasible" else 1e-4) * (
                1 + abs(b)
            ), (i, name)
    print("\ncases", counts)
    for kind, errs in worst.items():
        print(kind, {k: f"{v:.2e}" for k, v in errs.items()})
    assert counts["infeasible"] > 0 and counts["active"] > 100  # the families are exercised


def _margin(pois, sensor, search, psi_prev):
    """Gap between the best and the second-best local maximum of Gamma-bar (reference, on a
    0.25 deg grid, relative to the best), and the arg max."""
    grid = np.linspace(-math.pi, math.pi, 1440, endpoint=False)
    d = np.remainder(grid - psi_prev + math.pi, 2 * math.pi) - math.pi
    vals = objective(grid, pois, sensor) - search.penalty * d * d
    peaks = np.nonzero((vals >= np.roll(vals, 1)) & (vals > np.roll(vals, -1)))[0]
    order = peaks[np.argsort(-vals[peaks])]
    best = vals[order[0]]
    second = vals[order[1]] if len(order) > 1 else -np.inf
    return (best - second) / abs(best), grid[order[0]]


def test_safety_aware_matches_reference():
    """Safety-aware psi_d: C vs reference within 0.5 deg (DESIGN.md: the yaw search lands
    within a fraction of a degree of the true maximiser), compared only where the problem is
    unambiguous: the second-best local maximum of Gamma-bar is at least 5 % below the best.
    The psi-independent outputs (mu, mu_d, thrust) must agree to 1e-5 in every case. The
    paper's CBF (no reversal margin), as the problem below is rebuilt from the paper."""
    rng = np.random.default_rng(7)
    params = ControllerParams(yaw_method=YawMethod.SAFETY_AWARE, cbf_reversal=False)
    pp = params.perception
    compared = 0
    worst_psi = 0.0
    for i in range(24):
        vehicle, setpoint, obstacles, state = random_case(rng, n_max=4, d_min=0.5)
        r = ref.controller_step(vehicle, setpoint, obstacles, 0.5, state, params)
        c = core.controller_step(vehicle, setpoint, obstacles, 0.5, state, params)
        assert c.status == r.status, i
        e = errors(c, r, vehicle, params)
        for name in ("mu", "mu_d", "thrust_cmd"):
            if r.diag.qp_status == Status.OK:
                assert e[name] <= TOL, (i, name, e[name])
        n = obstacles.count
        if n == 0:
            assert c.psi_d_rad == pytest.approx(state.psi_prev_rad, abs=1e-6)
            assert r.psi_d_rad == state.psi_prev_rad
            continue
        # grid Gamma from the 9 deg Hermite H grid (docs/perception.md: Accuracy)
        assert c.diag.gamma_max == pytest.approx(r.diag.gamma_max, rel=1e-2)
        # the reference perception problem, rebuilt from its own definition
        d = obstacles.position_m - vehicle.r_m
        rows = [
            ref.cbf_row(
                vehicle.r_m,
                vehicle.v_m_s,
                obstacles.position_m[k],
                obstacles.velocity_m_s[k],
                ref.safety.CbfParams(
                    radius_m=1.5 * (obstacles.radius_m[k] + params.uav_radius_m),
                    zeta=1.0,
                    omega_n_rad_s=2.0,
                ),
                obstacles.accel_m_s2[k],
                mu=state.mu_prev_m_s2,
            )
            for k in range(n)
        ]
        h = np.array([row.h for row in rows])
        pois = PointsOfInterest(
            r=np.hypot(d[:, 0], d[:, 1]),
            theta=np.arctan2(d[:, 1], d[:, 0]),
            alpha=pp.alpha_obs * np.exp(np.minimum(-pp.gamma * h, 20.0)),
            beta=pp.beta_obs * np.exp(-pp.lambda_per_s * obstacles.tau_s),
        )
        margin, arg = _margin(pois, pp.sensor, pp.search, state.psi_prev_rad)
        assert c.diag.min_h_prev_m_s2 == pytest.approx(h.min(), rel=1e-4, abs=1e-4)
        if margin < 0.05:
            continue
        compared += 1
        gap = abs(math.remainder(c.psi_d_rad - r.psi_d_rad, 2 * math.pi))
        worst_psi = max(worst_psi, gap)
        assert gap <= math.radians(0.5), (i, c.psi_d_rad, r.psi_d_rad)
        assert abs(math.remainder(r.psi_d_rad - arg, 2 * math.pi)) <= math.radians(0.3)
    print(
        f"\nsafety-aware: {compared} unambiguous cases, worst |psi_C - psi_ref| "
        f"{math.degrees(worst_psi):.4f} deg"
    )
    assert compared >= 8


# ------------------------------------------------------------------ yaw methods

HOVER = VehicleState(r_m=[0.0, 0.0, 1.0], v_m_s=[0.0, 0.0, 0.0])


def one_obstacle(pos, vel=(0.0, 0.0, 0.0), radius=0.1, tau=0.0):
    return Obstacles(position_m=[pos], velocity_m_s=[vel], radius_m=[radius], tau_s=[tau])


@pytest.mark.parametrize("backend", BACKENDS)
def test_fixed_yaw(backend):
    params = ControllerParams(yaw_method=YawMethod.FIXED, fixed_yaw_rad=0.7)
    obs = one_obstacle([1.0, 1.0, 1.0])
    out = backend.controller_step(HOVER, Setpoint(r_d_m=[0, 0, 1]), obs, 0.0, params=params)
    assert out.psi_d_rad == pytest.approx(0.7, abs=1e-6)  # the parameter
    sp = Setpoint(r_d_m=[0, 0, 1], yaw_d_rad=-2.0)
    out = backend.controller_step(HOVER, sp, obs, 0.0, params=params)
    assert out.psi_d_rad == pytest.approx(-2.0, abs=1e-6)  # the setpoint's yaw wins
    sp = Setpoint(r_d_m=[0, 0, 1], yaw_d_rad=3.5)
    out = backend.controller_step(HOVER, sp, obs, 0.0, params=params)
    assert out.psi_d_rad == pytest.approx(3.5 - 2 * math.pi, abs=1e-6)  # wrapped

    def heading(q):
        w, x, y, z = q
        return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))

    # shaped (the default): q_d has psi_cmd, which a first step (dt = 0) leaves at the
    # reset value 0
    assert out.psi_cmd_rad == 0.0 and out.yaw_rate_cmd_rad_s == 0.0
    assert heading(out.q_d) == pytest.approx(0.0, abs=1e-6)
    # shaping off (the paper): q_d has psi_d
    params = replace(params, yaw_shaping=False)
    out = backend.controller_step(HOVER, sp, obs, 0.0, params=params)
    assert out.psi_cmd_rad == out.psi_d_rad
    assert heading(out.q_d) == pytest.approx(out.psi_d_rad, abs=1e-5)


@pytest.mark.parametrize("backend", BACKENDS)
def test_look_ahead_yaw(backend):
    params = ControllerParams(yaw_method=YawMethod.LOOK_AHEAD)
    state = ControllerState(psi_prev_rad=1.0)
    sp = Setpoint(r_d_m=[0, 0, 1], v_d_m_s=[-0.3, -0.3, 0.5])
    out = backend.controller_step(HOVER, sp, None, 0.0, state, params)
    assert out.psi_d_rad == pytest.approx(-0.75 * math.pi, abs=1e-6)
    assert not out.diag.flags & ControllerFlag.YAW_HELD
    slow = Setpoint(r_d_m=[0, 0, 1], v_d_m_s=[0.03, 0.03, 2.0])  # |v_xy| < 0.05 m/s
    out = backend.controller_step(HOVER, slow, None, 0.0, state, params)
    assert out.psi_d_rad == pytest.approx(1.0, abs=1e-6)
    assert out.diag.flags & ControllerFlag.YAW_HELD
    assert out.state.psi_prev_rad == pytest.approx(1.0, abs=1e-6)


@pytest.mark.parametrize("backend", BACKENDS)
def test_nearest_obstacle_yaw(backend):
    params = ControllerParams(yaw_method=YawMethod.NEAREST)
    state = ControllerState(psi_prev_rad=-0.5)
    # nearer by the barrier B = |d| - R: the big one at 1.2 m beats the small one at 1.0 m
    obs = Obstacles(
        position_m=[[1.0, 0.0, 1.0], [0.0, 1.2, 1.0], [-3.0, 0.0, 1.0]],
        velocity_m_s=np.zeros((3, 3)),
        radius_m=[0.05, 0.4, 0.1],
        tau_s=[0.0, 0.0, 0.0],
    )
    out = backend.controller_step(HOVER, Setpoint(r_d_m=[0, 0, 1]), obs, 0.0, state, params)
    assert out.psi_d_rad == pytest.approx(math.pi / 2, abs=1e-6)
    assert out.diag.min_barrier_m == pytest.approx(1.2 - 1.5 * (0.4 + 0.0685), abs=1e-6)
    out = backend.controller_step(HOVER, Setpoint(r_d_m=[0, 0, 1]), None, 0.0, state, params)
    assert out.psi_d_rad == pytest.approx(-0.5, abs=1e-6)  # no obstacle: hold
    assert out.diag.flags & ControllerFlag.YAW_HELD
    above = one_obstacle([0.0, 0.0, 2.0])  # straight above: no bearing, hold
    out = backend.controller_step(HOVER, Setpoint(r_d_m=[0, 0, 1]), above, 0.0, state, params)
    assert out.psi_d_rad == pytest.approx(-0.5, abs=1e-6)
    assert out.diag.flags & ControllerFlag.YAW_HELD


@pytest.mark.parametrize("backend", BACKENDS)
def test_safety_aware_looks_at_the_risky_obstacle(backend):
    """Two obstacles at the same range: the one closing in (low h) draws the camera, the
    receding one does not; swapping their speeds swaps psi_d."""
    params = ControllerParams(yaw_method=YawMethod.SAFETY_AWARE)
    pos = [[0.0, 1.0, 1.0], [0.0, -1.0, 1.0]]
    for closing, bearing in ((0, math.pi / 2), (1, -math.pi / 2)):
        vel = np.zeros((2, 3))
        vel[closing] = [0.0, -np.sign(pos[closing][1]) * 1.0, 0.0]
        obs = Obstacles(position_m=pos, velocity_m_s=vel, radius_m=[0.1, 0.1], tau_s=[0, 0])
        out = backend.controller_step(HOVER, Setpoint(r_d_m=[0, 0, 1]), obs, 0.0, params=params)
        assert abs(math.remainder(out.psi_d_rad - bearing, 2 * math.pi)) < math.radians(2)
        assert out.diag.gamma_max > 0


@pytest.mark.parametrize("backend", BACKENDS)
def test_h_is_evaluated_at_the_previous_mu(backend):
    """h_k uses state.mu_prev (controller.h), and the step stores its filtered mu there."""
    obs = one_obstacle([1.0, 0.0, 1.0])
    sp = Setpoint(r_d_m=[0, 0, 1])
    row = ref.cbf_row(
        HOVER.r_m,
        HOVER.v_m_s,
        [1.0, 0.0, 1.0],
        [0, 0, 0],
        ref.safety.CbfParams(radius_m=1.5 * (0.1 + 0.0685)),
    )
    for mu_prev in ([0.0, 0.0, 0.0], [2.0, -1.0, 0.5]):
        state = ControllerState(mu_prev_m_s2=mu_prev)
        out = backend.controller_step(HOVER, sp, obs, 0.0, state)
        assert out.diag.min_h_prev_m_s2 == pytest.approx(row.b - row.a @ mu_prev, abs=1e-5)
        assert out.diag.min_h_m_s2 == pytest.approx(row.b - row.a @ out.mu_m_s2, abs=1e-5)
        np.testing.assert_allclose(out.state.mu_prev_m_s2, out.mu_m_s2)
        assert out.state.psi_prev_rad == pytest.approx(out.psi_d_rad)


# ------------------------------------------------------------- safety filter


@pytest.mark.parametrize("backend", BACKENDS)
def test_filter_off(backend):
    """Filter off: mu = mu_d clipped to the box, flagged; the same step with the filter on
    keeps h >= 0 where the unfiltered command would violate it."""
    vehicle = VehicleState(r_m=[0, 0, 1], v_m_s=[1.0, 0, 0])  # flying at an obstacle
    obs = one_obstacle([0.8, 0.0, 1.0])
    sp = Setpoint(r_d_m=[0.5, 0, 1], v_d_m_s=[1.0, 0, 0])  # mu_d = [2, 0, 0]
    off = ControllerParams(safety_filter=False, yaw_method=YawMethod.FIXED)
    on = ControllerParams(safety_filter=True, yaw_method=YawMethod.FIXED)
    a = backend.controller_step(vehicle, sp, obs, 0.0, params=off)
    b = backend.controller_step(vehicle, sp, obs, 0.0, params=on)
    assert a.diag.flags & ControllerFlag.FILTER_OFF and not b.diag.flags & ControllerFlag.FILTER_OFF
    lo, hi = off.mu_min_m_s2, off.mu_max_m_s2
    np.testing.assert_allclose(a.mu_m_s2, np.clip(a.mu_d_m_s2, lo, hi), atol=1e-6)
    assert a.diag.qp_iterations == 0 and a.diag.n_active == 0 and a.diag.qp_status == Status.OK
    assert a.diag.min_h_m_s2 < 0 <= b.diag.min_h_m_s2 + 1e-5
    assert b.diag.n_active >= 1
    # mu_d inside the box: no clip flag; outside: MU_CLIPPED and status CLAMPED
    assert not a.diag.flags & ControllerFlag.MU_CLIPPED
    far = Setpoint(r_d_m=[5.0, 0, 1], v_d_m_s=[1.0, 0, 0])
    c = backend.controller_step(vehicle, far, None, 0.0, params=off)
    assert c.mu_d_m_s2[0] > hi[0] and c.mu_m_s2[0] == pytest.approx(hi[0])
    assert c.diag.flags & ControllerFlag.MU_CLIPPED and c.status == Status.CLAMPED
    # delta is the CLF excess at the clipped mu
    clf = ref.clf_row(vehicle.r_m, vehicle.v_m_s, far.r_d_m, far.v_d_m_s)
    assert c.diag.delta == pytest.approx(max(0.0, clf.a @ c.mu_m_s2 - clf.b), rel=1e-5)


@pytest.mark.parametrize("backend", BACKENDS)
def test_infeasible_status_propagates(backend):
    """Obstacles inside their barriers on every side: the QP is infeasible, the step returns
    QP_INFEASIBLE (the most severe degraded status) with finite outputs, mu in the box."""
    dirs = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
    vel = -dirs * 2.0  # all closing in at 2 m/s
    obs = Obstacles(
        position_m=HOVER.r_m + 0.3 * dirs,
        velocity_m_s=vel,
        radius_m=np.full(6, 0.1),
        tau_s=np.zeros(6),
    )
    params = ControllerParams(yaw_method=YawMethod.FIXED)
    out = backend.controller_step(HOVER, Setpoint(r_d_m=[0, 0, 1]), obs, 0.0, params=params)
    assert out.status == Status.QP_INFEASIBLE and out.diag.qp_status == Status.QP_INFEASIBLE
    assert out.diag.cbf_relax > 0
    assert np.all(out.mu_m_s2 >= params.mu_min_m_s2) and np.all(out.mu_m_s2 <= params.mu_max_m_s2)
    for value in (out.thrust_n, out.tau_n_m, out.motor_force_n, out.q_d, out.psi_d_rad):
        assert np.all(np.isfinite(value))


# ------------------------------------------------------------------ bad inputs


def _c_inputs():
    params = controller_params_to_c(ControllerParams())
    state = ffi.new("sy_controller_state_t *")
    assert lib.sy_controller_state_init(state, 0.3) == 0
    work = ffi.new("sy_controller_work_t *")
    inp = ffi.new("sy_controller_input_t *")
    inp.t_s = 1.0
    inp.r_m = [0.0, 0.0, 1.0]
    inp.q = [1.0, 0.0, 0.0, 0.0]
    inp.r_d_m = [0.2, 0.0, 1.0]
    inp.obstacles.count = 1
    inp.obstacles.position_m[0] = [1.0, 0.5, 1.0]
    inp.obstacles.radius_m[0] = 0.1
    out = ffi.new("sy_controller_output_t *")
    return params, state, work, inp, out


def _set(obj, path, value):
    *head, last = path.split(".")
    for part in head:
        obj = obj[int(part)] if part.isdigit() else getattr(obj, part)
    if last.isdigit():
        obj[int(last)] = value
    else:
        setattr(obj, last, value)


BAD_C = [
    ("in", "r_m.0", math.nan, Status.ERR_NONFINITE),
    ("in", "v_m_s.2", math.inf, Status.ERR_NONFINITE),
    ("in", "q.0", 0.1, Status.ERR_RANGE),  # |q|^2 outside (0.25, 4): the attitude law
    ("in", "t_s", -1.0, Status.ERR_RANGE),
    ("in", "yaw_d_rad", 60.0, Status.ERR_RANGE),
    ("in", "has_yaw_d", 2, Status.ERR_RANGE),
    ("in", "obstacles.count", 33, Status.ERR_COUNT),
    ("in", "obstacles.count", -1, Status.ERR_COUNT),
    ("in", "obstacles.radius_m.0", -0.1, Status.ERR_RANGE),
    ("in", "obstacles.tau_s.0", -1.0, Status.ERR_RANGE),
    ("in", "obstacles.tau_s.0", math.nan, Status.ERR_NONFINITE),
    ("in", "obstacles.velocity_m_s.0.1", math.inf, Status.ERR_NONFINITE),
    ("in", "r_d_m.1", 1e5, Status.ERR_RANGE),  # the QP rejects |b_clf| > 1e6
    ("params", "yaw_method", 5, Status.ERR_RANGE),
    ("params", "explore_speed_m_s", -0.1, Status.ERR_RANGE),
    ("params", "explore_radius_m", 11.0, Status.ERR_RANGE),
    ("state", "psi_cmd_rad", 51.0, Status.ERR_RANGE),
    ("state", "yaw_rate_rad_s", math.inf, Status.ERR_NONFINITE),
    ("params", "safety_filter", 2, Status.ERR_RANGE),
    ("params", "cbf_floor", 2, Status.ERR_RANGE),
    ("params", "cbf_floor_m", math.nan, Status.ERR_NONFINITE),
    ("params", "cbf_floor_m", 2e3, Status.ERR_RANGE),
    ("params", "safety_factor", 0.5, Status.ERR_RANGE),
    ("params", "uav_radius_m", math.nan, Status.ERR_NONFINITE),
    ("params", "mu_min_m_s2.0", 6.0, Status.ERR_RANGE),  # above mu_max
    ("params", "look_ahead_min_speed_m_s", 0.0, Status.ERR_RANGE),
    ("params", "cbf_zeta", 0.5, Status.ERR_RANGE),  # sy_cbf_row
    ("params", "xi", 0.0, Status.ERR_RANGE),  # sy_qp_solve
    ("params", "perception.beta_obs", 0.0, Status.ERR_RANGE),  # sy_perception_step
    ("params", "thrust.mass_kg", -1.0, Status.ERR_RANGE),  # sy_ctl_attitude_target
    ("params", "mixer.thrust_max_n", 0.0, Status.ERR_RANGE),  # sy_ctl_mix
    ("state", "psi_prev_rad", 51.0, Status.ERR_RANGE),
    ("state", "mu_prev_m_s2.1", math.nan, Status.ERR_NONFINITE),
]


@pytest.mark.parametrize(("which", "path", "value", "expected"), BAD_C)
def test_c_errors_leave_outputs_and_state_untouched(which, path, value, expected):
    params, state, work, inp, out = _c_inputs()
    assert lib.sy_controller_step(params, state, work, inp, out) >= 0  # valid baseline
    _set({"in": inp, "params": params, "state": state}[which], path, value)
    out_before = bytes(ffi.buffer(out))
    state_before = bytes(ffi.buffer(state))
    assert lib.sy_controller_step(params, state, work, inp, out) == expected
    assert bytes(ffi.buffer(out)) == out_before
    assert bytes(ffi.buffer(state)) == state_before


@pytest.mark.parametrize(
    ("first", "second", "expected"),
    [
        ("position_m.0.0", ("radius_m.1", -0.1), Status.ERR_RANGE),  # input error of obstacle 1
        ("position_m.0.0", ("tau_s.2", math.nan), Status.ERR_NONFINITE),
        ("position_m.0.0", None, Status.ERR_NONFINITE),  # the row of obstacle 0 overflows
        ("position_m.1.0", ("radius_m.0", -0.1), Status.ERR_RANGE),
    ],
)
def test_c_obstacle_errors_in_order(first, second, expected):
    """Each obstacle's input checks run inside the row loop; a row that overflows (finite but
    huge position) is still reported only after every obstacle's inputs passed, as if all
    inputs were checked first."""
    params, state, work, inp, out = _c_inputs()
    o = inp.obstacles
    o.count = 3
    for k in range(3):
        o.position_m[k] = [1.0 + k, 0.5, 1.0]
        o.radius_m[k] = 0.1
    assert lib.sy_controller_step(params, state, work, inp, out) >= 0
    _set(o, first, 3e38)
    if second is not None:
        _set(o, *second)
    assert lib.sy_controller_step(params, state, work, inp, out) == expected


def test_c_null_pointers():
    params, state, work, inp, out = _c_inputs()
    args = [params, state, work, inp, out]
    for i in range(5):
        bad = list(args)
        bad[i] = ffi.NULL
        assert lib.sy_controller_step(*bad) == Status.ERR_NULL
    assert lib.sy_controller_state_init(ffi.NULL, 0.0) == Status.ERR_NULL
    assert lib.sy_controller_state_init(state, math.nan) == Status.ERR_NONFINITE
    assert lib.sy_controller_state_init(state, 60.0) == Status.ERR_RANGE


def _fields(cdata, prefix=""):
    """(name, value) of every scalar in a cffi struct, recursively."""
    if isinstance(cdata, (int, float)):
        yield prefix, cdata
        return
    t = ffi.typeof(cdata)
    if t.kind == "struct":
        for name, _ in t.fields:
            yield from _fields(getattr(cdata, name), f"{prefix}.{name}")
    elif t.kind == "array":
        for i in range(t.length):
            yield from _fields(cdata[i], f"{prefix}[{i}]")
    else:
        yield prefix, cdata


def test_c_defaults_match_python():
    """sy_controller_params_default and ControllerParams() agree field by field (to float32
    rounding: the LQR gains come from a closed form in C and from scipy in Python)."""
    c = dict(_fields(lib.sy_controller_params_default()))
    p = dict(_fields(controller_params_to_c(ControllerParams())[0]))
    assert c.keys() == p.keys()
    for name in c:
        assert c[name] == pytest.approx(p[name], rel=1e-6, abs=1e-12), name


BAD_PY = [
    (lambda: VehicleState(r_m=[0, math.nan, 0], v_m_s=[0, 0, 0]), "r_m"),
    (lambda: VehicleState(r_m=[0, 0, 0], v_m_s=[0, 0]), "v_m_s"),
    (lambda: VehicleState(r_m=[0, 0, 0], v_m_s=[0, 0, 0], q=[0.1, 0, 0, 0]), "q"),
    (lambda: Setpoint(r_d_m=[0, 0, 1], yaw_d_rad=99.0), "yaw_d_rad"),
    (lambda: Obstacles([[0, 0, 0]], [[0, 0, 0]], radius_m=[-1.0], tau_s=[0.0]), "radius_m"),
    (lambda: Obstacles([[0, 0, 0]], [[0, 0, 0]], radius_m=[0.1], tau_s=[-1.0]), "tau_s"),
    (lambda: Obstacles([[0, 0]], [[0, 0, 0]], radius_m=[0.1], tau_s=[0.0]), "position_m"),
    (
        lambda: Obstacles(np.zeros((33, 3)), np.zeros((33, 3)), np.ones(33), np.zeros(33)),
        "obstacles",
    ),
    (lambda: ControllerParams(yaw_method=9), "yaw_method"),
    (lambda: ControllerParams(safety_factor=0.5), "safety_factor"),
    (lambda: ControllerParams(uav_radius_m=-1.0), "uav_radius_m"),
    (lambda: ControllerParams(mu_min_m_s2=[0, 0, 6]), "mu_min_m_s2"),
    (lambda: ControllerParams(h_diag=[0, 1, 1]), "h_diag"),
    (lambda: ControllerParams(xi=0.0), "xi"),
    (lambda: ControllerParams(qp_max_iter=0), "qp_max_iter"),
    (lambda: ControllerParams(safety_filter=1), "safety_filter"),
    (lambda: ControllerParams(cbf_floor=1), "cbf_floor"),
    (lambda: ControllerParams(cbf_floor_m=2e3), "cbf_floor_m"),
    (lambda: ControllerParams(cbf_zeta=0.5), "zeta"),
    (lambda: ControllerParams(fixed_yaw_rad=math.inf), "fixed_yaw_rad"),
    (lambda: ControllerParams(look_ahead_min_speed_m_s=0.0), "look_ahead_min_speed_m_s"),
    (lambda: PerceptionParams(gamma=-1.0), "gamma"),
    (lambda: ControllerState(psi_prev_rad=60.0), "psi_prev_rad"),
    (lambda: ControllerState(mu_prev_m_s2=[0, 0, math.nan]), "mu_prev_m_s2"),
]


@pytest.mark.parametrize(("make", "name"), BAD_PY)
def test_bad_python_inputs_name_the_parameter(make, name):
    with pytest.raises(ValueError, match=name):
        make()


@pytest.mark.parametrize("backend", BACKENDS)
def test_bad_step_arguments(backend):
    sp = Setpoint(r_d_m=[0, 0, 1])
    with pytest.raises(ValueError, match="t_s"):
        backend.controller_step(HOVER, sp, None, -1.0)
    with pytest.raises(ValueError, match="vehicle"):
        backend.controller_step("hover", sp, None, 0.0)
    with pytest.raises(ValueError, match="obstacles"):
        backend.controller_step(HOVER, sp, object(), 0.0)


def test_core_raises_safeyaw_error_for_c_errors():
    far = Setpoint(r_d_m=[0, 1e5, 1])  # finite, but the CLF row exceeds the QP's 1e6 bound
    with pytest.raises(SafeyawError) as info:
        core.controller_step(HOVER, far, None, 0.0)
    assert info.value.status == Status.ERR_RANGE


# ------------------------------------------------------------ state and tracks


def test_stateful_controller_with_tracks():
    """The C Controller keeps its state between steps and consumes sy_tracks_predict's set;
    the reference fed the same states gives the same commands."""
    tracks = Tracks()
    tracks.update(3, [1.0, 0.5, 1.0], 0.1, 0.0, velocity_m_s=[-0.5, 0.0, 0.0])
    params = ControllerParams(yaw_method=YawMethod.NEAREST)
    ctl = Controller(params, psi0_rad=0.2)
    assert ctl.state.psi_prev_rad == pytest.approx(0.2)
    vehicle, sp = HOVER, Setpoint(r_d_m=[0.5, 0, 1], v_d_m_s=[0.2, 0, 0])
    for k in range(3):
        t = 0.002 * k
        obstacles = tracks.predict(t)
        state_in = ctl.state
        c = ctl.step(vehicle, sp, obstacles, t)
        r = ref.controller_step(vehicle, sp, obstacles, t, state_in, params)
        assert errors(c, r, vehicle, params)["mu"] <= TOL
        assert abs(c.psi_d_rad - r.psi_d_rad) <= TOL
        assert c.state.steps == r.state.steps == k + 1
        assert c.diag.dt_s == pytest.approx(0.002 if k else 0.0, abs=1e-7)
        np.testing.assert_allclose(c.state.mu_prev_m_s2, c.mu_m_s2)
    # an error leaves the state as it was
    before = ctl.state
    with pytest.raises(SafeyawError):
        ctl.step(vehicle, Setpoint(r_d_m=[0, 1e5, 1]), None, 0.01)
    after = ctl.state
    assert after.steps == before.steps and after.t_prev_s == before.t_prev_s
    np.testing.assert_array_equal(after.mu_prev_m_s2, before.mu_prev_m_s2)


# --------------------------------------------------------------- closed loop


def _fly(params, obstacle_at, seconds=3.0):
    """The C controller on the simulated Crazyflie at 500 Hz (plant at 1 kHz, its own motor
    constants), flying from (0, 0, 1) towards (2.5, 0, 1) past a static obstacle. Returns the
    smallest barrier B = |r_c - r| - R seen, the final state, the last output and the
    altitude range."""
    from safeyaw.reference.control import MixerParams
    from safeyaw.sim.crazyflie import CRAZYFLIE_21
    from safeyaw.sim.plant import OMEGA, POS, QUAT, VEL, Plant

    mixer = MixerParams(
        arm_m=CRAZYFLIE_21.arm_m,
        thrust_to_torque_m=CRAZYFLIE_21.thrust_to_torque_m,
        thrust_max_n=CRAZYFLIE_21.thrust_max_n,
    )
    params = replace(params, mixer=mixer)
    plant = Plant()
    ctl = Controller(params)
    state = plant.hover_state((0.0, 0.0, 1.0))
    obs = one_obstacle(obstacle_at, radius=0.1)
    sp = Setpoint(r_d_m=[2.5, 0.0, 1.0])
    radius = params.safety_factor * (0.1 + params.uav_radius_m)
    b_min = math.inf
    z_range = (math.inf, -math.inf)
    out = None
    for k in range(int(seconds * 500)):
        vehicle = VehicleState(
            r_m=state[POS], v_m_s=state[VEL], q=state[QUAT], w_rad_s=state[OMEGA]
        )
        out = ctl.step(vehicle, sp, obs, 0.002 * k)
        state = plant.step(state, out.motor_force_n, n_steps=2)
        b_min = min(b_min, float(np.linalg.norm(np.asarray(obstacle_at) - state[POS]) - radius))
        z_range = (min(z_range[0], state[POS][2]), max(z_range[1], state[POS][2]))
    return b_min, state, out, z_range


@pytest.mark.slow
def test_closed_loop_filter_keeps_the_barrier_and_off_does_not():
    """Safety filter on: the vehicle goes round the obstacle (slightly off the straight line),
    B stays >= -1 cm (discrete time, motor lag) and the altitude holds; off: it flies
    through the barrier."""
    fixed = ControllerParams(yaw_method=YawMethod.FIXED)
    b_on, state_on, _, z_on = _fly(fixed, [1.2, 0.05, 1.0])
    b_off, _, _, _ = _fly(replace(fixed, safety_filter=False), [1.2, 0.05, 1.0])
    assert b_on > -0.01
    assert b_off < -0.1
    assert state_on[0] > 2.0  # it got past the obstacle (x = 1.2), towards the goal at 2.5
    # no altitude loss (xi = 1 once made the QP bang-bang; the mixer then cut the collective)
    assert 0.95 < z_on[0] and z_on[1] < 1.05


@pytest.mark.slow
@pytest.mark.parametrize(
    ("method", "expected"),
    [
        (YawMethod.FIXED, 1.0),  # fixed_yaw_rad
        (YawMethod.NEAREST, math.atan2(1.5, 0.5)),  # at the obstacle, seen from ~(0.5, 0)
    ],
)
def test_closed_loop_vehicle_yaw_follows_the_method(method, expected):
    from safeyaw.sim.plant import QUAT, yaw_from_quat

    params = ControllerParams(yaw_method=method, fixed_yaw_rad=1.0)
    _, state, out, _ = _fly(params, [0.5, 1.5, 1.0], seconds=4.0)
    if method == YawMethod.NEAREST:
        d = np.array([0.5, 1.5]) - state[:2]
        expected = math.atan2(d[1], d[0])
    assert abs(math.remainder(out.psi_d_rad - expected, 2 * math.pi)) < 1e-3
    yaw = yaw_from_quat(state[QUAT])
    assert abs(math.remainder(yaw - expected, 2 * math.pi)) < math.radians(1.0)


def test_uncertainty_margin_matches_reference_and_widens_the_barrier():
    """Ours, not the paper's: with cbf_sigma_k = 2 every obstacle's barrier radius grows
    by min(2 sigma_k, 0.3 m), sigma_k = sqrt(position_var_m2). 600 random steps with random
    variances (a third zero, some past the bound) through the C core and the reference:
    every output within the baselines' tolerance. And the margin does what it says: one
    obstacle, its barrier B = |r_c - r| - R shrinks by exactly the margin (min_barrier_m)."""
    rng = np.random.default_rng(20261222)
    for i in range(600):
        vehicle, setpoint, obstacles, state = random_case(rng)
        n = obstacles.count
        var = f32(rng.uniform(0.0, 0.05, n) * (rng.random(n) > 0.3))
        obstacles = replace(obstacles, position_var_m2=var)
        params = ControllerParams(
            yaw_method=YawMethod(1 + i % 3), cbf_sigma_k=2.0, cbf_reversal=bool(i % 2)
        )
        r = ref.controller_step(vehicle, setpoint, obstacles, 0.5, state, params)
        c = core.controller_step(vehicle, setpoint, obstacles, 0.5, state, params)
        assert c.status == r.status and c.diag.qp_status == r.diag.qp_status, i
        assert abs(c.psi_d_rad - r.psi_d_rad) <= TOL, i
        tol = TOL if r.diag.qp_status != Status.QP_INFEASIBLE else TOL_INFEASIBLE
        for name, e in errors(c, r, vehicle, params).items():
            assert e <= tol, (i, name, e)
    vehicle, setpoint, obstacles, state = random_case(np.random.default_rng(3), n_max=1)
    while obstacles.count != 1:
        vehicle, setpoint, obstacles, state = random_case(rng, n_max=1)
    paper = ControllerParams(cbf_reversal=False)
    for var, margin in ((0.0, 0.0), (0.01, 0.2), (0.09, 0.3)):  # 2 sigma: 0, 0.2, 0.6 -> 0.3
        obs = replace(obstacles, position_var_m2=f32([var]))
        base = ref.controller_step(vehicle, setpoint, obstacles, 0.5, state, paper)
        for backend in (ref, core):
            out = backend.controller_step(
                vehicle, setpoint, obs, 0.5, state, replace(paper, cbf_sigma_k=2.0)
            )
            assert out.diag.min_barrier_m == pytest.approx(
                base.diag.min_barrier_m - margin, abs=1e-5
            )


def test_reversal_margin_is_twice_speed_times_age_and_bounded():
    """Ours (the default): obstacle k's barrier radius grows by min(2 |v_k| tau_k, 0.3 m),
    added to the sigma margin before the bound. One obstacle, B = |r_c - r| - R shrinks by
    exactly that margin against the paper's CBF (min_barrier_m), in C and reference; and
    with reversal on, 600 random steps (random speeds and ages) agree between them."""
    rng = np.random.default_rng(20261223)
    for i in range(600):
        vehicle, setpoint, obstacles, state = random_case(rng)
        n = obstacles.count
        obstacles = replace(obstacles, tau_s=f32(rng.uniform(0.0, 1.0, n) * (rng.random(n) > 0.3)))
        params = ControllerParams(yaw_method=YawMethod(1 + i % 4), cbf_reversal=True)
        r = ref.controller_step(vehicle, setpoint, obstacles, 0.5, state, params)
        c = core.controller_step(vehicle, setpoint, obstacles, 0.5, state, params)
        assert c.status == r.status and c.diag.qp_status == r.diag.qp_status, i
        tol = TOL if r.diag.qp_status != Status.QP_INFEASIBLE else TOL_INFEASIBLE
        for name, e in errors(c, r, vehicle, params).items():
            assert e <= tol, (i, name, e)
    vehicle, setpoint, obstacles, state = random_case(rng, n_max=1)
    while obstacles.count != 1:
        vehicle, setpoint, obstacles, state = random_case(rng, n_max=1)
    paper = ControllerParams(cbf_reversal=False)
    speed_0 = float(np.linalg.norm(obstacles.velocity_m_s[0]))
    for tau, var, k in ((0.0, 0.0, 0.0), (0.05, 0.0, 0.0), (0.05, 0.0025, 2.0), (5.0, 0.0, 0.0)):
        obs = replace(obstacles, tau_s=f32([tau]), position_var_m2=f32([var]))
        margin = min(2.0 * speed_0 * tau + k * math.sqrt(var), 0.3)
        base = ref.controller_step(vehicle, setpoint, obs, 0.5, state, paper)
        for backend in (ref, core):
            out = backend.controller_step(
                vehicle, setpoint, obs, 0.5, state, replace(paper, cbf_reversal=True, cbf_sigma_k=k)
            )
            assert out.diag.min_barrier_m == pytest.approx(
                base.diag.min_barrier_m - margin, abs=1e-5
            ), (tau, var, k)
    with pytest.raises(ValueError, match="cbf_reversal"):
        ControllerParams(cbf_reversal=1)  # type: ignore[arg-type]


def test_uncertainty_params_and_inputs_are_checked():
    with pytest.raises(ValueError, match="cbf_sigma_k"):
        ControllerParams(cbf_sigma_k=-1.0)
    with pytest.raises(ValueError, match="cbf_margin_max_m"):
        ControllerParams(cbf_margin_max_m=20.0)
    rng = np.random.default_rng(1)
    obstacles = random_case(rng, n_max=3)[2]
    while obstacles.count == 0:
        obstacles = random_case(rng, n_max=3)[2]
    with pytest.raises(ValueError, match="position_var_m2"):
        replace(obstacles, position_var_m2=-np.ones(obstacles.count))
