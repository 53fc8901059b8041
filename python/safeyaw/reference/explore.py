"""Float64 reference of the exploration term (ours, not the paper's).

Written from the derivation in ``docs/perception.md`` ("Exploration"), not from the C core
(``sy_step_explore`` in ``controller.c``, ``add_explore`` in ``perception.c``).

The paper's density has points of interest only for obstacles already detected. The
exploration term adds, on J = 20 bearings theta_j = -pi + j 2 pi / J, the risk of an
obstacle that may have arrived unseen:

* c_j, the confidence that bearing j is still clear, is 1 while the camera has the bearing
  within +-sigma and otherwise decays as eq. ``Dissipation``:
  c_j <- c_j exp(-dt (v_o + |v_xy|) / rho), where rho / (v_o + |v_xy|) is the time in which
  an obstacle at the speed bound v_o and the UAV at its speed can close the range;
* h_j is eq. ``CBF`` of a hypothetical obstacle of radius r_o at the range edge rho on
  bearing j, at the UAV's height, closing at v_o, evaluated at mu_prev like every real
  obstacle;
* e_j = (1 - c_j) alpha_obs exp(-gamma h_j) M / (2 sigma): eq. ``Peak`` for that obstacle,
  times the chance that it is there, spread over one camera view, with M the density mass
  inside the range disc of a unit peak on the range edge (:func:`explore_mass`);
* E(theta), the radial integral of the exploration density, interpolates e_j with the C1
  smoothstep s(f) = f^2 (3 - 2 f); it is added to H in eq. ``ObjectiveFunction4``.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from safeyaw.angles import wrap_pi
from safeyaw.params import Sensor

__all__ = [
    "EXPLORE_BEARINGS",
    "bearings",
    "explore_density",
    "explore_mass",
    "explore_objective",
    "explore_values",
]

FloatArray = NDArray[np.float64]

#: Bearings of the exploration term (SY_EXPLORE_BEARINGS), 18 deg apart.
EXPLORE_BEARINGS = 20
_DELTA = 2.0 * math.pi / EXPLORE_BEARINGS
#: eq. Peak's exponent clamp (SY_RISK_EXP_MAX), as for real obstacles.
_RISK_EXP_MAX = 20.0
# Gauss-Legendre nodes per smoothstep piece: the integrand is a cubic times a cosine.
_GL_X, _GL_W = np.polynomial.legendre.leggauss(8)


def bearings() -> FloatArray:
    """theta_j = -pi + j 2 pi / J, j = 0 .. J - 1 [rad]."""
    return -math.pi + _DELTA * np.arange(EXPLORE_BEARINGS)


def _values(explore_h: ArrayLike) -> FloatArray:
    e = np.asarray(explore_h, dtype=float)
    if e.shape != (EXPLORE_BEARINGS,):
        raise ValueError(f"explore_h must have shape ({EXPLORE_BEARINGS},), got {e.shape}")
    if not np.all(np.isfinite(e)) or np.any(e < 0.0):
        raise ValueError("explore_h must be finite and >= 0")
    return e


def explore_density(theta: ArrayLike, explore_h: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """E(theta) and dE/dtheta: the smoothstep interpolation of e_j between bearings."""
    e = _values(explore_h)
    th = np.asarray(theta, dtype=float)
    x = np.mod(th + math.pi, 2.0 * math.pi) / _DELTA
    j = np.minimum(np.floor(x).astype(int), EXPLORE_BEARINGS - 1)
    f = x - j
    d = e[(j + 1) % EXPLORE_BEARINGS] - e[j]
    return e[j] + d * f * f * (3.0 - 2.0 * f), d * 6.0 * f * (1.0 - f) / _DELTA


def explore_mass(beta_obs: float, rho: float) -> float:
    """Mass of 1 / (beta |z - z_e|^2 + 1) over the disc |z| <= rho, z_e on its edge.

    Seen from a point on the circle the disc is the chord fan s <= 2 rho cos(phi),
    |phi| < pi / 2, so the mass is int (1 / (2 beta)) ln(1 + 4 beta rho^2 cos^2 phi) dphi
    = (pi / beta) ln((1 + sqrt(1 + 4 beta rho^2)) / 2), by
    int_0^{pi/2} ln(a^2 cos^2 x + b^2 sin^2 x) dx = pi ln((a + b) / 2).
    """
    return math.pi / beta_obs * math.log(0.5 * (1.0 + math.sqrt(1.0 + 4.0 * beta_obs * rho**2)))


def _quality(delta: FloatArray, sensor: Sensor) -> FloatArray:
    if sensor.quality == "binary":
        return np.ones_like(delta)
    return (np.cos(delta) - math.cos(sensor.kappa)) / (1.0 - math.cos(sensor.kappa))


def explore_objective(psi: ArrayLike, explore_h: ArrayLike, sensor: Sensor) -> FloatArray | float:
    """int_{psi - sigma}^{psi + sigma} E(theta) Q(psi - theta) dtheta, per psi: the
    exploration term's part of eq. ObjectiveFunction4, by Gauss-Legendre on each
    smoothstep piece of the window (exact to rounding for the cubic pieces times Q)."""
    e = _values(explore_h)
    psis = np.atleast_1d(np.asarray(psi, dtype=float))
    sigma = sensor.half_fov
    out = np.empty(len(psis))
    for i, p in enumerate(psis):
        lo, hi = p - sigma, p + sigma
        # knots theta_j (unwrapped) inside the window split it into smooth pieces
        k0 = math.ceil((lo + math.pi) / _DELTA)
        k1 = math.floor((hi + math.pi) / _DELTA)
        edges = [lo, *(-math.pi + _DELTA * np.arange(k0, k1 + 1)), hi]
        total = 0.0
        for a, b in itertools.pairwise(edges):
            if b <= a:
                continue
            th = 0.5 * (a + b) + 0.5 * (b - a) * _GL_X
            val, _ = explore_density(th, e)
            total += 0.5 * (b - a) * float(np.sum(_GL_W * val * _quality(p - th, sensor)))
        out[i] = total
    return out if np.ndim(psi) else float(out[0])


def explore_values(
    clear: ArrayLike,
    camera_yaw_rad: float,
    dt_s: float,
    v_m_s: ArrayLike,
    mu_prev_m_s2: ArrayLike,
    *,
    speed_m_s: float,
    radius_m: float,
    uav_radius_m: float,
    safety_factor: float,
    zeta: float,
    omega_n_rad_s: float,
    alpha_obs: float,
    gamma: float,
    beta_obs: float,
    sensor: Sensor,
) -> tuple[FloatArray, FloatArray]:
    """The next confidences c_j and the exploration values e_j (module docstring).

    ``clear`` is the previous c_j, ``camera_yaw_rad`` the heading of body x, ``dt_s`` the
    time since the last step (<= 0: no decay).
    """
    c = np.asarray(clear, dtype=float)
    theta = bearings()
    rho, sigma = sensor.range, sensor.half_fov
    off = wrap_pi(theta - camera_yaw_rad)
    v = np.asarray(v_m_s, dtype=float)
    decay = math.exp(-max(dt_s, 0.0) * (speed_m_s + math.hypot(v[0], v[1])) / rho)
    c_new = np.where(np.abs(off) <= sigma, 1.0, c * decay)
    mu = np.asarray(mu_prev_m_s2, dtype=float)
    barrier = safety_factor * (radius_m + uav_radius_m)
    u = np.stack([np.cos(theta), np.sin(theta), np.zeros_like(theta)], axis=1)
    # the obstacle at d = rho u closing at speed_m_s: d' = -speed u - v
    b = rho - barrier  # B
    vu = u @ v
    b_dot = -speed_m_s - vu  # u . d'
    perp2 = float(v @ v) - vu * vu  # |d'|^2 - (u . d')^2
    b_ddot = perp2 / rho - u @ mu  # + u . (a_obstacle - mu), a_obstacle = 0
    h = b_ddot + 2.0 * zeta * omega_n_rad_s * b_dot + omega_n_rad_s**2 * b
    alpha = alpha_obs * np.exp(np.minimum(-gamma * h, _RISK_EXP_MAX))
    scale = explore_mass(beta_obs, rho) / (2.0 * sigma)
    return c_new, (1.0 - c_new) * alpha * scale
