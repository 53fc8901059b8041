"""C core (float32) against the float64 reference for the rows, laws and mixer.

Inputs are rounded to float32 first and fed to both backends, so only the arithmetic
differs. Each output's error is divided by the natural scale of that output (the sum of
the magnitudes of the terms that make it up, so cancellation is not mistaken for a bug)
and must stay <= 1e-5.
"""

from __future__ import annotations

import inspect
import math

import numpy as np
import pytest

import safeyaw.core as core
import safeyaw.reference as ref
from safeyaw.reference.control import AttitudeParams, MixerParams, PositionParams, ThrustParams
from safeyaw.reference.safety import CbfParams, ClfParams

TOL = 1e-5
N = 400


def f32(x):
    return np.asarray(x, dtype=np.float32).astype(float)


def rel(c, r, scale) -> float:
    return float(np.max(np.abs(np.asarray(c, float) - np.asarray(r, float))) / scale)


@pytest.fixture
def rng():
    return np.random.default_rng(20261214)


@pytest.mark.parametrize(
    "name",
    [
        "cbf_row",
        "clf_row",
        "position_control",
        "desired_attitude",
        "quaternion_error",
        "attitude_control",
        "mix",
    ],
)
def test_same_signatures(name):
    assert inspect.signature(getattr(core, name)) == inspect.signature(getattr(ref, name))


def test_cbf_row(rng):
    worst = 0.0
    for _ in range(N):
        r, v, rc, vc, ac, mu = (f32(rng.uniform(-5, 5, 3)) for _ in range(6))
        params = CbfParams(
            radius_m=float(f32(rng.uniform(0, 1))),
            zeta=float(f32(rng.uniform(1, 3))),
            omega_n_rad_s=float(f32(rng.uniform(0.1, 5))),
            reversal=bool(rng.random() < 0.5),
        )
        use_ac = rng.random() < 0.7
        args = (r, v, rc, vc, params)
        c = core.cbf_row(*args, a_c=ac if use_ac else None, mu=mu)
        p = ref.cbf_row(*args, a_c=ac if use_ac else None, mu=mu)
        n = np.linalg.norm(rc - r)
        w = np.linalg.norm(vc - v)
        om = params.omega_n_rad_s
        scale_b = (
            np.linalg.norm(ac) * use_ac
            + w * w / n
            + 2 * params.zeta * om * w
            + om * om * (n + params.radius_m)
        )
        assert c.status == p.status
        worst = max(
            worst,
            rel(c.a, p.a, 1.0),
            rel(c.b, p.b, scale_b),
            rel(c.h, p.h, scale_b + np.linalg.norm(mu)),
            rel(c.barrier_m, p.barrier_m, n + params.radius_m),
            rel(c.barrier_rate_m_s, p.barrier_rate_m_s, w),
        )
    print(f"test_cbf_row: max scaled error {worst:.2e}")
    assert worst <= TOL


def test_clf_row(rng):
    worst = 0.0
    for _ in range(N):
        _, p = ref.lqr_gains(*rng.uniform(0.1, 50, 2), rng.uniform(0.1, 5))
        params = ClfParams(p=f32(p), rate_per_s=float(f32(rng.uniform(0, 3))))
        r, v, rd, vd, ad = (f32(rng.uniform(-5, 5, 3)) for _ in range(5))
        c = core.clf_row(r, v, rd, vd, params, a_d=ad)
        q = ref.clf_row(r, v, rd, vd, params, a_d=ad)
        e = np.concatenate([rd - r, vd - v])
        pe = np.abs(params.p) @ np.abs(e)
        scale_v = np.abs(e) @ pe
        scale_b = params.rate_per_s * scale_v + 2 * pe @ np.abs(np.concatenate([vd - v, ad]))
        worst = max(
            worst,
            rel(c.value, q.value, scale_v),
            rel(c.a, q.a, 2 * np.max(pe[3:])),
            rel(c.b, q.b, scale_b),
        )
    print(f"test_clf_row: max scaled error {worst:.2e}")
    assert worst <= TOL


def test_position_control(rng):
    worst = 0.0
    for _ in range(N):
        k = f32(rng.uniform(-10, 10, (3, 6)))
        r, v, rd, vd, ad = (f32(rng.uniform(-5, 5, 3)) for _ in range(5))
        params = PositionParams(k_lqr=k)
        c = core.position_control(r, v, rd, vd, params, a_d=ad)
        p = ref.position_control(r, v, rd, vd, params, a_d=ad)
        e = np.concatenate([rd - r, vd - v])
        worst = max(worst, rel(c, p, np.max(np.abs(k) @ np.abs(e) + np.abs(ad))))
    print(f"test_position_control: max scaled error {worst:.2e}")
    assert worst <= TOL


def _align(q, q_ref):
    return q if float(np.dot(q, q_ref)) >= 0 else -q


def test_desired_attitude(rng):
    worst = 0.0
    for _ in range(N):
        params = ThrustParams(
            mass_kg=float(f32(rng.uniform(0.02, 0.05))),
            tilt_max_rad=float(f32(rng.uniform(0.1, 1.4))),
            min_vertical_force_n=float(f32(rng.uniform(0.001, 0.1))),
        )
        mu = f32(rng.uniform(-20, 20, 3))
        psi = float(f32(rng.uniform(-4, 4)))
        c = core.desired_attitude(mu, psi, params)
        p = ref.desired_attitude(mu, psi, params)
        scale = params.mass_kg * (np.linalg.norm(mu) + params.gravity_m_s2)
        assert c.status == p.status
        worst = max(
            worst,
            rel(c.force_n, p.force_n, scale),
            rel(c.thrust_n, p.thrust_n, scale),
            rel(_align(c.q_d, p.q_d), p.q_d, 1.0),
        )
    print(f"test_desired_attitude: max scaled error {worst:.2e}")
    assert worst <= TOL


def _random_quat(rng):
    q = rng.normal(size=4)
    return f32(q / np.linalg.norm(q) * rng.uniform(0.9, 1.1))


def test_quaternion_error(rng):
    worst = 0.0
    for _ in range(N):
        q, qd = _random_quat(rng), _random_quat(rng)
        worst = max(worst, rel(core.quaternion_error(q, qd), ref.quaternion_error(q, qd), 1.0))
    print(f"test_quaternion_error: max scaled error {worst:.2e}")
    assert worst <= TOL


def test_attitude_control(rng):
    worst = 0.0
    for _ in range(N):
        a = rng.normal(size=(3, 3)) * 3e-6
        j = f32(np.diag(rng.uniform(10e-6, 40e-6, 3)) + 0.5 * (a + a.T) * 0.2)
        params = AttitudeParams(
            k_q_per_s2=float(f32(rng.uniform(1, 2000))),
            k_w_per_s=float(f32(rng.uniform(1, 100))),
            k_q_yaw_per_s2=float(f32(rng.uniform(1, 2000))),
            k_w_yaw_per_s=float(f32(rng.uniform(1, 100))),
            inertia_kg_m2=j,
        )
        q, qd = _random_quat(rng), _random_quat(rng)
        w, wd, wdd = (
            f32(rng.uniform(-10, 10, 3)),
            f32(rng.uniform(-5, 5, 3)),
            f32(rng.uniform(-50, 50, 3)),
        )
        p = ref.attitude_control(q, w, qd, params, w_d=wd, wdot_d=wdd)
        if abs(p.q_e[0]) < 1e-4:
            continue  # sgn(m_e) switches there; rounding may pick either side
        c = core.attitude_control(q, w, qd, params, w_d=wd, wdot_d=wdd)
        nu_scale = (
            max(params.k_q_per_s2, params.k_q_yaw_per_s2)
            + max(params.k_w_per_s, params.k_w_yaw_per_s) * np.max(np.abs(wd) + np.abs(w))
            + np.max(np.abs(wdd))
        )
        jmax = np.max(np.abs(j))
        tau_scale = 3 * jmax * (nu_scale + 3 * np.max(np.abs(w)) ** 2)
        worst = max(
            worst,
            rel(c.q_e, p.q_e, 1.0),
            rel(c.nu_rad_s2, p.nu_rad_s2, nu_scale),
            rel(c.tau_n_m, p.tau_n_m, tau_scale),
        )
    print(f"test_attitude_control: max scaled error {worst:.2e}")
    assert worst <= TOL


def test_mix(rng):
    worst = 0.0
    flags_seen = set()
    for _ in range(4 * N):
        params = MixerParams()
        if rng.random() < 0.3:
            params = MixerParams(
                arm_m=float(f32(rng.uniform(0.03, 0.2))),
                thrust_to_torque_m=float(f32(rng.uniform(0.004, 0.04))),
                thrust_max_n=float(f32(rng.uniform(0.05, 2.0))),
            )
        fmax = params.thrust_max_n
        a = params.arm_m / math.sqrt(2)
        k = params.thrust_to_torque_m
        thrust = float(f32(rng.uniform(-0.2, 4.5) * fmax))
        tau = f32(rng.uniform(-1.5, 1.5, 3) * np.array([a * fmax, a * fmax, k * fmax]))
        if rng.random() < 0.1:
            tau[2] = 0.0
        c = core.mix(thrust, tau, params)
        p = ref.mix(thrust, tau, params)
        assert c.flags == p.flags
        assert c.status == p.status
        flags_seen.add(int(p.flags))
        worst = max(
            worst,
            rel(c.force_n, p.force_n, fmax),
            rel(c.thrust_n, p.thrust_n, 4 * fmax),
            rel(c.tau_n_m[:2], p.tau_n_m[:2], 4 * a * fmax),
            rel(c.tau_n_m[2], p.tau_n_m[2], 4 * k * fmax),
        )
    print(f"test_mix: max scaled error {worst:.2e}")
    assert worst <= TOL
    assert len(flags_seen) >= 6  # the random set exercised most saturation paths


def test_lqr_closed_form_matches_scipy(rng):
    for _ in range(50):
        q_pos, q_vel, r_acc = (
            float(f32(x))
            for x in (rng.uniform(0.1, 100), rng.uniform(0, 100), rng.uniform(0.05, 10))
        )
        k_c = core.ffi.new("float[3][6]")
        p_c = core.ffi.new("float[6][6]")
        rate_c = core.ffi.new("float *")
        assert core.lib.sy_ctl_lqr_gains(q_pos, q_vel, r_acc, k_c, p_c, rate_c) == 0
        k, p = ref.lqr_gains(q_pos, q_vel, r_acc)
        kc = np.array([[k_c[i][j] for j in range(6)] for i in range(3)])
        pc = np.array([[p_c[i][j] for j in range(6)] for i in range(6)])
        assert rel(kc, k, np.max(np.abs(k))) <= TOL
        assert rel(pc, p, np.max(np.abs(p))) <= TOL
        rate = ref.clf_rate(q_pos, q_vel, r_acc)
        assert abs(rate_c[0] - rate) <= 1e-4 * rate


def test_c_defaults_match_python_defaults():
    lib = core.lib
    cbf = lib.sy_cbf_params_default()
    d = CbfParams()
    assert (cbf.radius_m, cbf.zeta, cbf.omega_n_rad_s) == pytest.approx(
        (d.radius_m, d.zeta, d.omega_n_rad_s), rel=1e-6
    )
    clf = lib.sy_clf_params_default()
    dc = ClfParams()
    assert np.array([[clf.p[i][j] for j in range(6)] for i in range(6)]) == pytest.approx(dc.p)
    assert clf.rate_per_s == pytest.approx(dc.rate_per_s, rel=1e-5)
    pos = lib.sy_ctl_position_params_default()
    assert np.array([[pos.k[i][j] for j in range(6)] for i in range(3)]) == pytest.approx(
        PositionParams().k_lqr, rel=1e-6
    )
    th = lib.sy_ctl_thrust_params_default()
    dt = ThrustParams()
    assert (th.mass_kg, th.gravity_m_s2, th.tilt_max_rad, th.min_vertical_force_n) == pytest.approx(
        (dt.mass_kg, dt.gravity_m_s2, dt.tilt_max_rad, dt.min_vertical_force_n), rel=1e-6
    )
    att = lib.sy_ctl_attitude_params_default()
    da = AttitudeParams()
    assert (att.k_q_per_s2, att.k_w_per_s, att.k_q_yaw_per_s2, att.k_w_yaw_per_s) == pytest.approx(
        (da.k_q_per_s2, da.k_w_per_s, da.k_q_yaw_per_s2, da.k_w_yaw_per_s)
    )
    j = np.array([[att.inertia_kg_m2[i][k] for k in range(3)] for i in range(3)])
    assert j == pytest.approx(da.inertia_kg_m2, rel=1e-6, abs=1e-12)
    mx = lib.sy_ctl_mixer_params_default()
    dm = MixerParams()
    assert (mx.arm_m, mx.thrust_to_torque_m, mx.thrust_max_n) == pytest.approx(
        (dm.arm_m, dm.thrust_to_torque_m, dm.thrust_max_n), rel=1e-6
    )
