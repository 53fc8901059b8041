"""Float64 reference of one full controller step (``sy_controller_step``).

It composes the reference functions of this package in the order documented in
``firmware/core/include/safeyaw/controller.h``:

1. per obstacle k the barrier radius ``R_k = safety_factor (radius_k + uav_radius_m)``, the
   CBF row (:func:`~safeyaw.reference.cbf_row`) and ``h_k`` evaluated at the *previous*
   step's filtered acceleration ``mu_prev`` (kept in :class:`ControllerState`; zero after a
   reset), because eq. ``Peak`` needs h before this step's QP has run;
2. the perception input: horizontal range (clamped to 1 km) and bearing of each obstacle
   centre relative to the UAV, h_k and tau_k;
3. psi_d by the yaw method (:class:`YawMethod`): safety-aware perception
   (:func:`~safeyaw.reference.desired_yaw` on alpha = eq. ``Peak``, beta = eq.
   ``Dissipation``), or a Section IV baseline: fixed, look-ahead along v_d (held while
   ``|v_d,xy| < look_ahead_min_speed_m_s``), nearest obstacle (smallest barrier B_k; held
   without obstacles or straight above/below); wrapped to (-pi, pi];
4. mu_d (eq. ``LQR``), the CLF row, mu from :func:`~safeyaw.reference.solve_safety_qp`, or
   with the filter off ``mu = clip(mu_d, mu_min, mu_max)``;
5. f_d and q_d (:func:`~safeyaw.reference.desired_attitude`), the attitude law with
   w_d = wdot_d = 0, and the mixer.

Degraded statuses combine by severity: QP_INFEASIBLE > QP_ITERATION_LIMIT > CLAMPED > OK.
Bad inputs raise ``ValueError`` naming the parameter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from enum import IntEnum, IntFlag
from typing import TYPE_CHECKING, cast

import numpy as np

from safeyaw.angles import wrap_pi
from safeyaw.errors import Status
from safeyaw.params import PointsOfInterest, Sensor, YawSearch
from safeyaw.reference.control import (
    MAX_ABS_ANGLE_RAD,
    AttitudeParams,
    MixerParams,
    MixFlag,
    PositionParams,
    ThrustParams,
    _finite,
    _vector,
    attitude_control,
    desired_attitude,
    mix,
    position_control,
)
from safeyaw.reference.explore import EXPLORE_BEARINGS, explore_values
from safeyaw.reference.perception import confidence, desired_yaw, objective, risk_peak
from safeyaw.reference.qp import MAX_ABS, MAX_ITER, MAX_OBSTACLES, solve_safety_qp
from safeyaw.reference.safety import CbfParams, ClfParams, cbf_row, clf_row

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

__all__ = [
    "DISTANCE_MAX_M",
    "MIN_BEARING_M",
    "NO_OBSTACLE",
    "ControllerDiag",
    "ControllerFlag",
    "ControllerOutput",
    "ControllerParams",
    "ControllerState",
    "Obstacles",
    "PerceptionParams",
    "Setpoint",
    "VehicleState",
    "YawMethod",
    "controller_step",
    "floor_bound",
    "shape_yaw",
]

#: Horizontal range clamp of the perception input (SY_DISTANCE_MAX_M) [m].
DISTANCE_MAX_M = 1.0e3
#: Below this horizontal range the nearest obstacle has no bearing (SY_CONTROLLER_MIN_BEARING_M).
MIN_BEARING_M = 1.0e-3
#: min_h / min_barrier without obstacles (SY_CONTROLLER_NO_OBSTACLE = FLT_MAX).
NO_OBSTACLE = float(np.finfo(np.float32).max)
_TIME_MAX_S = 1.0e6  # SY_TRACK_TIME_MAX_S
#: Longest step the yaw shaping integrates over (SY_YAW_SHAPING_DT_MAX_S) [s].
YAW_SHAPING_DT_MAX_S = 0.1
#: Bound of the shaping rate in the state (SY_YAW_RATE_STATE_MAX) [rad/s].
YAW_RATE_STATE_MAX = 1.0e3
_RISK_EXP_MAX = 20.0  # SY_RISK_EXP_MAX
_BETA_MIN = 1.0e-9  # SY_BETA_MIN


class YawMethod(IntEnum):
    """How psi_d is chosen (``sy_yaw_method_t``)."""

    SAFETY_AWARE = 0
    FIXED = 1
    LOOK_AHEAD = 2
    NEAREST = 3
    SAFETY_EXPLORE = 4  # ours: safety-aware plus the exploration term


class ControllerFlag(IntFlag):
    """Bits of ``diag.flags`` (``sy_controller_flag_t``)."""

    NONE = 0
    FILTER_OFF = 1
    MU_CLIPPED = 2
    YAW_HELD = 4
    CBF_DEGENERATE = 8
    ATTITUDE_CLAMPED = 16
    MIX_SATURATED = 32
    PERCEPTION_CLAMPED = 64
    EXPLORED = 128


def _rank(status: Status) -> int:
    return {Status.OK: 0, Status.QP_INFEASIBLE: 3, Status.QP_ITERATION_LIMIT: 2}.get(status, 1)


def _worse(a: Status, b: Status) -> Status:
    return b if _rank(b) > _rank(a) else a


def _in(name: str, value: float, lo: float, hi: float, unit: str = "") -> float:
    value = _finite(name, value)
    if not lo <= value <= hi:
        raise ValueError(f"{name} must be in [{lo:g}, {hi:g}]{unit}, got {value!r}")
    return value


def _default_sensor() -> Sensor:
    # sy_sensor_default: 66 deg FOV (AI-deck HM01B0 + stock lens), kappa 45 deg, 3 m range.
    return Sensor(half_fov=0.5 * 1.1519173, kappa=0.7853982, range=3.0, quality="cosine")


@dataclass(frozen=True)
class PerceptionParams:
    """Parameters of the perception step (``sy_perception_params_t``).

    Parameters
    ----------
    alpha_obs : float
        Nominal peak height of eq. ``Peak``, in [0, 1e10]. Default 1.
    gamma : float, 1/(m/s^2)
        Risk decay rate, in [0, 1e6]. Default 0.5.
    beta_obs : float, 1/m^2
        Nominal dissipation of eq. ``Dissipation``, in [1e-9, 1e9]. Default 10.
    lambda_per_s : float, 1/s
        Confidence decay rate, in [0, 1e6]. Default 1.
    sensor : Sensor
        Default: ``sy_sensor_default`` (66 deg FOV, kappa 45 deg, 3 m).
    search : YawSearch
        Default: 9 deg increment, no penalty, 4.5 deg H step, 4 candidates.
    """

    alpha_obs: float = 1.0
    gamma: float = 0.5
    beta_obs: float = 10.0
    lambda_per_s: float = 1.0
    sensor: Sensor = field(default_factory=_default_sensor)
    search: YawSearch = field(default_factory=YawSearch)

    def __post_init__(self) -> None:
        object.__setattr__(self, "alpha_obs", _in("alpha_obs", self.alpha_obs, 0.0, 1e10))
        object.__setattr__(self, "gamma", _in("gamma", self.gamma, 0.0, 1e6))
        object.__setattr__(self, "beta_obs", _in("beta_obs", self.beta_obs, 1e-9, 1e9, " 1/m^2"))
        object.__setattr__(
            self, "lambda_per_s", _in("lambda_per_s", self.lambda_per_s, 0.0, 1e6, " 1/s")
        )
        if not isinstance(self.sensor, Sensor):
            raise ValueError(f"sensor must be a Sensor, got {type(self.sensor).__name__}")
        if not isinstance(self.search, YawSearch):
            raise ValueError(f"search must be a YawSearch, got {type(self.search).__name__}")


def _box(value: float) -> np.ndarray:
    return np.full(3, value)


@dataclass(frozen=True)
class ControllerParams:
    """Parameters of :func:`controller_step` (``sy_controller_params_t``).

    Parameters
    ----------
    position, clf, thrust, attitude, mixer :
        The stages' own parameter objects (defaults as in C).
    cbf_zeta : float
        zeta of eq. ``CBF``, >= 1. Default 1.
    cbf_omega_n_rad_s : float, rad/s
        omega_n of eq. ``CBF``, > 0. Default 2.
    safety_factor : float
        R_k = safety_factor (radius_k + uav_radius_m), in [1, 100]. Default 1.5 (paper).
    uav_radius_m : float, m
        Radius of the sphere enclosing the UAV, in [0, 10]. Default 0.0685 (sim).
    cbf_sigma_k : float
        Ours, not the paper's: obstacle k's barrier radius grows by k sigma_k, sigma_k =
        sqrt(position_var_m2[k]) the std of its predicted centre (the tracks' covariance
        grown over tau_k), in [0, 10]. Default 0: off (the paper).
    cbf_reversal : bool
        Ours, not the paper's (False: the paper's CBF). Default True: each obstacle may
        reverse unseen (a bounce, a turn), so its barrier radius grows by 2 |v_k| tau_k
        (where the obstacle can be against where the track predicts it) and the barrier's
        rate takes no credit for it moving away (:class:`CbfParams` ``reversal``).
    cbf_margin_max_m : float, m
        Bound of the sum of those two margins, in [0, 10]. Default 0.3 (about R of the
        study's obstacles).
    cbf_floor : bool
        Ours, not the paper's (False: off). Default True: the floor barrier, eq. CBF on
        B = z - cbf_floor_m, bounds mu_z from below (:func:`floor_bound`), so the filter's
        corrections never drive the vehicle into the floor.
    cbf_floor_m : float, m
        The floor barrier's height, |.| <= 1e3. Default 0.3 (docs/controller.md).
    mu_min_m_s2, mu_max_m_s2 : (3,) array_like, m/s^2
        QP box, mu_min <= mu_max, |.| <= 1e6. Default [-3, -3, -3] / [3, 3, 2]: at the
        corner m |mu - g| is 76 % of 4 x 0.12 N, leaving attitude headroom (controller.h).
    h_diag : (3,) array_like
        H_qp diagonal (QP ranges). Default 1.
    xi : float
        CLF slack weight (QP range). Default 0.01: xi |a_clf|^2 ~ h_diag for a unit
        tracking error; xi = 1 made the QP bang-bang in closed loop (controller.h).
    qp_max_iter : int
        Iteration bound of the C solver, in [1, 1000]. Default 100. (The reference QP is
        exact and ignores it.)
    safety_filter : bool
        False: no QP, mu = mu_d clipped to the box.
    perception : PerceptionParams
    yaw_method : YawMethod
    fixed_yaw_rad : float, rad
        psi_d of the fixed method without a setpoint yaw, |.| <= 50. Default 0.
    look_ahead_min_speed_m_s : float, m/s
        The look-ahead method holds psi_d below this |v_d,xy|, in (0, 1e3]. Default 0.05.
    yaw_shaping : bool
        Ours, not the paper's: the attitude target follows psi_cmd, psi_d shaped by a rate
        and an acceleration limit (:func:`shape_yaw`). False: psi_d itself (the paper).
        Default True.
    yaw_rate_max_rad_s : float, rad/s
        Shaping rate limit, in (0, 100]. Default 2.5: the yaw loop's lag behind a ramp,
        2 k_w W / k_q, stays at 0.25 rad (docs/controller.md).
    yaw_accel_max_rad_s2 : float, rad/s^2
        Shaping acceleration limit, in (0, 1e4]. Default 23: half of the yaw torque the
        mixer has around hover, 4 k (f_max - m g / 4), over J_zz (docs/controller.md).
    explore_speed_m_s : float, m/s
        SAFETY_EXPLORE: v_o, the speed bound of obstacles not seen yet, in [0, 100].
        Default 0.5 (walking pace, the study's obstacles).
    explore_radius_m : float, m
        SAFETY_EXPLORE: the radius such an obstacle is given, in [0, 10]. Default 0.1 (the
        paper's obstacles).
    """

    position: PositionParams = field(default_factory=PositionParams)
    clf: ClfParams = field(default_factory=ClfParams)
    cbf_zeta: float = 1.0
    cbf_omega_n_rad_s: float = 2.0
    safety_factor: float = 1.5
    uav_radius_m: float = 0.0685
    cbf_sigma_k: float = 0.0
    cbf_reversal: bool = True
    cbf_margin_max_m: float = 0.3
    cbf_floor: bool = True
    cbf_floor_m: float = 0.3
    mu_min_m_s2: np.ndarray = field(default_factory=lambda: _box(-3.0))
    mu_max_m_s2: np.ndarray = field(default_factory=lambda: np.array([3.0, 3.0, 2.0]))
    h_diag: np.ndarray = field(default_factory=lambda: _box(1.0))
    xi: float = 0.01
    qp_max_iter: int = MAX_ITER
    safety_filter: bool = True
    perception: PerceptionParams = field(default_factory=PerceptionParams)
    yaw_method: YawMethod = YawMethod.SAFETY_AWARE
    fixed_yaw_rad: float = 0.0
    look_ahead_min_speed_m_s: float = 0.05
    yaw_shaping: bool = True
    yaw_rate_max_rad_s: float = 2.5
    yaw_accel_max_rad_s2: float = 23.0
    explore_speed_m_s: float = 0.5
    explore_radius_m: float = 0.1
    thrust: ThrustParams = field(default_factory=ThrustParams)
    attitude: AttitudeParams = field(default_factory=AttitudeParams)
    mixer: MixerParams = field(default_factory=MixerParams)

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        # zeta and omega_n are checked by CbfParams, with their names.
        CbfParams(radius_m=0.0, zeta=self.cbf_zeta, omega_n_rad_s=self.cbf_omega_n_rad_s)
        set_(self, "cbf_zeta", float(self.cbf_zeta))
        set_(self, "cbf_omega_n_rad_s", float(self.cbf_omega_n_rad_s))
        set_(self, "safety_factor", _in("safety_factor", self.safety_factor, 1.0, 100.0))
        set_(self, "uav_radius_m", _in("uav_radius_m", self.uav_radius_m, 0.0, 10.0, " m"))
        set_(self, "cbf_sigma_k", _in("cbf_sigma_k", self.cbf_sigma_k, 0.0, 10.0))
        set_(self, "cbf_margin_max_m",
             _in("cbf_margin_max_m", self.cbf_margin_max_m, 0.0, 10.0, " m"))  # fmt: skip
        lo = _vector("mu_min_m_s2", self.mu_min_m_s2)
        hi = _vector("mu_max_m_s2", self.mu_max_m_s2)
        if np.any(np.abs(lo) > MAX_ABS) or np.any(np.abs(hi) > MAX_ABS):
            raise ValueError(f"mu_min_m_s2 and mu_max_m_s2 must lie in [-{MAX_ABS:g}, {MAX_ABS:g}]")
        if np.any(lo > hi):
            raise ValueError("mu_min_m_s2 must be <= mu_max_m_s2 in every axis")
        h = _vector("h_diag", self.h_diag)
        if np.any(h < 1e-6) or np.any(h > 1e6) or h.max() > 1e6 * h.min():
            raise ValueError("h_diag must lie in [1e-6, 1e6] with max/min <= 1e6")
        for arr in (lo, hi, h):
            arr.setflags(write=False)
        set_(self, "mu_min_m_s2", lo)
        set_(self, "mu_max_m_s2", hi)
        set_(self, "h_diag", h)
        set_(self, "xi", _in("xi", self.xi, 1e-6, 1e6))
        if not (isinstance(self.qp_max_iter, int) and 1 <= self.qp_max_iter <= 1000):
            raise ValueError(f"qp_max_iter must be an int in [1, 1000], got {self.qp_max_iter!r}")
        if not isinstance(self.safety_filter, bool):
            raise ValueError(f"safety_filter must be a bool, got {self.safety_filter!r}")
        try:
            set_(self, "yaw_method", YawMethod(self.yaw_method))
        except ValueError:
            raise ValueError(
                f"yaw_method must be one of {[m.name for m in YawMethod]}, got {self.yaw_method!r}"
            ) from None
        set_(
            self,
            "fixed_yaw_rad",
            _in("fixed_yaw_rad", self.fixed_yaw_rad, -MAX_ABS_ANGLE_RAD, MAX_ABS_ANGLE_RAD, " rad"),
        )
        speed = _finite("look_ahead_min_speed_m_s", self.look_ahead_min_speed_m_s)
        if not 0.0 < speed <= 1e3:
            raise ValueError(f"look_ahead_min_speed_m_s must be in (0, 1e3] m/s, got {speed!r}")
        set_(self, "look_ahead_min_speed_m_s", speed)
        if not isinstance(self.cbf_reversal, bool):
            raise ValueError(f"cbf_reversal must be a bool, got {self.cbf_reversal!r}")
        if not isinstance(self.cbf_floor, bool):
            raise ValueError(f"cbf_floor must be a bool, got {self.cbf_floor!r}")
        set_(self, "cbf_floor_m", _in("cbf_floor_m", self.cbf_floor_m, -1e3, 1e3, " m"))
        if not isinstance(self.yaw_shaping, bool):
            raise ValueError(f"yaw_shaping must be a bool, got {self.yaw_shaping!r}")
        for name, top, unit in (
            ("yaw_rate_max_rad_s", 100.0, "rad/s"),
            ("yaw_accel_max_rad_s2", 1e4, "rad/s^2"),
        ):
            value = _finite(name, getattr(self, name))
            if not 0.0 < value <= top:
                raise ValueError(f"{name} must be in (0, {top:g}] {unit}, got {value!r}")
            set_(self, name, value)
        set_(self, "explore_speed_m_s",
             _in("explore_speed_m_s", self.explore_speed_m_s, 0.0, 100.0, " m/s"))  # fmt: skip
        set_(self, "explore_radius_m",
             _in("explore_radius_m", self.explore_radius_m, 0.0, 10.0, " m"))  # fmt: skip
        for name, cls in (
            ("position", PositionParams),
            ("clf", ClfParams),
            ("perception", PerceptionParams),
            ("thrust", ThrustParams),
            ("attitude", AttitudeParams),
            ("mixer", MixerParams),
        ):
            if not isinstance(getattr(self, name), cls):
                raise ValueError(f"{name} must be a {cls.__name__}")


@dataclass(frozen=True)
class VehicleState:
    """UAV state: r_m (3,) m, v_m_s (3,) m/s, q (4,) [w, x, y, z] body to world with
    |q|^2 in (0.25, 4), w_rad_s (3,) rad/s body rates."""

    r_m: np.ndarray
    v_m_s: np.ndarray
    q: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))
    w_rad_s: np.ndarray = field(default_factory=lambda: np.zeros(3))

    if TYPE_CHECKING:
        # For the type checker only (the dataclass __init__ is used at run time): the
        # fields take any array_like; __post_init__ stores them as read-only arrays.
        def __init__(
            self, r_m: ArrayLike, v_m_s: ArrayLike, q: ArrayLike = ..., w_rad_s: ArrayLike = ...
        ) -> None: ...

    def __post_init__(self) -> None:
        for name, n in (("r_m", 3), ("v_m_s", 3), ("q", 4), ("w_rad_s", 3)):
            arr = _vector(name, getattr(self, name), n)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        n2 = float(self.q @ self.q)
        if not 0.25 < n2 < 4.0:
            raise ValueError(f"q must have a squared norm in (0.25, 4), got {n2!r}")


@dataclass(frozen=True)
class Setpoint:
    """Reference: r_d_m (3,) m, v_d_m_s (3,) m/s, a_d_m_s2 (3,) m/s^2, and an optional yaw
    yaw_d_rad (rad, |.| <= 50) used by the fixed method."""

    r_d_m: np.ndarray
    v_d_m_s: np.ndarray = field(default_factory=lambda: np.zeros(3))
    a_d_m_s2: np.ndarray = field(default_factory=lambda: np.zeros(3))
    yaw_d_rad: float | None = None

    if TYPE_CHECKING:
        # For the type checker only, as VehicleState's.
        def __init__(
            self,
            r_d_m: ArrayLike,
            v_d_m_s: ArrayLike = ...,
            a_d_m_s2: ArrayLike = ...,
            yaw_d_rad: float | None = None,
        ) -> None: ...

    def __post_init__(self) -> None:
        for name in ("r_d_m", "v_d_m_s", "a_d_m_s2"):
            arr = _vector(name, getattr(self, name))
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        if self.yaw_d_rad is not None:
            yaw = _in("yaw_d_rad", self.yaw_d_rad, -MAX_ABS_ANGLE_RAD, MAX_ABS_ANGLE_RAD, " rad")
            object.__setattr__(self, "yaw_d_rad", yaw)


@dataclass(frozen=True)
class Obstacles:
    """Predicted obstacles (``sy_obstacle_set_t``); ``safeyaw.core.tracks.ObstacleSet`` has the
    same fields and is accepted wherever this is.

    position_m, velocity_m_s, accel_m_s2 : (N, 3) m, m/s, m/s^2 (accel defaults to 0);
    radius_m : (N,) m in [0, 1e3]; tau_s : (N,) s, >= 0; position_var_m2 : (N,) m^2, >= 0,
    the variance of each predicted centre per axis (defaults to 0). N <= 32.
    """

    position_m: np.ndarray
    velocity_m_s: np.ndarray
    radius_m: np.ndarray
    tau_s: np.ndarray
    accel_m_s2: np.ndarray | None = None
    position_var_m2: np.ndarray | None = None

    def __post_init__(self) -> None:
        pos = np.array(self.position_m, dtype=float)
        if pos.size == 0:
            pos = pos.reshape(0, 3)
        if pos.ndim != 2 or pos.shape[1] != 3:
            raise ValueError(f"position_m must have shape (N, 3), got {pos.shape}")
        n = len(pos)
        if n > MAX_OBSTACLES:
            raise ValueError(f"obstacles: at most {MAX_OBSTACLES}, got {n}")
        acc = np.zeros((n, 3)) if self.accel_m_s2 is None else self.accel_m_s2
        var = np.zeros(n) if self.position_var_m2 is None else self.position_var_m2
        arrays = {
            "position_var_m2": (var, (n,)),
            "position_m": (pos, (n, 3)),
            "velocity_m_s": (self.velocity_m_s, (n, 3)),
            "accel_m_s2": (acc, (n, 3)),
            "radius_m": (self.radius_m, (n,)),
            "tau_s": (self.tau_s, (n,)),
        }
        for name, (value, shape) in arrays.items():
            arr = np.array(value, dtype=float)
            if arr.size == 0 and n == 0:
                arr = arr.reshape(shape)
            if arr.shape != shape:
                raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"{name} must be finite (no NaN or inf)")
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        if np.any(self.radius_m < 0) or np.any(self.radius_m > DISTANCE_MAX_M):
            raise ValueError(f"radius_m must lie in [0, {DISTANCE_MAX_M:g}] m")
        if np.any(self.tau_s < 0):
            raise ValueError("tau_s must be >= 0 s")
        if np.any(cast(np.ndarray, self.position_var_m2) < 0):  # an array after the loop
            raise ValueError("position_var_m2 must be >= 0 m^2")

    @property
    def count(self) -> int:
        """Number of obstacles N."""
        return len(self.radius_m)

    @classmethod
    def coerce(cls, obstacles: object | None) -> Obstacles:
        """An :class:`Obstacles` from None (no obstacles), itself, or any object with the
        fields of ``sy_obstacle_set_t`` (e.g. ``safeyaw.core.tracks.ObstacleSet``)."""
        if obstacles is None:
            return cls(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), np.zeros(0))
        if isinstance(obstacles, cls):
            return obstacles
        try:
            return cls(
                position_m=obstacles.position_m,  # type: ignore[attr-defined]
                velocity_m_s=obstacles.velocity_m_s,  # type: ignore[attr-defined]
                radius_m=obstacles.radius_m,  # type: ignore[attr-defined]
                tau_s=obstacles.tau_s,  # type: ignore[attr-defined]
                accel_m_s2=getattr(obstacles, "accel_m_s2", None),
                position_var_m2=getattr(obstacles, "position_var_m2", None),
            )
        except AttributeError as exc:
            raise ValueError(f"obstacles lacks a field of sy_obstacle_set_t: {exc}") from None


@dataclass(frozen=True)
class ControllerState:
    """What one step hands to the next (``sy_controller_state_t``).

    mu_prev_m_s2 : (3,) m/s^2 -- previous filtered mu (h_k is evaluated at it; 0 = hover);
    psi_prev_rad : rad -- previous psi_d; psi_cmd_rad : rad -- the shaped yaw of the
    attitude target, None: psi_prev_rad (a reset); yaw_rate_rad_s : rad/s -- its rate,
    |.| <= 1e3; t_prev_s : s -- previous time, -1 before the first step; steps : int --
    completed steps; explore_clear : (20,) in [0, 1] -- confidence that each exploration
    bearing is still clear (0: never seen), kept by the SAFETY_EXPLORE method.
    """

    mu_prev_m_s2: np.ndarray = field(default_factory=lambda: np.zeros(3))
    psi_prev_rad: float = 0.0
    t_prev_s: float = -1.0
    steps: int = 0
    psi_cmd_rad: float | None = None
    yaw_rate_rad_s: float = 0.0
    explore_clear: np.ndarray = field(default_factory=lambda: np.zeros(EXPLORE_BEARINGS))

    def __post_init__(self) -> None:
        mu = _vector("mu_prev_m_s2", self.mu_prev_m_s2)
        if np.any(np.abs(mu) > MAX_ABS):
            raise ValueError(f"mu_prev_m_s2 must lie in [-{MAX_ABS:g}, {MAX_ABS:g}] m/s^2")
        mu.setflags(write=False)
        object.__setattr__(self, "mu_prev_m_s2", mu)
        psi = _in("psi_prev_rad", self.psi_prev_rad, -MAX_ABS_ANGLE_RAD, MAX_ABS_ANGLE_RAD, " rad")
        object.__setattr__(self, "psi_prev_rad", wrap_pi(psi))
        if self.psi_cmd_rad is None:
            object.__setattr__(self, "psi_cmd_rad", self.psi_prev_rad)
        psi_cmd = cast(float, self.psi_cmd_rad)  # not None: set just above
        cmd = _in("psi_cmd_rad", psi_cmd, -MAX_ABS_ANGLE_RAD, MAX_ABS_ANGLE_RAD, " rad")
        object.__setattr__(self, "psi_cmd_rad", wrap_pi(cmd))
        rate = _in("yaw_rate_rad_s", self.yaw_rate_rad_s, -YAW_RATE_STATE_MAX, YAW_RATE_STATE_MAX)
        object.__setattr__(self, "yaw_rate_rad_s", rate)
        clear = _vector("explore_clear", self.explore_clear, EXPLORE_BEARINGS)
        if np.any(clear < 0.0) or np.any(clear > 1.0):
            raise ValueError("explore_clear must lie in [0, 1]")
        clear.setflags(write=False)
        object.__setattr__(self, "explore_clear", clear)
        object.__setattr__(self, "t_prev_s", _finite("t_prev_s", self.t_prev_s))


@dataclass(frozen=True)
class ControllerDiag:
    """Diagnostics of one step (``sy_controller_diag_t``); fields as in C."""

    qp_status: Status
    qp_phase: int
    qp_iterations: int
    n_active: int
    n_obstacles: int
    delta: float
    cbf_relax: float
    clf_value: float
    min_h_m_s2: float
    min_h_prev_m_s2: float
    min_barrier_m: float
    gamma_max: float
    perception_status: Status
    mix_flags: MixFlag
    flags: ControllerFlag
    dt_s: float


@dataclass(frozen=True)
class ControllerOutput:
    """Result of :func:`controller_step`.

    thrust_n (N), tau_n_m (3,) N m, motor_force_n (4,) N: what the clamped motor forces
    achieve; thrust_cmd_n, tau_cmd_n_m: before the mixer; psi_d_rad in (-pi, pi]: the
    method's yaw reference; psi_cmd_rad in (-pi, pi], yaw_rate_cmd_rad_s: the shaped yaw
    the attitude target uses and its rate; explore_h (20,): the exploration values e_j
    (SAFETY_EXPLORE only, else None);
    mu_m_s2, mu_d_m_s2 (3,) m/s^2; q_d (4,); status; diag; state: the next
    :class:`ControllerState`.
    """

    thrust_n: float
    tau_n_m: np.ndarray
    motor_force_n: np.ndarray
    thrust_cmd_n: float
    tau_cmd_n_m: np.ndarray
    psi_d_rad: float
    mu_m_s2: np.ndarray
    mu_d_m_s2: np.ndarray
    q_d: np.ndarray
    status: Status
    diag: ControllerDiag
    state: ControllerState
    psi_cmd_rad: float = 0.0
    yaw_rate_cmd_rad_s: float = 0.0
    explore_h: np.ndarray | None = None


def _check_type(name: str, value: object, cls: type) -> None:
    if not isinstance(value, cls):
        raise ValueError(f"{name} must be a {cls.__name__}, got {type(value).__name__}")


def shape_yaw(
    psi_d: float, psi_cmd: float, rate: float, dt_s: float, rate_max: float, accel_max: float
) -> tuple[float, float]:
    """One step of the yaw shaping (docs/controller.md, "Yaw shaping"): the next psi_cmd
    and its rate.

    psi_cmd moves towards psi_d the short way with |rate| <= rate_max and a rate change of
    at most accel_max dt per step, braking in time to stop at psi_d: a discrete
    time-optimal double integrator. ``dt_s`` <= 0 leaves both unchanged; steps longer than
    YAW_SHAPING_DT_MAX_S count as that.
    """
    if not dt_s > 0.0:
        return psi_cmd, rate
    dt = min(dt_s, YAW_SHAPING_DT_MAX_S)
    err = wrap_pi(psi_d - psi_cmd)
    # Braking at accel_max in steps of dt covers v dt (1 + 2 + ... ) = v^2 / (2 a) + v dt / 2:
    # the largest speed that still stops within |err| solves that for v.
    half = 0.5 * accel_max * dt
    stop = max(0.0, math.sqrt(half * half + 2.0 * accel_max * abs(err)) - half)
    goal = math.copysign(min(rate_max, stop, abs(err) / dt), err)
    new_rate = rate + min(max(goal - rate, -accel_max * dt), accel_max * dt)
    return wrap_pi(psi_cmd + new_rate * dt), new_rate


def _perceive(
    params: PerceptionParams,
    r: np.ndarray,
    theta: np.ndarray,
    h: np.ndarray,
    tau: np.ndarray,
    psi_prev: float,
    explore: np.ndarray | None = None,
) -> tuple[float, float, Status]:
    """psi_d, Gamma_max on the search grid and the status of the safety-aware search
    (with the exploration values ``explore`` added, if given)."""
    status = Status.OK
    if len(h) == 0 and explore is None:
        return wrap_pi(psi_prev), 0.0, status
    # eq. Peak with the C core's clamp of the exponent at SY_RISK_EXP_MAX.
    if params.gamma > 0.0 and np.any(-params.gamma * h > _RISK_EXP_MAX):
        h = np.maximum(h, -_RISK_EXP_MAX / params.gamma)
        status = Status.CLAMPED
    alpha = np.asarray(risk_peak(h, params.alpha_obs, params.gamma), dtype=float)
    # eq. Dissipation, clamped below at SY_BETA_MIN as in C.
    beta = np.asarray(confidence(tau, params.beta_obs, params.lambda_per_s), dtype=float)
    if np.any(beta < _BETA_MIN):
        beta = np.maximum(beta, _BETA_MIN)
        status = Status.CLAMPED
    pois = PointsOfInterest(r=r, theta=theta, alpha=alpha, beta=beta)
    psi_d, _ = desired_yaw(pois, params.sensor, params.search, psi_prev, explore=explore)
    m = params.search.search_steps
    grid = -math.pi + (2.0 * math.pi / m) * np.arange(m)
    gamma_max = float(np.max(objective(grid, pois, params.sensor, explore=explore)))
    return wrap_pi(psi_d), gamma_max, status


def floor_bound(
    z_m: float,
    v_z_m_s: float,
    mu_d_z_m_s2: float,
    lo_m_s2: float,
    hi_m_s2: float,
    params: ControllerParams,
) -> float:
    """The QP box's lower bound of mu_z with the floor barrier (ours), m/s^2.

    Eq. CBF for the barrier B = z - z_floor, whose second derivative is mu_z itself,
    asks B'' + 2 zeta omega_n B' + omega_n^2 B >= 0, i.e.
    mu_z >= -(2 zeta omega_n v_z + omega_n^2 (z - z_floor)). That bound is lowered to
    the nominal mu_d,z when it lies above it (the filter may keep the nominal's own
    descent, a landing, but adds none), and to the box's top; the box's bottom stays
    the floor of the result.
    """
    w, zeta = params.cbf_omega_n_rad_s, params.cbf_zeta
    barrier = -(2.0 * zeta * w * v_z_m_s + w * w * (z_m - params.cbf_floor_m))
    return max(lo_m_s2, min(barrier, mu_d_z_m_s2, hi_m_s2))


def controller_step(
    vehicle: VehicleState,
    setpoint: Setpoint,
    obstacles: object | None,
    t_s: float,
    state: ControllerState | None = None,
    params: ControllerParams | None = None,
) -> ControllerOutput:
    """One full controller step (``sy_controller_step``), float64.

    Parameters
    ----------
    vehicle : VehicleState
        r, v, q, w of the UAV.
    setpoint : Setpoint
        r_d, v_d, a_d and the optional yaw of the fixed method.
    obstacles : Obstacles, safeyaw.core.tracks.ObstacleSet or None
        Obstacles predicted to ``t_s``.
    t_s : float, s
        Time of the step, in [0, 1e6].
    state : ControllerState, optional
        The previous step's ``output.state`` (default: a reset state).
    params : ControllerParams, optional

    Returns
    -------
    ControllerOutput
        Commands, psi_d, mu, diagnostics and the next state.
    """
    params = ControllerParams() if params is None else params
    state = ControllerState() if state is None else state
    _check_type("vehicle", vehicle, VehicleState)
    _check_type("setpoint", setpoint, Setpoint)
    _check_type("state", state, ControllerState)
    _check_type("params", params, ControllerParams)
    obs = Obstacles.coerce(obstacles)
    t_s = _in("t_s", t_s, 0.0, _TIME_MAX_S, " s")
    r, v = vehicle.r_m, vehicle.v_m_s
    status = Status.OK
    flags = ControllerFlag.NONE
    n = obs.count
    # arrays (never None) once Obstacles.__post_init__ has run
    position_var_m2 = cast(np.ndarray, obs.position_var_m2)
    accel_m_s2 = cast(np.ndarray, obs.accel_m_s2)

    # 1-3. rows, h at mu_prev, perception input
    rows = []
    h_prev = np.zeros(n)
    ranges = np.zeros(n)
    theta = np.zeros(n)
    for k in range(n):
        radius = params.safety_factor * (obs.radius_m[k] + params.uav_radius_m)
        # ours: the uncertain centre widens the barrier, bounded (docs/tracks.md)
        margin = 0.0
        if params.cbf_sigma_k > 0.0 and position_var_m2[k] > 0.0:
            margin += params.cbf_sigma_k * math.sqrt(position_var_m2[k])
        if params.cbf_reversal:
            margin += 2.0 * float(np.linalg.norm(obs.velocity_m_s[k])) * obs.tau_s[k]
        radius += min(margin, params.cbf_margin_max_m)
        cbf = CbfParams(
            radius_m=radius,
            zeta=params.cbf_zeta,
            omega_n_rad_s=params.cbf_omega_n_rad_s,
            reversal=params.cbf_reversal,
        )
        row = cbf_row(
            r,
            v,
            obs.position_m[k],
            obs.velocity_m_s[k],
            cbf,
            accel_m_s2[k],
            mu=state.mu_prev_m_s2,
        )
        if row.status != Status.OK:
            flags |= ControllerFlag.CBF_DEGENERATE
            status = _worse(status, row.status)
        rows.append(row)
        h_prev[k] = row.h
        d = obs.position_m[k] - r
        ranges[k] = math.hypot(d[0], d[1])
        if ranges[k] > DISTANCE_MAX_M:
            ranges[k] = DISTANCE_MAX_M
            flags |= ControllerFlag.PERCEPTION_CLAMPED
            status = _worse(status, Status.CLAMPED)
        theta[k] = math.atan2(d[1], d[0])

    # 4. yaw
    psi = state.psi_prev_rad
    gamma_max = 0.0
    yaw_status = Status.OK
    method = params.yaw_method
    explore_h = None
    clear = state.explore_clear
    if method == YawMethod.SAFETY_EXPLORE:  # ours: the exploration term (reference/explore.py)
        w, x, y, z = vehicle.q
        pp = params.perception
        clear, explore_h = explore_values(
            state.explore_clear,
            math.atan2(2.0 * (w * z + x * y), w * w + x * x - y * y - z * z),
            t_s - state.t_prev_s if state.t_prev_s >= 0 else 0.0,
            v,
            state.mu_prev_m_s2,
            speed_m_s=params.explore_speed_m_s,
            radius_m=params.explore_radius_m,
            uav_radius_m=params.uav_radius_m,
            safety_factor=params.safety_factor,
            zeta=params.cbf_zeta,
            omega_n_rad_s=params.cbf_omega_n_rad_s,
            alpha_obs=pp.alpha_obs,
            gamma=pp.gamma,
            beta_obs=pp.beta_obs,
            sensor=pp.sensor,
        )
        flags |= ControllerFlag.EXPLORED
    if method in (YawMethod.SAFETY_AWARE, YawMethod.SAFETY_EXPLORE):
        psi, gamma_max, yaw_status = _perceive(
            params.perception, ranges, theta, h_prev, obs.tau_s, state.psi_prev_rad, explore_h
        )
        if yaw_status != Status.OK:
            flags |= ControllerFlag.PERCEPTION_CLAMPED
    elif method == YawMethod.FIXED:
        psi = params.fixed_yaw_rad if setpoint.yaw_d_rad is None else setpoint.yaw_d_rad
    elif method == YawMethod.LOOK_AHEAD:
        vx, vy = setpoint.v_d_m_s[0], setpoint.v_d_m_s[1]
        if math.hypot(vx, vy) >= params.look_ahead_min_speed_m_s:
            psi = math.atan2(vy, vx)
        else:
            flags |= ControllerFlag.YAW_HELD
    else:  # NEAREST
        if n and ranges[best := int(np.argmin([row.barrier_m for row in rows]))] >= MIN_BEARING_M:
            psi = theta[best]
        else:
            flags |= ControllerFlag.YAW_HELD
    psi = wrap_pi(psi)
    status = _worse(status, yaw_status)

    # 4b. yaw shaping (ours): the attitude target follows psi_cmd
    if params.yaw_shaping:
        dt = t_s - state.t_prev_s if state.t_prev_s >= 0 else 0.0
        psi_cmd, yaw_rate = shape_yaw(
            psi,
            cast(float, state.psi_cmd_rad),  # a float after ControllerState.__post_init__
            state.yaw_rate_rad_s,
            dt,
            params.yaw_rate_max_rad_s,
            params.yaw_accel_max_rad_s2,
        )
    else:
        psi_cmd, yaw_rate = psi, 0.0

    # 5. LQR, CLF row, QP or filter off
    mu_d = position_control(
        r, v, setpoint.r_d_m, setpoint.v_d_m_s, params.position, setpoint.a_d_m_s2
    )
    clf = clf_row(r, v, setpoint.r_d_m, setpoint.v_d_m_s, params.clf, setpoint.a_d_m_s2)
    lo, hi = params.mu_min_m_s2, params.mu_max_m_s2
    if params.safety_filter and params.cbf_floor:
        lo = lo.copy()
        lo[2] = floor_bound(r[2], v[2], mu_d[2], lo[2], hi[2], params)
    if params.safety_filter:
        a_cbf = np.array([row.a for row in rows]).reshape(n, 3)
        b_cbf = np.array([row.b for row in rows])
        qp = solve_safety_qp(mu_d, a_cbf, b_cbf, clf.a, clf.b, lo, hi, params.h_diag, params.xi)
        mu, delta = qp.mu, qp.delta
        qp_status, qp_phase, qp_iter = qp.status, qp.phase, qp.iterations
        n_active, cbf_relax = len(qp.active_cbf), qp.cbf_relax
    else:
        flags |= ControllerFlag.FILTER_OFF
        mu = np.clip(mu_d, lo, hi)
        qp_status, qp_phase, qp_iter, n_active, cbf_relax = Status.OK, 0, 0, 0, 0.0
        if np.any(mu != mu_d):
            flags |= ControllerFlag.MU_CLIPPED
            qp_filter_status = Status.CLAMPED
        else:
            qp_filter_status = Status.OK
        delta = max(0.0, float(clf.a @ mu) - clf.b)
    status = _worse(status, qp_status if params.safety_filter else qp_filter_status)

    # 6. attitude and mixer
    target = desired_attitude(mu, psi_cmd, params.thrust)
    if target.status != Status.OK:
        flags |= ControllerFlag.ATTITUDE_CLAMPED
        status = _worse(status, target.status)
    att = attitude_control(vehicle.q, vehicle.w_rad_s, target.q_d, params.attitude)
    mixed = mix(target.thrust_n, att.tau_n_m, params.mixer)
    if mixed.status != Status.OK:
        flags |= ControllerFlag.MIX_SATURATED
        status = _worse(status, mixed.status)

    h_now = [row.b - float(row.a @ mu) for row in rows]
    diag = ControllerDiag(
        qp_status=Status(qp_status),
        qp_phase=qp_phase,
        qp_iterations=qp_iter,
        n_active=n_active,
        n_obstacles=n,
        delta=float(delta),
        cbf_relax=float(cbf_relax),
        clf_value=clf.value,
        min_h_m_s2=min(h_now, default=NO_OBSTACLE),
        min_h_prev_m_s2=float(np.min(h_prev)) if n else NO_OBSTACLE,
        min_barrier_m=min((row.barrier_m for row in rows), default=NO_OBSTACLE),
        gamma_max=gamma_max,
        perception_status=yaw_status,
        mix_flags=mixed.flags,
        flags=flags,
        dt_s=t_s - state.t_prev_s if state.t_prev_s >= 0 else 0.0,
    )
    next_state = replace(
        state,
        mu_prev_m_s2=np.array(mu, dtype=float),
        psi_prev_rad=psi,
        psi_cmd_rad=psi_cmd,
        yaw_rate_rad_s=yaw_rate,
        explore_clear=clear,
        t_prev_s=t_s,
        steps=min(state.steps + 1, 1 << 30),
    )
    return ControllerOutput(
        thrust_n=mixed.thrust_n,
        tau_n_m=mixed.tau_n_m,
        motor_force_n=mixed.force_n,
        thrust_cmd_n=target.thrust_n,
        tau_cmd_n_m=att.tau_n_m,
        psi_d_rad=psi,
        mu_m_s2=np.array(mu, dtype=float),
        mu_d_m_s2=mu_d,
        q_d=target.q_d,
        status=status,
        diag=diag,
        state=next_state,
        psi_cmd_rad=psi_cmd,
        yaw_rate_cmd_rad_s=yaw_rate,
        explore_h=explore_h,
    )
