"""Float64 reference of the CLF-CBF-QP safety filter (eq. ``QPFilter``) and its fallback.

The problem, in the paper's notation::

    minimise   1/2 mu_qp^T diag(h_diag) mu_qp + 1/2 xi delta^2,   mu = mu_d + mu_qp
    subject to A_cbf mu <= b_cbf,   a_clf . mu <= b_clf + delta,
               mu_min <= mu <= mu_max,   delta >= 0.

It is solved exactly by a float64 dual active-set method on the least-distance form
(u = D^(1/2) (x - x0), unit rows), with the working set factorised by NumPy QR. When
the CBF rows contradict the box, the documented two-phase fallback of
``firmware/core/include/safeyaw/qp.h`` is applied (see :func:`solve_safety_qp`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import cast

import numpy as np
from numpy.typing import ArrayLike

from safeyaw.errors import SafeyawError, Status

__all__ = [
    "H_RATIO_MAX",
    "LIFT",
    "MAX_ABS",
    "MAX_ITER",
    "MAX_OBSTACLES",
    "NULL_ROW",
    "RELAX_REL",
    "WEIGHT_MAX",
    "WEIGHT_MIN",
    "QPResult",
    "phase1_lift",
    "solve_safety_qp",
]

# Mirrors of safeyaw/qp.h (input limits and fallback constants).
MAX_OBSTACLES = 32  # SY_MAX_OBSTACLES
MAX_ABS = 1.0e6  # SY_QP_MAX_ABS
WEIGHT_MIN, WEIGHT_MAX = 1.0e-6, 1.0e6  # SY_QP_WEIGHT_MIN, SY_QP_WEIGHT_MAX
H_RATIO_MAX = 1.0e4  # SY_QP_H_RATIO_MAX: largest max(h_diag) / min(h_diag)
NULL_ROW = 1.0e-9  # SY_QP_NULL_ROW
LIFT = 100.0  # SY_QP_LIFT
RELAX_REL = 8192.0 * float(np.finfo(np.float32).eps)  # SY_QP_RELAX_REL (~1e-3)
MAX_ITER = 100  # sy_qp_settings_default().max_iter

_TOL = 1e-11  # float64 primal/dual tolerance (relative)
_TOL_DEP = 1e-9  # residual below which a unit row is dependent on the working set


@dataclass(frozen=True)
class QPResult:
    """Solution of eq. ``QPFilter``.

    Attributes
    ----------
    mu : (3,) ndarray, m/s^2
        Filtered command mu_d + mu_qp, always finite and inside the box.
    delta : float, CLF units
        CLF slack, >= 0.
    status : Status
        ``OK``, ``QP_INFEASIBLE`` (fallback returned) or ``QP_ITERATION_LIMIT``.
    iterations : int
        Active-set iterations over all phases.
    cbf_relax : float, m/s^2
        t_relax of the fallback (row k relaxed by ``|A_k| t_relax``); 0 when feasible.
    cbf_violation : float, m/s^2
        ``max_k (A_k mu - b_k) / |A_k|`` at ``mu`` on the original rows (0 if no rows).
    phase : int
        0 solved directly, 1 relaxed QP of the fallback, 2 phase-1 point returned.
    active_cbf : tuple of int
        CBF rows in the final working set.
    """

    mu: np.ndarray
    delta: float
    status: Status
    iterations: int
    cbf_relax: float = 0.0
    cbf_violation: float = 0.0
    phase: int = 0
    active_cbf: tuple[int, ...] = ()


def _ldp(M: np.ndarray, d: np.ndarray, max_iter: int) -> tuple[Status, np.ndarray, int, list[int]]:
    """Dual active set for min 1/2 |u|^2 s.t. M u <= d (rows unit length or zero)."""
    n = M.shape[1]
    used = np.any(M != 0.0, axis=1)
    W: list[int] = []
    lam = np.zeros(0)
    u = np.zeros(n)
    it = 0
    while True:
        if W:
            Q, R = np.linalg.qr(M[W].T)
            y = np.linalg.solve(R.T, d[W])
            lam_star = -np.linalg.solve(R, y)
        else:
            Q = np.zeros((n, 0))
            R = np.zeros((0, 0))
            y = lam_star = np.zeros(0)
        tol = _TOL * max(1.0, float(np.max(np.abs(lam_star), initial=0.0)))
        neg = np.flatnonzero(lam_star < -tol)
        if neg.size:
            if it >= max_iter:
                return Status.QP_ITERATION_LIMIT, u, it, W
            it += 1
            steps = lam[neg] / (lam[neg] - lam_star[neg])
            k = int(neg[np.argmin(steps)])
            lam = np.maximum(lam + float(np.min(steps)) * (lam_star - lam), 0.0)
            del W[k]
            lam = np.delete(lam, k)
            continue
        lam = np.maximum(lam_star, 0.0)
        u = Q @ y
        viol = M @ u - d
        thr = _TOL * (np.abs(d) + np.linalg.norm(u) + 1e-300)
        viol[~used] = -np.inf
        viol[W] = -np.inf
        j = int(np.argmax(viol))
        if viol[j] <= thr[j]:
            return Status.OK, u, it, W
        if it >= max_iter:
            return Status.QP_ITERATION_LIMIT, u, it, W
        it += 1
        m = M[j]
        rc = Q.T @ m
        r = m - Q @ rc
        if len(W) < n and np.linalg.norm(r) > _TOL_DEP:
            W.append(j)
            lam = np.append(lam, 0.0)
            continue
        c = np.linalg.solve(R, rc)
        pos = np.flatnonzero(c > _TOL * max(1.0, float(np.max(np.abs(c)))))
        if not pos.size:
            return Status.QP_INFEASIBLE, u, it, W
        steps = lam[pos] / c[pos]
        k = int(pos[np.argmin(steps)])
        alpha = float(np.min(steps))
        lam = np.maximum(lam - alpha * c, 0.0)
        del W[k]
        lam = np.delete(lam, k)
        W.append(j)
        lam = np.append(lam, alpha)


def _rows(
    G: np.ndarray, g: np.ndarray, x0: np.ndarray, xs: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Unit LDP rows of G x <= g with x = x0 + xs * u (zero rows stay zero)."""
    V = G * xs
    s = np.linalg.norm(V, axis=1)
    ok = s > 0.0
    M = np.zeros_like(V)
    d = np.zeros(len(g))
    M[ok] = V[ok] / s[ok, None]
    d[ok] = (g[ok] - G[ok] @ x0) / s[ok]
    return M, d


def _main_rows(
    A: np.ndarray,
    b: np.ndarray,
    norms: np.ndarray,
    a_clf: np.ndarray,
    b_clf: float,
    mu_min: np.ndarray,
    mu_max: np.ndarray,
    relax: float,
) -> tuple[np.ndarray, np.ndarray]:
    n = len(b)
    G = np.zeros((n + 8, 4))
    g = np.zeros(n + 8)
    live = norms > 0.0
    G[:n, :3][live] = A[live]
    g[:n][live] = b[live] + norms[live] * relax
    G[n, :3] = a_clf
    G[n, 3] = -1.0
    g[n] = b_clf
    for j in range(3):
        G[n + 1 + j, j] = 1.0
        g[n + 1 + j] = mu_max[j]
        G[n + 4 + j, j] = -1.0
        g[n + 4 + j] = -mu_min[j]
    G[n + 7, 3] = -1.0
    return G, g


def phase1_lift(mu_d: np.ndarray, mu_min: np.ndarray, mu_max: np.ndarray) -> float:
    """T = LIFT (1 + R), R the largest distance from mu_d to a corner of the box."""
    reach = np.maximum(np.abs(mu_d - mu_min), np.abs(mu_d - mu_max))
    return LIFT * (1.0 + float(np.linalg.norm(reach)))


def _vector(name: str, value: object, shape: tuple[int, ...]) -> np.ndarray:
    arr = np.array(value, dtype=float)
    if arr.shape != shape:
        raise SafeyawError(Status.ERR_COUNT, "solve_safety_qp", f"{name} must have shape {shape}")
    if not np.all(np.isfinite(arr)):
        raise SafeyawError(Status.ERR_NONFINITE, "solve_safety_qp", f"{name} must be finite")
    return arr


def _validate(
    mu_d: ArrayLike,
    A_cbf: ArrayLike,
    b_cbf: ArrayLike,
    a_clf: ArrayLike,
    b_clf: float,
    mu_min: ArrayLike,
    mu_max: ArrayLike,
    h_diag: ArrayLike,
    xi: float,
) -> dict[str, np.ndarray]:
    A = np.array(A_cbf, dtype=float)
    if A.size == 0:
        A = A.reshape(0, 3)
    if A.ndim != 2 or A.shape[1] != 3 or A.shape[0] > MAX_OBSTACLES:
        raise SafeyawError(
            Status.ERR_COUNT, "solve_safety_qp", f"A_cbf must be (N, 3), N <= {MAX_OBSTACLES}"
        )
    n = A.shape[0]
    vals = {
        "mu_d": _vector("mu_d", mu_d, (3,)),
        "A_cbf": _vector("A_cbf", A, (n, 3)),
        "b_cbf": _vector("b_cbf", np.reshape(b_cbf, -1) if n == 0 else b_cbf, (n,)),
        "a_clf": _vector("a_clf", a_clf, (3,)),
        "b_clf": _vector("b_clf", b_clf, ()),
        "mu_min": _vector("mu_min", mu_min, (3,)),
        "mu_max": _vector("mu_max", mu_max, (3,)),
        "h_diag": _vector("h_diag", h_diag, (3,)),
        "xi": _vector("xi", xi, ()),
    }
    for name in ("A_cbf", "b_cbf", "a_clf", "b_clf", "mu_d", "mu_min", "mu_max"):
        if np.any(np.abs(vals[name]) > MAX_ABS):
            raise SafeyawError(Status.ERR_RANGE, "solve_safety_qp", f"|{name}| > {MAX_ABS:g}")
    for name in ("h_diag", "xi"):
        w = vals[name]
        if np.any(w < WEIGHT_MIN) or np.any(w > WEIGHT_MAX):
            raise SafeyawError(
                Status.ERR_RANGE,
                "solve_safety_qp",
                f"{name} must lie in [{WEIGHT_MIN:g}, {WEIGHT_MAX:g}]",
            )
    h = vals["h_diag"]
    if np.max(h) > H_RATIO_MAX * np.min(h):
        raise SafeyawError(
            Status.ERR_RANGE, "solve_safety_qp", f"max(h_diag)/min(h_diag) > {H_RATIO_MAX:g}"
        )
    if np.any(vals["mu_min"] > vals["mu_max"]):
        raise SafeyawError(Status.ERR_RANGE, "solve_safety_qp", "mu_min must be <= mu_max")
    return vals


def solve_safety_qp(
    mu_d: ArrayLike,
    A_cbf: ArrayLike,
    b_cbf: ArrayLike,
    a_clf: ArrayLike,
    b_clf: float,
    mu_min: ArrayLike,
    mu_max: ArrayLike,
    h_diag: ArrayLike,
    xi: float,
) -> QPResult:
    """Solve the CLF-CBF-QP (eq. ``QPFilter``), with the documented fallback.

    Parameters
    ----------
    mu_d : (3,) array_like, m/s^2
        Nominal (LQR) command.
    A_cbf : (N, 3) array_like
        CBF rows, ``A_cbf mu <= b_cbf``; N <= 32.
    b_cbf : (N,) array_like, m/s^2 (for unit rows)
        CBF right-hand sides.
    a_clf : (3,) array_like, CLF units per m/s^2
        CLF row, ``a_clf . mu <= b_clf + delta``.
    b_clf : float, CLF units
    mu_min, mu_max : (3,) array_like, m/s^2
        Box, ``mu_min <= mu_max``.
    h_diag : (3,) array_like, 1/(m/s^2)^2
        Diagonal of H_qp, each in [1e-6, 1e6], max/min <= 1e4 (float32 conditioning).
    xi : float
        Slack weight, in [1e-6, 1e6].

    Returns
    -------
    QPResult
        ``mu`` (in the box), ``delta``, ``status``, ``iterations`` and diagnostics.

    Raises
    ------
    SafeyawError
        (a ``ValueError``) with ``ERR_COUNT`` for wrong shapes or N > 32, ``ERR_NONFINITE``
        for NaN/inf, ``ERR_RANGE`` for magnitudes above 1e6, weights outside
        [1e-6, 1e6], an h_diag ratio above 1e4 or ``mu_min > mu_max``.

    Notes
    -----
    Infeasible problems (status ``QP_INFEASIBLE``). Phase 1: with unit rows
    ``n_k = A_k/|A_k|``, ``c_k = b_k/|A_k|`` and the lift ``T`` of :func:`phase1_lift`,
    solve ``min 1/2 |mu - mu_d|^2 + 1/2 (t + T)^2`` s.t. ``n_k mu - t <= c_k`` and the
    box; ``mu1`` is its solution (clamped) and ``t1 = max_k(n_k mu1 - c_k)``. Phase 2:
    with ``t_relax = max(t1, 0) + RELAX_REL (1 + max(t1, 0) + S)``, S the largest
    ``|c_k| + |n_k|.|mu1|`` over the rows violated at mu1 (0 if none),
    solve the original QP with rows ``A_k mu <= b_k + |A_k| t_relax``. Rows with
    ``max|A_k| < 1e-9`` mean ``0 <= b_k``: ignored, or (``b_k < 0``) infeasible.
    """
    v = _validate(mu_d, A_cbf, b_cbf, a_clf, b_clf, mu_min, mu_max, h_diag, xi)
    mu_d, A, b = v["mu_d"], v["A_cbf"], v["b_cbf"]
    a_clf, b_clf = v["a_clf"], float(v["b_clf"])
    lo, hi, h, xi = v["mu_min"], v["mu_max"], v["h_diag"], float(v["xi"])
    n = len(b)
    amax = np.max(np.abs(A), axis=1) if n else np.zeros(0)
    null = amax < NULL_ROW
    norms = np.where(null, 0.0, np.linalg.norm(A, axis=1))
    null_violated = bool(np.any(null & (b < 0.0)))

    x0 = np.append(mu_d, 0.0)
    xs = 1.0 / np.sqrt(np.append(h, xi))

    def finish(
        u: np.ndarray | None,
        W: list[int],
        status: Status,
        relax: float,
        phase: int,
        iterations: int,
        x_0: np.ndarray = x0,
        x_s: np.ndarray = xs,
        mu: np.ndarray | None = None,
    ) -> QPResult:
        if mu is None:  # u is given when mu is not
            mu = np.clip(x_0[:3] + x_s[:3] * cast(np.ndarray, u)[:3], lo, hi)
        delta = max(0.0, float(a_clf @ mu) - b_clf)
        live = ~null
        viol = float(np.max((A[live] @ mu - b[live]) / norms[live])) if np.any(live) else 0.0
        active = tuple(int(i) for i in W if i < n) if phase != 2 else ()
        return QPResult(
            mu=mu,
            delta=delta,
            status=status,
            iterations=iterations,
            cbf_relax=relax,
            cbf_violation=viol,
            phase=phase,
            active_cbf=active,
        )

    G, g = _main_rows(A, b, norms, a_clf, b_clf, lo, hi, 0.0)
    M, d = _rows(G, g, x0, xs)
    st, u, it, W = _ldp(M, d, MAX_ITER)
    if st != Status.QP_INFEASIBLE and not null_violated:
        return finish(u, W, st, 0.0, 0, it)

    # Phase 1: least uniform violation of the unit CBF rows inside the box.
    total = it
    lift = phase1_lift(mu_d, lo, hi)
    live = ~null
    G1 = np.zeros((n + 8, 4))
    g1 = np.zeros(n + 8)
    G1[:n, :3][live] = A[live] / norms[live, None]
    G1[:n, 3][live] = -1.0
    g1[:n][live] = b[live] / norms[live]
    for j in range(3):
        G1[n + 1 + j, j] = 1.0
        g1[n + 1 + j] = hi[j]
        G1[n + 4 + j, j] = -1.0
        g1[n + 4 + j] = -lo[j]
    y0 = np.append(mu_d, -lift)
    M1, d1 = _rows(G1, g1, y0, np.ones(4))
    st1, u1, it1, _ = _ldp(M1, d1, MAX_ITER)
    total += it1
    mu1 = np.clip(mu_d if st1 == Status.QP_INFEASIBLE else y0[:3] + u1[:3], lo, hi)
    if np.any(live):
        nk = A[live] / norms[live, None]
        ck = b[live] / norms[live]
        viol = nk @ mu1 - ck
        t1 = max(float(np.max(viol)), 0.0)
        mags = np.abs(nk) @ np.abs(mu1) + np.abs(ck)
        size = float(np.max(mags[viol > 0.0], initial=0.0))  # violated rows only
    else:
        t1, size = 0.0, 0.0
    relax = t1 + RELAX_REL * (1.0 + t1 + size)

    G, g = _main_rows(A, b, norms, a_clf, b_clf, lo, hi, relax)
    M, d = _rows(G, g, x0, xs)
    st2, u2, it2, W2 = _ldp(M, d, MAX_ITER)
    total += it2
    if st2 == Status.OK:
        return finish(u2, W2, Status.QP_INFEASIBLE, relax, 1, total)
    return finish(None, [], Status.QP_INFEASIBLE, relax, 2, total, mu=mu1)
