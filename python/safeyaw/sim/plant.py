"""Rigid-body quadrotor plant with first-order motors, integrated with RK4.

Conventions
-----------
- World frame: x, y horizontal, **z up** (gravity g = [0, 0, -9.81] m/s^2, as in the paper).
- Body frame: x forward (camera axis), y left, z up (thrust axis). Motor layout, spin
  directions and the force-to-wrench map are in :mod:`safeyaw.sim.crazyflie`.
- Attitude: unit quaternion q = [w, x, y, z], **scalar first, Hamilton product,
  body-to-world**: v_world = q (x) [0, v_body] (x) q^-1. Its kinematics are
  dq/dt = 1/2 q (x) [0, omega], with omega the body angular velocity.

State
-----
One flat float64 vector of length :data:`STATE_SIZE` = 17:

=======  ===========  ==========================================
index    symbol       meaning
=======  ===========  ==========================================
0:3      p            position in the world frame, m
3:6      v            velocity in the world frame, m/s
6:10     q            attitude quaternion [w, x, y, z]
10:13    omega        body angular velocity, rad/s
13:17    F            actual thrust of motors M1..M4, N
=======  ===========  ==========================================

Dynamics
--------
dp/dt = v;  m dv/dt = R(q) [0, 0, sum F] + R(q) F_drag,b - m g e_z;
dq/dt = 1/2 q (x) [0, omega];  J domega/dt = tau(F) - omega x J omega;
tau_m dw_i/dt = w_cmd,i - w_i with F_i = k_eta w_i^2 and w_cmd,i = sqrt(clip(F_cmd,i, 0,
F_max) / k_eta) (``motor_model = "rotor_speed"``), or tau_m dF_i/dt = clip(F_cmd,i, 0, F_max)
- F_i (``motor_model = "thrust"``); see :mod:`safeyaw.sim.crazyflie`.

The motor equation is linear in w (or in F) with a command held over the step, so it is
solved exactly: u(t) = u_c + (u_0 - u_c) exp(-t/tau_m) with u = sqrt(F) (proportional to
w) or u = F; the state keeps the thrust F either way. The rigid body is integrated with classic RK4
using the exact motor wrench at the RK4 stage times, and q is renormalised after every
step. The same arithmetic runs on Python floats (:func:`step`, one vehicle, lowest
overhead) or on NumPy columns (:func:`step_batch`, many vehicles at once); the compiled
plant of the simulator's closed loop (``_plant.c``, :func:`compiled_constants`) repeats the
float stepper operation for operation and gives the same doubles.

Optional rotor drag: F_drag,b = -c [v_bx, v_by, 0] with v_b = R^T v
(``CrazyflieParams.rotor_drag_xy_kg_per_s``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from safeyaw.sim.crazyflie import CRAZYFLIE_21, GRAVITY_M_S2, CrazyflieParams

__all__ = [
    "MOTORS",
    "OMEGA",
    "POS",
    "QUAT",
    "STATE_SIZE",
    "VEL",
    "Plant",
    "angular_momentum_world",
    "compiled_constants",
    "list_stepper",
    "make_state",
    "quat_from_yaw",
    "quat_multiply",
    "rotation_matrix",
    "rotational_energy",
    "step",
    "step_batch",
    "yaw_from_quat",
    "yaw_from_quats",
]

STATE_SIZE = 17
POS = slice(0, 3)
VEL = slice(3, 6)
QUAT = slice(6, 10)
OMEGA = slice(10, 13)
MOTORS = slice(13, 17)

DEFAULT_DT_S = 1e-3
MAX_DT_S = 5e-3  # the issue asks for >= 1 kHz physics; allow up to 200 Hz for experiments

_Col = float | NDArray[np.float64]  # a state component or motor: one vehicle, or N (step_batch)
#: The unrolled float step: (y[:13], F1..F4, Fcmd1..Fcmd4) -> (y_new, F1..F4 new).
_FloatStep = Callable[
    [list[float], float, float, float, float, float, float, float, float],
    tuple[list[float], float, float, float, float],
]
#: :func:`list_stepper`'s ``advance(state, motor_cmd_n) -> state``.
_ListStepper = Callable[[list[float], Sequence[float]], list[float]]
#: A quaternion [w, x, y, z] or another short vector of floats.
_Vec = Sequence[float] | NDArray[np.float64]


def make_state(
    position_m: ArrayLike = (0.0, 0.0, 0.0),
    velocity_m_s: ArrayLike = (0.0, 0.0, 0.0),
    quaternion: ArrayLike = (1.0, 0.0, 0.0, 0.0),
    omega_rad_s: ArrayLike = (0.0, 0.0, 0.0),
    motor_forces_n: ArrayLike = (0.0, 0.0, 0.0, 0.0),
) -> NDArray[np.float64]:
    """Build a plant state vector.

    Parameters
    ----------
    position_m : (3,) array_like, m
        World position.
    velocity_m_s : (3,) array_like, m/s
        World velocity.
    quaternion : (4,) array_like
        Body-to-world attitude [w, x, y, z]; normalised here (must not be zero).
    omega_rad_s : (3,) array_like, rad/s
        Body angular velocity.
    motor_forces_n : (4,) array_like, N
        Current thrust of motors M1..M4.

    Returns
    -------
    (17,) ndarray
        The state (layout in the module docstring).
    """
    s = np.concatenate(
        [
            np.asarray(position_m, float).reshape(3),
            np.asarray(velocity_m_s, float).reshape(3),
            np.asarray(quaternion, float).reshape(4),
            np.asarray(omega_rad_s, float).reshape(3),
            np.asarray(motor_forces_n, float).reshape(4),
        ]
    )
    if not np.all(np.isfinite(s)):
        raise ValueError("state must be finite (no NaN or inf)")
    n = np.linalg.norm(s[QUAT])
    if n < 1e-12:
        raise ValueError("quaternion must be non-zero")
    s[QUAT] /= n
    return s


@dataclass(frozen=True)
class _Constants:
    """Per-(params, dt) constants of the integrator, computed once."""

    inv_m: float
    g: float
    jx: float
    jy: float
    jz: float
    a: float
    k: float
    tmax: float
    drag_over_m: float
    e_half: float
    e_full: float
    dt: float
    rotor_speed: bool


_CACHE: dict[tuple[CrazyflieParams, float], _Constants] = {}


def _constants(params: CrazyflieParams, dt_s: float) -> _Constants:
    key = (params, dt_s)
    c = _CACHE.get(key)
    if c is None:
        if not (isinstance(dt_s, (int, float)) and 0.0 < dt_s <= MAX_DT_S):
            raise ValueError(f"dt_s must be in (0, {MAX_DT_S:g}] s, got {dt_s!r}")
        tau = params.motor_tau_s
        c = _Constants(
            inv_m=1.0 / params.mass_kg,
            g=GRAVITY_M_S2,
            jx=params.inertia_xx_kg_m2,
            jy=params.inertia_yy_kg_m2,
            jz=params.inertia_zz_kg_m2,
            a=params.arm_m / math.sqrt(2.0),
            k=params.thrust_to_torque_m,
            tmax=params.thrust_max_n,
            drag_over_m=params.rotor_drag_xy_kg_per_s / params.mass_kg,
            e_half=math.exp(-0.5 * dt_s / tau),
            e_full=math.exp(-dt_s / tau),
            dt=float(dt_s),
            rotor_speed=params.motor_model == "rotor_speed",
        )
        if len(_CACHE) > 64:
            _CACHE.clear()
        _CACHE[key] = c
    return c


def _wrench(c: _Constants, f1: _Col, f2: _Col, f3: _Col, f4: _Col) -> tuple[_Col, _Col, _Col, _Col]:
    """Collective thrust and body torques of the X layout (floats or arrays)."""
    return (
        f1 + f2 + f3 + f4,
        c.a * (-f1 - f2 + f3 + f4),
        c.a * (-f1 + f2 + f3 - f4),
        c.k * (-f1 + f2 - f3 + f4),
    )


def _motor_lag(
    c: _Constants, motors: Sequence[_Col], cmd: Sequence[_Col], e: float
) -> tuple[_Col, ...]:
    """Motor thrusts after the part of the step whose decay factor is e = exp(-t / tau_m)."""
    if c.rotor_speed:  # the lag acts on w, proportional to sqrt(F)
        return tuple(
            (np.sqrt(u) + (np.sqrt(f) - np.sqrt(u)) * e) ** 2
            for f, u in zip(motors, cmd, strict=True)
        )
    return tuple(u + (f - u) * e for f, u in zip(motors, cmd, strict=True))


def _deriv(c: _Constants, y: Sequence[_Col], w: Sequence[_Col]) -> tuple[_Col, ...]:
    """Time derivative of the 13 rigid-body components y for wrench w = (T, tx, ty, tz)."""
    _px, _py, _pz, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz = y
    thrust, tx, ty, tz = w
    # Third column of R(q): the body z axis in the world frame.
    bx = 2.0 * (qx * qz + qw * qy)
    by = 2.0 * (qy * qz - qw * qx)
    bz = 1.0 - 2.0 * (qx * qx + qy * qy)
    s = thrust * c.inv_m
    ax = s * bx
    ay = s * by
    az = s * bz - c.g
    if c.drag_over_m:
        # First and second columns of R(q): body x and y axes in the world frame.
        r00 = 1.0 - 2.0 * (qy * qy + qz * qz)
        r10 = 2.0 * (qx * qy + qw * qz)
        r20 = 2.0 * (qx * qz - qw * qy)
        r01 = 2.0 * (qx * qy - qw * qz)
        r11 = 1.0 - 2.0 * (qx * qx + qz * qz)
        r21 = 2.0 * (qy * qz + qw * qx)
        ubx = -c.drag_over_m * (r00 * vx + r10 * vy + r20 * vz)
        uby = -c.drag_over_m * (r01 * vx + r11 * vy + r21 * vz)
        ax = ax + r00 * ubx + r01 * uby
        ay = ay + r10 * ubx + r11 * uby
        az = az + r20 * ubx + r21 * uby
    return (
        vx,
        vy,
        vz,
        ax,
        ay,
        az,
        -0.5 * (qx * wx + qy * wy + qz * wz),
        0.5 * (qw * wx + qy * wz - qz * wy),
        0.5 * (qw * wy + qz * wx - qx * wz),
        0.5 * (qw * wz + qx * wy - qy * wx),
        (tx - (c.jz - c.jy) * wy * wz) / c.jx,
        (ty - (c.jx - c.jz) * wz * wx) / c.jy,
        (tz - (c.jy - c.jx) * wx * wy) / c.jz,
    )


def _rk4(
    c: _Constants, y: Sequence[_Col], motors: Sequence[_Col], cmd: Sequence[_Col]
) -> tuple[list[_Col], tuple[_Col, ...]]:
    """One RK4 step of the rigid body with exact motor lag; returns (y_new, motors_new)."""
    w0 = _wrench(c, *motors)
    m_half = _motor_lag(c, motors, cmd, c.e_half)
    m_full = _motor_lag(c, motors, cmd, c.e_full)
    wh = _wrench(c, *m_half)
    wf = _wrench(c, *m_full)
    h = c.dt
    hh = 0.5 * h
    k1 = _deriv(c, y, w0)
    k2 = _deriv(c, [a + hh * b for a, b in zip(y, k1, strict=True)], wh)
    k3 = _deriv(c, [a + hh * b for a, b in zip(y, k2, strict=True)], wh)
    k4 = _deriv(c, [a + h * b for a, b in zip(y, k3, strict=True)], wf)
    h6 = h / 6.0
    out = [
        a + h6 * (b1 + 2.0 * (b2 + b3) + b4)
        for a, b1, b2, b3, b4 in zip(y, k1, k2, k3, k4, strict=True)
    ]
    qw, qx, qy, qz = out[6:10]
    inv_n = 1.0 / (qw * qw + qx * qx + qy * qy + qz * qz) ** 0.5
    out[6] = qw * inv_n
    out[7] = qx * inv_n
    out[8] = qy * inv_n
    out[9] = qz * inv_n
    return out, m_full


def _make_float_stepper(c: _Constants) -> _FloatStep:
    """Unrolled RK4 step on Python floats with the constants bound as locals (fast path).

    Same arithmetic as :func:`_rk4` (checked by the tests against :func:`step_batch`).
    """
    inv_m, g = c.inv_m, c.g
    jx, jy, jz = c.jx, c.jy, c.jz
    ax_, ay_, az_ = (jz - jy) / jx, (jx - jz) / jy, (jy - jx) / jz
    ijx, ijy, ijz = 1.0 / jx, 1.0 / jy, 1.0 / jz
    a, k, eh, ef, h = c.a, c.k, c.e_half, c.e_full, c.dt
    hh, h6 = 0.5 * h, h / 6.0
    drag = c.drag_over_m
    sqrt = math.sqrt
    rotor_speed = c.rotor_speed

    def deriv(
        vx: float, vy: float, vz: float, qw: float, qx: float, qy: float, qz: float,
        wx: float, wy: float, wz: float, thrust: float, tx: float, ty: float, tz: float,
    ) -> tuple[float, float, float, float, float, float, float, float, float, float]:  # fmt: skip
        s = thrust * inv_m
        ddx = s * 2.0 * (qx * qz + qw * qy)
        ddy = s * 2.0 * (qy * qz - qw * qx)
        ddz = s * (1.0 - 2.0 * (qx * qx + qy * qy)) - g
        if drag:
            r00 = 1.0 - 2.0 * (qy * qy + qz * qz)
            r10 = 2.0 * (qx * qy + qw * qz)
            r20 = 2.0 * (qx * qz - qw * qy)
            r01 = 2.0 * (qx * qy - qw * qz)
            r11 = 1.0 - 2.0 * (qx * qx + qz * qz)
            r21 = 2.0 * (qy * qz + qw * qx)
            ubx = -drag * (r00 * vx + r10 * vy + r20 * vz)
            uby = -drag * (r01 * vx + r11 * vy + r21 * vz)
            ddx += r00 * ubx + r01 * uby
            ddy += r10 * ubx + r11 * uby
            ddz += r20 * ubx + r21 * uby
        return (
            ddx,
            ddy,
            ddz,
            -0.5 * (qx * wx + qy * wy + qz * wz),
            0.5 * (qw * wx + qy * wz - qz * wy),
            0.5 * (qw * wy + qz * wx - qx * wz),
            0.5 * (qw * wz + qx * wy - qy * wx),
            tx * ijx - ax_ * wy * wz,
            ty * ijy - ay_ * wz * wx,
            tz * ijz - az_ * wx * wy,
        )

    def one(
        y: list[float], f1: float, f2: float, f3: float, f4: float,
        c1: float, c2: float, c3: float, c4: float,
    ) -> tuple[list[float], float, float, float, float]:  # fmt: skip
        px, py, pz, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz = y
        # Exact motor lag at the RK4 stage times 0, h/2, h.
        if rotor_speed:  # on w, proportional to sqrt(F)
            s1, s2, s3, s4 = sqrt(c1), sqrt(c2), sqrt(c3), sqrt(c4)
            r1, r2, r3, r4 = sqrt(f1), sqrt(f2), sqrt(f3), sqrt(f4)
            u1, u2, u3, u4 = (
                s1 + (r1 - s1) * eh,
                s2 + (r2 - s2) * eh,
                s3 + (r3 - s3) * eh,
                s4 + (r4 - s4) * eh,
            )
            g1, g2, g3, g4 = u1 * u1, u2 * u2, u3 * u3, u4 * u4
            u1, u2, u3, u4 = (
                s1 + (r1 - s1) * ef,
                s2 + (r2 - s2) * ef,
                s3 + (r3 - s3) * ef,
                s4 + (r4 - s4) * ef,
            )
            n1, n2, n3, n4 = u1 * u1, u2 * u2, u3 * u3, u4 * u4
        else:
            g1, g2, g3, g4 = (
                c1 + (f1 - c1) * eh,
                c2 + (f2 - c2) * eh,
                c3 + (f3 - c3) * eh,
                c4 + (f4 - c4) * eh,
            )
            n1, n2, n3, n4 = (
                c1 + (f1 - c1) * ef,
                c2 + (f2 - c2) * ef,
                c3 + (f3 - c3) * ef,
                c4 + (f4 - c4) * ef,
            )
        w0 = (
            f1 + f2 + f3 + f4,
            a * (-f1 - f2 + f3 + f4),
            a * (-f1 + f2 + f3 - f4),
            k * (-f1 + f2 - f3 + f4),
        )
        wh = (
            g1 + g2 + g3 + g4,
            a * (-g1 - g2 + g3 + g4),
            a * (-g1 + g2 + g3 - g4),
            k * (-g1 + g2 - g3 + g4),
        )
        wf = (
            n1 + n2 + n3 + n4,
            a * (-n1 - n2 + n3 + n4),
            a * (-n1 + n2 + n3 - n4),
            k * (-n1 + n2 - n3 + n4),
        )
        # k = (dv, dq, dw); dp = v of the stage.
        k1 = deriv(vx, vy, vz, qw, qx, qy, qz, wx, wy, wz, *w0)
        v2 = (vx + hh * k1[0], vy + hh * k1[1], vz + hh * k1[2])
        k2 = deriv(
            *v2,
            qw + hh * k1[3],
            qx + hh * k1[4],
            qy + hh * k1[5],
            qz + hh * k1[6],
            wx + hh * k1[7],
            wy + hh * k1[8],
            wz + hh * k1[9],
            *wh,
        )
        v3 = (vx + hh * k2[0], vy + hh * k2[1], vz + hh * k2[2])
        k3 = deriv(
            *v3,
            qw + hh * k2[3],
            qx + hh * k2[4],
            qy + hh * k2[5],
            qz + hh * k2[6],
            wx + hh * k2[7],
            wy + hh * k2[8],
            wz + hh * k2[9],
            *wh,
        )
        v4 = (vx + h * k3[0], vy + h * k3[1], vz + h * k3[2])
        k4 = deriv(
            *v4,
            qw + h * k3[3],
            qx + h * k3[4],
            qy + h * k3[5],
            qz + h * k3[6],
            wx + h * k3[7],
            wy + h * k3[8],
            wz + h * k3[9],
            *wf,
        )
        out = [
            px + h6 * (vx + 2.0 * (v2[0] + v3[0]) + v4[0]),
            py + h6 * (vy + 2.0 * (v2[1] + v3[1]) + v4[1]),
            pz + h6 * (vz + 2.0 * (v2[2] + v3[2]) + v4[2]),
            vx + h6 * (k1[0] + 2.0 * (k2[0] + k3[0]) + k4[0]),
            vy + h6 * (k1[1] + 2.0 * (k2[1] + k3[1]) + k4[1]),
            vz + h6 * (k1[2] + 2.0 * (k2[2] + k3[2]) + k4[2]),
        ]
        nqw = qw + h6 * (k1[3] + 2.0 * (k2[3] + k3[3]) + k4[3])
        nqx = qx + h6 * (k1[4] + 2.0 * (k2[4] + k3[4]) + k4[4])
        nqy = qy + h6 * (k1[5] + 2.0 * (k2[5] + k3[5]) + k4[5])
        nqz = qz + h6 * (k1[6] + 2.0 * (k2[6] + k3[6]) + k4[6])
        inv_n = 1.0 / (nqw * nqw + nqx * nqx + nqy * nqy + nqz * nqz) ** 0.5
        out += (
            nqw * inv_n,
            nqx * inv_n,
            nqy * inv_n,
            nqz * inv_n,
            wx + h6 * (k1[7] + 2.0 * (k2[7] + k3[7]) + k4[7]),
            wy + h6 * (k1[8] + 2.0 * (k2[8] + k3[8]) + k4[8]),
            wz + h6 * (k1[9] + 2.0 * (k2[9] + k3[9]) + k4[9]),
        )
        return out, n1, n2, n3, n4

    return one


_FAST: dict[tuple[int, float], tuple[CrazyflieParams, _FloatStep, _Constants]] = {}


def _float_stepper(params: CrazyflieParams, dt_s: float) -> tuple[_FloatStep, _Constants]:
    key = (id(params), dt_s)
    hit = _FAST.get(key)
    if hit is None or hit[0] is not params:
        c = _constants(params, dt_s)
        hit = (params, _make_float_stepper(c), c)
        if len(_FAST) > 64:
            _FAST.clear()
        _FAST[key] = hit
    return hit[1], hit[2]


def step(
    state: NDArray[np.float64] | Sequence[float],
    motor_cmd_n: NDArray[np.float64] | Sequence[float],
    dt_s: float = DEFAULT_DT_S,
    params: CrazyflieParams = CRAZYFLIE_21,
    n_steps: int = 1,
) -> NDArray[np.float64]:
    """Advance one vehicle by ``n_steps`` steps, holding the motor commands throughout.

    Parameters
    ----------
    state : (17,) array_like
        Plant state (layout in the module docstring).
    motor_cmd_n : (4,) array_like, N
        Commanded thrust of motors M1..M4; clipped to [0, ``params.thrust_max_n``].
    dt_s : float, s
        Step, in (0, 5e-3]; the default 1 ms is the 1 kHz physics rate.
    params : CrazyflieParams
        Vehicle.
    n_steps : int
        Number of steps of ``dt_s`` with the same command (>= 1), e.g. 2 per 500 Hz
        control period; cheaper than calling :func:`step` twice.

    Returns
    -------
    (17,) ndarray
        State after ``n_steps * dt_s``.

    Raises
    ------
    ValueError
        If a motor command is NaN or infinite, or ``dt_s`` is out of range.
    """
    s = state.tolist() if isinstance(state, np.ndarray) else [float(x) for x in state]
    cmd = motor_cmd_n.tolist() if isinstance(motor_cmd_n, np.ndarray) else list(motor_cmd_n)
    if len(s) != STATE_SIZE or len(cmd) != 4:
        raise ValueError(f"state must have {STATE_SIZE} entries and motor_cmd_n 4")
    return np.array(list_stepper(params, dt_s, n_steps)(s, cmd))


def list_stepper(
    params: CrazyflieParams = CRAZYFLIE_21, dt_s: float = DEFAULT_DT_S, n_steps: int = 1
) -> _ListStepper:
    """The arithmetic of :func:`step` as a function on lists, for simulation loops.

    Returns ``advance(state, motor_cmd_n) -> state``: ``state`` a list of
    :data:`STATE_SIZE` floats, ``motor_cmd_n`` 4 floats [N] (clipped to [0,
    ``params.thrust_max_n``]), the new state a new list after ``n_steps`` steps of
    ``dt_s``. No NumPy conversions: a closed loop that keeps its state as a list saves
    them on every control period. Raises ``ValueError`` for a non-finite command.
    """
    one, c = _float_stepper(params, dt_s)
    if not (isinstance(n_steps, int) and n_steps >= 1):
        raise ValueError(f"n_steps must be an int >= 1, got {n_steps!r}")
    tmax = c.tmax
    steps = range(n_steps)

    def advance(state: list[float], motor_cmd_n: Sequence[float]) -> list[float]:
        c1, c2, c3, c4 = motor_cmd_n
        if not math.isfinite(c1 + c2 + c3 + c4):
            raise ValueError(f"motor_cmd_n must be finite, got {list(motor_cmd_n)!r}")
        c1 = 0.0 if c1 < 0.0 else (tmax if c1 > tmax else float(c1))
        c2 = 0.0 if c2 < 0.0 else (tmax if c2 > tmax else float(c2))
        c3 = 0.0 if c3 < 0.0 else (tmax if c3 > tmax else float(c3))
        c4 = 0.0 if c4 < 0.0 else (tmax if c4 > tmax else float(c4))
        y = state[:13]
        f1, f2, f3, f4 = state[13:]
        for _ in steps:
            y, f1, f2, f3, f4 = one(y, f1, f2, f3, f4, c1, c2, c3, c4)
        y += (f1, f2, f3, f4)
        return y

    return advance


def step_batch(
    states: ArrayLike,
    motor_cmd_n: ArrayLike,
    dt_s: float = DEFAULT_DT_S,
    params: CrazyflieParams = CRAZYFLIE_21,
) -> NDArray[np.float64]:
    """Advance N vehicles (same parameters) by one step; vectorised over vehicles.

    Parameters
    ----------
    states : (N, 17) ndarray
        Plant states, one per row.
    motor_cmd_n : (N, 4) ndarray, N
        Motor commands per vehicle; clipped to [0, ``params.thrust_max_n``].
    dt_s : float, s
        Step, in (0, 5e-3].
    params : CrazyflieParams
        Vehicle.

    Returns
    -------
    (N, 17) ndarray
        States after ``dt_s``; each row equals :func:`step` on that row to rounding.
    """
    c = _constants(params, dt_s)
    states = np.asarray(states, dtype=float)
    cmd = np.asarray(motor_cmd_n, dtype=float)
    if states.ndim != 2 or states.shape[1] != STATE_SIZE or cmd.shape != (len(states), 4):
        raise ValueError(f"states must be (N, {STATE_SIZE}) and motor_cmd_n (N, 4)")
    if not np.all(np.isfinite(cmd)):
        raise ValueError("motor_cmd_n must be finite")
    cmd = np.clip(cmd, 0.0, c.tmax)
    cols = list(states.T)
    y, m = _rk4(c, cols[:13], cols[13:], list(cmd.T))
    return np.column_stack(y + list(m))


def compiled_constants(
    params: CrazyflieParams = CRAZYFLIE_21, dt_s: float = DEFAULT_DT_S, n_steps: int = 1
) -> dict[str, float | int]:
    """The fields of the compiled plant's ``sysim_plant_t`` for a vehicle and step.

    The constants are those the float stepper binds (the same doubles), so the compiled
    plant repeats its arithmetic exactly.
    """
    if not (isinstance(n_steps, int) and n_steps >= 1):
        raise ValueError(f"n_steps must be an int >= 1, got {n_steps!r}")
    c = _constants(params, dt_s)
    h = c.dt
    return {
        "inv_m": c.inv_m,
        "g": c.g,
        "ax": (c.jz - c.jy) / c.jx,
        "ay": (c.jx - c.jz) / c.jy,
        "az": (c.jy - c.jx) / c.jz,
        "ijx": 1.0 / c.jx,
        "ijy": 1.0 / c.jy,
        "ijz": 1.0 / c.jz,
        "a": c.a,
        "k": c.k,
        "e_half": c.e_half,
        "e_full": c.e_full,
        "h": h,
        "hh": 0.5 * h,
        "h6": h / 6.0,
        "drag": c.drag_over_m,
        "tmax": c.tmax,
        "n_steps": n_steps,
        "motor_model": 1 if c.rotor_speed else 0,
    }


class Plant:
    """Convenience wrapper binding a vehicle and a step size.

    Parameters
    ----------
    params : CrazyflieParams
        Vehicle.
    dt_s : float, s
        Physics step, in (0, 5e-3]; default 1 ms (1 kHz).

    Examples
    --------
    >>> plant = Plant()
    >>> s = plant.hover_state(position_m=(0, 0, 1))
    >>> s = plant.step(s, [plant.params.hover_thrust_per_motor_n] * 4, n_steps=2)
    """

    def __init__(self, params: CrazyflieParams = CRAZYFLIE_21, dt_s: float = DEFAULT_DT_S) -> None:
        _constants(params, dt_s)  # validates dt_s
        self.params = params
        self.dt_s = float(dt_s)

    def step(
        self,
        state: NDArray[np.float64] | Sequence[float],
        motor_cmd_n: NDArray[np.float64] | Sequence[float],
        dt_s: float | None = None,
        n_steps: int = 1,
    ) -> NDArray[np.float64]:
        """:func:`step` with this plant's vehicle (and step size unless ``dt_s`` is given)."""
        dt = self.dt_s if dt_s is None else dt_s
        return step(state, motor_cmd_n, dt, self.params, n_steps)

    def step_batch(self, states: ArrayLike, motor_cmd_n: ArrayLike) -> NDArray[np.float64]:
        """One step of :func:`step_batch` with this plant's vehicle and step."""
        return step_batch(states, motor_cmd_n, self.dt_s, self.params)

    def hover_state(
        self, position_m: ArrayLike = (0.0, 0.0, 1.0), yaw_rad: float = 0.0
    ) -> NDArray[np.float64]:
        """State at rest at ``position_m`` with yaw ``yaw_rad`` and motors at hover thrust."""
        f = self.params.hover_thrust_per_motor_n
        return make_state(position_m, quaternion=quat_from_yaw(yaw_rad), motor_forces_n=[f] * 4)


# ---------------------------------------------------------------- quaternion helpers


def quat_multiply(p: _Vec, q: _Vec) -> NDArray[np.float64]:
    """Hamilton product p (x) q of quaternions [w, x, y, z]."""
    pw, px, py, pz = p
    qw, qx, qy, qz = q
    return np.array(
        [
            pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw,
        ]
    )


def rotation_matrix(q: _Vec) -> NDArray[np.float64]:
    """Body-to-world rotation matrix R (3, 3) of a unit quaternion [w, x, y, z]."""
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def quat_from_yaw(yaw_rad: float) -> NDArray[np.float64]:
    """Quaternion of a pure rotation by ``yaw_rad`` (rad) about world z."""
    return np.array([math.cos(0.5 * yaw_rad), 0.0, 0.0, math.sin(0.5 * yaw_rad)])


def yaw_from_quat(q: _Vec) -> float:
    """Inertial yaw of the body x axis (the camera axis) projected on the horizontal plane, rad.

    This is the psi of the paper's perception: atan2 of the world y and x components of
    R(q) e_x, in (-pi, pi], for one quaternion [w, x, y, z].
    """
    return float(yaw_from_quats(np.asarray(q, dtype=np.float64)))


def yaw_from_quats(q: NDArray[np.float64]) -> NDArray[np.float64]:
    """:func:`yaw_from_quat` of each quaternion of ``q`` (shape (..., 4)), rad."""
    w, x, y, z = np.moveaxis(np.asarray(q, dtype=np.float64), -1, 0)
    yaw: NDArray[np.float64] = np.arctan2(2.0 * (x * y + w * z), 1.0 - 2.0 * (y * y + z * z))
    return yaw


def angular_momentum_world(
    state: ArrayLike, params: CrazyflieParams = CRAZYFLIE_21
) -> NDArray[np.float64]:
    """Angular momentum about the centre of mass in the world frame, R J omega (kg m^2/s)."""
    s = np.asarray(state, float)
    j = np.array([params.inertia_xx_kg_m2, params.inertia_yy_kg_m2, params.inertia_zz_kg_m2])
    h: NDArray[np.float64] = rotation_matrix(s[QUAT]) @ (j * s[OMEGA])
    return h


def rotational_energy(state: ArrayLike, params: CrazyflieParams = CRAZYFLIE_21) -> float:
    """Rotational kinetic energy 1/2 omega^T J omega (J)."""
    s = np.asarray(state, float)
    j = np.array([params.inertia_xx_kg_m2, params.inertia_yy_kg_m2, params.inertia_zz_kg_m2])
    w = s[OMEGA]
    return 0.5 * float(np.dot(w, j * w))
