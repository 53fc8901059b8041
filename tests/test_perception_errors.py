"""Bad inputs to the perception core: an error status in C (outputs untouched) and a
ValueError naming the parameter in Python."""

from __future__ import annotations

import math

import numpy as np
import pytest

import safeyaw.core as core
from safeyaw import PointsOfInterest, SafeyawError, Sensor, YawSearch

lib, ffi = core.lib, core.ffi
NAN, INF = float("nan"), float("inf")


def _c_inputs():
    pois = ffi.new("sy_pois_t *")
    pois.count = 2
    pois.r_m[0:2] = [1.0, 2.0]
    pois.theta_rad[0:2] = [0.3, -1.0]
    pois.alpha[0:2] = [1.0, 0.5]
    pois.beta_per_m2[0:2] = [10.0, 5.0]
    sensor = ffi.new("sy_sensor_t *", lib.sy_sensor_default())
    search = ffi.new("sy_search_t *", lib.sy_search_default())
    return pois, sensor, search


def _desired_yaw(pois, sensor, search, psi_prev=0.0):
    work = ffi.new("sy_perception_work_t *")
    result = ffi.new("sy_yaw_result_t *")
    result.psi_d_rad = 123.0
    status = lib.sy_desired_yaw(pois, sensor, search, psi_prev, work, result)
    return status, result.psi_d_rad


def test_valid_inputs_are_ok():
    status, psi = _desired_yaw(*_c_inputs())
    assert status == lib.SY_OK and -math.pi < psi <= math.pi


CASES = [
    # (what to break, how, expected status)
    ("nan r", lambda p, s, q: p.r_m.__setitem__(0, NAN), "SY_ERR_NONFINITE"),
    ("inf theta", lambda p, s, q: p.theta_rad.__setitem__(1, INF), "SY_ERR_NONFINITE"),
    ("nan alpha", lambda p, s, q: p.alpha.__setitem__(0, NAN), "SY_ERR_NONFINITE"),
    ("beta zero", lambda p, s, q: p.beta_per_m2.__setitem__(0, 0.0), "SY_ERR_RANGE"),
    ("beta negative", lambda p, s, q: p.beta_per_m2.__setitem__(1, -1.0), "SY_ERR_RANGE"),
    ("alpha negative", lambda p, s, q: p.alpha.__setitem__(1, -1.0), "SY_ERR_RANGE"),
    ("r negative", lambda p, s, q: p.r_m.__setitem__(1, -0.1), "SY_ERR_RANGE"),
    ("count over capacity", lambda p, s, q: setattr(p, "count", 33), "SY_ERR_COUNT"),
    ("count negative", lambda p, s, q: setattr(p, "count", -1), "SY_ERR_COUNT"),
    ("kappa below sigma", lambda p, s, q: setattr(s, "kappa_rad", 0.1), "SY_ERR_RANGE"),
    ("rho zero", lambda p, s, q: setattr(s, "range_m", 0.0), "SY_ERR_RANGE"),
    ("rho negative", lambda p, s, q: setattr(s, "range_m", -1.0), "SY_ERR_RANGE"),
    ("rho nan", lambda p, s, q: setattr(s, "range_m", NAN), "SY_ERR_NONFINITE"),
    ("sigma zero", lambda p, s, q: setattr(s, "half_fov_rad", 0.0), "SY_ERR_RANGE"),
    ("bad quality", lambda p, s, q: setattr(s, "quality", 7), "SY_ERR_RANGE"),
    ("increment off-grid", lambda p, s, q: setattr(q, "increment_rad", 0.1), "SY_ERR_RANGE"),
    ("h step nan", lambda p, s, q: setattr(q, "h_step_rad", NAN), "SY_ERR_NONFINITE"),
    ("penalty negative", lambda p, s, q: setattr(q, "penalty", -1.0), "SY_ERR_RANGE"),
    ("no candidates", lambda p, s, q: setattr(q, "max_candidates", 0), "SY_ERR_RANGE"),
]


@pytest.mark.parametrize(("label", "breaker", "expected"), CASES, ids=[c[0] for c in CASES])
def test_c_rejects_bad_input_and_leaves_output(label, breaker, expected):
    pois, sensor, search = _c_inputs()
    breaker(pois, sensor, search)
    status, psi = _desired_yaw(pois, sensor, search)
    assert status == getattr(lib, expected)
    assert psi == 123.0  # untouched


def test_c_rejects_null_and_nan_psi_prev():
    pois, sensor, search = _c_inputs()
    work = ffi.new("sy_perception_work_t *")
    result = ffi.new("sy_yaw_result_t *")
    assert lib.sy_desired_yaw(ffi.NULL, sensor, search, 0.0, work, result) == lib.SY_ERR_NULL
    assert lib.sy_desired_yaw(pois, sensor, search, 0.0, ffi.NULL, result) == lib.SY_ERR_NULL
    assert lib.sy_desired_yaw(pois, sensor, search, NAN, work, result) == lib.SY_ERR_NONFINITE
    out = ffi.new("float[1]")
    theta = ffi.new("float[1]", [NAN])
    assert lib.sy_radial_integral(pois, sensor, theta, 1, out, out) == lib.SY_ERR_NONFINITE
    tau = ffi.new("float[1]", [-1.0])
    assert lib.sy_confidence(tau, 1, 10.0, 1.0, out) == lib.SY_ERR_RANGE
    unprepared = ffi.new("sy_perception_work_t *")
    assert lib.sy_objective_eval(unprepared, theta, 1, out) == lib.SY_ERR_RANGE


def test_perception_step_rejects_bad_tracks():
    params = ffi.new("sy_perception_params_t *", lib.sy_perception_params_default())
    step_in = ffi.new("sy_perception_input_t *")
    step_in.count = 1
    step_in.r_m[0], step_in.theta_rad[0], step_in.h[0], step_in.tau_s[0] = 1.0, 0.0, NAN, 0.0
    work = ffi.new("sy_perception_work_t *")
    result = ffi.new("sy_yaw_result_t *")
    assert lib.sy_perception_step(params, step_in, 0.0, work, result) == lib.SY_ERR_NONFINITE
    step_in.h[0] = 1.0
    step_in.tau_s[0] = -1.0
    assert lib.sy_perception_step(params, step_in, 0.0, work, result) == lib.SY_ERR_RANGE
    step_in.tau_s[0] = 0.5
    assert lib.sy_perception_step(params, step_in, 0.0, work, result) == lib.SY_OK


def test_python_core_names_the_parameter():
    sensor = Sensor(0.5, 0.7, 3.0)
    many = PointsOfInterest(np.ones(33), np.zeros(33), np.ones(33), np.ones(33))
    with pytest.raises(ValueError, match="pois"):
        core.desired_yaw(many, sensor, YawSearch(), 0.0)
    pois = PointsOfInterest([1.0], [0.0], [1.0], [1e10])
    with pytest.raises(ValueError, match="beta"):
        core.objective(0.0, pois, sensor)
    ok = PointsOfInterest([1.0], [0.0], [1.0], [1.0])
    with pytest.raises(ValueError, match="psi"):
        core.objective(np.array([0.0, NAN]), ok, sensor)
    with pytest.raises(ValueError, match="psi_prev"):
        core.desired_yaw(ok, sensor, YawSearch(), INF)
    with pytest.raises(ValueError, match="tau"):
        core.confidence([-1.0], 10.0, 1.0)
    with pytest.raises(ValueError, match="alpha_obs"):
        core.risk_peak([0.0], -1.0, 1.0)


def test_python_parameter_objects_reject_bad_values():
    with pytest.raises(ValueError, match="kappa"):
        Sensor(0.5, 0.4, 3.0)
    with pytest.raises(ValueError, match="range"):
        Sensor(0.5, 0.7, 0.0)
    with pytest.raises(ValueError, match="beta"):
        PointsOfInterest([1.0], [0.0], [1.0], [0.0])
    with pytest.raises(ValueError, match="increment"):
        YawSearch(increment=math.radians(7.3))


def test_safeyaw_error_is_a_value_error():
    assert issubclass(SafeyawError, ValueError)


def test_safeyaw_error_survives_pickling():
    """Worker processes (the Monte Carlo pool) send errors back through pickle."""
    import pickle

    err = pickle.loads(pickle.dumps(SafeyawError(-4, "desired_yaw", "kappa")))
    assert isinstance(err, SafeyawError) and err.status == -4 and "kappa" in str(err)
