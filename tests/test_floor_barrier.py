"""The floor barrier (ours; docs/controller.md, "Floor barrier"): eq. CBF on B = z - z_floor
bounds mu_z from below, never above the nominal mu_d,z.

References: the bound's closed form, written here from the rule; the C step against the
float64 reference (``safeyaw.reference.controller``) on states where the bound is active;
and the simulated Crazyflie (RK4 plant, rotor lag) under an obstacle that descends onto
it, where the paper's filter dodges downward into the floor (negative control).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

import safeyaw.core as core
import safeyaw.reference as ref
from safeyaw.core.controller import Controller
from safeyaw.errors import Status
from safeyaw.reference.controller import (
    ControllerParams,
    ControllerState,
    Obstacles,
    Setpoint,
    VehicleState,
    YawMethod,
    floor_bound,
)


def f32(x):
    return np.asarray(x, dtype=np.float32).astype(float)


@pytest.mark.parametrize(
    ("z", "v_z", "mu_d_z", "expected"),
    [
        # -(2 zeta w v_z + w^2 (z - 0.3)) with zeta = 1, w = 2: 4 (0.3 - z) - 4 v_z
        (1.0, 0.0, 1.0, -2.8),  # at the flight height: just inside the box
        (0.5, -0.5, 1.5, 1.2),  # sinking towards the floor: a climb is required
        (0.5, -0.5, 0.4, 0.4),  # ... but never more than the nominal asks (a landing)
        (0.1, -1.0, 5.0, 2.0),  # ... and never above the box's top
        (2.0, 0.5, 0.0, -3.0),  # high and climbing: the box's bottom
    ],
)
def test_bound_closed_form(z, v_z, mu_d_z, expected):
    assert floor_bound(z, v_z, mu_d_z, -3.0, 2.0, ControllerParams()) == pytest.approx(expected)


def _low_case(rng):
    """Near the floor, often sinking, one to three obstacles above pressing down."""
    r = np.r_[rng.uniform(-1, 1, 2), rng.uniform(0.2, 0.9)]
    vehicle = VehicleState(
        r_m=f32(r), v_m_s=f32(np.r_[rng.normal(0, 0.3, 2), rng.uniform(-1, 0.3)])
    )
    setpoint = Setpoint(r_d_m=f32(r + rng.normal(0, 0.3, 3)))
    n = int(rng.integers(1, 4))
    above = r + np.c_[rng.normal(0, 0.1, (n, 2)), rng.uniform(0.3, 0.8, n)]
    obstacles = Obstacles(
        position_m=f32(above),
        velocity_m_s=f32(np.c_[np.zeros((n, 2)), -rng.uniform(0, 1, n)]),
        radius_m=f32(rng.uniform(0.05, 0.15, n)),
        tau_s=f32(rng.uniform(0, 0.2, n)),
    )
    state = ControllerState(mu_prev_m_s2=f32(rng.uniform(-2, 2, 3)))
    return vehicle, setpoint, obstacles, state


def test_c_matches_reference_where_the_bound_is_active():
    """400 steps near the floor, fixed yaw: status, flags and mu as the reference (feasible
    QPs within 1e-5 of max(|mu|, 1)); the bound holds and is active in many of them."""
    rng = np.random.default_rng(20261222)
    params = ControllerParams(yaw_method=YawMethod.FIXED)
    active = feasible = 0
    for i in range(400):
        vehicle, setpoint, obstacles, state = _low_case(rng)
        r = ref.controller_step(vehicle, setpoint, obstacles, 0.5, state, params)
        c = core.controller_step(vehicle, setpoint, obstacles, 0.5, state, params)
        assert c.status == r.status and c.diag.qp_status == r.diag.qp_status, i
        assert c.diag.flags == r.diag.flags, i
        scale = max(float(np.max(np.abs(r.mu_m_s2))), 1.0)
        err = float(np.max(np.abs(np.asarray(c.mu_m_s2) - r.mu_m_s2))) / scale
        assert err <= (1e-5 if r.diag.qp_status == Status.OK else 1e-2), (i, err)
        lo = floor_bound(vehicle.r_m[2], vehicle.v_m_s[2], r.mu_d_m_s2[2], -3.0, 2.0, params)
        assert c.mu_m_s2[2] >= lo - 1e-4 * scale, i
        if r.diag.qp_status == Status.OK:
            feasible += 1
            active += abs(r.mu_m_s2[2] - lo) < 1e-6 and lo > -3.0
    assert feasible > 200 and active > 40, (feasible, active)  # measured: see the print
    print(f"\nfeasible {feasible}, bound active {active} of 400")


def _descending_obstacle(params: ControllerParams, seconds: float = 4.0) -> float:
    """The C controller on the simulated Crazyflie hovering at 0.6 m while an obstacle
    (r = 0.1 m) comes down on it from 1.0 m above at 0.5 m/s and stops at 0.45 m. Returns
    the lowest altitude [m] (0 if it hit the floor)."""
    from safeyaw.reference.control import MixerParams
    from safeyaw.sim.closed_loop import GROUND_Z_M
    from safeyaw.sim.crazyflie import CRAZYFLIE_21
    from safeyaw.sim.plant import OMEGA, POS, QUAT, VEL, Plant

    mixer = MixerParams(
        arm_m=CRAZYFLIE_21.arm_m,
        thrust_to_torque_m=CRAZYFLIE_21.thrust_to_torque_m,
        thrust_max_n=CRAZYFLIE_21.thrust_max_n,
    )
    ctl = Controller(replace(params, mixer=mixer, yaw_method=YawMethod.FIXED))
    plant = Plant()
    state = plant.hover_state((0.0, 0.0, 0.6))
    sp = Setpoint(r_d_m=[0.0, 0.0, 0.6])
    z_min = math.inf
    for k in range(int(seconds * 500)):
        t = 0.002 * k
        z_obs = max(1.6 - 0.5 * t, 0.45)
        obs = Obstacles(
            position_m=[[0.0, 0.03, z_obs]],
            velocity_m_s=[[0.0, 0.0, -0.5 if z_obs > 0.45 else 0.0]],
            radius_m=[0.1],
            tau_s=[0.0],
        )
        vehicle = VehicleState(
            r_m=state[POS], v_m_s=state[VEL], q=state[QUAT], w_rad_s=state[OMEGA]
        )
        state = plant.step(state, ctl.step(vehicle, sp, obs, t).motor_force_n, n_steps=2)
        z_min = min(z_min, float(state[POS][2]))
        if state[POS][2] <= GROUND_Z_M:
            return 0.0
    return z_min


@pytest.mark.slow
def test_an_obstacle_from_above_does_not_push_the_vehicle_into_the_floor():
    z_on = _descending_obstacle(ControllerParams())
    z_off = _descending_obstacle(ControllerParams(cbf_floor=False))
    print(f"\nlowest altitude: floor barrier {z_on:.3f} m, without {z_off:.3f} m")
    assert z_on > 0.25  # the barrier's height is 0.3 m
    assert z_off < 0.2  # the paper's filter dodges downward, towards the floor
