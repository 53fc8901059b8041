"""Perception functions backed by the float32 C core (``firmware/core/src/perception.c``).

Same names and signatures as :mod:`safeyaw.reference.perception`. Inputs are converted
to float32; outputs come back as float64 arrays (or floats for scalar input).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from safeyaw.core._ffi import check, ffi, lib
from safeyaw.params import MAX_POIS, PointsOfInterest, Sensor, YawSearch

__all__ = [
    "confidence",
    "density",
    "desired_yaw",
    "explore_density",
    "objective",
    "quality",
    "radial_integral",
    "risk_peak",
]

# Input bounds of the C core (firmware/core/include/safeyaw/config.h).
DISTANCE_MAX_M = 1e3
BETA_MIN, BETA_MAX = 1e-9, 1e9
ALPHA_MAX = 1e20
ANGLE_MAX_RAD = 50.0
EXPLORE_BEARINGS = 20  # SY_EXPLORE_BEARINGS
EXPLORE_MAX = 1e30  # SY_EXPLORE_MAX
MIN_HALF_FOV_RAD = 8.7266463e-3

_QUALITY = {"cosine": 0, "binary": 1}


def _angles(name: str, values: object) -> tuple[np.ndarray, tuple[int, ...]]:
    arr = np.asarray(values, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite (no NaN or inf)")
    if np.any(np.abs(arr) > ANGLE_MAX_RAD):
        raise ValueError(f"{name} must lie in [-{ANGLE_MAX_RAD:g}, {ANGLE_MAX_RAD:g}] rad")
    return np.ascontiguousarray(arr.ravel(), dtype=np.float32), arr.shape


def _out(values: np.ndarray, shape: tuple[int, ...]) -> np.ndarray | float:
    result = values.astype(float).reshape(shape)
    return float(result) if shape == () else result


def _buffer(arr: np.ndarray) -> object:
    return ffi.cast("float *", ffi.from_buffer(arr))


def sensor_to_c(sensor: Sensor) -> Any:  # a cffi struct pointer
    """Fill an ``sy_sensor_t`` from a :class:`~safeyaw.Sensor`."""
    if sensor.range > DISTANCE_MAX_M:
        raise ValueError(f"range must be <= {DISTANCE_MAX_M:g} m for the C core")
    if sensor.half_fov < MIN_HALF_FOV_RAD:
        raise ValueError(f"half_fov must be >= {MIN_HALF_FOV_RAD:.6g} rad (0.5 deg) for the C core")
    c = ffi.new("sy_sensor_t *")
    c.half_fov_rad = sensor.half_fov
    c.kappa_rad = sensor.kappa
    c.range_m = sensor.range
    c.quality = _QUALITY[sensor.quality]
    return c


def search_to_c(search: YawSearch) -> Any:  # a cffi struct pointer
    """Fill an ``sy_search_t`` from a :class:`~safeyaw.YawSearch`."""
    c = ffi.new("sy_search_t *")
    c.increment_rad = search.increment
    c.penalty = search.penalty
    c.h_step_rad = search.h_step
    c.max_candidates = search.max_candidates
    return c


def pois_to_c(pois: PointsOfInterest) -> Any:  # a cffi struct pointer
    """Fill an ``sy_pois_t``; checks the C core's capacity and bounds by name."""
    if pois.count > MAX_POIS:
        raise ValueError(f"pois has {pois.count} points; the C core holds at most {MAX_POIS}")
    bounds = {
        "r": (0.0, DISTANCE_MAX_M),
        "theta": (-ANGLE_MAX_RAD, ANGLE_MAX_RAD),
        "alpha": (0.0, ALPHA_MAX),
        "beta": (BETA_MIN, BETA_MAX),
    }
    for name, (lo, hi) in bounds.items():
        values = getattr(pois, name)
        if np.any(values < lo) or np.any(values > hi):
            raise ValueError(f"{name} must lie in [{lo:g}, {hi:g}] for the C core")
    c = ffi.new("sy_pois_t *")
    c.count = pois.count
    n = pois.count
    c.r_m[0:n] = pois.r.tolist()
    c.theta_rad[0:n] = pois.theta.tolist()
    c.alpha[0:n] = pois.alpha.tolist()
    c.beta_per_m2[0:n] = pois.beta.tolist()
    return c


def _scalar(name: str, value: float) -> float:
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return value


def risk_peak(h: np.ndarray | float, alpha_obs: float, gamma: float) -> np.ndarray | float:
    """alpha = alpha_obs exp(-gamma h) (eq. Peak), exponent clamped at 20 (SY_RISK_EXP_MAX)."""
    arr = np.asarray(h, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise ValueError("h must be finite (no NaN or inf)")
    alpha_obs, gamma = _scalar("alpha_obs", alpha_obs), _scalar("gamma", gamma)
    if not 0 <= alpha_obs <= 1e10:
        raise ValueError(f"alpha_obs must be in [0, 1e10], got {alpha_obs!r}")
    if not 0 <= gamma <= 1e6:
        raise ValueError(f"gamma must be in [0, 1e6], got {gamma!r}")
    x = np.ascontiguousarray(arr.ravel(), dtype=np.float32)
    out = np.empty_like(x)
    check(lib.sy_risk_peak(_buffer(x), len(x), alpha_obs, gamma, _buffer(out)), "risk_peak")
    return _out(out, arr.shape)


def confidence(tau: np.ndarray | float, beta_obs: float, lam: float) -> np.ndarray | float:
    """beta = beta_obs exp(-lambda tau) (eq. Dissipation), clamped below at 1e-9 1/m^2."""
    arr = np.asarray(tau, dtype=float)
    if not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise ValueError("tau must be finite and >= 0 s")
    beta_obs, lam = _scalar("beta_obs", beta_obs), _scalar("lam", lam)
    if not BETA_MIN <= beta_obs <= BETA_MAX:
        raise ValueError(f"beta_obs must be in [{BETA_MIN:g}, {BETA_MAX:g}] 1/m^2")
    if not 0 <= lam <= 1e6:
        raise ValueError(f"lam must be in [0, 1e6] 1/s, got {lam!r}")
    x = np.ascontiguousarray(arr.ravel(), dtype=np.float32)
    out = np.empty_like(x)
    check(lib.sy_confidence(_buffer(x), len(x), beta_obs, lam, _buffer(out)), "confidence")
    return _out(out, arr.shape)


def density(
    r: np.ndarray | float, theta: np.ndarray | float, pois: PointsOfInterest
) -> np.ndarray | float:
    """Phi(r, theta) (eq. PolarDensityFunction); r and theta broadcast together."""
    r_arr, theta_arr = np.broadcast_arrays(np.asarray(r, float), np.asarray(theta, float))
    if not np.all(np.isfinite(r_arr)) or np.any(r_arr < 0) or np.any(r_arr > DISTANCE_MAX_M):
        raise ValueError(f"r must be finite and in [0, {DISTANCE_MAX_M:g}] m")
    theta32, shape = _angles("theta", theta_arr)
    r32 = np.ascontiguousarray(r_arr.ravel(), dtype=np.float32)
    out = np.empty_like(r32)
    status = lib.sy_density(pois_to_c(pois), _buffer(r32), _buffer(theta32), len(r32), _buffer(out))
    check(status, "density")
    return _out(out, shape)


def quality(delta: np.ndarray | float, sensor: Sensor) -> np.ndarray | float:
    """Q(psi - theta) (eqs. PolarQualityFunction / BinaryQualityFunction)."""
    x, shape = _angles("delta", delta)
    out = np.empty_like(x)
    check(lib.sy_quality(sensor_to_c(sensor), _buffer(x), len(x), _buffer(out)), "quality")
    return _out(out, shape)


def radial_integral(
    theta: np.ndarray | float, pois: PointsOfInterest, sensor: Sensor
) -> np.ndarray | float:
    """H(theta) = int_0^rho Phi r dr, in closed form with atan2."""
    x, shape = _angles("theta", theta)
    out = np.empty_like(x)
    status = lib.sy_radial_integral(
        pois_to_c(pois), sensor_to_c(sensor), _buffer(x), len(x), _buffer(out), ffi.NULL
    )
    check(status, "radial_integral")
    return _out(out, shape)


def _prepared(
    pois: PointsOfInterest, sensor: Sensor, search: YawSearch, explore: object = None
) -> object:
    work = ffi.new("sy_perception_work_t *")
    args = (pois_to_c(pois), sensor_to_c(sensor), search_to_c(search))
    if explore is None:
        status = lib.sy_objective_prepare(*args, work)
    else:
        status = lib.sy_objective_prepare_explore(*args, _explore_values(explore), work)
    check(status, "objective")
    return work


def objective(
    psi: np.ndarray | float,
    pois: PointsOfInterest,
    sensor: Sensor,
    search: YawSearch | None = None,
    explore: np.ndarray | None = None,
) -> np.ndarray | float:
    """Gamma(psi) (eq. ObjectiveFunction4) from H sampled at ``search.h_step``; with
    ``explore`` (ours) the exploration density is added to H."""
    x, shape = _angles("psi", psi)
    work = _prepared(pois, sensor, search or YawSearch(), explore)
    out = np.empty_like(x)
    check(lib.sy_objective_eval(work, _buffer(x), len(x), _buffer(out)), "objective")
    return _out(out, shape)


def _explore_values(explore: object) -> object:
    e = np.asarray(explore, dtype=float)
    if e.shape != (EXPLORE_BEARINGS,):
        raise ValueError(f"explore must have shape ({EXPLORE_BEARINGS},), got {e.shape}")
    if not np.all(np.isfinite(e)) or np.any(e < 0.0) or np.any(e > EXPLORE_MAX):
        raise ValueError(f"explore must be finite and in [0, {EXPLORE_MAX:g}]")
    return ffi.new("float[]", e.tolist())


def desired_yaw(
    pois: PointsOfInterest,
    sensor: Sensor,
    search: YawSearch,
    psi_prev: float,
    explore: np.ndarray | None = None,
) -> tuple[float, float]:
    """psi_d = argmax Gamma-bar (eqs. ObjectiveFunction5, DesiredYaw) and Gamma-bar(psi_d);
    with ``explore`` (20 values e_j, ours) the exploration density is added to H
    (``sy_desired_yaw_explore``)."""
    psi_prev = _scalar("psi_prev", psi_prev)
    if abs(psi_prev) > ANGLE_MAX_RAD:
        raise ValueError(f"psi_prev must lie in [-{ANGLE_MAX_RAD:g}, {ANGLE_MAX_RAD:g}] rad")
    work = ffi.new("sy_perception_work_t *")
    result = ffi.new("sy_yaw_result_t *")
    args = (pois_to_c(pois), sensor_to_c(sensor), search_to_c(search))
    if explore is None:
        status = lib.sy_desired_yaw(*args, psi_prev, work, result)
    else:
        status = lib.sy_desired_yaw_explore(*args, _explore_values(explore), psi_prev, work, result)
    check(status, "desired_yaw")
    return float(result.psi_d_rad), float(result.gamma_bar)


def explore_density(
    theta: np.ndarray | float, explore: np.ndarray
) -> tuple[np.ndarray | float, np.ndarray | float]:
    """E(theta) and dE/dtheta of the exploration values (``sy_explore_density``)."""
    x, shape = _angles("theta", theta)
    e = np.empty_like(x)
    de = np.empty_like(x)
    status = lib.sy_explore_density(
        _explore_values(explore), _buffer(x), len(x), _buffer(e), _buffer(de)
    )
    check(status, "explore_density")
    return _out(e, shape), _out(de, shape)
