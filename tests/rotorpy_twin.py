"""RotorPy's multirotor configured as our Crazyflie: an independent plant for the tests.

RotorPy (S. Folk et al., ``pip install rotorpy``, used here only through its public API:
``rotorpy.vehicles.multirotor.Multirotor`` and the ``quad_params`` dict layout of
``rotorpy.vehicles.crazyflie_params``) integrates

    dx/dt = v;  m dv/dt = R(q) sum_i k_eta w_i^2 e_z - m g e_z   (aero off);
    dq/dt = 1/2 q (x) [omega, 0]  (q = [x, y, z, w], scalar LAST, body to world);
    J domega/dt = sum_i r_i x (k_eta w_i^2 e_z) + sum_i d_i k_m w_i^2 e_z - omega x J omega;
    tau_m dw_i/dt = clip(w_cmd,i, rotor_speed_min, rotor_speed_max) - w_i,

with ``scipy.integrate.solve_ivp`` over each ``step(state, control, t_step)``: the command
is held, ``integrator_kwargs`` are passed through (default ``{'method': 'RK45'}`` at
SciPy's default rtol = 1e-3, atol = 1e-6; we pass :data:`INTEGRATOR`), R(q) inside the
right-hand side is SciPy's ``Rotation.from_quat`` (which normalises q), q is renormalised
after the step and the rotor speeds are clipped to [min, max] again (after the motor
noise, 0 here). With ``aero=False`` the frame drag (c_Dx/y/z), rotor drag (k_d, k_z),
flapping (k_flap) and translational lift (k_h) are skipped; we set them to 0 as well.

Mapping to our plant (``safeyaw.sim.plant``, ``safeyaw.sim.crazyflie``)
----------------------------------------------------------------------
- Frames: both world z up with g = 9.81 m/s^2, body x forward, y left, z up; both
  quaternions are Hamilton, body to world, omega in the body frame. Only the storage order
  differs: ours [w, x, y, z], RotorPy's [x, y, z, w].
- Rotors: RotorPy's Crazyflie puts r1 at (+a, +a) (front left), r2 (+a, -a), r3 (-a, -a),
  r4 (-a, +a) with ``rotor_directions`` [+1, -1, +1, -1] (yaw torque +d_i k_m w_i^2).
  Ours: M1 (+a, -a) -kappa, M2 (-a, -a) +kappa, M3 (-a, +a) -kappa, M4 (+a, +a) +kappa.
  So r1, r2, r3, r4 = M4, M1, M2, M3 (:data:`OURS_OF_ROTORPY`), positions and yaw signs
  both: the geometry is kept, only the numbering differs.
- Thrust coefficient: k_eta = ``CrazyflieParams.rotor_thrust_coeff_n_s2`` (2.3e-8
  N/(rad/s)^2, RotorPy's Crazyflie value), k_m = kappa k_eta (so k_m / k_eta is our
  thrust-to-torque ratio), rotor_speed_max = sqrt(thrust_max_n / k_eta), rotor_speed_min
  = 0, and a motor force F maps to w = sqrt(clip(F, 0, F_max) / k_eta). The value of
  k_eta cancels out of the dynamics: thrust k_eta w^2 with w lagging sqrt(F_cmd / k_eta)
  is sqrt(F) lagging sqrt(F_cmd).
- Motor lag: RotorPy lags the ROTOR SPEED with tau_m; our ``motor_model="rotor_speed"``
  is the same model (sqrt(F) follows the exact first-order lag of sqrt of the clipped
  command), ``motor_model="thrust"`` lags the thrust itself (a different plant).
"""

from __future__ import annotations

import math

import numpy as np
from rotorpy.vehicles import crazyflie_params as rp_crazyflie
from rotorpy.vehicles.multirotor import Multirotor

from safeyaw.sim.crazyflie import CrazyflieParams

#: Our motor index (0 = M1) of RotorPy's rotors r1..r4.
OURS_OF_ROTORPY = (3, 0, 1, 2)
#: RotorPy's rotor index of our motors M1..M4 (the inverse permutation).
ROTORPY_OF_OURS = (1, 2, 3, 0)
#: DOP853 (8th order) at rtol = 1e-12 / atol = 1e-13 instead of SciPy's default RK45 at
#: 1e-3 / 1e-6. Over a 1-2 ms step it takes ONE step (14 right-hand sides: 12 stages and 2
#: for the initial step size), whose relative truncation error is of order
#: (h lambda)^9 / 9! with lambda = max(1 / tau_m, |omega|): 3e-15 at h lambda = 0.1
#: (h = 2 ms, |omega| = 50 rad/s), at the level of rounding.
INTEGRATOR = {"method": "DOP853", "rtol": 1e-12, "atol": 1e-13}


def quad_params(params: CrazyflieParams) -> dict:
    """RotorPy ``quad_params`` of our vehicle.

    RotorPy's own Crazyflie rotor layout and spin directions
    (``rotorpy.vehicles.crazyflie_params.quad_params``: ``rotor_pos`` directions,
    ``rotor_directions``) with our arm length; our mass, inertia, thrust-to-torque ratio
    (k_m = kappa k_eta), motor time constant and thrust limit; aerodynamics and motor noise
    off. The numbering is RotorPy's, so :data:`OURS_OF_ROTORPY` is a claim the tests check,
    not something built in here.
    """
    k_eta = params.rotor_thrust_coeff_n_s2
    rotor_pos = {
        name: params.arm_m * np.asarray(r, dtype=float) / np.linalg.norm(r)
        for name, r in rp_crazyflie.quad_params["rotor_pos"].items()
    }
    return {
        "mass": params.mass_kg,
        "Ixx": params.inertia_xx_kg_m2,
        "Iyy": params.inertia_yy_kg_m2,
        "Izz": params.inertia_zz_kg_m2,
        "Ixy": 0.0,
        "Iyz": 0.0,
        "Ixz": 0.0,
        "num_rotors": 4,
        "rotor_pos": rotor_pos,
        "rotor_directions": np.array(rp_crazyflie.quad_params["rotor_directions"], dtype=float),
        "rI": np.zeros(3),
        "c_Dx": 0.0,
        "c_Dy": 0.0,
        "c_Dz": 0.0,
        "k_eta": k_eta,
        "k_m": params.thrust_to_torque_m * k_eta,
        "k_d": 0.0,
        "k_z": 0.0,
        "k_h": 0.0,
        "k_flap": 0.0,
        "tau_m": params.motor_tau_s,
        "rotor_speed_min": 0.0,
        "rotor_speed_max": math.sqrt(params.thrust_max_n / k_eta),
        "motor_noise_std": 0.0,
    }


def make_multirotor(params: CrazyflieParams, integrator: dict | None = None) -> Multirotor:
    """A RotorPy ``Multirotor`` of our vehicle, commanded by motor speeds, aero off."""
    return Multirotor(
        quad_params(params),
        control_abstraction="cmd_motor_speeds",
        aero=False,
        enable_ground=False,
        integrator_kwargs=dict(INTEGRATOR if integrator is None else integrator),
    )


def to_rotorpy(state, k_eta: float) -> dict:
    """Our 17-state (p, v, q [w, x, y, z], omega, F1..F4) as a RotorPy state dict."""
    s = np.asarray(state, dtype=float)
    forces = np.clip(s[13:17], 0.0, None)
    return {
        "x": s[0:3].copy(),
        "v": s[3:6].copy(),
        "q": np.array([s[7], s[8], s[9], s[6]]),
        "w": s[10:13].copy(),
        "wind": np.zeros(3),
        "rotor_speeds": np.sqrt(forces[list(OURS_OF_ROTORPY)] / k_eta),
    }


def from_rotorpy(state: dict, k_eta: float) -> np.ndarray:
    """A RotorPy state dict as our 17-state; motor thrusts k_eta w^2 in our order M1..M4."""
    q = state["q"]
    w = np.asarray(state["rotor_speeds"], dtype=float)
    return np.concatenate(
        [
            state["x"],
            state["v"],
            [q[3], q[0], q[1], q[2]],
            state["w"],
            k_eta * w[list(ROTORPY_OF_OURS)] ** 2,
        ]
    )


def motor_speeds(forces_n, params: CrazyflieParams) -> np.ndarray:
    """RotorPy ``cmd_motor_speeds`` (rad/s, r1..r4) of our motor commands F1..F4 (N)."""
    f = np.clip(np.asarray(forces_n, dtype=float), 0.0, params.thrust_max_n)
    return np.sqrt(f[list(OURS_OF_ROTORPY)] / params.rotor_thrust_coeff_n_s2)


class RotorpyPlant:
    """RotorPy flying our vehicle, with our plant's units and motor numbering.

    The RotorPy state dict is kept between steps (converted only for reading), so the
    twin's arithmetic is RotorPy's own: ``reset(state17)``, then ``step(F_cmd, t_step)``
    returns our 17-state after ``t_step`` s with the motor commands (N, M1..M4) held.
    """

    def __init__(self, params: CrazyflieParams, integrator: dict | None = None) -> None:
        self.params = params
        self.k_eta = params.rotor_thrust_coeff_n_s2
        self.vehicle = make_multirotor(params, integrator)
        self._state: dict | None = None

    def reset(self, state) -> np.ndarray:
        """Start from our 17-state (motor thrusts become rotor speeds sqrt(F / k_eta))."""
        self._state = to_rotorpy(state, self.k_eta)
        return self.state

    @property
    def state(self) -> np.ndarray:
        """The current state as our 17-state."""
        if self._state is None:
            raise RuntimeError("call reset(state) first")
        return from_rotorpy(self._state, self.k_eta)

    def step(self, motor_cmd_n, t_step: float) -> np.ndarray:
        """Advance by ``t_step`` s holding the motor commands; returns the new 17-state."""
        if self._state is None:
            raise RuntimeError("call reset(state) first")
        control = {"cmd_motor_speeds": motor_speeds(motor_cmd_n, self.params)}
        self._state = self.vehicle.step(self._state, control, t_step)
        return self.state
