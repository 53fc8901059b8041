"""Position law, desired attitude, attitude law and mixer backed by the float32 C core
(``firmware/core/src/control.c``).

Same names and signatures as :mod:`safeyaw.reference.control`, and the same parameter
and result classes. Inputs are rounded to float32; outputs come back as float64.
Negative C statuses raise :class:`safeyaw.SafeyawError` (a ``ValueError``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from safeyaw.core._ffi import check, ffi, lib
from safeyaw.reference.control import (
    AttitudeCommand,
    AttitudeParams,
    AttitudeTarget,
    MixerParams,
    MixFlag,
    MixOutput,
    PositionParams,
    ThrustParams,
)

__all__ = [
    "attitude_control",
    "attitude_params_to_c",
    "desired_attitude",
    "mix",
    "mixer_params_to_c",
    "position_control",
    "position_params_to_c",
    "quaternion_error",
    "thrust_params_to_c",
]


def _vec(values: object, n: int = 3) -> object:
    """A ``float[n]`` from an array-like of shape (n,); shape errors as ValueError."""
    arr = np.asarray(values, dtype=float)
    if arr.shape != (n,):
        raise ValueError(f"expected shape ({n},), got {arr.shape}")
    return ffi.new(f"float[{n}]", [float(x) for x in arr])


def _opt(values: object | None) -> object:
    return ffi.NULL if values is None else _vec(values)


def _arr(cdata: Any, n: int) -> np.ndarray:  # cdata: a cffi float[n]
    return np.array([cdata[i] for i in range(n)], dtype=float)


def position_params_to_c(params: PositionParams) -> Any:  # a cffi struct pointer
    """Fill an ``sy_ctl_position_params_t``."""
    c = ffi.new("sy_ctl_position_params_t *")
    for i in range(3):
        for j in range(6):
            c.k[i][j] = float(params.k_lqr[i, j])
    return c


def thrust_params_to_c(params: ThrustParams) -> Any:  # a cffi struct pointer
    """Fill an ``sy_ctl_thrust_params_t``."""
    c = ffi.new("sy_ctl_thrust_params_t *")
    c.mass_kg = params.mass_kg
    c.gravity_m_s2 = params.gravity_m_s2
    c.tilt_max_rad = params.tilt_max_rad
    c.min_vertical_force_n = params.min_vertical_force_n
    return c


def attitude_params_to_c(params: AttitudeParams) -> Any:  # a cffi struct pointer
    """Fill an ``sy_ctl_attitude_params_t``."""
    c = ffi.new("sy_ctl_attitude_params_t *")
    c.k_q_per_s2 = params.k_q_per_s2
    c.k_w_per_s = params.k_w_per_s
    c.k_q_yaw_per_s2 = params.k_q_yaw_per_s2
    c.k_w_yaw_per_s = params.k_w_yaw_per_s
    for i in range(3):
        for j in range(3):
            c.inertia_kg_m2[i][j] = float(params.inertia_kg_m2[i, j])
    return c


def mixer_params_to_c(params: MixerParams) -> Any:  # a cffi struct pointer
    """Fill an ``sy_ctl_mixer_params_t``."""
    c = ffi.new("sy_ctl_mixer_params_t *")
    c.arm_m = params.arm_m
    c.thrust_to_torque_m = params.thrust_to_torque_m
    c.thrust_max_n = params.thrust_max_n
    return c


def position_control(
    r: object,
    v: object,
    r_d: object,
    v_d: object,
    params: PositionParams | None = None,
    a_d: object | None = None,
) -> np.ndarray:
    """Eq. ``LQR`` in C (``sy_ctl_position``); see :func:`safeyaw.reference.position_control`."""
    params = PositionParams() if params is None else params
    out = ffi.new("float[3]")
    status = lib.sy_ctl_position(
        position_params_to_c(params), _vec(r), _vec(v), _vec(r_d), _vec(v_d), _opt(a_d), out
    )
    check(status, "position_control")
    return _arr(out, 3)


def desired_attitude(
    mu: object, psi_d: float, params: ThrustParams | None = None
) -> AttitudeTarget:
    """f_d and q_d in C (``sy_ctl_attitude_target``); see
    :func:`safeyaw.reference.desired_attitude`."""
    params = ThrustParams() if params is None else params
    out = ffi.new("sy_ctl_attitude_target_t *")
    status = check(
        lib.sy_ctl_attitude_target(thrust_params_to_c(params), _vec(mu), float(psi_d), out),
        "desired_attitude",
    )
    return AttitudeTarget(
        force_n=_arr(out.force_n, 3),
        thrust_n=float(out.thrust_n),
        q_d=_arr(out.q_d, 4),
        status=status,
    )


def quaternion_error(q: object, q_d: object) -> np.ndarray:
    """Eq. ``QuaternionError`` in C (``sy_ctl_quat_error``)."""
    out = ffi.new("float[4]")
    check(lib.sy_ctl_quat_error(_vec(q, 4), _vec(q_d, 4), out), "quaternion_error")
    return _arr(out, 4)


def attitude_control(
    q: object,
    w: object,
    q_d: object,
    params: AttitudeParams | None = None,
    w_d: object | None = None,
    wdot_d: object | None = None,
) -> AttitudeCommand:
    """Eqs. ``QuaternionError`` ... ``AttitudeIO`` in C (``sy_ctl_attitude``)."""
    params = AttitudeParams() if params is None else params
    out = ffi.new("sy_ctl_attitude_out_t *")
    status = lib.sy_ctl_attitude(
        attitude_params_to_c(params),
        _vec(q, 4),
        _vec(w),
        _vec(q_d, 4),
        _opt(w_d),
        _opt(wdot_d),
        out,
    )
    check(status, "attitude_control")
    return AttitudeCommand(
        tau_n_m=_arr(out.tau_n_m, 3), nu_rad_s2=_arr(out.nu_rad_s2, 3), q_e=_arr(out.q_e, 4)
    )


def mix(thrust: float, tau: object, params: MixerParams | None = None) -> MixOutput:
    """The Crazyflie 2.1 X mixer in C (``sy_ctl_mix``); see :func:`safeyaw.reference.mix`."""
    params = MixerParams() if params is None else params
    out = ffi.new("sy_ctl_mix_out_t *")
    status = check(lib.sy_ctl_mix(mixer_params_to_c(params), float(thrust), _vec(tau), out), "mix")
    return MixOutput(
        force_n=_arr(out.force_n, 4),
        thrust_n=float(out.thrust_n),
        tau_n_m=_arr(out.tau_n_m, 3),
        flags=MixFlag(out.flags),
        status=status,
    )
