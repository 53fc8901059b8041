"""The compiled plant and closed loop (``python/safeyaw/sim/_plant.c``) against their
reference, the Python plant (:func:`safeyaw.sim.plant.list_stepper`) and the Python loop of
:mod:`safeyaw.sim.closed_loop` (``FlightOptions(plant="python")``).

The C plant repeats the float stepper's float64 arithmetic operation for operation and is
compiled without FMA contraction, so the reference here is exact: the same doubles, not a
tolerance. A study flight is then the same flight to the last bit on either loop."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

import safeyaw.sim.closed_loop as cl
from safeyaw.core._ffi import ffi, lib
from safeyaw.sim.closed_loop import FlightOptions, run_flight
from safeyaw.sim.crazyflie import CRAZYFLIE_21, CrazyflieParams
from safeyaw.sim.plant import STATE_SIZE, compiled_constants, list_stepper, make_state
from safeyaw.sim.scenario import apply_overrides, load_scenario

VEHICLES = {
    "thrust": CRAZYFLIE_21,
    "rotor_speed": replace(CRAZYFLIE_21, motor_model="rotor_speed"),
    "rotor_speed+drag": CrazyflieParams(motor_model="rotor_speed", rotor_drag_xy_kg_per_s=7.2e-3),
    "thrust+drag": CrazyflieParams(rotor_drag_xy_kg_per_s=7.2e-3),
}


def c_plant(params: CrazyflieParams, dt_s: float, n_steps: int):
    plant = ffi.new("sysim_plant_t *")
    for name, value in compiled_constants(params, dt_s, n_steps).items():
        setattr(plant, name, value)
    return plant


def random_state(rng: np.random.Generator) -> list[float]:
    return make_state(
        rng.normal(size=3),
        rng.normal(scale=2.0, size=3),
        rng.normal(size=4),
        rng.normal(scale=5.0, size=3),
        rng.uniform(0.0, 0.12, 4),
    ).tolist()


@pytest.mark.parametrize("vehicle", list(VEHICLES))
@pytest.mark.parametrize(("dt_s", "n_steps"), [(1e-3, 2), (5e-3, 1), (2.5e-4, 3)])
def test_c_plant_gives_the_python_plants_doubles(vehicle, dt_s, n_steps):
    """200 random states and commands (a third of them outside [0, F_max]), 5 calls each:
    every component equal to the Python float stepper's, bit for bit."""
    params = VEHICLES[vehicle]
    advance = list_stepper(params, dt_s, n_steps)
    plant = c_plant(params, dt_s, n_steps)
    rng = np.random.default_rng(12)
    s_c = ffi.new("double[17]")
    cmd_c = ffi.new("double[4]")
    for _ in range(200):
        s_py = random_state(rng)
        s_c[0:STATE_SIZE] = s_py
        for _ in range(5):
            cmd = rng.uniform(-0.04, 0.16, 4).tolist()
            cmd_c[0:4] = cmd
            assert lib.sysim_plant_advance(plant, s_c, cmd_c) == lib.SYSIM_RUNNING
            s_py = advance(s_py, cmd)
        assert list(s_c) == s_py


def test_c_plant_rejects_a_non_finite_command_and_keeps_the_state():
    plant = c_plant(CRAZYFLIE_21, 1e-3, 2)
    s0 = make_state((0, 0, 1), motor_forces_n=[0.07] * 4).tolist()
    s_c = ffi.new("double[17]", s0)
    for bad in (math.nan, math.inf, -math.inf):
        cmd = ffi.new("double[4]", [0.05, bad, 0.05, 0.05])
        assert lib.sysim_plant_advance(plant, s_c, cmd) == lib.SYSIM_BAD_INPUT
        assert list(s_c) == s0
    assert lib.sysim_plant_advance(ffi.NULL, s_c, cmd) == lib.SYSIM_BAD_INPUT
    plant.n_steps = 0
    cmd = ffi.new("double[4]", [0.05] * 4)
    assert lib.sysim_plant_advance(plant, s_c, cmd) == lib.SYSIM_BAD_INPUT
    assert list(s_c) == s0


def trace_equal(a, b) -> None:
    keys = ("t_s", "r_m", "v_m_s", "yaw_rad", "psi_d_rad", "mu_m_s2", "qp_status", "tracked")
    for key in (*keys, "flags"):
        assert np.array_equal(a.trace[key], b.trace[key]), key
    assert a.trace["detections"] == b.trace["detections"]
    assert len(a.trace["tracks"]) == len(b.trace["tracks"]) == len(a.trace["t_s"])
    for x, y in zip(a.trace["tracks"], b.trace["tracks"], strict=True):
        assert all(np.array_equal(u, v) for u, v in zip(x, y, strict=True))


@pytest.mark.parametrize("profile", ["infinity", "sine"])
@pytest.mark.parametrize("method", ["safety-aware", "look-ahead"])
def test_compiled_loop_flies_the_reference_loops_flight(profile, method):
    """8 s of two study flights (seed 0) with tracked obstacles, on either loop: the same
    metrics and, recorded, the same state, psi_d, mu, QP status and track count at every
    tick. Unrecorded, the compiled loop runs the ticks between camera events in one C call,
    recorded it stops at every tick: both must agree with the reference."""
    sc = load_scenario(profile)
    for flight in (0, 1):
        ref = run_flight(sc, flight, method, 0, FlightOptions(plant="python", duration_s=8))
        fast = run_flight(sc, flight, method, 0, FlightOptions(duration_s=8))
        assert fast.metrics == ref.metrics
        assert ref.metrics.detections > 0 or profile == "infinity"
    rec = [
        run_flight(sc, 0, method, 0, FlightOptions(plant=p, duration_s=4, record=True))
        for p in ("python", "compiled")
    ]
    trace_equal(*rec)
    for a, b in zip(rec[0].trace["perception"], rec[1].trace["perception"], strict=True):
        assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))


def test_rotor_speed_model_flies_the_same_on_both_loops():
    sc = load_scenario("infinity")
    sc = replace(sc, vehicle=replace(sc.vehicle, motor_model="rotor_speed"))
    ref = run_flight(sc, 0, "look-ahead", 0, FlightOptions(plant="python", duration_s=3))
    fast = run_flight(sc, 0, "look-ahead", 0, FlightOptions(duration_s=3))
    assert fast.metrics == ref.metrics


def test_a_crash_ends_the_flight_on_both_loops(monkeypatch):
    """A mixer limited to 0.01 N per motor cannot hold the 0.029 kg vehicle: both loops
    stop at the same tick with "ground", and agree on every metric."""
    real = cl.controller_params

    def weak(*args, **kwargs):
        p = real(*args, **kwargs)
        return replace(p, mixer=replace(p.mixer, thrust_max_n=0.01))

    monkeypatch.setattr(cl, "controller_params", weak)
    sc = apply_overrides(load_scenario("infinity"), ["obstacles.count=0"])
    ms = [
        run_flight(sc, 0, "fixed", options=FlightOptions(duration_s=3.0, plant=p)).metrics
        for p in ("python", "compiled")
    ]
    assert ms[0] == ms[1]
    assert ms[1].crashed and ms[1].crash == "ground" and 0.3 < ms[1].duration_s < 1.0


def test_a_controller_error_ends_the_flight_on_both_loops(monkeypatch):
    """A NaN in the reference from t = 0.5 s makes sy_controller_step return
    SY_ERR_NONFINITE: both loops end the flight there with the same message."""
    sc = apply_overrides(load_scenario("infinity"), ["obstacles.count=0"])
    ref_cls = type(sc.reference)
    real = ref_cls.evaluate

    def broken(self, t):
        rd, vd, ad = real(self, t)
        rd = rd.copy()
        rd[np.asarray(t) >= 0.5] = np.nan
        return rd, vd, ad

    monkeypatch.setattr(ref_cls, "evaluate", broken)
    ms = [
        run_flight(sc, 0, "fixed", options=FlightOptions(duration_s=2.0, plant=p)).metrics
        for p in ("python", "compiled")
    ]
    assert ms[0] == ms[1]
    assert ms[1].crashed and "sy_controller_step at t = 0.500 s" in ms[1].crash
    assert "NONFINITE" in ms[1].crash


def test_plant_option_is_validated():
    with pytest.raises(ValueError, match="plant must be one of"):
        FlightOptions(plant="rk45")
    with pytest.raises(ValueError, match="backend 'core'"):
        FlightOptions(plant="compiled", backend="reference")
    assert FlightOptions().compiled_plant
    assert not FlightOptions(backend="reference").compiled_plant
    assert not FlightOptions(plant="python").compiled_plant
