"""The tracks' Kalman filter (``filter="kalman"``): the C table (float32) against the
float64 reference written from the derivation (``safeyaw.reference.tracks``), the
reference against the statistics it claims (NEES and NIS of a target that moves as the
model says), and the behaviour the filter is for (a bounce is caught at the first frame
after it)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from safeyaw.core._ffi import ffi, lib
from safeyaw.core.tracks import Tracks, TracksParams
from safeyaw.errors import SafeyawError, Status
from safeyaw.reference.tracks import KalmanParams, KalmanTrack

KF = TracksParams(filter="kalman", timeout_s=10.0)
REF = KalmanParams(
    accel_std_m_s2=KF.accel_std_m_s2, meas_std_m=KF.meas_std_m, gate_nis=KF.gate_nis,
    max_speed_m_s=KF.max_speed_m_s, min_dt_s=KF.min_dt_s,
)  # fmt: skip
F32 = np.float32


def f32(x) -> np.ndarray:
    return np.asarray(x, dtype=F32).astype(float)


def random_walk(rng: np.random.Generator, n: int, bounce_every: int | None = None):
    """Detection times (8 Hz with jitter, missed frames, repeats) and positions of an
    obstacle at up to 1 m/s that reverses a velocity component now and then."""
    t, p = 0.5, rng.uniform(-2, 2, 3)
    v = rng.uniform(-0.7, 0.7, 3)
    out = []
    for k in range(n):
        dt = rng.choice([0.125, 0.125, 0.25, 0.375, 0.0005, 0.0]) + rng.uniform(0, 2e-3)
        t += dt
        p = p + v * dt
        if bounce_every and k % bounce_every == bounce_every - 1:
            v[rng.integers(3)] *= -1.0
        out.append((t, p + rng.normal(0, 0.01, 3)))
    return out


def feed(tr: Tracks, ref: KalmanTrack, seq):
    """Start the C track (id 5) and the reference from seq[0], then feed each later
    detection to both (float32-rounded for the reference too), yielding after each."""
    t0, z0 = seq[0]
    tr.update(5, z0, 0.1, t0)
    ref.start(f32(z0), float(F32(t0)))
    for t, z in seq[1:]:
        tr.update(5, z, 0.1, t)
        ref.update(f32(z), float(F32(t)))
        yield t


@pytest.mark.parametrize("seed", range(6))
def test_c_table_follows_the_reference(seed):
    """120 detections per sequence, some of them manoeuvres: after every update the C
    track (float32) equals the float64 reference within float32 rounding carried through
    the filter: position 2e-4 m, velocity 2e-3 m/s + 1e-3 relative, pp and pv 1e-3
    relative, vv 3e-3 relative (vv - pv^2 / S cancels: after a start or a re-opening the
    prior vv is up to 2,000 times the posterior, times float32's 1.2e-7); the same
    detections fail the manoeuvre test (measured worst: 1.6e-4, 5.7e-5, 1.3e-4, 6.0e-4
    relative)."""
    tr = Tracks(KF)
    ref = KalmanTrack(REF)
    for _ in feed(tr, ref, random_walk(np.random.default_rng(seed), 120, bounce_every=17)):
        c = tr.tracks()[0]
        np.testing.assert_allclose(c.position_m, ref.x[:, 0], atol=2e-4)
        np.testing.assert_allclose(c.velocity_m_s, ref.x[:, 1], atol=2e-3, rtol=1e-3)
        np.testing.assert_allclose(c.var_pos_m2, ref.P[:, 0, 0], rtol=1e-3, atol=1e-12)
        np.testing.assert_allclose(c.cov_pos_vel_m2_s, ref.P[:, 0, 1], rtol=1e-3, atol=1e-9)
        np.testing.assert_allclose(c.var_vel_m2_s2, ref.P[:, 1, 1], rtol=3e-3, atol=1e-9)
        assert c.manoeuvres == ref.manoeuvres
    if seed == 0:
        assert ref.manoeuvres >= 3  # the sequences exercise the manoeuvre test


def test_reference_covariance_is_consistent():
    """A target whose acceleration is white and held over each 1/8 s frame with the
    filter's sigma_a (the model exactly), detected with the filter's sigma_z: the filter's
    normalised estimation error squared averages 2 per axis (a 2-state chi-square) and its
    normalised innovation 1, within the sampling error of 3 x 1500 frames (about 3 %). The
    gate is set out of reach: no manoeuvres are in the model."""
    params = KalmanParams(accel_std_m_s2=0.5, meas_std_m=0.03, gate_nis=1e9)
    rng = np.random.default_rng(7)
    dt, n = 0.125, 1600
    p, v = np.zeros(3), np.array([0.3, -0.2, 0.0])
    tr = KalmanTrack(params)
    tr.start(p + rng.normal(0, params.meas_std_m, 3), 0.0)
    nees, nis = [], []
    for k in range(1, n):
        a = rng.normal(0, params.accel_std_m_s2, 3)
        p = p + v * dt + 0.5 * a * dt * dt
        v = v + a * dt
        z = p + rng.normal(0, params.meas_std_m, 3)
        xp = tr.x[:, 0] + tr.x[:, 1] * dt
        s = np.array([tr._propagate(tr.P[i], dt)[0, 0] for i in range(3)]) + params.meas_std_m**2
        tr.update(z, k * dt)
        if k > 100:  # past the start transient
            nis.extend((z - xp) ** 2 / s)
            for i in range(3):
                err = np.array([p[i], v[i]]) - tr.x[i]
                nees.append(float(err @ np.linalg.solve(tr.P[i], err)))
    assert np.mean(nees) == pytest.approx(2.0, rel=0.06)
    assert np.mean(nis) == pytest.approx(1.0, rel=0.06)


def test_two_sightings_give_the_closed_form_velocity():
    """Noise-free, 1/8 s apart: the second sighting's velocity is K_v (z2 - z1) with
    K_v = (dt V + q12) / (2 R + dt^2 V + q11) (prior vv = V = v_max^2, pp = R; q of the
    held acceleration): the two-point velocity shrunk by the prior's weight."""
    tr = Tracks(KF)
    tr.update(1, [0.0, 0.0, 1.0], 0.1, 1.0)
    tr.update(1, [0.0625, -0.05, 1.0], 0.1, 1.125)
    dt, r, big, a2 = 0.125, KF.meas_std_m**2, KF.max_speed_m_s**2, KF.accel_std_m_s2**2
    kv = (dt * big + a2 * dt**3 / 2) / (2 * r + dt**2 * big + a2 * dt**4 / 4)
    v = tr.tracks()[0].velocity_m_s
    np.testing.assert_allclose(v, kv * np.array([0.0625, -0.05, 0.0]), rtol=1e-5, atol=1e-7)
    assert kv * dt == pytest.approx(1.0, abs=1e-3)


def bounce_errors(params: TracksParams, t_bounce_frac: float) -> list[float]:
    """Speed error after each frame of a 0.5 m/s obstacle that bounces off x = 0 between
    frames 8 and 9 (at the fraction t_bounce_frac of the interval); noise-free, 8 Hz."""
    tr = Tracks(params)
    dt = 0.125
    tb = 8 * dt + t_bounce_frac * dt
    x0 = 0.5 * tb  # reaches the wall at tb
    errs = []
    for k in range(20):
        t = k * dt
        x = x0 - 0.5 * t if t <= tb else 0.5 * (t - tb)
        tr.update(2, [x, 1.0, 1.0], 0.1, t)
        v_true = -0.5 if t <= tb else 0.5
        errs.append(abs(tr.tracks()[0].velocity_m_s[0] - v_true))
    return errs


@pytest.mark.parametrize("frac", [0.1, 0.3, 0.5, 0.7, 0.9])
def test_a_bounce_is_caught_within_two_frames(frac):
    """A 0.5 m/s component reverses between two frames. By the second frame after the
    bounce the manoeuvre test has fired and the track restarted from two detections that
    both follow the bounce, when it fired there, or from one on each side when it fired at
    the first frame (error 2 f v for a bounce at the fraction f of the interval, at most
    0.1 m/s here since it fires at the first frame only for early bounces): the velocity
    error is below 0.1 m/s from the second frame on. The alpha-beta filter (gains 0.7 /
    0.35) is still above 0.1 m/s two frames after every one of these bounces."""
    kf = bounce_errors(KF, frac)
    ab = bounce_errors(TracksParams(filter="alpha-beta", timeout_s=10.0), frac)
    assert max(kf[3:8]) < 1e-3  # settled before the bounce
    assert max(kf[10:]) < 0.1
    assert ab[10] > 0.1
    assert sum(kf[9:14]) < sum(ab[9:14])


def test_measured_velocity_restarts_the_state():
    tr = Tracks(KF)
    tr.update(4, [0.0, 0.0, 1.0], 0.1, 1.0)
    tr.update(4, [0.1, 0.0, 1.0], 0.1, 1.1, velocity_m_s=[0.3, 0.2, 0.0])
    c = tr.tracks()[0]
    np.testing.assert_allclose(c.velocity_m_s, [0.3, 0.2, 0.0], rtol=1e-6)
    np.testing.assert_allclose(c.var_vel_m2_s2, KF.meas_std_m**2, rtol=1e-6)
    assert c.has_velocity


@pytest.mark.parametrize(
    ("field", "value", "status"),
    [
        ("filter", 2, Status.ERR_RANGE),
        ("filter", -1, Status.ERR_RANGE),
        ("accel_std_m_s2", -0.1, Status.ERR_RANGE),
        ("accel_std_m_s2", math.nan, Status.ERR_NONFINITE),
        ("meas_std_m", 0.0, Status.ERR_RANGE),
        ("meas_std_m", 5e-5, Status.ERR_RANGE),  # R would underflow float32 arithmetic
        ("max_speed_m_s", 5e-4, Status.ERR_RANGE),
        ("meas_std_m", 1.5, Status.ERR_RANGE),
        ("gate_nis", 0.0, Status.ERR_RANGE),
        ("gate_nis", math.inf, Status.ERR_NONFINITE),
    ],
)
def test_bad_kalman_params(field, value, status):
    p = ffi.new("sy_tracks_params_t *", lib.sy_tracks_params_default())
    setattr(p, field, value)
    t = ffi.new("sy_tracks_t *")
    assert lib.sy_tracks_init(t, p) == status


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"filter": "ukf"}, "filter"),
        ({"accel_std_m_s2": -1.0}, "accel_std_m_s2"),
        ({"meas_std_m": 0.0}, "meas_std_m"),
        ({"gate_nis": 0.0}, "gate_nis"),
    ],
)
def test_wrapper_names_the_kalman_parameter(kwargs, name):
    with pytest.raises(ValueError, match=rf"\b{name}\b"):
        TracksParams(**kwargs)


def test_kalman_defaults_agree():
    c = lib.sy_tracks_params_default()
    py = TracksParams()
    for name in ("accel_std_m_s2", "meas_std_m", "gate_nis"):
        assert getattr(c, name) == pytest.approx(getattr(py, name), rel=1e-7)
    assert c.filter == 1 and py.filter == "kalman"  # SY_TRACK_FILTER_KALMAN


def test_bad_detection_leaves_a_kalman_table_unchanged():
    tr = Tracks(KF)
    tr.update(3, [0, 0, 1], 0.1, 0.8)
    tr.update(3, [0.1, 0, 1], 0.1, 0.9)
    before = tr.snapshot()
    with pytest.raises(SafeyawError):
        tr.update(3, [0.1, 0, 1], 0.1, 0.7)  # older than the last sighting
    assert tr.snapshot() == before
    assert tr.is_consistent()


def test_predicted_variance_follows_the_reference():
    """sy_tracks_predict's position_var_m2 at tau after the last sighting equals the
    reference's (F(tau) P F(tau)^T + Q(tau))[0, 0] (the axes share P; 3e-3 relative, the
    covariance's float32 bound) for tau from 0 to 2 s, on a sequence with a restart; with
    the alpha-beta filter it is 0."""
    tr = Tracks(KF)
    ref = KalmanTrack(REF)
    for _ in feed(tr, ref, random_walk(np.random.default_rng(4), 40, bounce_every=9)):
        pass
    for tau in (0.0, 0.05, 0.125, 0.5, 2.0):
        t = float(F32(ref.t_s + tau))
        got = tr.predict(t).position_var_m2[0]
        want = ref.predict_variance(t)
        assert np.allclose(want, want[0])  # the axes share one covariance
        assert got == pytest.approx(want[0], rel=3e-3), tau
    ab = Tracks(TracksParams(filter="alpha-beta", timeout_s=10.0))
    ab.update(1, [0.0, 0.0, 1.0], 0.1, 1.0)
    ab.update(1, [0.1, 0.0, 1.0], 0.1, 1.125)
    assert ab.predict(1.5).position_var_m2[0] == 0.0
