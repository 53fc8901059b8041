"""Float64 reference of the safety-aware perception maths (paper Section III).

Written from the paper's equations, not from the C core. Equation names are the LaTeX labels of
``paper/safety-aware-perception.tex``. Angles are radians, lengths metres, times seconds.

Notes on the maths
------------------
* H (the unlabelled equation after ``ObjectiveFunction3``) is the closed-form radial integral
  ``int_0^rho Phi r dr``. The paper's ``arctan(rho sqrt(4ac - b^2) / (2c + b rho))`` is wrong by
  pi wherever ``2c + b rho < 0`` (an obstacle inside the range with a sharp peak): the angle is
  ``arctan((2a rho + b)/sqrt(D)) - arctan(b/sqrt(D))``, which lies in (0, pi), so ``atan2`` is
  used. ``D = 4ac - b^2`` is formed as ``4 beta (beta r_k^2 sin^2 phi + 1)`` (no cancellation),
  and the log term uses ``log1p`` unless its argument is close to -1.
* Gamma (eq. ``ObjectiveFunction4``) is integrated per point of interest in the wrapped
  relative bearing ``phi = theta - theta_k``, split at +-pi so each piece lies in [-pi, pi],
  with the substitution ``phi = w_k sinh(u)``. ``w_k`` is the distance of the nearest complex
  singularity of ``H_k`` from the real axis (a branch point at ``phi = i w_k``), which the
  substitution maps to ``u = i pi/2``; Gauss-Legendre in ``u`` then converges geometrically and
  the node count of each piece is chosen from its Bernstein-ellipse parameter (the entire
  factors, Q and the cos/sin content of a broad H, are accounted for by capping the
  singularity height at 1 rad). The cosine Q is formed as a product of sines (no cancellation
  for a small kappa). tests/test_reference_quadrature.py checks it against direct adaptive
  quadrature of eq. ObjectiveFunction for beta in [1e-3, 1e3] 1/m^2 (~1e-14 relative); one-off
  checks against quadrature of a cancellation-free integrand agreed to ~1e-14 up to 1e8.
* ``desired_yaw`` searches the grid ``psi_prev + j * increment``, so psi_prev itself is always a
  candidate, then polishes grid local maxima with scipy's bounded Brent method.
"""

from __future__ import annotations

import math
from functools import cache

import numpy as np
from numpy.typing import ArrayLike, NDArray

from safeyaw.angles import wrap_pi
from safeyaw.params import PointsOfInterest, Sensor, YawSearch
from safeyaw.reference.explore import explore_objective

__all__ = [
    "confidence",
    "density",
    "desired_yaw",
    "objective",
    "quality",
    "radial_integral",
    "risk_peak",
]

FloatArray = NDArray[np.float64]

_TWO_PI = 2.0 * math.pi
#: Target relative accuracy of each Gauss-Legendre piece of Gamma.
_GAMMA_TOL = 1e-14
#: Height (rad) above which the growth of the entire factors limits the node count.
_Y_CAP = 1.0
#: Node counts used for the pieces of Gamma (each piece uses the smallest sufficient one).
_NODE_LEVELS = (8, 12, 16, 24, 32, 48, 64, 96, 128, 192, 256, 384, 512)


# --------------------------------------------------------------------------- validation helpers


def _finite_array(name: str, value: ArrayLike) -> FloatArray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a real number or array of real numbers") from exc
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite (no NaN or inf)")
    return arr


def _finite_scalar(
    name: str, value: object, low: float | None = None, strict: bool = False
) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a real scalar, got {type(value).__name__}")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if low is not None:
        if strict and not value > low:
            raise ValueError(f"{name} must be > {low:g}, got {value!r}")
        if not strict and not value >= low:
            raise ValueError(f"{name} must be >= {low:g}, got {value!r}")
    return value


def _check_type(name: str, value: object, cls: type) -> None:
    if not isinstance(value, cls):
        raise ValueError(
            f"{name} must be a safeyaw.params.{cls.__name__}, got {type(value).__name__}"
        )


def _as_output(arr: FloatArray, like: FloatArray) -> FloatArray | float:
    return float(arr) if like.ndim == 0 else arr


# --------------------------------------------------------------------------- Peak, Dissipation


def risk_peak(h: ArrayLike, alpha_obs: float, gamma: float) -> FloatArray | float:
    """Density peak height from the CBF value (eq. Peak).

    ``alpha_k = alpha_obs * exp(-gamma * h_k)``.

    Parameters
    ----------
    h : array_like, CBF units (m/s^2 for the second-order CBF of eq. CBF)
        CBF constraint value(s) h_k; finite, any sign.
    alpha_obs : float, density units
        Nominal peak height, >= 0.
    gamma : float, 1/(CBF units)
        Risk decay rate, >= 0.

    Returns
    -------
    alpha : ndarray or float, density units
        Same shape as ``h`` (a float for a scalar ``h``).

    Raises
    ------
    ValueError
        Non-finite or out-of-range inputs, or a result that overflows float64.
    """
    h_arr = _finite_array("h", h)
    alpha_obs = _finite_scalar("alpha_obs", alpha_obs, 0.0)
    gamma = _finite_scalar("gamma", gamma, 0.0)
    with np.errstate(over="ignore"):
        out = alpha_obs * np.exp(-gamma * h_arr)
    if not np.all(np.isfinite(out)):
        raise ValueError("h is so negative that alpha_obs*exp(-gamma*h) overflows float64")
    return _as_output(out, h_arr)


def confidence(tau: ArrayLike, beta_obs: float, lam: float) -> FloatArray | float:
    """Density dissipation from the time since last observation (eq. Dissipation).

    ``beta_k = beta_obs * exp(-lam * tau_k)``. The result underflows to 0 for
    ``lam * tau > ~745``, which :class:`~safeyaw.params.PointsOfInterest` rejects.

    Parameters
    ----------
    tau : array_like, s
        Time since the obstacle was last seen, >= 0.
    beta_obs : float, 1/m^2
        Nominal dissipation factor, > 0.
    lam : float, 1/s
        Confidence decay rate, >= 0.

    Returns
    -------
    beta : ndarray or float, 1/m^2
        Same shape as ``tau``.
    """
    tau_arr = _finite_array("tau", tau)
    if np.any(tau_arr < 0):
        raise ValueError("tau must be >= 0 s")
    beta_obs = _finite_scalar("beta_obs", beta_obs, 0.0, strict=True)
    lam = _finite_scalar("lam", lam, 0.0)
    return _as_output(beta_obs * np.exp(-lam * tau_arr), tau_arr)


# --------------------------------------------------------------------------- Phi and Q


def density(r: ArrayLike, theta: ArrayLike, pois: PointsOfInterest) -> FloatArray | float:
    """Polar density Phi(r, theta) (eq. PolarDensityFunction).

    ``Phi = sum_k alpha_k / (beta_k [r^2 - 2 r r_k cos(theta - theta_k) + r_k^2] + 1)``; the
    squared distance is evaluated as ``(r - r_k)^2 + 4 r r_k sin^2((theta - theta_k)/2)``.

    Parameters
    ----------
    r : array_like, m
        Radius, >= 0; broadcast against ``theta``.
    theta : array_like, rad
        Bearing in the inertially aligned body frame.
    pois : PointsOfInterest
        The N points (N = 0 gives zeros).

    Returns
    -------
    phi : ndarray or float, density units
        Shape ``broadcast(r, theta)``.
    """
    _check_type("pois", pois, PointsOfInterest)
    r_arr = _finite_array("r", r)
    th_arr = _finite_array("theta", theta)
    if np.any(r_arr < 0):
        raise ValueError("r must be >= 0 m")
    try:
        r_b, th_b = np.broadcast_arrays(r_arr, th_arr)
    except ValueError as exc:
        raise ValueError(f"r {r_arr.shape} and theta {th_arr.shape} do not broadcast") from exc
    out = np.zeros(r_b.shape)
    for rk, tk, ak, bk in zip(pois.r, pois.theta, pois.alpha, pois.beta, strict=True):
        s = np.sin(0.5 * (th_b - tk))
        d2 = (r_b - rk) ** 2 + 4.0 * r_b * rk * s * s
        out = out + ak / (bk * d2 + 1.0)
    return _as_output(out, r_b)


def quality(delta: ArrayLike, sensor: Sensor) -> FloatArray | float:
    """Sensor quality Q(delta), delta = psi - theta (eqs. BinaryQualityFunction,
    PolarQualityFunction).

    With ``d = wrap(delta)`` in (-pi, pi]: Q = 0 for ``|d| > sigma``; otherwise 1 (binary) or
    ``(cos d - cos kappa) / (1 - cos kappa)`` (cosine), evaluated as
    ``sin((kappa + d)/2) sin((kappa - d)/2) / sin^2(kappa/2)``.

    Parameters
    ----------
    delta : array_like, rad
        Angle between the camera axis and the bearing.
    sensor : Sensor
        half_fov sigma, kappa (>= sigma, so Q >= 0), quality kind.

    Returns
    -------
    q : ndarray or float, dimensionless in [0, 1]
        Same shape as ``delta``.
    """
    _check_type("sensor", sensor, Sensor)
    d_arr = _finite_array("delta", delta)
    return _as_output(_quality_wrapped(np.asarray(wrap_pi(d_arr)), sensor), d_arr)


def _quality_wrapped(d: FloatArray, sensor: Sensor) -> FloatArray:
    inside = np.abs(d) <= sensor.half_fov
    if sensor.quality == "binary":
        return np.where(inside, 1.0, 0.0)
    k = sensor.kappa
    q = np.sin(0.5 * (k + d)) * np.sin(0.5 * (k - d)) / math.sin(0.5 * k) ** 2
    return np.where(inside, q, 0.0)


# --------------------------------------------------------------------------- H


def _h_terms(
    cos_phi: FloatArray,
    sin_phi: FloatArray,
    sin_half: FloatArray,
    r_k: FloatArray,
    alpha: FloatArray,
    beta: FloatArray,
    rho: float,
) -> FloatArray:
    """Per-point H_k at relative bearings phi (all arguments broadcast), closed form."""
    c = beta * r_k * r_k + 1.0
    # a rho^2 + b rho + c, written as a sum of non-negative terms
    num = beta * ((rho - r_k) ** 2 + 4.0 * rho * r_k * sin_half * sin_half) + 1.0
    x = beta * rho * (rho - 2.0 * r_k * cos_phi) / c  # = num/c - 1
    ratio = num / c
    with np.errstate(divide="ignore", invalid="ignore"):
        log_term = np.where(ratio < 0.5, np.log(ratio), np.log1p(np.maximum(x, -0.5)))
    sqrt_d = 2.0 * np.sqrt(beta * (beta * r_k * r_k * sin_phi * sin_phi + 1.0))
    b = -2.0 * beta * r_k * cos_phi
    angle = np.arctan2(rho * sqrt_d, 2.0 * c + b * rho)  # in (0, pi): NOT arctan(ratio)
    return alpha / (2.0 * beta) * (log_term - (2.0 * b / sqrt_d) * angle)


def radial_integral(theta: ArrayLike, pois: PointsOfInterest, sensor: Sensor) -> FloatArray | float:
    """Radial integral H(theta) = int_0^rho Phi(r, theta) r dr, closed form (unlabelled
    equation after eq. ObjectiveFunction3).

    ``H = sum_k alpha_k/(2 beta_k) [ln((a rho^2 + b rho + c)/c)
    - 2b/sqrt(4ac - b^2) * atan2(rho sqrt(4ac - b^2), 2c + b rho)]`` with ``a = beta_k``,
    ``b = -2 beta_k r_k cos(theta - theta_k)``, ``c = beta_k r_k^2 + 1``. The paper's arctan is
    replaced by atan2 (it is off by pi where ``2c + b rho < 0``).

    Parameters
    ----------
    theta : array_like, rad
        Bearing(s).
    pois : PointsOfInterest
        The N points (N = 0 gives zeros).
    sensor : Sensor
        Only ``range`` (rho, m) is used.

    Returns
    -------
    h : ndarray or float, density units * m^2
        Same shape as ``theta``.
    """
    _check_type("pois", pois, PointsOfInterest)
    _check_type("sensor", sensor, Sensor)
    th_arr = _finite_array("theta", theta)
    if pois.count == 0:
        return _as_output(np.zeros(th_arr.shape), th_arr)
    phi = th_arr[..., None] - pois.theta  # (..., N)
    s_half = np.sin(0.5 * phi)
    c_half = np.cos(0.5 * phi)
    cos_phi = 1.0 - 2.0 * s_half * s_half
    sin_phi = 2.0 * s_half * c_half
    terms = _h_terms(cos_phi, sin_phi, s_half, pois.r, pois.alpha, pois.beta, sensor.range)
    return _as_output(terms.sum(axis=-1), th_arr)


# --------------------------------------------------------------------------- Gamma


@cache
def _gauss_legendre(n: int) -> tuple[FloatArray, FloatArray]:
    x, w = np.polynomial.legendre.leggauss(n)
    x.setflags(write=False)
    w.setflags(write=False)
    return x, w


def _singularity_height(r_k: FloatArray, beta: FloatArray, rho: float) -> FloatArray:
    """Imaginary part y* of the branch point of H_k(phi) nearest the real phi axis.

    A root of ``beta (r^2 - 2 r r_k cos phi + r_k^2) + 1`` enters [0, rho] at ``phi = i y*``:
    ``cosh y* = min_{0<r<=rho} (beta (r^2 + r_k^2) + 1) / (2 beta r r_k)``. The minimiser is
    ``r* = sqrt(r_k^2 + 1/beta)`` (double root, ``y* = asinh(1/(sqrt(beta) r_k))``) when
    ``r* <= rho``, else the endpoint ``r = rho``.
    """
    r_safe = np.maximum(r_k, 1e-100)
    inner = np.arcsinh(1.0 / (np.sqrt(beta) * r_safe))
    z = (beta * (rho - r_k) ** 2 + 1.0) / (2.0 * beta * rho * r_safe)
    zs = np.minimum(z, 1.0)
    # acosh(1 + z), accurate for small z
    outer = np.where(z > 1.0, np.arccosh(1.0 + z), np.log1p(zs + np.sqrt(zs * (zs + 2.0))))
    r_star = np.sqrt(r_k * r_k + 1.0 / beta)
    return np.minimum(np.where(r_star <= rho, inner, outer), 50.0)


def _bernstein_rho(s: NDArray[np.complex128], mid: FloatArray, half: FloatArray) -> FloatArray:
    """Bernstein-ellipse parameter of the interval (mid +- half) through the point s."""
    z = (s - mid) / half
    root = np.sqrt(z - 1.0) * np.sqrt(z + 1.0)
    rho: FloatArray = np.maximum(np.abs(z + root), np.abs(z - root))
    return rho


def _gamma_per_psi(
    psi: FloatArray, pois: PointsOfInterest, sensor: Sensor, tol: float
) -> FloatArray:
    """Gamma at the flat array ``psi`` (validated inputs)."""
    keep = pois.alpha > 0
    out = np.zeros(psi.shape)
    if not np.any(keep) or psi.size == 0:
        return out
    r_k = pois.r[keep]
    th_k = pois.theta[keep]
    alpha = pois.alpha[keep]
    beta = pois.beta[keep]
    sigma = sensor.half_fov
    rho = sensor.range

    y_star = _singularity_height(r_k, beta, rho)
    width = np.clip(y_star, 1e-12, math.pi)  # substitution phi = width * sinh(u)

    # Window of point k in phi = theta - theta_k: centre c = wrap(psi - theta_k), c +- sigma.
    centre = wrap_pi(psi[:, None] - th_k[None, :])  # (P, K)
    lo = centre - sigma
    hi = centre + sigma
    # Piece A lies in [-pi, pi]; piece B (shifted by 2 pi) exists when the window crosses +-pi.
    a_lo = np.maximum(lo, -math.pi)
    a_hi = np.minimum(hi, math.pi)
    b_lo = np.where(lo < -math.pi, lo + _TWO_PI, -math.pi)
    b_hi = np.where(lo < -math.pi, math.pi, hi - _TWO_PI)
    has_b = (lo < -math.pi) | (hi > math.pi)

    p_idx, k_idx = np.nonzero(np.ones_like(centre, dtype=bool))
    pieces_lo = np.concatenate([a_lo.ravel(), b_lo[has_b]])
    pieces_hi = np.concatenate([a_hi.ravel(), b_hi[has_b]])
    b_p, b_k = np.nonzero(has_b)
    piece_p = np.concatenate([p_idx, b_p])
    piece_k = np.concatenate([k_idx, b_k])
    # c + shift, so that (c + shift) - phi is the true psi - theta on piece B as well
    piece_c = np.concatenate(
        [centre.ravel(), centre[has_b] + np.where(lo[has_b] < -math.pi, _TWO_PI, -_TWO_PI)]
    )
    u_lo = np.arcsinh(pieces_lo / width[piece_k])
    u_hi = np.arcsinh(pieces_hi / width[piece_k])
    nonempty = u_hi > u_lo  # a piece B can round to zero length
    piece_p, piece_k, piece_c, u_lo, u_hi = (
        a[nonempty] for a in (piece_p, piece_k, piece_c, u_lo, u_hi)
    )
    w = width[piece_k]
    mid = 0.5 * (u_lo + u_hi)
    half = 0.5 * (u_hi - u_lo)

    # Node count from the nearest singularity in u: the branch point i*y* (and its periodic
    # copies at +-2 pi + i*y*), mapped through u = asinh(phi / w).
    # Q (and the cos/sin content of a broad H) is entire but grows off the real axis: treat
    # it as a singularity at height _Y_CAP, so broad peaks and wide windows get enough nodes.
    ys = np.minimum(y_star[piece_k], _Y_CAP)
    rho_min = np.full(mid.shape, np.inf)
    for shift in (0.0, _TWO_PI, -_TWO_PI):
        s = np.arcsinh((shift + 1j * ys) / w)
        rho_min = np.minimum(rho_min, _bernstein_rho(s, mid, half))
    # The integrand is singular ON the ellipse: use a slightly smaller one, plus a margin.
    rho_eff = 1.0 + 0.85 * (np.maximum(rho_min, 1.0 + 1e-6) - 1.0)
    need = (math.log(1.0 / tol) + 3.0) / (2.0 * np.log(rho_eff))

    contrib = np.zeros(mid.shape)
    q_cos = sensor.quality == "cosine"
    half_k = 0.5 * sensor.kappa
    q_scale = 1.0 / math.sin(half_k) ** 2
    level_of = np.searchsorted(np.asarray(_NODE_LEVELS), need)
    level_of = np.minimum(level_of, len(_NODE_LEVELS) - 1)
    for lev in np.unique(level_of):
        sel = np.nonzero(level_of == lev)[0]
        x, wts = _gauss_legendre(_NODE_LEVELS[lev])
        u = mid[sel, None] + half[sel, None] * x[None, :]
        ws = w[sel, None]
        phi = ws * np.sinh(u)
        jac = ws * np.cosh(u)
        s_half = np.sin(0.5 * phi)
        c_half = np.cos(0.5 * phi)
        cos_phi = 1.0 - 2.0 * s_half * s_half
        sin_phi = 2.0 * s_half * c_half
        kk = piece_k[sel, None]
        hk = _h_terms(cos_phi, sin_phi, s_half, r_k[kk], alpha[kk], beta[kk], rho)
        if q_cos:
            # Q(d) = (cos d - cos kappa)/(1 - cos kappa), d = psi - theta, without cancellation
            half_d = 0.5 * (piece_c[sel, None] - phi)
            q = np.maximum(np.sin(half_k + half_d) * np.sin(half_k - half_d) * q_scale, 0.0)
        else:
            q = 1.0
        contrib[sel] = half[sel] * ((hk * q * jac) @ wts)
    np.add.at(out, piece_p, contrib)
    return out


def objective(
    psi: ArrayLike,
    pois: PointsOfInterest,
    sensor: Sensor,
    search: YawSearch | None = None,
    explore: ArrayLike | None = None,
) -> FloatArray | float:
    """Observed risk Gamma(psi) = int_{psi-sigma}^{psi+sigma} H(theta) Q(psi - theta) dtheta
    (eq. ObjectiveFunction4, equal to the double integral of eq. ObjectiveFunction).

    Evaluated to about 1e-13 relative by per-point Gauss-Legendre quadrature in a sinh-mapped
    relative bearing (see the module notes), vectorised over ``psi``.

    Parameters
    ----------
    psi : array_like, rad
        Camera yaw(s) (inertial yaw of body x).
    pois : PointsOfInterest
        The N points (N = 0 gives zeros).
    sensor : Sensor
        sigma, kappa, rho and the quality kind.
    search : YawSearch, optional
        Accepted for API parity with ``safeyaw.core`` and ignored: the C core samples H at
        ``search.h_step``; the reference integrates accurately.
    explore : (20,) array_like, optional
        Ours, not the paper's: the exploration values e_j; their density E is added to H
        (:mod:`safeyaw.reference.explore`).

    Returns
    -------
    gamma : ndarray or float, density units * m^2 * rad
        Same shape as ``psi``.
    """
    _check_type("pois", pois, PointsOfInterest)
    _check_type("sensor", sensor, Sensor)
    if search is not None:
        _check_type("search", search, YawSearch)
    psi_arr = _finite_array("psi", psi)
    flat = _gamma_per_psi(psi_arr.ravel(), pois, sensor, _GAMMA_TOL)
    if explore is not None:
        flat = flat + explore_objective(psi_arr.ravel(), explore, sensor)
    return _as_output(flat.reshape(psi_arr.shape), psi_arr)


def _objective_bar(
    psi: FloatArray,
    pois: PointsOfInterest,
    sensor: Sensor,
    penalty: float,
    psi_prev: float,
    tol: float = _GAMMA_TOL,
    explore: FloatArray | None = None,
) -> FloatArray:
    d = wrap_pi(psi - psi_prev)
    gamma = _gamma_per_psi(psi, pois, sensor, tol)
    if explore is not None:
        gamma = gamma + explore_objective(psi, explore, sensor)
    return gamma - penalty * d * d


def desired_yaw(
    pois: PointsOfInterest,
    sensor: Sensor,
    search: YawSearch,
    psi_prev: float,
    explore: ArrayLike | None = None,
) -> tuple[float, float]:
    """Desired yaw psi_d = argmax Gamma_bar (eqs. ObjectiveFunction5, DesiredYaw).

    ``Gamma_bar(psi) = Gamma(psi) - penalty * wrap(psi - psi_prev)^2`` (wrapped, so the yaw does
    not jump at +-pi). Gamma_bar is evaluated on the grid ``psi_prev + j * increment``; the
    ``max_candidates`` best grid local maxima are polished with a bounded scalar optimiser on
    +-increment around each, and the best polished point is returned.

    Parameters
    ----------
    pois : PointsOfInterest
        The N points. N = 0 (or all alpha_k = 0 with no penalty) returns
        ``(wrap(psi_prev), 0.0)``.
    sensor : Sensor
        sigma, kappa, rho, quality kind.
    search : YawSearch
        ``increment`` (rad), ``penalty`` (Gamma units / rad^2), ``max_candidates``.
    psi_prev : float, rad
        psi_{d,0}, the previous desired yaw.
    explore : (20,) array_like, optional
        Ours: exploration values e_j whose density is added to H (see :func:`objective`).

    Returns
    -------
    psi_d : float, rad
        In (-pi, pi].
    gamma_bar : float, density units * m^2 * rad
        Gamma_bar(psi_d).
    """
    _check_type("pois", pois, PointsOfInterest)
    _check_type("sensor", sensor, Sensor)
    _check_type("search", search, YawSearch)
    psi_prev = _finite_scalar("psi_prev", psi_prev)
    prev_w = float(wrap_pi(psi_prev))
    ex = None if explore is None else np.asarray(explore, dtype=float)
    no_explore = ex is None or not np.any(ex > 0)
    if (pois.count == 0 or not np.any(pois.alpha > 0)) and no_explore:
        return prev_w, 0.0
    from scipy.optimize import minimize_scalar  # scipy is only needed here

    eps = search.penalty
    m = search.search_steps
    step = _TWO_PI / m
    grid = prev_w + step * np.arange(m)
    vals = _objective_bar(grid, pois, sensor, eps, prev_w, explore=ex)
    is_max = (vals >= np.roll(vals, 1)) & (vals >= np.roll(vals, -1))
    cand = np.nonzero(is_max)[0]
    cand = cand[np.argsort(-vals[cand], kind="stable")][: search.max_candidates]

    best_psi, best_val = float(grid[cand[0]]), float(vals[cand[0]])
    for j in cand:
        centre = float(grid[j])
        res = minimize_scalar(
            lambda x: (
                -float(_objective_bar(np.array([x]), pois, sensor, eps, prev_w, explore=ex)[0])
            ),
            bounds=(centre - step, centre + step),
            method="bounded",
            options={"xatol": 1e-10},
        )
        for x, v in ((float(res.x), -float(res.fun)), (centre, float(vals[j]))):
            if v > best_val:
                best_psi, best_val = x, v
    return float(wrap_pi(best_psi)), best_val
