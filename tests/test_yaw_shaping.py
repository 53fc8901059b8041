"""Yaw-reference shaping (controller.h step 4b, docs/controller.md "Yaw shaping").

References: the time-optimal closed form of a rate- and acceleration-limited double
integrator (rest to rest over Delta: Delta / W + W / A when Delta >= W^2 / A, else
2 sqrt(Delta / A)), the float64 reference :func:`safeyaw.reference.controller.shape_yaw`
(written from the docs) for the C core, and the Python plant for the closed-loop checks.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from safeyaw.core.controller import Controller
from safeyaw.core.controller import controller_step as core_step
from safeyaw.reference.controller import (
    ControllerParams,
    ControllerState,
    Setpoint,
    VehicleState,
    YawMethod,
    shape_yaw,
)
from safeyaw.reference.controller import controller_step as ref_step
from safeyaw.sim.closed_loop import GROUND_Z_M, controller_params
from safeyaw.sim.plant import list_stepper, make_state, quat_from_yaw
from safeyaw.sim.scenario import apply_overrides, load_scenario

W, A, DT = 2.5, 23.0, 0.002  # the defaults and the study's 500 Hz


def _run(psi_d, steps, psi=0.0, rate=0.0, w=W, a=A, dt=DT):
    out = []
    for _ in range(steps):
        psi, rate = shape_yaw(psi_d, psi, rate, dt, w, a)
        out.append((psi, rate))
    return np.array(out)


@pytest.mark.parametrize("delta", [0.01, 0.2, 0.5, 1.0, 2.0, 3.0])
def test_step_is_time_optimal_within_limits(delta):
    traj = _run(delta, 3000)
    psi, rate = traj[:, 0], traj[:, 1]
    assert np.all(np.abs(rate) <= W + 1e-12)  # rate limit
    assert np.all(np.abs(np.diff(np.concatenate([[0.0], rate]))) <= A * DT * (1 + 1e-9))
    # the braking curve is exact when the rate is a multiple of A dt; in between it can
    # pass the target by less than A dt^2 / 2 (2.3e-5 rad here) before settling on it
    assert np.all(psi <= delta + 0.5 * A * DT * DT)
    reached = int(np.argmax(np.abs(psi - delta) < 1e-9))
    assert abs(psi[reached] - delta) < 1e-9 and abs(rate[-1]) < 1e-12
    t_opt = delta / W + W / A if delta >= W * W / A else 2.0 * math.sqrt(delta / A)
    # the discrete law is at most a few steps slower than the continuous optimum
    assert t_opt <= (reached + 1) * DT <= t_opt + 4 * DT


def test_short_way_and_wrap():
    # from 3.0 to -3.0 rad the short way is +0.283 rad through pi
    traj = _run(-3.0, 1000, psi=3.0)
    assert np.all(traj[:60, 1] >= 0.0)
    assert traj[-1, 0] == pytest.approx(-3.0, abs=1e-9)
    assert np.all(np.abs(traj[:, 0]) <= math.pi)


def test_reversal_brakes_at_the_acceleration_limit():
    psi, rate = 0.0, W  # moving at full rate, target now behind
    traj = _run(-1.0, 2000, psi=psi, rate=rate)
    assert np.all(np.abs(np.diff(traj[:, 1])) <= A * DT * (1 + 1e-9))
    assert traj[-1, 0] == pytest.approx(-1.0, abs=1e-9)


def test_no_time_no_motion_and_long_gaps():
    assert shape_yaw(1.0, 0.2, 0.5, 0.0, W, A) == (0.2, 0.5)
    assert shape_yaw(1.0, 0.2, 0.5, -0.1, W, A) == (0.2, 0.5)
    # a 10 s gap counts as 0.1 s: the rate grows by A * 0.1 = 2.3 rad/s, the yaw by 0.23
    psi, rate = shape_yaw(3.0, 0.0, 0.0, 10.0, W, A)
    assert rate == pytest.approx(A * 0.1) and psi == pytest.approx(A * 0.1 * 0.1)


def _vehicle(rng):
    yaw = rng.uniform(-math.pi, math.pi)
    return VehicleState(
        r_m=rng.normal(0.0, 0.3, 3) + np.array([0.0, 0.0, 1.0]),
        v_m_s=rng.normal(0.0, 0.5, 3),
        q=quat_from_yaw(yaw),
        w_rad_s=rng.normal(0.0, 0.5, 3),
    )


# The shaping is the same code for every method; safety-aware-explore's psi_d matches the
# reference only to the H grid's accuracy (tests/test_explore.py), so it is left out here.
@pytest.mark.parametrize("method", [m for m in YawMethod if m != YawMethod.SAFETY_EXPLORE])
def test_core_matches_reference(method):
    """One step of the C core from random shaping states against the float64 reference."""
    rng = np.random.default_rng(14)
    params = ControllerParams(yaw_method=method)
    for _ in range(150):
        state = ControllerState(
            psi_prev_rad=rng.uniform(-math.pi, math.pi),
            psi_cmd_rad=rng.uniform(-math.pi, math.pi),
            yaw_rate_rad_s=rng.uniform(-3.0, 3.0),
            t_prev_s=1.0,
        )
        dt = float(rng.choice([0.002, 0.01, 0.2]))
        sp = Setpoint(
            r_d_m=[0.0, 0.0, 1.0],
            v_d_m_s=rng.normal(0.0, 0.5, 3),
            yaw_d_rad=rng.uniform(-3.0, 3.0),
        )
        veh = _vehicle(rng)
        c = core_step(veh, sp, None, 1.0 + dt, state=state, params=params)
        r = ref_step(veh, sp, None, 1.0 + dt, state=state, params=params)
        assert c.psi_d_rad == pytest.approx(r.psi_d_rad, abs=2e-6)
        gap = math.remainder(c.psi_cmd_rad - r.psi_cmd_rad, 2 * math.pi)
        assert abs(gap) < 5e-6
        assert c.yaw_rate_cmd_rad_s == pytest.approx(r.yaw_rate_cmd_rad_s, abs=5e-5)
        assert c.state.psi_cmd_rad == c.psi_cmd_rad and c.state.psi_prev_rad == c.psi_d_rad
        assert np.allclose(c.q_d, r.q_d, atol=5e-5)


@pytest.mark.parametrize("backend", ["core", "reference"])
def test_bad_shaping_params_and_state(backend):
    for name, value in (("yaw_rate_max_rad_s", 0.0), ("yaw_accel_max_rad_s2", 2e4)):
        with pytest.raises(ValueError, match=name):
            ControllerParams(**{name: value})
    with pytest.raises(ValueError, match="yaw_shaping"):
        ControllerParams(yaw_shaping=1)
    with pytest.raises(ValueError, match="yaw_rate_rad_s"):
        ControllerState(yaw_rate_rad_s=2e3)
    with pytest.raises(ValueError, match="psi_cmd_rad"):
        ControllerState(psi_cmd_rad=float("nan"))


def _fly_yaw_schedule(profile, yaw_at, shaping=True, duration_s=8.0):
    """The profile's reference flown with the fixed method and a setpoint yaw from
    ``yaw_at(k, rng)`` at every 500 Hz tick (no obstacles). Returns the crash or None,
    and the largest tilt (rad) and position error (m) seen."""
    sc = apply_overrides(load_scenario(profile), ["obstacles.count=0"])
    params = replace(controller_params(sc, "fixed"), yaw_shaping=shaping)
    ctl = Controller(params)
    tim = sc.timing
    n = int(duration_s / tim.control_dt_s)
    t = np.arange(n) * tim.control_dt_s
    rd, vd, ad = sc.reference.evaluate(t)
    advance = list_stepper(sc.vehicle, tim.physics_dt_s, tim.physics_steps_per_control)
    s = make_state(rd[0], quaternion=quat_from_yaw(0.0),
                   motor_forces_n=[sc.vehicle.hover_thrust_per_motor_n] * 4).tolist()  # fmt: skip
    rng = np.random.default_rng(3)
    tilt_max = err_max = 0.0
    for k in range(n):
        if s[2] <= GROUND_Z_M:
            return "ground", tilt_max, err_max
        if s[7] * s[7] + s[8] * s[8] > 0.5:
            return "flipped", tilt_max, err_max
        tilt_max = max(tilt_max, 2.0 * math.asin(min(1.0, math.hypot(s[7], s[8]))))
        err_max = max(err_max, float(np.linalg.norm(np.array(s[0:3]) - rd[k])))
        veh = VehicleState(r_m=s[0:3], v_m_s=s[3:6], q=s[6:10], w_rad_s=s[10:13])
        sp = Setpoint(r_d_m=rd[k], v_d_m_s=vd[k], a_d_m_s2=ad[k], yaw_d_rad=yaw_at(k, rng))
        out = ctl.step(veh, sp, None, float(t[k]))
        s = advance(s, out.motor_force_n.tolist())
    return None, tilt_max, err_max


def _flip_180(k, rng):
    return 0.0 if (k // 50) % 2 == 0 else math.pi  # 180 deg every 100 ms


def _random(k, rng):
    return float(rng.uniform(-math.pi, math.pi))  # a new yaw every 2 ms


@pytest.mark.parametrize("profile", ["infinity", "sine"])
@pytest.mark.parametrize("schedule", [_flip_180, _random], ids=["flip180", "random"])
def test_wild_yaw_references_never_crash(profile, schedule):
    crash, tilt, err = _fly_yaw_schedule(profile, schedule)
    assert crash is None
    assert tilt < math.radians(45.0)  # upright throughout
    # and on the reference: 3-6 cm here, where psi_d unshaped gives 19-21 cm (no crash:
    # the mixer scales yaw last, control.h)
    assert err < 0.1


@pytest.mark.parametrize("step", [core_step, ref_step], ids=["core", "reference"])
def test_first_step_holds_the_wrapped_state(step):
    # found by fuzz_controller_step: with dt = 0 the held psi_cmd must still be wrapped
    state = ControllerState(psi_prev_rad=0.0, psi_cmd_rad=5.0, yaw_rate_rad_s=1.0)
    veh = VehicleState(r_m=[0.0, 0.0, 1.0], v_m_s=[0.0, 0.0, 0.0])
    out = step(veh, Setpoint(r_d_m=[0.0, 0.0, 1.0]), None, 0.0, state=state)
    assert out.psi_cmd_rad == pytest.approx(5.0 - 2 * math.pi, abs=1e-6)
    assert out.yaw_rate_cmd_rad_s == 1.0
