"""Float64 reference of the position law, desired attitude, attitude law and mixer.

Written from Section II of the paper (eqs. ``LQR``, ``QuaternionError``,
``AttitudeController``, ``AttitudeIO`` and f_d = m (mu - g)) and from the rules
documented in ``firmware/core/include/safeyaw/control.h``, not from the C.

Conventions: world z up, g = [0, 0, -gravity]; body x forward (camera axis), y left,
z up. Quaternions are [w, x, y, z] (scalar first, Hamilton), rotating body vectors into
the world. psi_d is the ZYX Euler yaw of q_d.

Rules (the same in C):

* Desired attitude: f_d = m (mu - g); f_z is raised to at least
  ``min_vertical_force_n`` (so f_d ~ 0 gives the hover-up axis), then the horizontal
  part is shortened so that the tilt is at most ``tilt_max_rad``; z_b = f / |f|,
  T = |f|, x_b = unit(y_c x z_b) with y_c = [-sin psi_d, cos psi_d, 0], y_b = z_b x x_b,
  and q_d has w >= 0.
* Mixer (Crazyflie 2.1 X; M1 front-right CCW, M2 back-right CW, M3 back-left CCW,
  M4 front-left CW): clamp T to [0, 4 f_max]; scale roll/pitch (ratio kept, yaw dropped)
  if they alone span more than f_max; then lower the collective if the top motor
  saturates, or scale roll/pitch if the bottom motor would go negative (the collective
  is never raised); yaw last, scaled to the largest factor that keeps every motor in
  [0, f_max], so yaw never costs thrust or tilt.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from enum import IntFlag

import numpy as np

from safeyaw.errors import Status

__all__ = [
    "LQR_Q_POS",
    "LQR_Q_VEL",
    "LQR_R_ACC",
    "MAX_ABS_ANGLE_RAD",
    "AttitudeCommand",
    "AttitudeParams",
    "AttitudeTarget",
    "MixFlag",
    "MixOutput",
    "MixerParams",
    "PositionParams",
    "ThrustParams",
    "allocation",
    "attitude_control",
    "clf_rate",
    "desired_attitude",
    "lqr_gains",
    "mix",
    "position_control",
    "quaternion_error",
]

#: Default LQR weights (SY_CTL_LQR_* in control.h): Q = diag(16 I3, 8 I3), R = I3, which
#: gives per axis K = [4, 4], a critically damped 2 rad/s loop.
LQR_Q_POS = 16.0
LQR_Q_VEL = 8.0
LQR_R_ACC = 1.0
#: Largest |angle| input accepted, as in the C core (SY_MAX_ABS_ANGLE_RAD in config.h).
MAX_ABS_ANGLE_RAD = 50.0


def _finite(name: str, value: float) -> float:
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return value


def _vector(name: str, value: object, n: int = 3) -> np.ndarray:
    arr = np.array(value, dtype=float)
    if arr.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite (no NaN or inf)")
    return arr


def _matrix(name: str, value: object, shape: tuple[int, int]) -> np.ndarray:
    arr = np.array(value, dtype=float)
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite (no NaN or inf)")
    arr.setflags(write=False)
    return arr


def _weights(q_pos: float, q_vel: float, r_acc: float) -> tuple[float, float, float]:
    q_pos = _finite("q_pos", q_pos)
    q_vel = _finite("q_vel", q_vel)
    r_acc = _finite("r_acc", r_acc)
    if not q_pos > 0:
        raise ValueError(f"q_pos must be > 0, got {q_pos!r}")
    if not q_vel >= 0:
        raise ValueError(f"q_vel must be >= 0, got {q_vel!r}")
    if not r_acc > 0:
        raise ValueError(f"r_acc must be > 0, got {r_acc!r}")
    return q_pos, q_vel, r_acc


def _double_integrator(
    q_pos: float, q_vel: float, r_acc: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    eye = np.eye(3)
    zero = np.zeros((3, 3))
    a = np.block([[zero, eye], [zero, zero]])
    b = np.vstack([zero, eye])
    q = np.diag([q_pos] * 3 + [q_vel] * 3)
    r = r_acc * eye
    return a, b, q, r


def lqr_gains(
    q_pos: float = LQR_Q_POS, q_vel: float = LQR_Q_VEL, r_acc: float = LQR_R_ACC
) -> tuple[np.ndarray, np.ndarray]:
    """LQR of the double integrator x = [r; v], x' = [v; mu] (eq. ``LQR``).

    Parameters
    ----------
    q_pos : float
        Weight of the position error, Q = diag(q_pos I3, q_vel I3), > 0.
    q_vel : float
        Weight of the velocity error, >= 0.
    r_acc : float
        Weight of the acceleration, R = r_acc I3, > 0.

    Returns
    -------
    K : (3, 6) ndarray, [1/s^2 | 1/s]
        mu_d = K [r_d - r; v_d - v] + a_d.
    P : (6, 6) ndarray
        Solution of A^T P + P A - P B R^-1 B^T P + Q = 0 (``scipy.linalg.solve_continuous_are``);
        K = R^-1 B^T P. The CLF is V = e^T P e.
    """
    from scipy.linalg import solve_continuous_are

    a, b, q, r = _double_integrator(*_weights(q_pos, q_vel, r_acc))
    p = solve_continuous_are(a, b, q, r)
    p = 0.5 * (p + p.T)
    k = np.linalg.solve(r, b.T @ p)
    return k, p


def clf_rate(q_pos: float = LQR_Q_POS, q_vel: float = LQR_Q_VEL, r_acc: float = LQR_R_ACC) -> float:
    """Default CLF decay rate c [1/s]: the smallest generalized eigenvalue of (Q + K^T R K, P).

    Along the LQR loop V' = -e^T (Q + K^T R K) e, so this is the largest c with
    V' <= -c V for every error e: the nominal mu_d meets the CLF row with zero slack.
    """
    from scipy.linalg import eigh

    q_pos, q_vel, r_acc = _weights(q_pos, q_vel, r_acc)
    k, p = lqr_gains(q_pos, q_vel, r_acc)
    _, _, q, r = _double_integrator(q_pos, q_vel, r_acc)
    m = q + k.T @ r @ k
    return float(eigh(m, p, eigvals_only=True).min())


# ----------------------------------------------------------------- parameters


@functools.lru_cache(maxsize=1)
def _default_gains() -> tuple[np.ndarray, np.ndarray, float]:
    """K, P and the CLF rate for the default weights, computed once (read-only arrays)."""
    k, p = lqr_gains()
    k.setflags(write=False)
    p.setflags(write=False)
    return k, p, clf_rate()


def _default_k() -> np.ndarray:
    return _default_gains()[0]


def _default_inertia() -> np.ndarray:
    # Förster 2015 via crazyflie-firmware controller_lee.c (DESIGN.md) [kg m^2]
    return np.diag([16.571710e-6, 16.655602e-6, 29.261652e-6])


@dataclass(frozen=True)
class PositionParams:
    """Gain of the position law (eq. ``LQR``).

    Parameters
    ----------
    k_lqr : (3, 6) array_like, [1/s^2 | 1/s]
        K_lqr; columns 0-2 multiply r_d - r, columns 3-5 multiply v_d - v.
        Default: :func:`lqr_gains` with the default weights.
    """

    k_lqr: np.ndarray = field(default_factory=_default_k)

    def __post_init__(self) -> None:
        object.__setattr__(self, "k_lqr", _matrix("k_lqr", self.k_lqr, (3, 6)))


@dataclass(frozen=True)
class ThrustParams:
    """Parameters of f_d = m (mu - g) and of the desired-attitude rule.

    Parameters
    ----------
    mass_kg : float, kg
        m, > 0. Default 0.029 (crazyflie-firmware CF_MASS, DESIGN.md).
    gravity_m_s2 : float, m/s^2
        |g|, > 0. Default 9.81 (paper).
    tilt_max_rad : float, rad
        Largest tilt of z_b from vertical, in (0, pi/2). Default 45 deg (chosen).
    min_vertical_force_n : float, N
        Lower bound of f_z, > 0. Default 0.1 m g (chosen).
    """

    mass_kg: float = 0.029
    gravity_m_s2: float = 9.81
    tilt_max_rad: float = math.pi / 4
    min_vertical_force_n: float = 0.1 * 0.029 * 9.81

    def __post_init__(self) -> None:
        for name in ("mass_kg", "gravity_m_s2", "min_vertical_force_n"):
            value = _finite(name, getattr(self, name))
            if not value > 0:
                raise ValueError(f"{name} must be > 0, got {value!r}")
            object.__setattr__(self, name, value)
        tilt = _finite("tilt_max_rad", self.tilt_max_rad)
        if not 0 < tilt < math.pi / 2:
            raise ValueError(f"tilt_max_rad must be in (0, pi/2) rad, got {tilt!r}")
        object.__setattr__(self, "tilt_max_rad", tilt)


@dataclass(frozen=True)
class AttitudeParams:
    """Gains and inertia of the attitude law (eqs. ``AttitudeController``, ``AttitudeIO``).

    Parameters
    ----------
    k_q_per_s2 : float, 1/s^2
        k_q of roll and pitch (body x and y), > 0. Default 400 (chosen: with the motors'
        72 ms lag tau the axis is tau s^3 + s^2 + k_w s + k_q / 2, damping 0.19; 800 gives
        0.07, which rings when the mixer saturates, docs/controller.md).
    k_w_per_s : float, 1/s
        k_omega of roll and pitch, > 0. Default 40.
    k_q_yaw_per_s2 : float, 1/s^2
        Ours (the paper has one k_q): k_q of the yaw axis (body z), > 0. Default 800
        (small-angle stiffness k_q / 2 = (20 rad/s)^2; the yaw shaping's limits use it).
    k_w_yaw_per_s : float, 1/s
        k_omega of the yaw axis, > 0. Default 40 (critically damped at 20 rad/s).
    inertia_kg_m2 : (3, 3) array_like, kg m^2
        J, symmetric positive definite. Default diag(16.571710, 16.655602, 29.261652) e-6
        (Förster 2015, DESIGN.md).
    """

    k_q_per_s2: float = 400.0
    k_w_per_s: float = 40.0
    k_q_yaw_per_s2: float = 800.0
    k_w_yaw_per_s: float = 40.0
    inertia_kg_m2: np.ndarray = field(default_factory=_default_inertia)

    def __post_init__(self) -> None:
        for name in ("k_q_per_s2", "k_w_per_s", "k_q_yaw_per_s2", "k_w_yaw_per_s"):
            value = _finite(name, getattr(self, name))
            if not value > 0:
                raise ValueError(f"{name} must be > 0, got {value!r}")
            object.__setattr__(self, name, value)
        j = _matrix("inertia_kg_m2", self.inertia_kg_m2, (3, 3))
        if np.max(np.abs(j - j.T)) > 1e-5 * np.max(np.abs(j)):
            raise ValueError("inertia_kg_m2 must be symmetric")
        if not (j[0, 0] > 0 and np.linalg.det(j[:2, :2]) > 0 and np.linalg.det(j) > 0):
            raise ValueError("inertia_kg_m2 must be positive definite")
        object.__setattr__(self, "inertia_kg_m2", j)


@dataclass(frozen=True)
class MixerParams:
    """Crazyflie 2.1 X mixer geometry and motor limit.

    Parameters
    ----------
    arm_m : float, m
        Centre to motor axis, > 0. Default 0.046 (DESIGN.md).
    thrust_to_torque_m : float, m
        Yaw reaction torque per newton of motor force, > 0. Default 0.0069928949
        (crazyflie-firmware THRUST2TORQUE, 2.1+ propellers).
    thrust_max_n : float, N
        Largest force of one motor, > 0. Default 0.12 (crazyflie-firmware THRUST_MAX).

    Notes
    -----
    The defaults are crazyflie-firmware's (commit 2a18fc29) for 2.1+ propellers with
    battery compensation, the same as ``safeyaw.sim.crazyflie``.
    """

    arm_m: float = 0.046
    thrust_to_torque_m: float = 0.0069928948992470565
    thrust_max_n: float = 0.12

    def __post_init__(self) -> None:
        for name in ("arm_m", "thrust_to_torque_m", "thrust_max_n"):
            value = _finite(name, getattr(self, name))
            if not value > 0:
                raise ValueError(f"{name} must be > 0, got {value!r}")
            object.__setattr__(self, name, value)


# -------------------------------------------------------------------- results


@dataclass(frozen=True)
class AttitudeTarget:
    """Output of :func:`desired_attitude`.

    force_n : (3,) ndarray, N -- f after the rule (along z_b); thrust_n : float, N -- T = |f|;
    q_d : (4,) ndarray -- [w, x, y, z], w >= 0; status : Status -- CLAMPED if the rule changed f.
    """

    force_n: np.ndarray
    thrust_n: float
    q_d: np.ndarray
    status: Status


@dataclass(frozen=True)
class AttitudeCommand:
    """Output of :func:`attitude_control`.

    tau_n_m : (3,) ndarray, N m (eq. AttitudeIO); nu_rad_s2 : (3,) ndarray, rad/s^2
    (eq. AttitudeController); q_e : (4,) ndarray (eq. QuaternionError).
    """

    tau_n_m: np.ndarray
    nu_rad_s2: np.ndarray
    q_e: np.ndarray


class MixFlag(IntFlag):
    """Saturation steps taken by :func:`mix` (``sy_mix_flag_t``)."""

    NONE = 0
    THRUST_CLAMPED = 1
    ROLL_PITCH_SCALED = 2
    YAW_SCALED = 4
    COLLECTIVE_REDUCED = 8
    TORQUE_SCALED = 16


@dataclass(frozen=True)
class MixOutput:
    """Output of :func:`mix`.

    force_n : (4,) ndarray, N -- M1..M4 in [0, f_max]; thrust_n : float, N and
    tau_n_m : (3,) ndarray, N m -- what the forces achieve; flags : MixFlag; status : Status.
    """

    force_n: np.ndarray
    thrust_n: float
    tau_n_m: np.ndarray
    flags: MixFlag
    status: Status


# ------------------------------------------------------------------ functions


def position_control(
    r: object,
    v: object,
    r_d: object,
    v_d: object,
    params: PositionParams | None = None,
    a_d: object | None = None,
) -> np.ndarray:
    """Eq. ``LQR``: mu_d = K_lqr [r_d - r; v_d - v] + a_d.

    Parameters
    ----------
    r, r_d : (3,) array_like, m
        UAV and reference positions.
    v, v_d : (3,) array_like, m/s
        UAV and reference velocities.
    params : PositionParams
        K_lqr (default from :func:`lqr_gains`).
    a_d : (3,) array_like, m/s^2, optional
        Reference acceleration (zero if omitted).

    Returns
    -------
    (3,) ndarray, m/s^2
        mu_d.
    """
    params = PositionParams() if params is None else params
    e = np.concatenate(
        [_vector("r_d", r_d) - _vector("r", r), _vector("v_d", v_d) - _vector("v", v)]
    )
    a_d = np.zeros(3) if a_d is None else _vector("a_d", a_d)
    mu_d: np.ndarray = params.k_lqr @ e + a_d
    return mu_d


def desired_attitude(
    mu: object, psi_d: float, params: ThrustParams | None = None
) -> AttitudeTarget:
    """f_d = m (mu - g) and the desired attitude q_d from f_d and psi_d (rule in the module doc).

    Parameters
    ----------
    mu : (3,) array_like, m/s^2
        Filtered virtual acceleration.
    psi_d : float, rad
        Desired yaw (ZYX Euler yaw of q_d), |psi_d| <= 50.
    params : ThrustParams

    Returns
    -------
    AttitudeTarget
    """
    from scipy.spatial.transform import Rotation

    params = ThrustParams() if params is None else params
    mu = _vector("mu", mu)
    psi_d = _finite("psi_d", psi_d)
    if abs(psi_d) > MAX_ABS_ANGLE_RAD:
        raise ValueError(f"psi_d must lie in [-{MAX_ABS_ANGLE_RAD:g}, {MAX_ABS_ANGLE_RAD:g}] rad")
    f = params.mass_kg * (mu - np.array([0.0, 0.0, -params.gravity_m_s2]))
    status = Status.OK
    if f[2] < params.min_vertical_force_n:
        f[2] = params.min_vertical_force_n
        status = Status.CLAMPED
    horiz = math.hypot(f[0], f[1])
    horiz_max = f[2] * math.tan(params.tilt_max_rad)
    if horiz > horiz_max:
        f[:2] *= horiz_max / horiz
        status = Status.CLAMPED
    thrust = float(np.linalg.norm(f))
    z_b = f / thrust
    y_c = np.array([-math.sin(psi_d), math.cos(psi_d), 0.0])
    x_b = np.cross(y_c, z_b)
    x_b /= np.linalg.norm(x_b)
    y_b = np.cross(z_b, x_b)
    xyzw = Rotation.from_matrix(np.column_stack([x_b, y_b, z_b])).as_quat()
    q_d = np.array([xyzw[3], xyzw[0], xyzw[1], xyzw[2]])
    q_d /= np.linalg.norm(q_d)
    if q_d[0] < 0:
        q_d = -q_d
    return AttitudeTarget(force_n=f, thrust_n=thrust, q_d=q_d, status=status)


def _quat(name: str, q: object) -> np.ndarray:
    q = _vector(name, q, 4)
    n2 = float(q @ q)
    if not 0.25 < n2 < 4.0:
        raise ValueError(f"{name} must have a squared norm in (0.25, 4), got {n2!r}")
    unit: np.ndarray = q / math.sqrt(n2)
    return unit


def _hamilton(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    aw, av = a[0], a[1:]
    bw, bv = b[0], b[1:]
    return np.concatenate([[aw * bw - av @ bv], aw * bv + bw * av + np.cross(av, bv)])


def quaternion_error(q: object, q_d: object) -> np.ndarray:
    """Eq. ``QuaternionError``: q_e = q^-1 (x) q_d = [m_e, n_e] (both normalised first).

    Parameters
    ----------
    q, q_d : (4,) array_like
        Current and desired attitude [w, x, y, z]; squared norm in (0.25, 4).

    Returns
    -------
    (4,) ndarray
        q_e, the desired attitude relative to the current one (body frame).
    """
    q = _quat("q", q)
    q_d = _quat("q_d", q_d)
    q_inv = np.concatenate([[q[0]], -q[1:]]) / float(q @ q)
    return _hamilton(q_inv, q_d)


def attitude_control(
    q: object,
    w: object,
    q_d: object,
    params: AttitudeParams | None = None,
    w_d: object | None = None,
    wdot_d: object | None = None,
) -> AttitudeCommand:
    """Eqs. ``QuaternionError``, ``AttitudeController``, ``AttitudeIO``.

    nu = k_q n_e sgn(m_e) + k_w (w_d - w) + wdot_d with sgn(0) = +1, and
    tau = J nu + w x J w.

    Parameters
    ----------
    q, q_d : (4,) array_like
        Current and desired attitude [w, x, y, z].
    w : (3,) array_like, rad/s
        Body angular velocity.
    params : AttitudeParams
    w_d : (3,) array_like, rad/s, optional
        Desired body angular velocity (zero if omitted).
    wdot_d : (3,) array_like, rad/s^2, optional
        Desired angular acceleration (zero if omitted).

    Returns
    -------
    AttitudeCommand
    """
    params = AttitudeParams() if params is None else params
    w = _vector("w", w)
    w_d = np.zeros(3) if w_d is None else _vector("w_d", w_d)
    wdot_d = np.zeros(3) if wdot_d is None else _vector("wdot_d", wdot_d)
    q_e = quaternion_error(q, q_d)
    sgn = 1.0 if q_e[0] >= 0 else -1.0
    k_q = np.array([params.k_q_per_s2, params.k_q_per_s2, params.k_q_yaw_per_s2])
    k_w = np.array([params.k_w_per_s, params.k_w_per_s, params.k_w_yaw_per_s])
    nu = k_q * q_e[1:] * sgn + k_w * (w_d - w) + wdot_d
    j = params.inertia_kg_m2
    tau = j @ nu + np.cross(w, j @ w)
    return AttitudeCommand(tau_n_m=tau, nu_rad_s2=nu, q_e=q_e)


#: Motor positions in units of a = arm / sqrt(2), M1..M4 (x forward, y left).
_MOTOR_XY = np.array([[1.0, -1.0], [-1.0, -1.0], [-1.0, 1.0], [1.0, 1.0]])
#: Yaw reaction sign of each motor: CCW rotors (M1, M3) push the body CW (-z).
_YAW_SIGN = np.array([-1.0, 1.0, -1.0, 1.0])


def allocation(params: MixerParams) -> np.ndarray:
    """(4, 4) matrix mapping motor forces to [T, tau_x, tau_y, tau_z]."""
    a = params.arm_m / math.sqrt(2.0)
    return np.vstack(
        [
            np.ones(4),
            a * _MOTOR_XY[:, 1],  # tau_x = sum y_i f_i
            -a * _MOTOR_XY[:, 0],  # tau_y = -sum x_i f_i
            params.thrust_to_torque_m * _YAW_SIGN,
        ]
    )


def mix(thrust: float, tau: object, params: MixerParams | None = None) -> MixOutput:
    """Collective thrust and body torques to the four motor forces, with saturation.

    Parameters
    ----------
    thrust : float, N
        Collective thrust T.
    tau : (3,) array_like, N m
        Body torques.
    params : MixerParams

    Returns
    -------
    MixOutput
        Forces in [0, thrust_max_n], the achieved T and tau, and the saturation flags
        (rule in the module doc).
    """
    params = MixerParams() if params is None else params
    thrust = _finite("thrust", thrust)
    tau = _vector("tau", tau).copy()
    fmax = params.thrust_max_n
    alloc = allocation(params)
    inv = np.linalg.inv(alloc)
    flags = MixFlag.NONE
    if not 0.0 <= thrust <= 4 * fmax:
        thrust = min(max(thrust, 0.0), 4 * fmax)
        flags |= MixFlag.THRUST_CLAMPED
    rp = inv @ np.array([0.0, tau[0], tau[1], 0.0])
    if np.ptp(rp) > fmax:
        tau[:2] *= fmax / np.ptp(rp)
        rp = inv @ np.array([0.0, tau[0], tau[1], 0.0])
        flags |= MixFlag.ROLL_PITCH_SCALED
        if tau[2] != 0.0:
            tau[2] = 0.0
            flags |= MixFlag.YAW_SCALED
    yaw = inv @ np.array([0.0, 0.0, 0.0, tau[2]])
    t = thrust / 4
    if t + rp.max() > fmax:  # collective gives way to roll/pitch
        t = fmax - rp.max()
        flags |= MixFlag.COLLECTIVE_REDUCED
    elif t + rp.min() < 0:  # never raise the collective: scale roll/pitch
        rp = rp * (t / -rp.min())
        flags |= MixFlag.TORQUE_SCALED
    # yaw last: largest lam in [0, 1] with 0 <= t + rp + lam yaw <= fmax
    base = t + rp
    limits = [1.0]
    for b_i, y_i in zip(base, yaw, strict=True):
        if y_i > 0 and b_i + y_i > fmax:
            limits.append(max((fmax - b_i) / y_i, 0.0))
        elif y_i < 0 and b_i + y_i < 0:
            limits.append(max(b_i / -y_i, 0.0))
    lam = min(limits)
    if lam < 1.0:
        flags |= MixFlag.YAW_SCALED
    d = rp + lam * yaw
    f = np.clip(t + d, 0.0, fmax)
    wrench = alloc @ f
    return MixOutput(
        force_n=f,
        thrust_n=float(wrench[0]),
        tau_n_m=wrench[1:],
        flags=flags,
        status=Status.CLAMPED if flags else Status.OK,
    )
