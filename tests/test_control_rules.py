"""Documented rules of the control core, checked on both backends.

Desired attitude near f_d = 0 and for horizontal or downward f_d, the mixer's
reconstruction, bounds and roll/pitch priority under saturation, the short-way sign of
the quaternion error, the degenerate CBF geometry, and bad-input errors.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import safeyaw.core as core
import safeyaw.reference as ref
from safeyaw import SafeyawError, Status
from safeyaw.reference.control import (
    AttitudeParams,
    MixerParams,
    MixFlag,
    PositionParams,
    ThrustParams,
    allocation,
)
from safeyaw.reference.safety import CbfParams, ClfParams

BACKENDS = [pytest.param(ref, id="reference"), pytest.param(core, id="core")]
G = 9.81


def _rotation(q):
    return Rotation.from_quat([q[1], q[2], q[3], q[0]])


def _tilt(q) -> float:
    z_b = _rotation(q).as_matrix()[:, 2]
    return math.acos(min(1.0, z_b[2]))


# ---------------------------------------------------------------- desired attitude


@pytest.mark.parametrize("backend", BACKENDS)
def test_hover_gives_level_attitude_with_the_yaw(backend):
    p = ThrustParams()
    out = backend.desired_attitude([0.0, 0.0, 0.0], 0.7, p)
    assert out.status == Status.OK
    assert out.thrust_n == pytest.approx(p.mass_kg * G, rel=1e-6)
    assert out.q_d == pytest.approx([math.cos(0.35), 0, 0, math.sin(0.35)], abs=1e-6)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("eps", [0.0, 1e-9, 1e-4, -1e-4])
def test_zero_force_gives_hover_up_axis(backend, eps):
    """f_d ~ 0 (free-fall command): z_b = up, T = min_vertical_force_n, yaw kept."""
    p = ThrustParams()
    out = backend.desired_attitude([eps, -eps, -G + eps], -2.0, p)
    assert out.status == Status.CLAMPED
    assert np.all(np.isfinite(out.q_d))
    assert out.thrust_n == pytest.approx(p.min_vertical_force_n, rel=1e-4)
    assert _tilt(out.q_d) < 1e-3
    assert _rotation(out.q_d).as_euler("ZYX")[0] == pytest.approx(-2.0, abs=1e-5)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("psi", [0.0, 1.0, math.pi, -2.5])
@pytest.mark.parametrize(
    "mu",
    [
        [30.0, 0.0, -G],  # horizontal f_d
        [0.0, -30.0, -G - 5.0],  # pointing down
        [1e4, 1e4, 0.0],  # very large tilt request
        [3.0, 4.0, 0.0],  # within the tilt limit
    ],
)
def test_tilt_rule_finite_and_bounded(backend, psi, mu):
    p = ThrustParams()
    out = backend.desired_attitude(mu, psi, p)
    assert np.all(np.isfinite(out.q_d)) and math.isfinite(out.thrust_n)
    assert np.linalg.norm(out.q_d) == pytest.approx(1.0, abs=1e-6)
    assert out.q_d[0] >= 0
    assert _tilt(out.q_d) <= p.tilt_max_rad + 1e-5
    assert out.force_n[2] >= p.min_vertical_force_n * (1 - 1e-6)
    # z_b is along the returned force, T is its length, and psi is the ZYX yaw
    z_b = _rotation(out.q_d).as_matrix()[:, 2]
    assert z_b == pytest.approx(np.asarray(out.force_n) / out.thrust_n, abs=1e-5)
    assert out.thrust_n == pytest.approx(np.linalg.norm(out.force_n), rel=1e-6)
    yaw = _rotation(out.q_d).as_euler("ZYX")[0]
    assert math.remainder(yaw - psi, 2 * math.pi) == pytest.approx(0.0, abs=1e-5)
    # the horizontal force keeps the direction of the request
    f_req = np.array(mu[:2])
    if np.linalg.norm(f_req) > 0:
        cos = f_req @ out.force_n[:2] / (np.linalg.norm(f_req) * np.linalg.norm(out.force_n[:2]))
        assert cos == pytest.approx(1.0, abs=1e-6)
    expect = Status.OK if mu == [3.0, 4.0, 0.0] else Status.CLAMPED
    assert out.status == expect


@pytest.mark.parametrize("backend", BACKENDS)
def test_unclamped_force_is_exactly_f_d(backend):
    p = ThrustParams()
    mu = np.array([1.0, -2.0, 3.0])
    out = backend.desired_attitude(mu, 0.0, p)
    f_d = p.mass_kg * (mu + np.array([0.0, 0.0, G]))
    assert out.force_n == pytest.approx(f_d, rel=1e-6)
    assert out.status == Status.OK


# -------------------------------------------------------------------------- mixer


@pytest.mark.parametrize("backend", BACKENDS)
def test_mixer_reconstructs_when_unsaturated(backend):
    rng = np.random.default_rng(5)
    p = MixerParams()
    for _ in range(200):
        thrust = rng.uniform(0.15, 0.3)
        tau = rng.uniform(-1, 1, 3) * [4e-4, 4e-4, 2e-4]
        out = backend.mix(thrust, tau, p)
        assert out.flags == MixFlag.NONE and out.status == Status.OK
        assert out.thrust_n == pytest.approx(thrust, rel=1e-5)
        assert out.tau_n_m == pytest.approx(tau, rel=1e-4, abs=1e-9)
        # against the allocation matrix written from the layout
        assert allocation(p) @ out.force_n == pytest.approx(np.r_[thrust, tau], rel=1e-4, abs=1e-9)


def test_motor_layout_signs():
    """Positive roll torque lifts the left motors (M3, M4), positive pitch the rear ones
    (M2, M3), positive yaw the CW ones (M2, M4)."""
    p = MixerParams()
    base = ref.mix(0.3, [0, 0, 0], p).force_n
    for axis, up in ((0, [2, 3]), (1, [1, 2]), (2, [1, 3])):
        tau = np.zeros(3)
        tau[axis] = 1e-4
        df = ref.mix(0.3, tau, p).force_n - base
        assert set(np.flatnonzero(df > 0)) == set(up)


@pytest.mark.parametrize("backend", BACKENDS)
def test_mixer_respects_motor_bounds(backend):
    rng = np.random.default_rng(6)
    p = MixerParams()
    for _ in range(500):
        thrust = rng.uniform(-0.5, 1.0)
        tau = rng.uniform(-1, 1, 3) * 10 ** rng.uniform(-5, -1)
        out = backend.mix(thrust, tau, p)
        assert np.all(out.force_n >= 0.0)
        assert np.all(out.force_n <= p.thrust_max_n * (1 + 1e-6))
        assert out.thrust_n == pytest.approx(np.sum(out.force_n), rel=1e-5, abs=1e-9)


@pytest.mark.parametrize("backend", BACKENDS)
def test_mixer_keeps_roll_pitch_by_reducing_thrust(backend):
    """Near full thrust, roll/pitch torque is delivered in full; the collective gives way."""
    p = MixerParams()
    tau = [2e-3, -1e-3, 0.0]
    out = backend.mix(0.46, tau, p)
    assert out.flags == MixFlag.COLLECTIVE_REDUCED
    assert out.tau_n_m == pytest.approx(tau, rel=1e-4)
    assert out.thrust_n < 0.46
    assert np.max(out.force_n) == pytest.approx(p.thrust_max_n, rel=1e-6)


@pytest.mark.parametrize("backend", BACKENDS)
def test_mixer_drops_yaw_before_roll_pitch_and_thrust(backend):
    p = MixerParams()
    tau = [2.5e-3, 0.0, 2e-3]  # roll fits with the hover thrust, this yaw does not
    out = backend.mix(0.3, tau, p)
    assert out.flags == MixFlag.YAW_SCALED
    assert out.tau_n_m[0] == pytest.approx(tau[0], rel=1e-4)
    assert out.thrust_n == pytest.approx(0.3, rel=1e-5)
    assert 0 < out.tau_n_m[2] < tau[2]
    assert np.max(out.force_n) == pytest.approx(p.thrust_max_n, rel=1e-5)  # headroom used


@pytest.mark.parametrize("backend", BACKENDS)
def test_mixer_yaw_never_costs_thrust(backend):
    """A yaw step (psi_d jumps) at hover keeps the collective: no altitude loss."""
    p = MixerParams()
    rng = np.random.default_rng(8)
    for _ in range(200):
        thrust = rng.uniform(0.0, 4 * p.thrust_max_n)
        tau_xy = rng.uniform(-1, 1, 2) * 1e-3
        tau = [*tau_xy, rng.choice([-1, 1]) * 10 ** rng.uniform(-4, -1)]
        with_yaw = backend.mix(thrust, tau, p)
        without = backend.mix(thrust, [*tau_xy, 0.0], p)
        assert with_yaw.thrust_n == pytest.approx(without.thrust_n, rel=1e-5, abs=1e-9)
        assert with_yaw.tau_n_m[:2] == pytest.approx(without.tau_n_m[:2], rel=1e-4, abs=1e-9)
        assert abs(with_yaw.tau_n_m[2]) <= abs(tau[2]) * (1 + 1e-5)
        assert with_yaw.tau_n_m[2] * np.sign(tau[2]) >= -1e-9


@pytest.mark.parametrize("backend", BACKENDS)
def test_mixer_scales_roll_pitch_keeping_direction(backend):
    p = MixerParams()
    tau = [1e-2, -6e-3, 1e-3]  # more than the motors can give at any thrust
    out = backend.mix(0.25, tau, p)
    assert out.flags & MixFlag.ROLL_PITCH_SCALED and out.flags & MixFlag.YAW_SCALED
    assert out.tau_n_m[2] == pytest.approx(0.0, abs=1e-9)
    ratio = out.tau_n_m[0] / out.tau_n_m[1]
    assert ratio == pytest.approx(tau[0] / tau[1], rel=1e-4)
    assert np.ptp(out.force_n) == pytest.approx(p.thrust_max_n, rel=1e-4)  # all authority used


@pytest.mark.parametrize("backend", BACKENDS)
def test_mixer_zero_thrust_stays_zero(backend):
    out = backend.mix(0.0, [1e-3, -1e-3, 1e-4], MixerParams())
    assert out.force_n == pytest.approx(np.zeros(4), abs=1e-12)
    assert out.flags == MixFlag.TORQUE_SCALED | MixFlag.YAW_SCALED
    out = backend.mix(-1.0, [0, 0, 0], MixerParams())
    assert out.flags == MixFlag.THRUST_CLAMPED and np.all(out.force_n == 0)


@pytest.mark.parametrize("backend", BACKENDS)
def test_mixer_low_thrust_scales_roll_pitch_keeping_ratio(backend):
    tau = np.array([1e-3, 5e-4, 2e-4])
    out = backend.mix(0.02, tau, MixerParams())
    assert out.flags & MixFlag.TORQUE_SCALED
    assert out.thrust_n == pytest.approx(0.02, rel=1e-5)
    assert np.min(out.force_n) == pytest.approx(0.0, abs=1e-9)
    k = out.tau_n_m[:2] / tau[:2]
    assert k[1] == pytest.approx(k[0], rel=1e-4) and 0 < k[0] < 1
    assert 0 <= out.tau_n_m[2] <= tau[2]


# ---------------------------------------------------------------- attitude law


def _axis_angle(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.r_[math.cos(angle / 2), math.sin(angle / 2) * axis]


@pytest.mark.parametrize("backend", BACKENDS)
def test_roll_pitch_and_yaw_take_their_own_gains(backend):
    """Ours: a tilt error about body x or y is driven by k_q_per_s2 / k_w_per_s, a yaw
    error by k_q_yaw_per_s2 / k_w_yaw_per_s (nu = k_q sin(angle / 2) - k_w w per axis)."""
    p = AttitudeParams(k_q_per_s2=300.0, k_w_per_s=30.0, k_q_yaw_per_s2=900.0, k_w_yaw_per_s=50.0)
    q = np.array([1.0, 0.0, 0.0, 0.0])
    w = np.array([0.2, -0.3, 0.4])
    for axis, (kq, kw) in enumerate(((300.0, 30.0), (300.0, 30.0), (900.0, 50.0))):
        q_d = _axis_angle(np.eye(3)[axis], 0.3)
        nu = backend.attitude_control(q, w, q_d, p).nu_rad_s2
        assert nu[axis] == pytest.approx(kq * math.sin(0.15) - kw * w[axis], rel=1e-5)
        for other in {0, 1, 2} - {axis}:
            k_w_other = 50.0 if other == 2 else 30.0
            assert nu[other] == pytest.approx(-k_w_other * w[other], rel=1e-5)


@pytest.mark.parametrize("backend", BACKENDS)
def test_quaternion_error_takes_the_short_way(backend):
    p = AttitudeParams()
    q = np.array([1.0, 0.0, 0.0, 0.0])
    for angle in (0.5, 2.0, math.radians(170), math.radians(200), math.radians(300)):
        q_d = _axis_angle([0, 0, 1], angle)
        cmd = backend.attitude_control(q, np.zeros(3), q_d, p)
        short = math.remainder(angle, 2 * math.pi)  # signed short-way angle
        assert np.sign(cmd.nu_rad_s2[2]) == np.sign(short)
        assert cmd.nu_rad_s2[:2] == pytest.approx([0, 0], abs=1e-6)
        assert cmd.nu_rad_s2[2] == pytest.approx(
            p.k_q_yaw_per_s2 * math.sin(abs(short) / 2) * np.sign(short), rel=1e-5
        )
        # q_d and -q_d are the same attitude: same command
        neg = backend.attitude_control(q, np.zeros(3), -q_d, p)
        assert neg.nu_rad_s2 == pytest.approx(cmd.nu_rad_s2, rel=1e-6, abs=1e-6)


@pytest.mark.parametrize("backend", BACKENDS)
def test_quaternion_error_is_relative_in_the_body_frame(backend):
    q = _axis_angle([0, 0, 1], 1.0)  # yawed 1 rad
    x, y, z, w = Rotation.from_euler("ZYX", [1.0, 0.0, 0.3]).as_quat()
    q_d = np.array([w, x, y, z])
    q_e = backend.quaternion_error(q, q_d)
    assert q_e == pytest.approx(_axis_angle([1, 0, 0], 0.3), abs=1e-6)  # roll about body x


@pytest.mark.parametrize("backend", BACKENDS)
def test_attitude_io_cancels_gyroscopic_term(backend):
    p = AttitudeParams()
    w = np.array([3.0, -2.0, 1.0])
    q = np.array([1.0, 0, 0, 0])
    cmd = backend.attitude_control(q, w, q, p, w_d=w)
    j = p.inertia_kg_m2
    assert cmd.nu_rad_s2 == pytest.approx(np.zeros(3), abs=1e-5)
    assert cmd.tau_n_m == pytest.approx(np.cross(w, j @ w), rel=1e-5)


# --------------------------------------------------------------------- CBF / CLF


@pytest.mark.parametrize("backend", BACKENDS)
def test_cbf_degenerate_geometry_has_a_status_not_nan(backend):
    row = backend.cbf_row([1, 2, 3], [0.5, 0, 0], [1, 2, 3 + 1e-5], [0, 0, 1], mu=[0, 0, 0])
    assert row.status == Status.CLAMPED
    assert row.a == pytest.approx([0, 0, -1])
    assert all(math.isfinite(x) for x in (row.b, row.barrier_m, row.barrier_rate_m_s, row.h))
    assert row.barrier_m == pytest.approx(1e-5 - CbfParams().radius_m, abs=1e-6)


@pytest.mark.parametrize("backend", BACKENDS)
def test_cbf_row_geometry(backend):
    """Obstacle straight ahead on x, approaching at 1 m/s: A = e_x, B = 1.85, B' = -1."""
    p = CbfParams(radius_m=0.15, zeta=1.0, omega_n_rad_s=2.0)
    row = backend.cbf_row([0, 0, 0], [1, 0, 0], [2, 0, 0], [0, 0, 0], p, mu=[0.5, 0, 0])
    assert row.a == pytest.approx([1, 0, 0])
    assert row.barrier_m == pytest.approx(1.85)
    assert row.barrier_rate_m_s == pytest.approx(-1.0)
    assert row.b == pytest.approx(-4.0 + 4 * 1.85, rel=1e-6)
    assert row.h == pytest.approx(-0.5 - 4.0 + 4 * 1.85, rel=1e-6)


# ------------------------------------------------------------------- bad inputs


GOOD = {
    "cbf_row": ([0, 0, 0], [0, 0, 0], [1, 0, 0], [0, 0, 0]),
    "clf_row": ([0, 0, 0], [0, 0, 0], [1, 0, 0], [0, 0, 0]),
    "position_control": ([0, 0, 0], [0, 0, 0], [1, 0, 0], [0, 0, 0]),
    "desired_attitude": ([0, 0, 0], 0.0),
    "quaternion_error": ([1, 0, 0, 0], [1, 0, 0, 0]),
    "attitude_control": ([1, 0, 0, 0], [0, 0, 0], [1, 0, 0, 0]),
    "mix": (0.3, [0, 0, 0]),
}


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("name", sorted(GOOD))
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_inputs_raise(backend, name, bad):
    fn = getattr(backend, name)
    args = GOOD[name]
    fn(*args)  # the good call works
    for i, arg in enumerate(args):
        broken = list(args)
        if np.ndim(arg) == 0:
            broken[i] = bad
        else:
            broken[i] = np.array(arg, float)
            broken[i][-1] = bad
        with pytest.raises(ValueError) as info:
            fn(*broken)
        if backend is core:
            assert isinstance(info.value, SafeyawError)
            assert info.value.status in (Status.ERR_NONFINITE, Status.ERR_RANGE)


@pytest.mark.parametrize("backend", BACKENDS)
def test_huge_yaw_raises(backend):
    backend.desired_attitude([0, 0, 0], 49.0)
    with pytest.raises(ValueError):
        backend.desired_attitude([0, 0, 0], 51.0)


@pytest.mark.parametrize("backend", BACKENDS)
def test_bad_quaternion_norm_raises(backend):
    with pytest.raises(ValueError):
        backend.quaternion_error([0.1, 0, 0, 0], [1, 0, 0, 0])
    with pytest.raises(ValueError):
        backend.attitude_control([1, 0, 0, 0], [0, 0, 0], [3, 0, 0, 0])


@pytest.mark.parametrize(
    ("cls", "field", "value"),
    [
        (CbfParams, "radius_m", -0.1),
        (CbfParams, "zeta", 0.9),
        (CbfParams, "omega_n_rad_s", 0.0),
        (CbfParams, "omega_n_rad_s", math.nan),
        (ClfParams, "rate_per_s", -1.0),
        (ClfParams, "p", np.eye(5)),
        (ClfParams, "p", np.triu(np.ones((6, 6)))),
        (ClfParams, "p", -np.eye(6)),
        (PositionParams, "k_lqr", np.zeros((3, 5))),
        (PositionParams, "k_lqr", np.full((3, 6), math.inf)),
        (ThrustParams, "mass_kg", 0.0),
        (ThrustParams, "tilt_max_rad", math.pi / 2),
        (ThrustParams, "min_vertical_force_n", 0.0),
        (AttitudeParams, "k_q_per_s2", -1.0),
        (AttitudeParams, "k_w_per_s", 0.0),
        (AttitudeParams, "inertia_kg_m2", -np.eye(3)),
        (AttitudeParams, "inertia_kg_m2", np.triu(np.ones((3, 3)))),
        (MixerParams, "arm_m", 0.0),
        (MixerParams, "thrust_to_torque_m", -1.0),
        (MixerParams, "thrust_max_n", math.inf),
    ],
)
def test_parameter_validation_names_the_field(cls, field, value):
    with pytest.raises(ValueError, match=field):
        cls(**{field: value})


def test_c_statuses_for_null_and_range():
    """The C entry points report NULL and out-of-range parameters themselves."""
    ffi, lib = core.ffi, core.lib
    v = ffi.new("float[3]", [0, 0, 0])
    vc = ffi.new("float[3]", [1, 0, 0])
    row = ffi.new("sy_cbf_row_t *")
    p = lib.sy_cbf_params_default()
    pp = ffi.new("sy_cbf_params_t *", p)
    assert lib.sy_cbf_row(pp, v, v, vc, v, ffi.NULL, row) == Status.OK
    assert lib.sy_cbf_row(ffi.NULL, v, v, vc, v, ffi.NULL, row) == Status.ERR_NULL
    assert lib.sy_cbf_row(pp, v, v, vc, v, ffi.NULL, ffi.NULL) == Status.ERR_NULL
    pp.zeta = 0.5
    assert lib.sy_cbf_row(pp, v, v, vc, v, ffi.NULL, row) == Status.ERR_RANGE
    pp.zeta = math.nan
    assert lib.sy_cbf_row(pp, v, v, vc, v, ffi.NULL, row) == Status.ERR_NONFINITE
    big = ffi.new("float[3]", [3e38, 3e38, 0])
    pp.zeta = 1.0
    assert lib.sy_cbf_row(pp, v, v, big, v, ffi.NULL, row) == Status.ERR_NONFINITE

    clf = ffi.new("sy_clf_params_t *", lib.sy_clf_params_default())
    crow = ffi.new("sy_clf_row_t *")
    assert lib.sy_clf_row(clf, v, v, vc, v, ffi.NULL, crow) == Status.OK
    clf.p[0][3] = 5.0  # no longer symmetric
    assert lib.sy_clf_row(clf, v, v, vc, v, ffi.NULL, crow) == Status.ERR_RANGE

    mixp = ffi.new("sy_ctl_mixer_params_t *", lib.sy_ctl_mixer_params_default())
    mout = ffi.new("sy_ctl_mix_out_t *")
    mixp.thrust_max_n = 0.0
    assert lib.sy_ctl_mix(mixp, 0.1, v, mout) == Status.ERR_RANGE
    assert lib.sy_ctl_mix(mixp, 0.1, ffi.NULL, mout) == Status.ERR_NULL

    thp = ffi.new("sy_ctl_thrust_params_t *", lib.sy_ctl_thrust_params_default())
    tout = ffi.new("sy_ctl_attitude_target_t *")
    thp.tilt_max_rad = 2.0
    assert lib.sy_ctl_attitude_target(thp, v, 0.0, tout) == Status.ERR_RANGE
    huge = ffi.new("float[3]", [3e38, 3e38, 3e38])
    thp.tilt_max_rad = 0.5
    assert lib.sy_ctl_attitude_target(thp, huge, 0.0, tout) == Status.ERR_NONFINITE

    att = ffi.new("sy_ctl_attitude_params_t *", lib.sy_ctl_attitude_params_default())
    aout = ffi.new("sy_ctl_attitude_out_t *")
    q = ffi.new("float[4]", [1, 0, 0, 0])
    assert lib.sy_ctl_attitude(att, q, v, q, ffi.NULL, ffi.NULL, aout) == Status.OK
    att.inertia_kg_m2[0][1] = 1e-3  # not symmetric
    assert lib.sy_ctl_attitude(att, q, v, q, ffi.NULL, ffi.NULL, aout) == Status.ERR_RANGE
    assert lib.sy_ctl_lqr_gains(0.0, 1.0, 1.0, ffi.NULL, ffi.NULL, ffi.NULL) == Status.ERR_RANGE
    assert lib.sy_ctl_lqr_gains(math.nan, 1.0, 1.0, ffi.NULL, ffi.NULL, ffi.NULL) == (
        Status.ERR_NONFINITE
    )


def test_error_outputs_untouched():
    """On an error status the C core leaves its outputs as they were."""
    ffi, lib = core.ffi, core.lib
    out = ffi.new("float[3]", [7, 7, 7])
    pos = ffi.new("sy_ctl_position_params_t *", lib.sy_ctl_position_params_default())
    bad = ffi.new("float[3]", [0, math.nan, 0])
    z = ffi.new("float[3]", [0, 0, 0])
    assert lib.sy_ctl_position(pos, z, z, bad, z, ffi.NULL, out) == Status.ERR_NONFINITE
    assert list(out) == [7, 7, 7]


# ------------------------------------------------------------ robustness sweep


def _wild(rng, n):
    """Values from every regime: ordinary, tiny, huge, float32 limits, NaN, inf."""
    pool = np.array([0.0, 1e-30, -1e-30, 1e30, -1e30, 3e38, -3e38, math.nan, math.inf, -math.inf])
    out = rng.normal(size=n) * 10 ** rng.uniform(-3, 3, n)
    pick = rng.random(n) < 0.15
    out[pick] = rng.choice(pool, pick.sum())
    return out


def test_core_never_returns_non_finite_output():
    """Hostile inputs end in a SafeyawError or in finite, bounded outputs (no NaN)."""
    rng = np.random.default_rng(99)
    counts = {"ok": 0, "error": 0}
    calls = {
        "cbf_row": lambda: core.cbf_row(
            *(_wild(rng, 3) for _ in range(4)), a_c=_wild(rng, 3), mu=_wild(rng, 3)
        ),
        "clf_row": lambda: core.clf_row(*(_wild(rng, 3) for _ in range(4)), a_d=_wild(rng, 3)),
        "position_control": lambda: core.position_control(
            *(_wild(rng, 3) for _ in range(4)), a_d=_wild(rng, 3)
        ),
        "desired_attitude": lambda: core.desired_attitude(_wild(rng, 3), float(_wild(rng, 1)[0])),
        "attitude_control": lambda: core.attitude_control(
            _wild(rng, 4), _wild(rng, 3), _wild(rng, 4), w_d=_wild(rng, 3), wdot_d=_wild(rng, 3)
        ),
        "mix": lambda: core.mix(float(_wild(rng, 1)[0]), _wild(rng, 3)),
    }
    for _ in range(300):
        for name, call in calls.items():
            try:
                out = call()
            except SafeyawError as err:
                assert err.status < 0
                counts["error"] += 1
                continue
            counts["ok"] += 1
            values = out if isinstance(out, np.ndarray) else vars(out).values()
            for value in values:
                if value is None or isinstance(value, Status | MixFlag):
                    continue
                assert np.all(np.isfinite(value)), (name, out)
            if name == "mix":
                assert np.all((out.force_n >= 0) & (out.force_n <= MixerParams().thrust_max_n))
            if name == "desired_attitude":
                assert np.linalg.norm(out.q_d) == pytest.approx(1.0, abs=1e-5)
    assert counts["ok"] > 100 and counts["error"] > 100
