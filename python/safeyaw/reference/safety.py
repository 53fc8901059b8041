"""Float64 reference of the CBF and CLF rows of the CLF-CBF-QP (Section II of the paper).

CBF (eqs. ``SphericalSafeSet``, ``CBF``, ``CBFConstraint``, ``LinearCBFConstraint``) for
a moving sphere: with d = r_c - r, w = v_c - v, n = |d|, u = d / n,

    B = n - R,   B' = u . w,   B'' = (|w|^2 - (u . w)^2) / n + u . (a_c - mu),
    h(mu) = B'' + 2 zeta omega_n B' + omega_n^2 B  >= 0   <=>   A_cbf mu <= b_cbf.

Below ``CBF_MIN_DIST_M`` (UAV at the obstacle centre) u = [0, 0, -1] and the curvature
term is dropped; the status is CLAMPED.

CLF: V = e^T P e, e = [r_d - r; v_d - v], V' = 2 (P e) . [v_d - v; a_d - mu], and
V' <= -c V is a_clf . mu <= b_clf. The default c is :func:`safeyaw.reference.control.clf_rate`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from safeyaw.errors import Status
from safeyaw.reference.control import _default_gains, _finite, _matrix, _vector

__all__ = [
    "CBF_MIN_DIST_M",
    "CbfParams",
    "CbfRow",
    "ClfParams",
    "ClfRow",
    "cbf_h",
    "cbf_row",
    "cbf_terms",
    "clf_row",
]

#: Centre distance below which the CBF direction is undefined (SY_CBF_MIN_DIST_M) [m].
CBF_MIN_DIST_M = 1e-3


@dataclass(frozen=True)
class CbfParams:
    """Barrier of one spherical obstacle (eqs. ``SphericalSafeSet``, ``CBF``).

    Parameters
    ----------
    radius_m : float, m
        R, barrier radius including the UAV size, >= 0. Default 0.15 (paper Sec. IV:
        10 cm obstacles with safety factor 1.5).
    zeta : float
        Damping of the barrier dynamics, >= 1. Default 1.
    omega_n_rad_s : float, rad/s
        Natural frequency, > 0. Default 2 (chosen).
    reversal : bool
        Ours, not the paper's (default False: the paper's barrier). True: the barrier
        takes no credit for the obstacle moving away, which it may stop doing unseen (a
        bounce, a turn): the obstacle velocity's receding part along the line of sight is
        dropped before the row is built (docs/tracks.md).
    """

    radius_m: float = 0.15
    zeta: float = 1.0
    omega_n_rad_s: float = 2.0
    reversal: bool = False

    def __post_init__(self) -> None:
        radius = _finite("radius_m", self.radius_m)
        zeta = _finite("zeta", self.zeta)
        omega = _finite("omega_n_rad_s", self.omega_n_rad_s)
        if not radius >= 0:
            raise ValueError(f"radius_m must be >= 0 m, got {radius!r}")
        if not zeta >= 1:
            raise ValueError(f"zeta must be >= 1, got {zeta!r}")
        if not omega > 0:
            raise ValueError(f"omega_n_rad_s must be > 0 rad/s, got {omega!r}")
        object.__setattr__(self, "radius_m", radius)
        object.__setattr__(self, "zeta", zeta)
        object.__setattr__(self, "omega_n_rad_s", omega)
        if not isinstance(self.reversal, bool):
            raise ValueError(f"reversal must be a bool, got {self.reversal!r}")


@dataclass(frozen=True)
class ClfParams:
    """Quadratic CLF V = e^T P e matching the LQR.

    Parameters
    ----------
    p : (6, 6) array_like
        P, symmetric with a positive diagonal (the Riccati solution of :func:`lqr_gains`).
    rate_per_s : float, 1/s
        c in V' <= -c V, >= 0. Default :func:`clf_rate` for the default weights.
    """

    p: np.ndarray = field(default_factory=lambda: _default_gains()[1])
    rate_per_s: float = field(default_factory=lambda: _default_gains()[2])

    def __post_init__(self) -> None:
        p = _matrix("p", self.p, (6, 6))
        if np.max(np.abs(p - p.T)) > 1e-5 * np.max(np.abs(p)):
            raise ValueError("p must be symmetric")
        if not np.all(np.diag(p) > 0):
            raise ValueError("p must have a positive diagonal")
        rate = _finite("rate_per_s", self.rate_per_s)
        if not rate >= 0:
            raise ValueError(f"rate_per_s must be >= 0 1/s, got {rate!r}")
        object.__setattr__(self, "p", p)
        object.__setattr__(self, "rate_per_s", rate)


@dataclass(frozen=True)
class CbfRow:
    """One CBF row A_cbf mu <= b_cbf (eq. ``LinearCBFConstraint``).

    a : (3,) ndarray -- A_cbf (unit vector UAV -> obstacle centre); b : float, m/s^2 -- b_cbf;
    barrier_m : float, m -- B; barrier_rate_m_s : float, m/s -- B';
    h : float or None, m/s^2 -- h(mu) (eq. ``CBF``) if mu was given;
    status : Status -- CLAMPED for the degenerate geometry.
    """

    a: np.ndarray
    b: float
    barrier_m: float
    barrier_rate_m_s: float
    h: float | None
    status: Status


@dataclass(frozen=True)
class ClfRow:
    """The CLF row a_clf . mu <= b_clf (+ delta in the QP).

    a : (3,) ndarray; b : float; value : float -- V = e^T P e; status : Status.
    """

    a: np.ndarray
    b: float
    value: float
    status: Status


def cbf_terms(
    d: np.ndarray, v_c: np.ndarray, v: np.ndarray, params: CbfParams
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The mu-free terms of eq. ``CBF`` for arrays of obstacles (any leading shape).

    Parameters
    ----------
    d : (..., 3) ndarray, m
        Obstacle centres relative to the UAV, r_c - r.
    v_c, v : (..., 3) ndarray, m/s
        Obstacle and UAV velocities (broadcast against ``d``).
    params : CbfParams

    Returns
    -------
    u : (..., 3) ndarray
        Unit vector from the UAV to the centre ([0, 0, -1] below ``CBF_MIN_DIST_M``).
    barrier : (...) ndarray, m
        B = |d| - R.
    rate : (...) ndarray, m/s
        B' = u . w, w = v_c - v (with ``reversal``: v_c without its receding part).
    curvature : (...) ndarray, m/s^2
        (|w|^2 - (u . w)^2) / |d| (0 below ``CBF_MIN_DIST_M``).
    clamped : (...) ndarray of bool
        Below ``CBF_MIN_DIST_M``.
    """
    n = np.linalg.norm(d, axis=-1)
    clamped = n < CBF_MIN_DIST_M
    safe_n = np.where(clamped, 1.0, n)
    u = np.where(clamped[..., None], np.array([0.0, 0.0, -1.0]), d / safe_n[..., None])
    if params.reversal:
        # ours: the obstacle as if it stopped moving away along the line of sight
        v_c = v_c - np.maximum(np.einsum("...k,...k->...", u, v_c), 0.0)[..., None] * u
    w = v_c - v
    rate = np.einsum("...k,...k->...", u, w)
    curvature = np.where(clamped, 0.0, (np.einsum("...k,...k->...", w, w) - rate**2) / safe_n)
    return u, n - params.radius_m, rate, curvature, clamped


def cbf_h(
    d: np.ndarray,
    v_c: np.ndarray,
    v: np.ndarray,
    mu: np.ndarray,
    params: CbfParams,
    a_c: np.ndarray | None = None,
) -> np.ndarray:
    """h(mu) of eq. ``CBF`` for arrays of obstacles: the value :func:`cbf_row` returns as
    ``h``, for any leading shape (``d``, ``v_c`` (..., 3); ``v``, ``mu`` and ``a_c``
    broadcast against them) [m/s^2]."""
    u, barrier, rate, curvature, _ = cbf_terms(d, v_c, v, params)
    k1 = 2.0 * params.zeta * params.omega_n_rad_s
    k0 = params.omega_n_rad_s**2
    accel = curvature - np.einsum("...k,...k->...", u, np.broadcast_to(mu, u.shape))  # B''
    if a_c is not None:
        accel = accel + np.einsum("...k,...k->...", u, np.broadcast_to(a_c, u.shape))
    return np.asarray(accel + k1 * rate + k0 * barrier)


def cbf_row(
    r: object,
    v: object,
    r_c: object,
    v_c: object,
    params: CbfParams | None = None,
    a_c: object | None = None,
    mu: object | None = None,
) -> CbfRow:
    """CBF row of a moving spherical obstacle (eqs. ``CBF``, ``LinearCBFConstraint``).

    Parameters
    ----------
    r : (3,) array_like, m
        UAV position.
    v : (3,) array_like, m/s
        UAV velocity.
    r_c : (3,) array_like, m
        Obstacle centre.
    v_c : (3,) array_like, m/s
        Obstacle velocity.
    params : CbfParams
    a_c : (3,) array_like, m/s^2, optional
        Obstacle acceleration (zero if omitted).
    mu : (3,) array_like, m/s^2, optional
        UAV acceleration at which to evaluate h (eq. ``CBF``).

    Returns
    -------
    CbfRow
    """
    params = CbfParams() if params is None else params
    d = _vector("r_c", r_c) - _vector("r", r)
    v_c = _vector("v_c", v_c)
    v = _vector("v", v)
    a_c = np.zeros(3) if a_c is None else _vector("a_c", a_c)
    u, barrier_a, rate_a, curvature_a, clamped = cbf_terms(d, v_c, v, params)
    status = Status.CLAMPED if bool(clamped) else Status.OK
    barrier, rate = float(barrier_a), float(rate_a)
    k1 = 2.0 * params.zeta * params.omega_n_rad_s
    k0 = params.omega_n_rad_s**2
    b = float(u @ a_c + float(curvature_a) + k1 * rate + k0 * barrier)
    h = None
    if mu is not None:
        h = float(cbf_h(d, v_c, v, _vector("mu", mu), params, a_c))
    if not all(math.isfinite(x) for x in (b, barrier, rate)):
        raise ValueError("cbf_row: result is not finite (inputs too large)")
    return CbfRow(a=u, b=b, barrier_m=barrier, barrier_rate_m_s=rate, h=h, status=status)


def clf_row(
    r: object,
    v: object,
    r_d: object,
    v_d: object,
    params: ClfParams | None = None,
    a_d: object | None = None,
) -> ClfRow:
    """CLF row: V' <= -c V written as a_clf . mu <= b_clf.

    Parameters
    ----------
    r, r_d : (3,) array_like, m
        UAV and reference positions.
    v, v_d : (3,) array_like, m/s
        UAV and reference velocities.
    params : ClfParams
    a_d : (3,) array_like, m/s^2, optional
        Reference acceleration (zero if omitted).

    Returns
    -------
    ClfRow
    """
    params = ClfParams() if params is None else params
    e_r = _vector("r_d", r_d) - _vector("r", r)
    e_v = _vector("v_d", v_d) - _vector("v", v)
    a_d = np.zeros(3) if a_d is None else _vector("a_d", a_d)
    e = np.concatenate([e_r, e_v])
    p = params.p
    value = float(e @ p @ e)
    # V' = 2 e^T P [e_v; a_d - mu] = 2 e^T P [e_v; a_d] - 2 (e^T P[:, 3:]) mu
    grad = 2.0 * (e @ p[:, 3:])
    drift = 2.0 * float(e @ p @ np.concatenate([e_v, a_d]))
    return ClfRow(a=-grad, b=-params.rate_per_s * value - drift, value=value, status=Status.OK)
