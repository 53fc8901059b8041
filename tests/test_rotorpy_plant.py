"""RotorPy, an independent simulator, checks our plant and our controller (issue 12, item 4).

RotorPy's ``Multirotor`` is configured as our Crazyflie (``rotorpy_twin``: aero off, no
motor noise, our mass, inertia, arm, thrust-to-torque ratio, motor lag and thrust limit,
RotorPy's own rotor layout and numbering). It lags the rotor speed, so it is compared with
our plant at ``motor_model="rotor_speed"``, set explicitly (the default does not matter
here); ``motor_model="thrust"`` is flown too and its gap to RotorPy printed.

What the two plants still do differently, and so what the bounds are made of:

- our plant: classic RK4 at h = 1 ms with the motor lag solved exactly; its truncation
  error is estimated a posteriori by Richardson extrapolation, R = 16/15 |x_h - x_h/2|
  (RK4 is of order 4), from a second run of our plant at h/2;
- RotorPy: DOP853 at rtol = 1e-12, one step per command period (``rotorpy_twin.INTEGRATOR``):
  truncation error of order (h_c lambda)^9 / 9! per step, lambda = max(1 / tau_m, |omega|);
- both: float64 rounding in different operation orders (RotorPy's R(q) from a normalised
  q, its q renormalised after each step; its rotor speeds, our thrusts), a few eps per
  operation and step;
- in closed loop: the C controller rounds its inputs to float32, so two plants whose states
  differ by far less than a float32 ulp can still feed it inputs one ulp apart; the bound
  takes the loop's response to a one-ulp shift of every input (D), computed on our plant.

Open loop: bound = 2 R + N eta S (:func:`_rounding_floor`); closed loop: B = 2 (D + R) +
N eta S. Both are computed from our plant alone, never from RotorPy's result.

Run time: 35-45 s on the 2-core development machine, most of it RotorPy's
``solve_ivp`` (about 2 ms per step, 6,000 steps) and the 10 s infinity flights.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

pytest.importorskip(
    "rotorpy", reason="rotorpy (pip install rotorpy) is the independent plant these tests fly"
)

from rotorpy.vehicles import crazyflie_params as rp_crazyflie

from rotorpy_twin import OURS_OF_ROTORPY, RotorpyPlant, make_multirotor, motor_speeds
from safeyaw.core.controller import Controller
from safeyaw.reference.controller import Setpoint, VehicleState
from safeyaw.sim.closed_loop import FlightOptions, controller_params, fly
from safeyaw.sim.crazyflie import (
    CRAZYFLIE_21,
    GRAVITY_M_S2,
    allocation_matrix,
    wrench_from_motor_forces,
)
from safeyaw.sim.obstacles import ObstacleSet
from safeyaw.sim.plant import Plant, list_stepper, make_state, quat_from_yaw
from safeyaw.sim.scenario import apply_overrides, load_scenario

P_RS = replace(CRAZYFLIE_21, motor_model="rotor_speed")
P_TH = replace(CRAZYFLIE_21, motor_model="thrust")
HOVER_N = CRAZYFLIE_21.hover_thrust_per_motor_n
F_MAX_N = CRAZYFLIE_21.thrust_max_n

#: Command period of every comparison (the controller's 500 Hz): RotorPy takes one
#: ``step`` of it, our plant two RK4 steps of H_S (four of H_S / 2 for Richardson).
CMD_DT_S = 2e-3
H_S = 1e-3
EPS = float(np.finfo(float).eps)
#: Rounding per step and state component of the two plants together, in eps: a
#: deliberately generous count of the correctly rounded operations between one state
#: component and the next (a handful per RK4 stage or DOP853 stage sum, each plant).
ROUNDING_EPS_PER_STEP = 16.0
GROUPS = ("p", "v", "att", "w", "F")


# ------------------------------------------------------------------ helpers


def _gaps(a: np.ndarray, b: np.ndarray) -> dict[str, np.ndarray]:
    """Per-sample gaps of two (n, 17) trajectories: |dp| m, |dv| m/s, the attitude angle
    between them rad, |d omega| rad/s, max |dF| N."""
    qa, qb = a[:, 6:10], b[:, 6:10]
    wa, va, wb, vb = qa[:, :1], qa[:, 1:], qb[:, :1], qb[:, 1:]
    vec = wa * vb - wb * va - np.cross(va, vb)  # vector part of conj(qa) (x) qb
    scal = np.sum(qa * qb, axis=1)
    return {
        "p": np.linalg.norm(a[:, 0:3] - b[:, 0:3], axis=1),
        "v": np.linalg.norm(a[:, 3:6] - b[:, 3:6], axis=1),
        "att": 2.0 * np.arctan2(np.linalg.norm(vec, axis=1), np.abs(scal)),
        "w": np.linalg.norm(a[:, 10:13] - b[:, 10:13], axis=1),
        "F": np.abs(a[:, 13:17] - b[:, 13:17]).max(axis=1),
    }


def _richardson(x_h: np.ndarray, x_h2: np.ndarray) -> dict[str, float]:
    """RK4 truncation error of the run at h, from the run at h/2: 16/15 |x_h - x_h/2|."""
    return {g: 16.0 / 15.0 * float(e.max()) for g, e in _gaps(x_h, x_h2).items()}


def _rounding_floor(x: np.ndarray, duration_s: float, open_loop: bool) -> dict[str, float]:
    """What rounding and RotorPy's truncation can add over a run (module docstring).

    Per step each state component is off by eta = ROUNDING_EPS_PER_STEP eps +
    (h_c lambda)^9 / 9! relative to its scale, lambda = max(1 / tau_m, Omega); over N steps
    by at most N eta S, with the scales S_w = Omega + h_c alpha_F (rad/s; alpha_F = a F_max /
    J_xx, the size of the per-motor torque terms whose sum is rounded), S_F = F_max (N),
    and, in open loop, errors carried down the kinematic chain over the run's duration T:
    S_att = 1 + T S_w (rad), S_v = V + h_c A + g T S_att (m/s), S_p = P + T S_v (m), with
    Omega, V, P the run's largest |omega|, |v|, |p| and A = 4 F_max / m. In closed loop
    (stable, its sensitivity to input errors covered by D) S_att = 1, S_v = V, S_p = P.
    """
    n = len(x) - 1
    t = duration_s
    omega = float(np.linalg.norm(x[:, 10:13], axis=1).max())
    lam = max(1.0 / CRAZYFLIE_21.motor_tau_s, omega)
    eta = ROUNDING_EPS_PER_STEP * EPS + (CMD_DT_S * lam) ** 9 / math.factorial(9)
    a = CRAZYFLIE_21.arm_m / math.sqrt(2.0)
    alpha_f = a * F_MAX_N / CRAZYFLIE_21.inertia_xx_kg_m2
    s_w = omega + CMD_DT_S * alpha_f
    v_max = float(np.linalg.norm(x[:, 3:6], axis=1).max())
    p_max = float(np.linalg.norm(x[:, 0:3], axis=1).max())
    if open_loop:
        s_att = 1.0 + t * s_w
        acc = 4.0 * F_MAX_N / CRAZYFLIE_21.mass_kg
        s_v = v_max + CMD_DT_S * acc + GRAVITY_M_S2 * t * s_att
        s_p = p_max + t * s_v
    else:
        s_att, s_v, s_p = 1.0, v_max, p_max
    scale = {"p": s_p, "v": s_v, "att": s_att, "w": s_w, "F": F_MAX_N}
    return {g: n * eta * scale[g] for g in GROUPS}


class _OurPlant:
    """Our plant behind RotorpyPlant's reset / step interface (one command period)."""

    def __init__(self, params, h_s: float = H_S) -> None:
        self._advance = list_stepper(params, h_s, round(CMD_DT_S / h_s))
        self._s: list = []

    def reset(self, state) -> np.ndarray:
        self._s = list(map(float, state))
        return np.array(self._s)

    def step(self, motor_cmd_n, t_step: float = CMD_DT_S) -> np.ndarray:
        assert t_step == CMD_DT_S
        self._s = self._advance(self._s, [float(f) for f in motor_cmd_n])
        return np.array(self._s)


def _rotorpy_plant(params) -> RotorpyPlant:
    return RotorpyPlant(params)


# ------------------------------------------------------------------ geometry


def test_twin_rotor_numbering_and_spin_match_ours():
    """RotorPy's Crazyflie layout (r1 front left, r2 front right, r3 rear right, r4 rear
    left; spins +1, -1, +1, -1) is ours with r1..r4 = M4, M1, M2, M3: its allocation matrix
    is our columns in that order, and the wrench it computes from the rotor speeds of any
    four forces is ours. Identity numbering would not be."""
    mr = make_multirotor(P_RS)
    a = allocation_matrix(P_RS)
    np.testing.assert_allclose(mr.f_to_TM, a[:, list(OURS_OF_ROTORPY)], rtol=1e-12, atol=1e-15)
    assert not np.allclose(mr.f_to_TM, a, atol=1e-6)
    rng = np.random.default_rng(12)
    for f in rng.uniform(0.0, F_MAX_N, size=(50, 4)):
        w = rng.normal(size=3)  # body rates enter only the aero terms, off here
        force_b, moment_b = mr.compute_body_wrench(w, motor_speeds(f, P_RS), np.zeros(3))
        thrust, tau = wrench_from_motor_forces(f, P_RS)
        np.testing.assert_allclose(force_b, [0.0, 0.0, thrust], rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(moment_b, tau, rtol=1e-10, atol=1e-15)
    assert P_RS.rotor_thrust_coeff_n_s2 == rp_crazyflie.quad_params["k_eta"]
    assert mr.tau_m == P_RS.motor_tau_s and mr.motor_noise == 0.0 and not mr.aero


# ------------------------------------------------------------------ open loop


def _roll_doublet(t: float) -> list[float]:
    """+-10 % of hover on the left pair against the right pair, 0.1 s each way."""
    d = 0.1 * HOVER_N if t < 0.1 else (-0.1 * HOVER_N if t < 0.2 else 0.0)
    return [HOVER_N - d, HOVER_N - d, HOVER_N + d, HOVER_N + d]


def _yaw_step_saturated(t: float) -> list[float]:
    """From 0.05 s to 0.5 s the CW pair (M2, M4, +kappa) is commanded 0.15 N (clipped to
    F_max = 0.12 N) and the CCW pair -0.01 N (clipped to 0): both ends of the motor range;
    hover commands after."""
    if 0.05 <= t < 0.5:
        return [-0.01, 0.15, -0.01, 0.15]
    return [HOVER_N] * 4


def _pitch_doublet_yaw_step(t: float) -> list[float]:
    """+-10 % pitch doublet (rear pair M2, M3 against the front pair), 0.1 s each way, and a
    30 % yaw step (M2, M4 up, M1, M3 down) from 0.05 s on."""
    p = 0.1 * HOVER_N if t < 0.1 else (-0.1 * HOVER_N if t < 0.2 else 0.0)
    y = 0.3 * HOVER_N if t >= 0.05 else 0.0
    return [HOVER_N - p - y, HOVER_N + p + y, HOVER_N + p - y, HOVER_N - p + y]


OPEN_LOOP = {
    "hover": (2.0, lambda t: [HOVER_N] * 4),
    "roll-doublet": (1.0, _roll_doublet),
    "yaw-step-saturated": (1.0, _yaw_step_saturated),
    "pitch-doublet-yaw-step": (1.0, _pitch_doublet_yaw_step),
}


def _open_loop(plant, s0: np.ndarray, cmds: np.ndarray) -> np.ndarray:
    out = [plant.reset(s0)]
    for c in cmds:
        out.append(plant.step(c, CMD_DT_S))
    return np.array(out)


@pytest.mark.parametrize("case", list(OPEN_LOOP))
def test_open_loop_matches_rotorpy(case):
    """The same motor command sequence (held over each 2 ms command period) through RotorPy
    and our plant (rotor-speed lag) from hover at (0, 0, 1): position, velocity, attitude,
    body rates and motor thrusts agree at every period within

        bound = 2 R + N eta S   (per quantity, over the run),

    R our RK4's Richardson error estimate (the factor 2 covers the estimate being
    asymptotic), N eta S the rounding and RotorPy truncation allowance of
    :func:`_rounding_floor`. Nothing in it comes from RotorPy's result. The thrust-lag plant
    is flown as well: its gap to RotorPy is printed, and in every case but hover it must
    exceed the bound 100 times over (the comparison can see the motor model)."""
    duration, law = OPEN_LOOP[case]
    n = round(duration / CMD_DT_S)
    cmds = np.array([law(k * CMD_DT_S) for k in range(n)])
    s0 = Plant(P_RS).hover_state((0.0, 0.0, 1.0))
    x_rp = _open_loop(_rotorpy_plant(P_RS), s0, cmds)
    x_h = _open_loop(_OurPlant(P_RS), s0, cmds)
    x_h2 = _open_loop(_OurPlant(P_RS, H_S / 2), s0, cmds)
    x_th = _open_loop(_OurPlant(P_TH), s0, cmds)

    rich = _richardson(x_h, x_h2)
    floor = _rounding_floor(x_h, duration, open_loop=True)
    err = {g: float(e.max()) for g, e in _gaps(x_rp, x_h).items()}
    gap_th = {g: float(e.max()) for g, e in _gaps(x_rp, x_th).items()}
    print(f"\n{case}: max |omega| {np.linalg.norm(x_h[:, 10:13], axis=1).max():.3g} rad/s")
    for g in GROUPS:
        bound = 2.0 * rich[g] + floor[g]
        print(
            f"  {g:>3}: rotorpy vs ours {err[g]:.2e} <= bound {bound:.2e} "
            f"(2 R {2 * rich[g]:.1e} + floor {floor[g]:.1e}); thrust-lag plant {gap_th[g]:.2e}"
        )
        assert err[g] <= bound, g
        if case != "hover":
            assert gap_th[g] > 100.0 * bound, g
    if case == "yaw-step-saturated":  # both ends of the motor range were reached
        assert cmds.max() > F_MAX_N and cmds.min() < 0.0
        assert x_rp[:, 13:17].max() > 0.999 * F_MAX_N
        assert x_rp[:, 13:17].min() < 1e-3 * F_MAX_N
        assert x_rp[:, 13:17].max() <= F_MAX_N * (1 + 1e-12)


# ------------------------------------------------------------------ closed loop

#: Closed-loop cases and their durations [s]: look-ahead yaw method, no obstacles.
CLOSED_LOOP = {"hover": 2.0, "step-0.5m": 3.0, "infinity": 10.0}


def _scenario():
    # psi_d flown unshaped (yaw.shaping = false): the look-ahead yaw jump that saturates a
    # motor is the stress case that tells the motor models apart; the shaping removes it
    return apply_overrides(load_scenario("infinity"), ["obstacles.count=0", "yaw.shaping=false"])


def _reference(case: str, sc, t: np.ndarray):
    if case == "infinity":
        return sc.reference.evaluate(t)
    r0 = sc.reference.position(0.0)
    rd = np.tile(r0, (len(t), 1))
    if case == "step-0.5m":
        rd[:, 0] += 0.5  # at rest at r0, commanded 0.5 m along +x from t = 0
    return rd, np.zeros_like(rd), np.zeros_like(rd)


def _closed_loop(sc, plant, t, rd, vd, ad, start, bias: float = 0.0):
    """The C controller (look-ahead yaw, 500 Hz) closed on ``plant``: the states (n, 17)
    and the motor commands (n, 4) at the ticks.

    ``bias`` = +1 (-1) hands the controller, at every tick, the float32 next above (below)
    the float32 rounding of every state input (the envelope of float32 input flips, see
    the test)."""
    ctrl = Controller(controller_params(sc, "look-ahead"), 0.0)
    hover = sc.vehicle.hover_thrust_per_motor_n
    s = plant.reset(make_state(start, quaternion=quat_from_yaw(0.0), motor_forces_n=[hover] * 4))
    log = np.empty((len(t), 17))
    cmds = np.empty((len(t), 4))
    to = np.float32(np.inf) * np.float32(bias) if bias else None
    for k in range(len(t)):
        log[k] = s
        x = s[:13]
        if bias:
            x = np.nextafter(x.astype(np.float32), to).astype(float)
        out = ctrl.step(
            VehicleState(x[0:3], x[3:6], x[6:10], x[10:13]),
            Setpoint(rd[k], vd[k], ad[k]),
            None,
            float(t[k]),
        )
        cmds[k] = out.motor_force_n
        if k + 1 < len(t):
            s = plant.step(out.motor_force_n, CMD_DT_S)
    return log, cmds


def _tracking(x: np.ndarray, rd: np.ndarray) -> tuple[float, float, float]:
    """RMS and max of |r - r_d| and max |z - z_d| (m)."""
    e = np.linalg.norm(x[:, 0:3] - rd, axis=1)
    return float(np.sqrt(np.mean(e**2))), float(e.max()), float(np.abs(x[:, 2] - rd[:, 2]).max())


@pytest.mark.parametrize("case", list(CLOSED_LOOP))
def test_closed_loop_on_rotorpy_matches_ours(case):
    """Our C controller flown on RotorPy and on our plant (rotor-speed lag), 500 Hz, from
    rest at r_d(0) with yaw 0: hover at (0, 0, 1), a 0.5 m step along +x, the first 10 s of
    the infinity reference (look-ahead yaw, unshaped: a 45 deg yaw jump at 0.23 s saturates a
    motor).

    Bound on the gaps in position, velocity, attitude, body rates and motor thrusts over the
    flight, each: B = 2 (D + R) + N eta S, where

    - D: the larger, over +1 and -1, of our closed loop's deviation when every state input
      of the controller is moved one float32 ulp at every tick. Two plants whose states
      differ by far less than an ulp (here ~1e-8 m at 1 m, where the ulp is 1.2e-7 m)
      hand the float32 controller inputs that are equal or one ulp apart; a persistent
      one-ulp shift of all inputs bounds what such flips can do (they are sparse and of
      either sign);
    - R: the Richardson estimate of our RK4's error in the loop, 16/15 |x_h - x_h/2|
      (which includes the controller's response to it);
    - 2: each plant is within D + R of the loop with an exact plant (triangle inequality);
    - N eta S: the rounding floor of :func:`_rounding_floor` without open-loop growth
      (it matters only where D and R vanish, e.g. the attitude in hover).

    Also checked: the same loop on our plant reproduces ``safeyaw.sim.closed_loop.fly``
    within B. With the thrust-lag plant the gap to RotorPy is printed (issue 12: altitude
    error 0.6 mm on ours vs 0.103 m on RotorPy's after the yaw jump; infinity tracking
    RMS/max 0.020/0.035 m vs 0.045/0.107 m) and, where motors saturate, must be far above B.
    """
    sc = _scenario()
    sc_rs = replace(sc, vehicle=replace(sc.vehicle, motor_model="rotor_speed"))
    sc_th = replace(sc, vehicle=replace(sc.vehicle, motor_model="thrust"))
    n = math.floor(CLOSED_LOOP[case] / CMD_DT_S + 1e-9) + 1
    t = np.arange(n) * CMD_DT_S
    rd, vd, ad = _reference(case, sc, t)
    start = sc.reference.position(0.0)
    args = (t, rd, vd, ad, start)

    x_rp, u_rp = _closed_loop(sc_rs, _rotorpy_plant(sc_rs.vehicle), *args)
    x_h, _ = _closed_loop(sc_rs, _OurPlant(sc_rs.vehicle), *args)
    x_h2, _ = _closed_loop(sc_rs, _OurPlant(sc_rs.vehicle, H_S / 2), *args)
    x_th, _ = _closed_loop(sc_th, _OurPlant(sc_th.vehicle), *args)
    shifted = [_closed_loop(sc_rs, _OurPlant(sc_rs.vehicle), *args, bias=b)[0] for b in (1, -1)]

    rich = _richardson(x_h, x_h2)
    floor = _rounding_floor(x_h, CLOSED_LOOP[case], open_loop=False)
    shift = {g: max(float(_gaps(x_b, x_h)[g].max()) for x_b in shifted) for g in GROUPS}
    bound = {g: 2.0 * (shift[g] + rich[g]) + floor[g] for g in GROUPS}
    err = {g: float(e.max()) for g, e in _gaps(x_rp, x_h).items()}
    gap_th = {g: float(e.max()) for g, e in _gaps(x_rp, x_th).items()}
    print(f"\n{case}:")
    for g in GROUPS:
        print(
            f"  {g:>3}: rotorpy vs ours {err[g]:.2e} <= B {bound[g]:.2e} (2 D {2 * shift[g]:.1e}"
            f" + 2 R {2 * rich[g]:.1e} + floor {floor[g]:.1e}); thrust-lag plant {gap_th[g]:.3g}"
        )
    for name, x in (("rotorpy", x_rp), ("ours, rotor_speed", x_h), ("ours, thrust", x_th)):
        rms, mx, dz = _tracking(x, rd)
        print(f"  {name:>17}: |r - r_d| RMS {rms:.4f} m, max {mx:.4f} m; max |z - z_d| {dz:.4g} m")
    print(f"  motor commands on rotorpy {u_rp.min():.4f}..{u_rp.max():.4f} N")
    for g in GROUPS:
        assert err[g] <= bound[g], g
    if case != "hover":  # the comparison resolves the motor model by far (measured: the
        # thrust-lag plant's gap is 690 B on the step, 2.4e5 B on infinity)
        assert gap_th["p"] > 300.0 * bound["p"]

    if case == "infinity":
        # The harness is the simulator's closed loop: fly() on our plant gives the same flight.
        o = sc.obstacles
        none = ObstacleSet(
            np.zeros((0, 2)), np.zeros((0, 2)), start[2], 0.1, o.arena_x_m, o.arena_y_m
        )
        opts = FlightOptions(duration_s=CLOSED_LOOP[case], record=True)
        res = fly(sc_rs, none, "look-ahead", opts)
        dfly = float(np.linalg.norm(res.trace["r_m"] - x_h[:, 0:3], axis=1).max())
        print(f"  fly() vs this loop on our plant: {dfly:.2e} m")
        assert dfly <= bound["p"]
        # The thrust-lag gap: a saturated yaw jump costs altitude only with the
        # rotor-speed lag; the two motor models part by orders of magnitude more than B.
        assert u_rp.max() >= F_MAX_N * (1 - 1e-6)  # a motor saturated
        assert _tracking(x_th, rd)[2] < 0.005 < 0.05 < _tracking(x_rp, rd)[2]
        assert gap_th["p"] > 1e4 * bound["p"]
