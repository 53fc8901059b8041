"""The attitude law against the motors' lag: swings of mu between box corners must not bring
the vehicle down (docs/controller.md, "Attitude gains").

The crash this guards against (docs/simulator.md, "Crashes"): with the rotor-speed lag
(72 ms) and k_q = 800 on roll and pitch the attitude loop's damping is 0.07; an infeasible
QP's fallback swings mu between box corners, the tilt rings, the mixer saturates with its
collective lowered, and the vehicle falls although mu_z asks to climb. Here the same
excitation comes from the setpoint: with the safety filter off, a setpoint jumping between
corners 1.5 m away (and 0.5 m up or down) drives mu to the box corners; the plant is the
simulator's (RK4, rotor-speed lag), the controller the C core. Negative control: the old
roll/pitch gains fall in some of the same schedules.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from safeyaw.core.controller import Controller
from safeyaw.reference.controller import ControllerParams, Setpoint, VehicleState
from safeyaw.sim.closed_loop import GROUND_Z_M, controller_params
from safeyaw.sim.plant import list_stepper, make_state, quat_from_yaw
from safeyaw.sim.scenario import apply_overrides, load_scenario

CORNERS = [(1, 1, -1), (-1, -1, 1), (1, -1, -1), (-1, 1, 1)]
SCHEDULES = [(period, dz) for period in (0.05, 0.1, 0.2) for dz in (0.0, 0.5)]


def _swing(params: ControllerParams, period_s: float, dz_m: float) -> tuple[str | None, float]:
    """1.5 s of corner swings (a new corner every period_s), then 1.5 s back at hover.
    Returns the crash (or None) and the lowest altitude [m]."""
    sc = apply_overrides(load_scenario("sine"), ["obstacles.count=0"])
    ctl = Controller(replace(params, safety_filter=False))
    tim = sc.timing
    advance = list_stepper(sc.vehicle, tim.physics_dt_s, tim.physics_steps_per_control)
    home = np.array([5.0, 0.0, 1.0])
    hover = [sc.vehicle.hover_thrust_per_motor_n] * 4
    s = make_state(home, quaternion=quat_from_yaw(0.0), motor_forces_n=hover).tolist()
    z_min = math.inf
    for k in range(int(3.0 / tim.control_dt_s)):
        t = k * tim.control_dt_s
        if s[2] <= GROUND_Z_M:
            return "ground", z_min
        if s[7] ** 2 + s[8] ** 2 > 0.5:
            return "flipped", z_min
        z_min = min(z_min, s[2])
        c = CORNERS[int(t / period_s) % 4]
        r_d = home + np.array([1.5 * c[0], 1.5 * c[1], dz_m * c[2]]) if t < 1.5 else home
        veh = VehicleState(r_m=s[0:3], v_m_s=s[3:6], q=s[6:10], w_rad_s=s[10:13])
        sp = Setpoint(r_d_m=r_d, v_d_m_s=np.zeros(3), a_d_m_s2=np.zeros(3), yaw_d_rad=0.0)
        s = advance(s, ctl.step(veh, sp, None, t).motor_force_n.tolist())
    return None, z_min


def _params() -> ControllerParams:
    sc = apply_overrides(load_scenario("sine"), ["obstacles.count=0"])
    return controller_params(sc, "fixed")


@pytest.mark.parametrize(("period_s", "dz_m"), SCHEDULES)
def test_corner_swings_keep_the_altitude(period_s, dz_m):
    crash, z_min = _swing(_params(), period_s, dz_m)
    assert crash is None
    assert z_min > 0.8  # measured 0.89-1.0 m; the old gains reach the floor


def test_the_old_roll_pitch_gains_fall():
    p = _params()
    old = replace(p, attitude=replace(p.attitude, k_q_per_s2=800.0, k_w_per_s=40.0))
    crashes = [_swing(old, period, dz)[0] for period, dz in SCHEDULES]
    assert crashes.count("ground") >= 2  # measured 3 of 6
