"""Physics checks of the quadrotor plant (safeyaw.sim.plant) against closed-form mechanics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from safeyaw.sim.crazyflie import (
    CRAZYFLIE_21,
    GRAVITY_M_S2,
    CrazyflieParams,
    allocation_matrix,
    motor_forces_from_wrench,
    wrench_from_motor_forces,
)
from safeyaw.sim.plant import (
    MOTORS,
    OMEGA,
    POS,
    QUAT,
    VEL,
    Plant,
    angular_momentum_world,
    make_state,
    quat_from_yaw,
    quat_multiply,
    rotation_matrix,
    rotational_energy,
    step,
    step_batch,
    yaw_from_quat,
    yaw_from_quats,
)

P = CRAZYFLIE_21
DT = 1e-3


def run(state, cmd, n, params=P, dt=DT):
    for _ in range(n):
        state = step(state, cmd, dt, params)
    return state


def test_yaw_of_quaternions_is_the_heading_of_body_x():
    """Reference: the rotation matrix's first column (R e_x), projected on the plane."""
    rng = np.random.default_rng(3)
    q = rng.normal(size=(50, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    expected = [math.atan2(rotation_matrix(qi)[1, 0], rotation_matrix(qi)[0, 0]) for qi in q]
    np.testing.assert_allclose(yaw_from_quats(q), expected, atol=1e-12)
    assert [yaw_from_quat(qi) for qi in q] == list(yaw_from_quats(q))
    assert isinstance(yaw_from_quat(q[0]), float)


def test_hover_equilibrium_holds_position_and_attitude():
    """Newton: four motors at m g / 4 balance gravity and, by symmetry, give zero torque."""
    plant = Plant()
    yaw = 0.7
    s0 = plant.hover_state(position_m=(0.3, -0.2, 1.0), yaw_rad=yaw)
    hover = [P.hover_thrust_per_motor_n] * 4
    s = run(s0, hover, 5000)  # 5 s
    np.testing.assert_allclose(s[POS], s0[POS], atol=1e-9)
    np.testing.assert_allclose(s[VEL], 0.0, atol=1e-9)
    np.testing.assert_allclose(s[QUAT], s0[QUAT], atol=1e-12)
    np.testing.assert_allclose(s[OMEGA], 0.0, atol=1e-12)
    np.testing.assert_allclose(s[MOTORS], hover, rtol=1e-12)
    assert yaw_from_quat(s[QUAT]) == pytest.approx(yaw, abs=1e-12)


def test_hover_thrust_is_not_trivially_balanced():
    """Control check for the hover test: 1 % less thrust sinks as z = z0 - (0.01 g) t^2 / 2."""
    f = 0.99 * P.hover_thrust_per_motor_n
    s0 = make_state((0, 0, 1.0), motor_forces_n=[f] * 4)
    s = run(s0, [f] * 4, 1000)
    assert s[2] == pytest.approx(1.0 - 0.5 * 0.01 * GRAVITY_M_S2 * 1.0**2, abs=1e-9)


def test_free_fall_matches_ballistic_parabola():
    """Zero thrust: z(t) = z0 + vz0 t - g t^2 / 2, x(t) = x0 + vx0 t (RK4 is exact on these)."""
    s0 = make_state((1.0, 2.0, 10.0), velocity_m_s=(0.5, -0.25, 1.0))
    t = 1.5
    s = run(s0, [0.0] * 4, 1500)
    expected = [1.0 + 0.5 * t, 2.0 - 0.25 * t, 10.0 + 1.0 * t - 0.5 * GRAVITY_M_S2 * t * t]
    np.testing.assert_allclose(s[POS], expected, atol=1e-10)
    np.testing.assert_allclose(s[VEL], [0.5, -0.25, 1.0 - GRAVITY_M_S2 * t], atol=1e-10)
    np.testing.assert_allclose(s[QUAT], [1, 0, 0, 0], atol=1e-14)


THRUST_LAG = CrazyflieParams(motor_model="thrust")
ROTOR_LAG = CrazyflieParams(motor_model="rotor_speed")


def test_motor_spin_down_in_free_fall():
    """Motors at hover commanded to 0. Thrust lag: F = F0 exp(-t/tau). Rotor-speed lag:
    w = w0 exp(-t/tau), so F = k w^2 = F0 exp(-2t/tau), a thrust lag of tau/2. Integrating
    the thrust twice with time constant T: z(t) = z0 + (4 F0 / m)(T t - T^2 (1 - exp(-t/T)))
    - g t^2 / 2."""
    f0 = P.hover_thrust_per_motor_n
    s0 = make_state((0, 0, 5.0), motor_forces_n=[f0] * 4)
    t = 0.5
    for params, tc in ((THRUST_LAG, P.motor_tau_s), (ROTOR_LAG, 0.5 * P.motor_tau_s)):
        s = run(s0, [0.0] * 4, 500, params)
        z = 5.0 + 4 * f0 / P.mass_kg * (tc * t - tc**2 * (1 - math.exp(-t / tc)))
        z -= 0.5 * GRAVITY_M_S2 * t * t
        assert s[2] == pytest.approx(z, abs=1e-9)
        np.testing.assert_allclose(s[MOTORS], f0 * math.exp(-t / tc), rtol=1e-12)


@pytest.mark.parametrize(
    "omega0",
    [
        (3.0, -2.0, 5.0),  # generic tumble
        (0.01, 6.0, 0.01),  # near the intermediate axis (y): the Dzhanibekov flip
    ],
)
def test_torque_free_rotation_conserves_momentum_and_energy(omega0):
    """Euler's equations with tau = 0: world-frame angular momentum R J omega and the kinetic
    energy omega^T J omega / 2 are invariants. Thrust is zero, so gravity exerts no torque."""
    s0 = make_state((0, 0, 0), quaternion=(0.9, 0.1, -0.3, 0.2), omega_rad_s=omega0)
    l0 = angular_momentum_world(s0)
    e0 = rotational_energy(s0)
    s = s0
    omega_min = np.array(omega0, float)
    omega_max = np.array(omega0, float)
    for _ in range(20):  # 20 x 500 steps = 10 s
        s = run(s, [0.0] * 4, 500)
        np.testing.assert_allclose(
            angular_momentum_world(s), l0, rtol=0, atol=1e-8 * np.linalg.norm(l0)
        )
        assert rotational_energy(s) == pytest.approx(e0, rel=1e-8)
        assert np.linalg.norm(s[QUAT]) == pytest.approx(1.0, abs=1e-13)
        omega_min = np.minimum(omega_min, s[OMEGA])
        omega_max = np.maximum(omega_max, s[OMEGA])
    # The body rates really vary (the invariants are not trivially constant).
    assert np.max(omega_max - omega_min) > 0.5


def test_quaternion_norm_stays_one_under_torque():
    """Renormalisation after each step keeps |q| = 1 through a long, torqued manoeuvre."""
    s = make_state((0, 0, 1), motor_forces_n=[P.hover_thrust_per_motor_n] * 4)
    cmd = np.array([0.06, 0.08, 0.07, 0.09])
    for _ in range(10):
        s = run(s, cmd, 300)
        assert abs(np.linalg.norm(s[QUAT]) - 1.0) < 1e-13
    assert np.linalg.norm(s[OMEGA]) > 1.0


def test_motor_lag_step_response_reaches_63_percent_at_tau():
    """First-order lag from rest to command c. Thrust lag: F(t) = c (1 - exp(-t/tau)), 63.2 %
    of the step at t = tau. Rotor-speed lag: w(t) = w_c (1 - exp(-t/tau)), so F = c (1 -
    exp(-t/tau))^2: 63.2 % of the rotor speed and 40.0 % of the thrust at t = tau."""
    c = 0.1
    for model, power in (("thrust", 1), ("rotor_speed", 2)):
        params = CrazyflieParams(motor_tau_s=0.05, motor_model=model)  # 50 steps of 1 ms
        s = run(make_state((0, 0, 1)), [c] * 4, 50, params)
        np.testing.assert_allclose(s[MOTORS], c * (1 - math.exp(-1.0)) ** power, rtol=1e-12)
        assert (s[13] / c) ** (1 / power) == pytest.approx(0.632, abs=1e-3)
        s = run(s, [c] * 4, 250, params)  # 6 tau in total
        assert s[13] == pytest.approx(c * (1 - math.exp(-6.0)) ** power, rel=1e-12)


def test_rotor_speed_lag_rises_slower_than_it_falls():
    """The asymmetry that separates the two models. With w lagged, a rise from 0 to F_max
    reaches F_max / 2 when w reaches w_max / sqrt 2 (71 %): t = tau ln(1 / (1 - 1/sqrt 2))
    = 1.23 tau; a fall from F_max to 0 reaches it when w has lost 29 %: t = tau ln(2) / 2
    = 0.35 tau. With the thrust lag both take tau ln 2 = 0.69 tau. (1 ms steps; the
    tolerance is the thrust's change over half a step.)"""
    fmax = P.thrust_max_n
    tau = 0.1
    cases = (
        ("rotor_speed", math.log(1.0 / (1.0 - 1.0 / math.sqrt(2.0))), 0.5 * math.log(2.0)),
        ("thrust", math.log(2.0), math.log(2.0)),
    )
    for model, n_up, n_down in cases:
        params = CrazyflieParams(motor_tau_s=tau, motor_model=model)
        up = run(make_state((0, 0, 1)), [fmax] * 4, round(1000 * n_up * tau), params)
        down = run(make_state((0, 0, 1), motor_forces_n=[fmax] * 4), [0.0] * 4,
                   round(1000 * n_down * tau), params)  # fmt: skip
        assert up[13] == pytest.approx(0.5 * fmax, rel=1e-2), model
        assert down[13] == pytest.approx(0.5 * fmax, rel=1e-2), model


def test_thrust_limits_clip_commands():
    """Commands outside [0, THRUST_MAX] act as the nearest limit; forces never leave it."""
    s = make_state((0, 0, 1), motor_forces_n=[0.05] * 4)
    over = [1.0, -1.0, 10.0, -0.5]
    for _ in range(10):
        s = run(s, over, 100)
        assert np.all(s[MOTORS] >= 0.0)
        assert np.all(s[MOTORS] <= P.thrust_max_n)
    np.testing.assert_allclose(s[MOTORS][[0, 2]], P.thrust_max_n, rtol=1e-5)
    np.testing.assert_allclose(s[MOTORS][[1, 3]], 0.0, atol=1e-7)
    clipped = run(
        make_state((0, 0, 1), motor_forces_n=[0.05] * 4),
        [P.thrust_max_n, 0, P.thrust_max_n, 0],
        1000,
    )
    np.testing.assert_allclose(s, clipped, atol=1e-12)


def test_non_finite_command_raises():
    s = make_state()
    with pytest.raises(ValueError, match="finite"):
        step(s, [0.0, math.nan, 0.0, 0.0])
    with pytest.raises(ValueError, match="finite"):
        step_batch(s[None, :], np.array([[0.0, 0.0, math.inf, 0.0]]))
    with pytest.raises(ValueError, match="dt_s"):
        step(s, [0.0] * 4, dt_s=0.01)


def test_allocation_matches_lever_arms_and_spin_directions():
    """Each motor's torque is r_i x [0, 0, F] plus the yaw reaction -/+ kappa F (M1 CCW,
    M2 CW, M3 CCW, M4 CW), for the documented positions M1 front-right ... M4 front-left."""
    a = P.arm_m / math.sqrt(2)
    positions = {0: (a, -a), 1: (-a, -a), 2: (-a, a), 3: (a, a)}
    yaw = {0: -1.0, 1: 1.0, 2: -1.0, 3: 1.0}
    for i, (x, y) in positions.items():
        f = np.zeros(4)
        f[i] = 0.1
        thrust, torque = wrench_from_motor_forces(f)
        expected = np.cross([x, y, 0.0], [0.0, 0.0, 0.1])
        expected[2] = yaw[i] * P.thrust_to_torque_m * 0.1
        assert thrust == pytest.approx(0.1)
        np.testing.assert_allclose(torque, expected, atol=1e-15)
    np.testing.assert_allclose(P.motor_positions_m[:, :2], [positions[i] for i in range(4)])
    # The mixer inverts the allocation.
    forces = motor_forces_from_wrench(0.3, [1e-3, -2e-3, 1e-4])
    thrust, torque = wrench_from_motor_forces(forces)
    assert thrust == pytest.approx(0.3)
    np.testing.assert_allclose(torque, [1e-3, -2e-3, 1e-4], atol=1e-15)
    assert np.linalg.matrix_rank(allocation_matrix()) == 4


def test_differential_thrust_rotates_the_right_way():
    """Left motors (M3, M4) stronger -> +x torque -> roll rate > 0; and +tau_z -> yaw left."""
    f = P.hover_thrust_per_motor_n
    s0 = make_state((0, 0, 1), motor_forces_n=[f] * 4)
    s = run(s0, [f - 0.01, f - 0.01, f + 0.01, f + 0.01], 50)
    assert s[10] > 0.1 and abs(s[11]) < 1e-9 * abs(s[10]) + 1e-12
    s = run(s0, [f - 0.01, f + 0.01, f - 0.01, f + 0.01], 200)
    assert s[12] > 0 and yaw_from_quat(s[QUAT]) > 0


def test_quaternion_convention_scalar_first_body_to_world():
    """q = [w, x, y, z] rotates body vectors into the world; the camera yaw is that of R e_x."""
    psi = 2.0
    q = quat_from_yaw(psi)
    np.testing.assert_allclose(
        rotation_matrix(q) @ [1, 0, 0], [math.cos(psi), math.sin(psi), 0], atol=1e-15
    )
    assert yaw_from_quat(q) == pytest.approx(psi)
    # v_world = q (x) [0, v] (x) q*, consistent with rotation_matrix.
    q = np.array([0.8, 0.2, -0.4, 0.4])
    q /= np.linalg.norm(q)
    v = np.array([0.3, -1.0, 2.0])
    qc = q * [1, -1, -1, -1]
    np.testing.assert_allclose(
        quat_multiply(quat_multiply(q, [0, *v]), qc)[1:], rotation_matrix(q) @ v
    )
    # Constant body yaw rate integrates to yaw = omega_z t.
    s = make_state((0, 0, 0), omega_rad_s=(0, 0, 0.5))
    s = run(s, [0.0] * 4, 1000)
    assert yaw_from_quat(s[QUAT]) == pytest.approx(0.5, abs=1e-12)


def test_batch_step_equals_single_step_and_n_steps():
    rng = np.random.default_rng(3)
    states = np.array(
        [
            make_state(
                rng.normal(size=3),
                rng.normal(size=3),
                rng.normal(size=4),
                rng.normal(size=3),
                rng.uniform(0, 0.1, 4),
            )
            for _ in range(5)
        ]
    )
    cmds = rng.uniform(-0.02, 0.13, size=(5, 4))
    batched = step_batch(states, cmds)
    for i in range(5):
        np.testing.assert_allclose(batched[i], step(states[i], cmds[i]), rtol=1e-13, atol=1e-15)
    for other in (
        CrazyflieParams(rotor_drag_xy_kg_per_s=7.2e-3),
        CrazyflieParams(motor_model="rotor_speed"),
        CrazyflieParams(motor_model="thrust"),
    ):
        batched = step_batch(states, cmds, params=other)
        for i in range(5):
            np.testing.assert_allclose(
                batched[i], step(states[i], cmds[i], params=other), rtol=1e-13, atol=1e-15
            )
    two = step(states[0], cmds[0], n_steps=2)
    np.testing.assert_allclose(two, step(step(states[0], cmds[0]), cmds[0]), rtol=1e-14, atol=1e-16)


def test_rotor_drag_decelerates_horizontal_motion():
    """Linear drag c v on body-horizontal velocity at hover: v(t) = v0 exp(-c t / m)."""
    c = 7.2e-3
    params = CrazyflieParams(rotor_drag_xy_kg_per_s=c)
    f = params.hover_thrust_per_motor_n
    s0 = make_state(
        (0, 0, 1),
        velocity_m_s=(1.0, 0.0, 0.0),
        quaternion=quat_from_yaw(0.4),
        motor_forces_n=[f] * 4,
    )
    s = run(s0, [f] * 4, 1000, params)
    assert s[3] == pytest.approx(math.exp(-c / params.mass_kg * 1.0), rel=1e-9)
    assert abs(s[4]) < 1e-12 and abs(s[5]) < 1e-9


def test_params_validation_names_field_and_range():
    with pytest.raises(ValueError, match=r"vehicle\.mass_kg must be in \(0\.01, 0\.1\]"):
        CrazyflieParams(mass_kg=1.0)
    with pytest.raises(ValueError, match="triangle"):
        CrazyflieParams(inertia_zz_kg_m2=1e-4)
    assert P.thrust_to_weight == pytest.approx(4 * 0.12 / (0.029 * 9.81))
