"""Independent check of the row maths: finite differences along simulated trajectories.

The UAV and the obstacle follow known smooth motions (polynomials plus sines, with
analytic velocity and acceleration). B(t) = |r_c(t) - r(t)| - R is evaluated from the
positions alone; its central differences must reproduce the row's B', the B'' implied
by h at mu = r''(t), and h itself. The same is done for the CLF: V(t) = e^T P e, and
the row's V'(mu) = a_clf . mu... rearranged, must match dV/dt.
"""

from __future__ import annotations

import numpy as np
import pytest

import safeyaw.core as core
import safeyaw.reference as ref
from safeyaw.reference.safety import CbfParams, ClfParams

BACKENDS = [pytest.param(ref, 1e-6, id="reference"), pytest.param(core, 2e-4, id="core")]


class Motion:
    """r(t) = p0 + p1 t + p2 t^2 + p3 t^3 + sum_k A_k sin(w_k t + phi_k), per axis."""

    def __init__(self, rng: np.random.Generator, scale: float) -> None:
        self.p = rng.uniform(-1, 1, (4, 3)) * scale * np.array([[1.0], [1.0], [0.3], [0.05]])
        self.amp = rng.uniform(-1, 1, (2, 3)) * scale * 0.5
        self.om = rng.uniform(0.5, 3.0, (2, 3))
        self.ph = rng.uniform(-np.pi, np.pi, (2, 3))

    def pos(self, t: float) -> np.ndarray:
        poly = self.p[0] + self.p[1] * t + self.p[2] * t**2 + self.p[3] * t**3
        return poly + np.sum(self.amp * np.sin(self.om * t + self.ph), axis=0)

    def vel(self, t: float) -> np.ndarray:
        poly = self.p[1] + 2 * self.p[2] * t + 3 * self.p[3] * t**2
        return poly + np.sum(self.amp * self.om * np.cos(self.om * t + self.ph), axis=0)

    def acc(self, t: float) -> np.ndarray:
        poly = 2 * self.p[2] + 6 * self.p[3] * t
        return poly - np.sum(self.amp * self.om**2 * np.sin(self.om * t + self.ph), axis=0)


def _fd(fun, t: float, dt: float) -> tuple[float, float, float]:
    """Value, first and second central differences (fourth order)."""
    f = {k: fun(t + k * dt) for k in (-2, -1, 0, 1, 2)}
    d1 = (f[-2] - 8 * f[-1] + 8 * f[1] - f[2]) / (12 * dt)
    d2 = (-f[-2] + 16 * f[-1] - 30 * f[0] + 16 * f[1] - f[2]) / (12 * dt * dt)
    return f[0], d1, d2


@pytest.mark.parametrize(("backend", "tol"), BACKENDS)
def test_cbf_row_matches_finite_differences(backend, tol):
    rng = np.random.default_rng(7)
    checked = 0
    for _ in range(30):
        uav, obs = Motion(rng, 2.0), Motion(rng, 2.0)
        params = CbfParams(
            radius_m=float(rng.uniform(0, 0.5)),
            zeta=float(rng.uniform(1, 2)),
            omega_n_rad_s=float(rng.uniform(0.5, 4)),
        )
        k1 = 2 * params.zeta * params.omega_n_rad_s
        k0 = params.omega_n_rad_s**2
        for t in rng.uniform(0, 3, 5):
            if np.linalg.norm(obs.pos(t) - uav.pos(t)) < 0.2:
                continue
            barrier, rate_fd, accel_fd = _fd(
                lambda s, o=obs, u=uav, rr=params.radius_m: (
                    np.linalg.norm(o.pos(s) - u.pos(s)) - rr
                ),
                t,
                1e-3,
            )
            mu = uav.acc(t)
            row = backend.cbf_row(
                uav.pos(t), uav.vel(t), obs.pos(t), obs.vel(t), params, a_c=obs.acc(t), mu=mu
            )
            h_fd = accel_fd + k1 * rate_fd + k0 * barrier
            n = np.linalg.norm(obs.pos(t) - uav.pos(t))
            w = np.linalg.norm(obs.vel(t) - uav.vel(t))
            scale = 1.0 + w * w / n + np.linalg.norm(obs.acc(t)) + np.linalg.norm(mu)
            scale += k1 * w + k0 * (n + params.radius_m)
            assert abs(row.barrier_m - barrier) <= tol * (n + params.radius_m)
            assert abs(row.barrier_rate_m_s - rate_fd) <= tol * (1.0 + w)
            accel_row = row.h - k1 * row.barrier_rate_m_s - k0 * row.barrier_m
            assert abs(accel_row - accel_fd) <= tol * scale
            assert abs(row.h - h_fd) <= tol * scale
            assert abs((row.b - row.a @ mu) - h_fd) <= tol * scale
            checked += 1
    assert checked > 100


@pytest.mark.parametrize(("backend", "tol"), BACKENDS)
def test_reversal_row_drops_only_the_receding_credit(backend, tol):
    """Ours (docs/tracks.md): with ``reversal`` the barrier's rate B' loses the obstacle's
    receding speed s = max(0, u . v_c) along the line of sight u, and nothing else moves:
    against the paper's row (itself checked by finite differences above) B' is lower by s,
    b by 2 zeta omega_n s (the curvature term |w_perp|^2 / |d| keeps its value, since v_c
    changes only along u), h by the same, and A and B are equal. An approaching obstacle
    (s = 0) gives the paper's row exactly."""
    rng = np.random.default_rng(19)
    receding = approaching = 0
    for _ in range(400):
        r, v, rc, vc, ac, mu = (rng.uniform(-2, 2, 3) for _ in range(6))
        if np.linalg.norm(rc - r) < 0.2:
            continue
        paper = CbfParams(
            radius_m=float(rng.uniform(0, 0.5)),
            zeta=float(rng.uniform(1, 2)),
            omega_n_rad_s=float(rng.uniform(0.5, 4)),
        )
        ours = CbfParams(paper.radius_m, paper.zeta, paper.omega_n_rad_s, reversal=True)
        p = backend.cbf_row(r, v, rc, vc, paper, a_c=ac, mu=mu)
        o = backend.cbf_row(r, v, rc, vc, ours, a_c=ac, mu=mu)
        u = (rc - r) / np.linalg.norm(rc - r)
        s = max(float(u @ vc), 0.0)
        k1 = 2 * paper.zeta * paper.omega_n_rad_s
        scale = 1.0 + np.linalg.norm(vc - v) ** 2 / 0.2 + k1 * 8 + paper.omega_n_rad_s**2 * 8
        np.testing.assert_allclose(o.a, p.a, atol=tol)
        assert o.barrier_m == pytest.approx(p.barrier_m, abs=tol * 8)
        assert o.barrier_rate_m_s == pytest.approx(p.barrier_rate_m_s - s, abs=tol * 8)
        assert o.b == pytest.approx(p.b - k1 * s, abs=tol * scale)
        assert o.h == pytest.approx(p.h - k1 * s, abs=tol * scale)
        if s == 0.0:
            assert (o.b, o.barrier_rate_m_s) == (p.b, p.barrier_rate_m_s)
            approaching += 1
        else:
            receding += 1
    assert receding > 100 and approaching > 100


def test_reversal_must_be_a_bool():
    with pytest.raises(ValueError, match="reversal"):
        CbfParams(reversal=1)  # type: ignore[arg-type]


@pytest.mark.parametrize(("backend", "tol"), BACKENDS)
def test_clf_row_matches_finite_differences(backend, tol):
    rng = np.random.default_rng(11)
    for _ in range(30):
        uav, refr = Motion(rng, 1.0), Motion(rng, 1.0)
        _, p = ref.lqr_gains(*rng.uniform(0.5, 20, 2), rng.uniform(0.5, 2))
        params = ClfParams(p=p, rate_per_s=float(rng.uniform(0, 2)))

        def lyap(s, uav=uav, refr=refr, p=p):
            e = np.concatenate([refr.pos(s) - uav.pos(s), refr.vel(s) - uav.vel(s)])
            return e @ p @ e

        for t in rng.uniform(0, 3, 4):
            value, dv_fd, _ = _fd(lyap, t, 1e-3)
            mu = uav.acc(t)
            row = backend.clf_row(
                uav.pos(t), uav.vel(t), refr.pos(t), refr.vel(t), params, a_d=refr.acc(t)
            )
            # a . mu <= b  <=>  V'(mu) + c V <= 0, and a . mu - b = V'(mu) + c V exactly
            dv_row = row.a @ mu - row.b - params.rate_per_s * row.value
            scale = 1.0 + np.max(np.abs(p)) * 36 * (1 + value)
            assert abs(row.value - value) <= tol * scale
            assert abs(dv_row - dv_fd) <= tol * scale * (1 + np.linalg.norm(mu))


def test_nominal_lqr_meets_the_clf_row():
    """With the default rate, mu_d of eq. LQR needs no CLF slack for any error."""
    rng = np.random.default_rng(3)
    for backend in (ref, core):
        for _ in range(200):
            r, v, rd, vd, ad = (rng.uniform(-3, 3, 3) for _ in range(5))
            mu_d = backend.position_control(r, v, rd, vd, a_d=ad)
            row = backend.clf_row(r, v, rd, vd, a_d=ad)
            assert row.a @ mu_d <= row.b + 1e-4 * (1 + abs(row.b) + row.value)


@pytest.mark.parametrize("reversal", [False, True])
def test_cbf_h_on_arrays_is_cbf_row_h(reversal):
    """The array form the study's metrics use (reference ``cbf_h``, any leading shape) gives
    each row's ``h`` of ``cbf_row``, for the paper's barrier and the reversal barrier,
    including centres closer than CBF_MIN_DIST_M (the clamped direction)."""
    rng = np.random.default_rng(23)
    d = rng.uniform(-2, 2, (7, 5, 3))
    d[0, 0] = [0.0, 0.0, 5e-4]  # clamped
    v_c, a_c = rng.uniform(-1, 1, (7, 5, 3)), rng.uniform(-1, 1, (7, 5, 3))
    v, mu = rng.uniform(-1, 1, (7, 1, 3)), rng.uniform(-3, 3, (7, 1, 3))
    params = CbfParams(radius_m=0.25, zeta=1.2, omega_n_rad_s=2.5, reversal=reversal)
    h = ref.safety.cbf_h(d, v_c, v, mu, params, a_c)
    assert h.shape == (7, 5)
    for i in range(7):
        for k in range(5):
            row = ref.cbf_row(np.zeros(3), v[i, 0], d[i, k], v_c[i, k], params, a_c[i, k], mu[i, 0])
            assert h[i, k] == pytest.approx(row.h, abs=1e-12)
