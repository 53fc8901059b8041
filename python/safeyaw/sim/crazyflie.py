"""Crazyflie 2.1 parameters: the one place where the simulated vehicle is defined.

Every number below carries its source and the reason it was chosen, because the public
Crazyflie simulators disagree (mass 27-34 g, thrust-to-torque ratio 0.006-0.034 m, motor
lag 15-100 ms). The rule used here: **where the flight firmware has a number, use the
firmware's number**, so the simulated vehicle is the vehicle the onboard mixer and the
Lee controller assume; where it has none, use the cited system identification.

Sources
-------
[FW]  bitcraze/crazyflie-firmware, ``src/platform/interface/platform_defaults_cf2.h``
      at commit 2a18fc29 (2026-08-21): ARM_LENGTH, CF_MASS, and THRUST_MAX / THRUST2TORQUE
      of the default build (2.1+ propellers with battery compensation: 0.12 N and
      0.0069928948992470565 m; 0.1125 N and 0.005964552 m are only the generic fallbacks
      of ``platform_defaults.h`` used when compensation is off).
[LEE] bitcraze/crazyflie-firmware, ``src/modules/src/controller/controller_lee.c``:
      J = diag(16.571710, 16.655602, 29.261652) e-6 kg m^2, quoting [FO].
[FO]  J. Förster, "System Identification of the Crazyflie 2.0 Nano Quadrocopter",
      BSc thesis, ETH Zurich, 2015.
[RP]  S. Folk et al., RotorPy (2023), ``rotorpy/vehicles/crazyflie_params.py``:
      tau_m = 0.072 s (first-order rotor-speed lag), k_d = 10.2506e-7 kg/rad (rotor drag),
      k_eta = 2.3e-8 N/(rad/s)^2.
[BC]  Bitcraze Crazyflie 2.1 product data: 92 mm motor-to-motor diagonal, 45 mm propellers.

Choices
-------
mass_kg = 0.029
    [FW] CF_MASS. This is the take-off mass the firmware's controllers use for feed-forward.
    It excludes decks: the AI-deck adds 4.4 g (Bitcraze) and a Lighthouse deck a few grams
    more, so the flown vehicle of the paper weighed about 35 g. The simulation study keeps
    the firmware value because the paper's simulation "closely matched the Crazyflie 2.1"
    and the C core and the plant must agree on m; heavier vehicles are an override
    (``vehicle.mass_kg``), and the thrust margin shrinks with them (see ``thrust_to_weight``).
arm_m = 0.046
    [FW] ARM_LENGTH, centre of mass to motor axis (half the 92 mm diagonal of [BC]).
inertia_xx/yy/zz_kg_m2 = 16.571710e-6, 16.655602e-6, 29.261652e-6
    [LEE] quoting [FO]; the only identified set in the firmware tree.
thrust_max_n = 0.12 (per motor)
    [FW] THRUST_MAX of the default build (2.1+ propellers, battery compensation on). With
    0.029 kg this is a thrust-to-weight ratio of 1.69.
thrust_to_torque_m = 0.0069928948992470565
    [FW] THRUST2TORQUE of the same build: yaw reaction torque per newton of thrust. It is
    the value the firmware's power distribution divides by, so a controller's yaw torque
    maps to the same motor forces in the simulation and on the vehicle, and it is the C
    mixer's default. (RotorPy's k_m/k_eta = 0.034 would give the yaw axis 4.9x the
    authority.)
motor_tau_s = 0.072
    [RP]: the time constant of the first-order lag of each motor. It is the slowest of the
    published values, which is the conservative end for a safety study: yaw and attitude
    respond no faster than on the real motor. Faster motors are an override
    (``vehicle.motor_tau_s``).
motor_model = "rotor_speed"
    What the lag acts on. ``"rotor_speed"``: [RP]'s model and where the 0.072 s figure
    comes from, a first-order lag on rotor speed w with thrust F = k_eta w^2, so sqrt(F)
    follows the lag: a motor spun down to a low thrust takes longer to come back up (to
    half of F_max from rest in 1.23 tau) than it takes to fall (0.35 tau). ``"thrust"``
    (the simulator's model before this choice, kept as an option): the lag on each
    motor's thrust (0.69 tau either way). The two agree for small changes around hover
    (the small-signal time constant of F = k w^2 equals that of w) and part when the
    motors saturate: after the look-ahead yaw reference jumps by about 45 deg at t = 0.23
    s on the infinity track, the altitude dips 0.10 m with the rotor-speed lag (rotorpy:
    0.103 m) and 0.6 mm with the thrust lag.
rotor_thrust_coeff_n_s2 = 2.3e-8
    [RP] k_eta, N/(rad/s)^2: converts thrust to rotor speed, w = sqrt(F / k_eta) (hover
    1764 rad/s). The plant's motion does not depend on it (the lag on w is the lag on
    sqrt(F) whatever k_eta is); it names the rotor speeds the plant reports.
    Consequence to design for: a PD attitude loop theta'' = -(k_q/2) theta - k_w theta'
    behind this lag has the characteristic polynomial tau s^3 + s^2 + k_w s + k_q/2; with
    k_q = 800, k_w = 40 its slowest complex pair has damping 0.07 (23 rad/s), against 0.32
    with tau = 0.03 s. Gains must be chosen for the lag (e.g. k_q = 128, k_w = 16 gives 0.33).
rotor_drag_xy_kg_per_s = 0.0 (default off)
    Optional linear rotor drag, F_b = -c [v_bx, v_by, 0] in the body frame. [RP]'s k_d at
    the hover rotor speed sqrt(m g / (4 k_eta)) = 1764 rad/s gives c = 4 k_d w = 7.2e-3
    kg/s (``ROTOR_DRAG_XY_RP_KG_PER_S``). Off by default so the ideal plant matches the
    paper's model; scenarios may switch it on.
uav_radius_m = 0.0685
    Radius of the sphere enclosing the vehicle: arm 0.046 m + propeller radius 0.0225 m
    ([BC] 45 mm propellers). Used for collision and barrier radii (see
    ``safeyaw.sim.scenario``).

Motor layout (X configuration, body frame x forward, y left, z up)
-----------------------------------------------------------------
::

              +x (front, camera axis)
        M4 (CW)      M1 (CCW)
             \\        /
              \\      /
    +y  ------   CoM   ------
              /      \\
             /        \\
        M3 (CCW)     M2 (CW)

=====  ===============  ===========  =================  ===================
motor  position (x, y)  where        spin (from above)  yaw reaction torque
=====  ===============  ===========  =================  ===================
M1     (+a, -a)         front-right  counter-clockwise  -kappa F1
M2     (-a, -a)         rear-right   clockwise          +kappa F2
M3     (-a, +a)         rear-left    counter-clockwise  -kappa F3
M4     (+a, +a)         front-left   clockwise          +kappa F4
=====  ===============  ===========  =================  ===================

with a = arm_m / sqrt(2) and kappa = thrust_to_torque_m. This numbering and these spin
directions are those implied by the sign pattern of the firmware's quadrotor power
distribution (M1 = T - roll - pitch - yaw, ...) and those of ``sy_ctl_mix`` in
``firmware/core/include/safeyaw/control.h``. Torques on the body:
tau_x = a(-F1 - F2 + F3 + F4), tau_y = a(-F1 + F2 + F3 - F4),
tau_z = kappa(-F1 + F2 - F3 + F4).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import ClassVar

import numpy as np

__all__ = [
    "CRAZYFLIE_21",
    "GRAVITY_M_S2",
    "ROTOR_DRAG_XY_RP_KG_PER_S",
    "CrazyflieParams",
    "allocation_matrix",
    "motor_forces_from_wrench",
    "wrench_from_motor_forces",
]

#: Standard gravity used everywhere in the simulator and by the paper (g = [0, 0, -9.81]).
GRAVITY_M_S2 = 9.81

#: RotorPy's rotor drag at hover (see module notes): 4 * 10.2506e-7 kg/rad * 1764 rad/s.
ROTOR_DRAG_XY_RP_KG_PER_S = 7.2e-3

#: Spin direction sign of each motor's yaw reaction torque (tau_z = kappa * sum(s_i F_i)).
YAW_SIGNS = (-1.0, 1.0, -1.0, 1.0)
#: Motor positions in units of a = arm / sqrt(2): (x, y) for M1..M4.
MOTOR_XY_UNITS = ((1.0, -1.0), (-1.0, -1.0), (-1.0, 1.0), (1.0, 1.0))


@dataclass(frozen=True)
class CrazyflieParams:
    """Physical parameters of the simulated quadrotor (sources in the module docstring).

    Parameters
    ----------
    mass_kg : float, kg
        Take-off mass, in (0.01, 0.1].
    arm_m : float, m
        Centre of mass to motor axis, in (0.01, 0.5].
    inertia_xx_kg_m2, inertia_yy_kg_m2, inertia_zz_kg_m2 : float, kg m^2
        Principal moments of inertia about body x, y, z, each in (0, 1e-3]; they must
        satisfy the triangle inequality of a rigid body.
    thrust_max_n : float, N
        Largest thrust of one motor, in (0, 1]. Commands are clipped to [0, thrust_max_n].
    thrust_to_torque_m : float, m
        Yaw reaction torque per unit thrust, in (0, 0.1].
    motor_tau_s : float, s
        First-order time constant of each motor, in (0, 1].
    motor_model : {"thrust", "rotor_speed"}
        What the motor lag acts on (module notes).
    rotor_thrust_coeff_n_s2 : float, N/(rad/s)^2
        Thrust per squared rotor speed k_eta, in (0, 1e-5].
    rotor_drag_xy_kg_per_s : float, kg/s
        Linear rotor drag on body-horizontal velocity, in [0, 1]; 0 disables it.
    uav_radius_m : float, m
        Radius of the sphere that encloses the vehicle (collision geometry), in (0, 1].
    """

    mass_kg: float = 0.029
    arm_m: float = 0.046
    inertia_xx_kg_m2: float = 16.571710e-6
    inertia_yy_kg_m2: float = 16.655602e-6
    inertia_zz_kg_m2: float = 29.261652e-6
    thrust_max_n: float = 0.12
    thrust_to_torque_m: float = 0.0069928948992470565
    motor_tau_s: float = 0.072
    rotor_drag_xy_kg_per_s: float = 0.0
    uav_radius_m: float = 0.0685
    motor_model: str = "rotor_speed"
    rotor_thrust_coeff_n_s2: float = 2.3e-8

    #: Values of ``motor_model``.
    MOTOR_MODELS: ClassVar[tuple[str, ...]] = ("thrust", "rotor_speed")

    _RANGES: ClassVar[dict[str, tuple[float, float, bool]]] = {
        "mass_kg": (0.01, 0.1, True),
        "arm_m": (0.01, 0.5, True),
        "inertia_xx_kg_m2": (0.0, 1e-3, True),
        "inertia_yy_kg_m2": (0.0, 1e-3, True),
        "inertia_zz_kg_m2": (0.0, 1e-3, True),
        "thrust_max_n": (0.0, 1.0, True),
        "thrust_to_torque_m": (0.0, 0.1, True),
        "motor_tau_s": (0.0, 1.0, True),
        "rotor_drag_xy_kg_per_s": (0.0, 1.0, False),
        "uav_radius_m": (0.0, 1.0, True),
        "rotor_thrust_coeff_n_s2": (0.0, 1e-5, True),
    }

    def __post_init__(self) -> None:
        if self.motor_model not in self.MOTOR_MODELS:
            raise ValueError(
                f"vehicle.motor_model must be one of {list(self.MOTOR_MODELS)}, "
                f"got {self.motor_model!r}"
            )
        for f in fields(self):
            if f.name == "motor_model":
                continue
            lo, hi, open_lo = self._RANGES[f.name]
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"vehicle.{f.name} must be a number, got {value!r}")
            value = float(value)
            ok = math.isfinite(value) and (lo < value if open_lo else lo <= value) and value <= hi
            if not ok:
                bracket = "(" if open_lo else "["
                raise ValueError(
                    f"vehicle.{f.name} must be in {bracket}{lo:g}, {hi:g}], got {value!r}"
                )
            object.__setattr__(self, f.name, value)
        jx, jy, jz = self.inertia_xx_kg_m2, self.inertia_yy_kg_m2, self.inertia_zz_kg_m2
        if jx + jy < jz or jy + jz < jx or jz + jx < jy:
            raise ValueError(
                "vehicle.inertia_*_kg_m2 violate the rigid-body triangle inequality "
                f"(each moment <= sum of the other two): {jx}, {jy}, {jz}"
            )
        hover = self.mass_kg * GRAVITY_M_S2 / 4.0
        if self.thrust_max_n <= hover:  # it could not even hover
            raise ValueError(
                f"vehicle.thrust_max_n must be > mass_kg g / 4 = {hover:.4g} N (hover), "
                f"got {self.thrust_max_n!r}"
            )

    @property
    def hover_thrust_per_motor_n(self) -> float:
        """Per-motor thrust that balances gravity, m g / 4 (N)."""
        return self.mass_kg * GRAVITY_M_S2 / 4.0

    @property
    def rotor_speed_max_rad_s(self) -> float:
        """Rotor speed at ``thrust_max_n``, sqrt(F_max / k_eta) (rad/s)."""
        return math.sqrt(self.thrust_max_n / self.rotor_thrust_coeff_n_s2)

    @property
    def thrust_to_weight(self) -> float:
        """Largest total thrust over weight (dimensionless)."""
        return 4.0 * self.thrust_max_n / (self.mass_kg * GRAVITY_M_S2)

    @property
    def inertia_kg_m2(self) -> np.ndarray:
        """Diagonal inertia matrix J (3, 3), kg m^2."""
        return np.diag([self.inertia_xx_kg_m2, self.inertia_yy_kg_m2, self.inertia_zz_kg_m2])

    @property
    def motor_positions_m(self) -> np.ndarray:
        """Motor positions (4, 3) in the body frame, m, rows M1..M4."""
        a = self.arm_m / math.sqrt(2.0)
        return np.array([[a * x, a * y, 0.0] for x, y in MOTOR_XY_UNITS])


#: The default vehicle: a Crazyflie 2.1 as the firmware describes it.
CRAZYFLIE_21 = CrazyflieParams()


def allocation_matrix(params: CrazyflieParams = CRAZYFLIE_21) -> np.ndarray:
    """Matrix A (4, 4) with [T, tau_x, tau_y, tau_z] = A @ [F1, F2, F3, F4].

    Parameters
    ----------
    params : CrazyflieParams
        Vehicle (arm and thrust-to-torque ratio are used).

    Returns
    -------
    (4, 4) ndarray
        Rows: collective thrust (N), body torques about x, y, z (N m) per newton of each
        motor's thrust. Columns: motors M1..M4 (layout in the module docstring).
    """
    a = params.arm_m / math.sqrt(2.0)
    k = params.thrust_to_torque_m
    cols = []
    for (x, y), s in zip(MOTOR_XY_UNITS, YAW_SIGNS, strict=True):
        # Thrust F along body +z at r = (a x, a y, 0): torque r x F = (a y F, -a x F, 0).
        cols.append([1.0, a * y, -a * x, k * s])
    return np.array(cols).T


def wrench_from_motor_forces(
    forces_n: np.ndarray, params: CrazyflieParams = CRAZYFLIE_21
) -> tuple[float, np.ndarray]:
    """Collective thrust and body torques produced by four motor forces.

    Parameters
    ----------
    forces_n : (4,) array_like, N
        Thrust of motors M1..M4.
    params : CrazyflieParams
        Vehicle.

    Returns
    -------
    thrust_n : float, N
        Collective thrust along body +z.
    torque_n_m : (3,) ndarray, N m
        Body torques about x, y, z.
    """
    w = allocation_matrix(params) @ np.asarray(forces_n, dtype=float)
    return float(w[0]), w[1:]


def motor_forces_from_wrench(
    thrust_n: float,
    torque_n_m: np.ndarray,
    params: CrazyflieParams = CRAZYFLIE_21,
    clip: bool = True,
) -> np.ndarray:
    """Motor forces that produce a collective thrust and body torques (the mixer).

    Parameters
    ----------
    thrust_n : float, N
        Collective thrust along body +z.
    torque_n_m : (3,) array_like, N m
        Body torques about x, y, z.
    params : CrazyflieParams
        Vehicle.
    clip : bool
        Clip each force to [0, thrust_max_n] (the plant clips anyway). Clipping is
        per motor, like the firmware's default power distribution, so a saturated
        wrench is not reproduced exactly.

    Returns
    -------
    (4,) ndarray, N
        Forces of motors M1..M4.
    """
    wrench = np.concatenate(([float(thrust_n)], np.asarray(torque_n_m, dtype=float)))
    forces = np.linalg.solve(allocation_matrix(params), wrench)
    if clip:
        forces = np.clip(forces, 0.0, params.thrust_max_n)
    return forces
