"""Problem families for the CLF-CBF-QP (eq. ``QPFilter``) and a host benchmark.

The generators return ``safeyaw.core.qp.problem_dtype`` arrays (float32 fields, the
layout of ``sy_qp_problem_t``), so the same problems go to the C solver in one batch
and, converted to float64, to the oracles. Three families:

* ``uniform``: random rows, right-hand sides, boxes and weights;
* ``scenario``: CBF rows of moving spherical obstacles around a moving UAV
  (eqs. ``CBF``, ``LinearCBFConstraint``), mostly not imminent, CLF row from a random
  quadratic CLF;
* ``nasty``: duplicate, parallel and nearly parallel rows, null rows, tight and
  degenerate boxes, weights from 1e-6 to 1e6 (h_diag ratios up to 1e4).

:func:`run` times the C solver in its own loop against DAQP's reported solve time.
"""

from __future__ import annotations

import time
from collections.abc import Mapping

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["FAMILIES", "make_problems", "problem_arrays", "run"]

FAMILIES = ("uniform", "scenario", "nasty")
MAX_N = 32


def _empty(count: int) -> np.ndarray:
    from safeyaw.core.qp import problem_dtype

    return np.zeros(count, dtype=problem_dtype)


def _counts(rng: np.random.Generator, count: int, n: int | None, low: int = 0) -> np.ndarray:
    if n is not None:
        return np.full(count, n, dtype=np.int32)
    return rng.integers(low, MAX_N + 1, size=count).astype(np.int32)


def _fill_common(p: np.ndarray, rng: np.random.Generator) -> None:
    count = len(p)
    p["a_clf"] = rng.normal(size=(count, 3))
    p["b_clf"] = rng.normal(size=count) * 2.0
    p["h_diag"] = rng.uniform(0.1, 10.0, size=(count, 3))
    p["xi"] = 10.0 ** rng.uniform(-1.0, 3.0, size=count)


def _uniform(rng: np.random.Generator, count: int, n: int | None) -> np.ndarray:
    p = _empty(count)
    p["n_cbf"] = _counts(rng, count, n)
    p["a_cbf"] = rng.uniform(-1.0, 1.0, size=(count, MAX_N, 3)) * rng.uniform(
        0.2, 5.0, size=(count, MAX_N, 1)
    )
    p["b_cbf"] = rng.uniform(-2.0, 6.0, size=(count, MAX_N))
    p["mu_d"] = rng.uniform(-8.0, 8.0, size=(count, 3))
    p["mu_min"] = -rng.uniform(0.5, 10.0, size=(count, 3))
    p["mu_max"] = rng.uniform(0.5, 10.0, size=(count, 3))
    _fill_common(p, rng)
    return p


def _scenario(rng: np.random.Generator, count: int, n: int | None) -> np.ndarray:
    """CBF rows of a UAV at the origin among moving spheres, h = B'' + 2 zeta w B' + w^2 B."""
    p = _empty(count)
    p["n_cbf"] = _counts(rng, count, n, low=1)
    shape = (count, MAX_N)
    v = rng.normal(size=(count, 1, 3)) * np.array([1.0, 1.0, 0.3])  # UAV velocity [m/s]
    # Obstacle centres: mostly 1.5-6 m away, some close (imminent), in a flat layer.
    dist = np.where(
        rng.uniform(size=shape) < 0.85, rng.uniform(1.5, 6.0, shape), rng.uniform(0.4, 1.5, shape)
    )
    bearing = rng.uniform(-np.pi, np.pi, shape)
    elev = rng.normal(scale=0.15, size=shape)
    rel = np.stack(  # UAV minus obstacle centre [m]
        [
            -dist * np.cos(elev) * np.cos(bearing),
            -dist * np.cos(elev) * np.sin(bearing),
            -dist * np.sin(elev),
        ],
        axis=-1,
    )
    v_c = rng.normal(size=(count, MAX_N, 3)) * np.array([0.8, 0.8, 0.1])
    a_c = rng.normal(size=(count, MAX_N, 3)) * 0.3
    radius = rng.uniform(0.15, 0.4, shape)
    zeta = rng.uniform(1.0, 2.0, shape)
    omega = rng.uniform(1.0, 4.0, shape)
    d = np.linalg.norm(rel, axis=-1)
    e = rel / d[..., None]
    v_rel = v - v_c
    B = d - radius
    Bd = np.sum(e * v_rel, axis=-1)
    curv = (np.sum(v_rel * v_rel, axis=-1) - Bd**2) / d
    # h = e.(mu - a_c) + curv + 2 zeta w B' + w^2 B >= 0  <=>  -e.mu <= b
    p["a_cbf"] = -e
    p["b_cbf"] = curv + 2.0 * zeta * omega * Bd + omega**2 * B - np.sum(e * a_c, axis=-1)
    p["mu_d"] = rng.normal(size=(count, 3)) * np.array([2.0, 2.0, 1.0])
    p["mu_min"] = np.array([-6.0, -6.0, -4.0])
    p["mu_max"] = np.array([6.0, 6.0, 4.0])
    # CLF row of V = e^T P e for a tracking error e = (p, v): a = 2 e_v^T P_vv, b = -c V - ...
    ev = rng.normal(size=(count, 3)) * 0.3
    p["a_clf"] = 2.0 * ev * rng.uniform(0.5, 2.0, size=(count, 1))
    p["b_clf"] = -rng.uniform(0.0, 1.0, size=count) * np.sum(ev * ev, axis=-1) + rng.normal(
        scale=0.2, size=count
    )
    p["h_diag"] = np.array([1.0, 1.0, 1.0]) * rng.uniform(0.5, 2.0, size=(count, 1))
    p["xi"] = 10.0 ** rng.uniform(0.0, 3.0, size=count)
    return p


def _nasty(rng: np.random.Generator, count: int, n: int | None) -> np.ndarray:
    p = _uniform(rng, count, n)
    A = p["a_cbf"].astype(float)
    b = p["b_cbf"].astype(float)
    nc = p["n_cbf"]
    for i in range(count):
        k = int(nc[i])
        if k < 2:
            continue
        kind = rng.integers(0, 6)
        src = rng.integers(0, k, size=max(1, k // 3))
        dst = rng.integers(0, k, size=len(src))
        if kind == 0:  # exact duplicates
            A[i, dst] = A[i, src]
            b[i, dst] = b[i, src]
        elif kind == 1:  # parallel rows, rescaled, other right-hand side
            scale = 10.0 ** rng.uniform(-3.0, 3.0, size=(len(src), 1))
            A[i, dst] = A[i, src] * scale
            b[i, dst] = b[i, src] * scale[:, 0] + rng.normal(scale=0.3, size=len(src))
        elif kind == 2:  # nearly parallel rows
            eps = 10.0 ** rng.uniform(-6.0, -2.0, size=(len(src), 1))
            A[i, dst] = A[i, src] + eps * rng.normal(size=(len(src), 3))
            b[i, dst] = b[i, src] + rng.normal(scale=1e-3, size=len(src))
        elif kind == 3:  # opposite rows: a slab, sometimes empty
            A[i, dst] = -A[i, src]
            b[i, dst] = -b[i, src] + rng.uniform(-0.5, 1.0, size=len(src))
        elif kind == 4:  # null and tiny rows
            A[i, dst] = A[i, src] * 10.0 ** rng.choice([-12.0, -6.0], size=(len(src), 1))
            b[i, dst] = np.abs(b[i, dst])
        else:  # rows through the same point: a degenerate vertex
            x = rng.uniform(-1.0, 1.0, size=3)
            b[i, :k] = A[i, :k] @ x
    p["a_cbf"] = A
    p["b_cbf"] = b
    # Tight and degenerate boxes.
    tight = rng.uniform(size=count) < 0.3
    width = 10.0 ** rng.choice([-7.0, -5.0, -3.0, -1.0], size=(count, 3))
    width[rng.uniform(size=(count, 3)) < 0.1] = 0.0
    centre = rng.uniform(-2.0, 2.0, size=(count, 3))
    lo = np.where(tight[:, None], centre - width / 2, p["mu_min"])
    hi = np.where(tight[:, None], centre + width / 2, p["mu_max"])
    p["mu_min"] = np.minimum(lo, hi)
    p["mu_max"] = np.maximum(lo, hi)
    # Huge and tiny weights: a common scale over eight decades, h_diag spread over
    # four (max/min <= 1e4 = SY_QP_H_RATIO_MAX), xi over eight around the same scale.
    spread = rng.uniform(size=count) < 0.5
    scale = 10.0 ** rng.uniform(-4.0, 4.0, size=count)
    h = scale[:, None] * 10.0 ** rng.uniform(-2.0, 2.0, size=(count, 3))
    p["h_diag"] = np.where(spread[:, None], np.clip(h, 1.01e-6, 0.99e6), p["h_diag"])
    xi = np.clip(scale * 10.0 ** rng.uniform(-4.0, 4.0, count), 1.01e-6, 0.99e6)
    p["xi"] = np.where(spread, xi, p["xi"])
    return p


def make_problems(family: str, count: int, seed: int = 0, n: int | None = None) -> np.ndarray:
    """``count`` problems of a family (``FAMILIES``), N random in [0, 32] unless ``n``."""
    rng = np.random.default_rng(seed)
    gen = {"uniform": _uniform, "scenario": _scenario, "nasty": _nasty}[family]
    p = gen(rng, count, n)
    # Unused rows zeroed so problems are fully determined by their first n_cbf rows.
    mask = np.arange(MAX_N)[None, :] >= p["n_cbf"][:, None]
    p["a_cbf"][mask] = 0.0
    p["b_cbf"][mask] = 0.0
    return p


def problem_arrays(rec: np.ndarray) -> dict[str, NDArray[np.float64] | float]:
    """One problem record as float64 keyword arguments of ``solve_safety_qp``."""
    k = int(rec["n_cbf"])
    return {
        "mu_d": rec["mu_d"].astype(float),
        "A_cbf": rec["a_cbf"][:k].astype(float),
        "b_cbf": rec["b_cbf"][:k].astype(float),
        "a_clf": rec["a_clf"].astype(float),
        "b_clf": float(rec["b_clf"]),
        "mu_min": rec["mu_min"].astype(float),
        "mu_max": rec["mu_max"].astype(float),
        "h_diag": rec["h_diag"].astype(float),
        "xi": float(rec["xi"]),
    }


def daqp_solve(
    q: Mapping[str, ArrayLike], with_setup: bool = False
) -> tuple[int, np.ndarray, float]:
    """DAQP on eq. ``QPFilter`` in x = (mu, delta): (exitflag, x, solve_time_s).

    With ``with_setup`` the time is DAQP's setup_time + solve_time."""
    import daqp

    A = np.asarray(q["A_cbf"])
    k = len(A)
    H = np.diag(np.append(q["h_diag"], q["xi"]))
    f = -np.append(np.asarray(q["h_diag"]) * q["mu_d"], 0.0)
    rows = np.zeros((k + 1, 4))
    rows[:k, :3] = A
    rows[k, :3] = q["a_clf"]
    rows[k, 3] = -1.0
    bu = np.concatenate([q["mu_max"], [1e30], q["b_cbf"], [q["b_clf"]]])
    bl = np.concatenate([q["mu_min"], [0.0], np.full(k + 1, -1e30)])
    sense = np.zeros(len(bu), dtype=np.int32)
    x, _, flag, info = daqp.solve(H, f, rows, bu, bl, sense)
    t = info["solve_time"] + (info["setup_time"] if with_setup else 0.0)
    return int(flag), np.asarray(x), float(t)


def daqp_fallback_time(q: Mapping[str, ArrayLike], relax: float) -> float:
    """DAQP's solve_time [s] for the two fallback QPs of ``qp.h`` on an infeasible
    problem: phase 1 (least uniform violation t of the unit CBF rows inside the box,
    cost 1/2 |mu - mu_d|^2 + 1/2 (t + T)^2) and phase 2 (the problem with every CBF row
    relaxed by |A_k| ``relax``, the C solver's own t_relax)."""
    import daqp

    A = np.asarray(q["A_cbf"])
    b = np.asarray(q["b_cbf"])
    norm = np.linalg.norm(A, axis=1)
    live = np.max(np.abs(A), axis=1) >= 1e-9 if len(A) else np.zeros(0, bool)
    mu_d, lo, hi = (np.asarray(q[k]) for k in ("mu_d", "mu_min", "mu_max"))
    reach = np.linalg.norm(np.maximum(np.abs(mu_d - lo), np.abs(mu_d - hi)))
    lift = 100.0 * (1.0 + reach)  # SY_QP_LIFT (1 + R)
    k = int(live.sum())
    rows = np.zeros((k, 4))
    rows[:, :3] = A[live] / norm[live, None]
    rows[:, 3] = -1.0
    bu = np.concatenate([hi, [1e30], b[live] / norm[live]])
    bl = np.concatenate([lo, [-1e30], np.full(k, -1e30)])
    f = -np.append(mu_d, -lift)
    _, _, _, info = daqp.solve(np.eye(4), f, rows, bu, bl, np.zeros(len(bu), dtype=np.int32))
    relaxed = dict(q)
    relaxed["A_cbf"] = A[live]
    relaxed["b_cbf"] = b[live] + norm[live] * relax
    return float(info["solve_time"]) + daqp_solve(relaxed)[2]


def _c_ns(probs: np.ndarray, rounds: int = 7) -> tuple[float, np.ndarray]:
    """Best-of-rounds wall time of one C batch call, per problem [ns], and the results."""
    from safeyaw.core.qp import solve_batch

    res = solve_batch(probs)  # warm up
    best = np.inf
    for _ in range(rounds):
        t0 = time.perf_counter()
        solve_batch(probs)
        best = min(best, time.perf_counter() - t0)
    return best / max(len(probs), 1) * 1e9, res


def run(repeats: int = 2000, seed: int = 7) -> str:
    """Host benchmark table: C ns per solve (batch loop) vs DAQP's reported solve time.

    Scenario-family problems with N in {2, 10, 20, 30}. The C time is the best of 7
    wall times of one ``sy_qp_solve_batch`` call divided by the count (cffi overhead
    once per batch); DAQP's is its own ``solve_time`` (setup excluded), the best of 3
    per problem, averaged over the same problems. "all" includes the infeasible
    problems, where C runs its two fallback phases and DAQP only detects
    infeasibility; "DAQP+fallback" adds DAQP's time for the same two fallback QPs
    (:func:`daqp_fallback_time`), the like-for-like figure for "all"; "feasible" is
    like for like by construction. The C time includes its
    setup (row scaling, one sqrt and one division per CBF row), so DAQP's setup+solve
    is listed too. Timings on a loaded host
    are noisy: compare ratios measured in one run.
    """
    lines = [
        f"== host: sy_qp_solve ns per solve (float32 C, one batch call) vs DAQP's own "
        f"solve_time (float64), {repeats} scenario problems per N, same run",
        "   all: every problem (C runs its fallback on the infeasible ones, DAQP only "
        "flags them); DAQP+fallback: DAQP also solves the two fallback QPs of qp.h there "
        "(like for like); feas: the feasible ones",
        f"{'N':>3} {'infeas':>6} {'C ns all':>9} {'DAQP ns all':>11} {'ratio':>6} "
        f"{'DAQP+fallback':>13} {'ratio':>6} "
        f"{'C ns feas':>10} {'DAQP ns feas':>12} {'ratio':>6} {'DAQP+setup feas':>15} "
        f"{'ratio':>6} {'C iters mean/max':>17}",
    ]
    for n in (2, 10, 20, 30):
        probs = make_problems("scenario", repeats, seed=seed + n, n=n)
        c_all, res = _c_ns(probs)
        feasible = res["status"] == 0
        c_feas, _ = _c_ns(probs[feasible])
        d = np.array([min(daqp_solve(problem_arrays(r))[2] for _ in range(3)) for r in probs])
        d_all, d_feas = d.mean() * 1e9, d[feasible].mean() * 1e9
        # Like for like: on the infeasible problems DAQP also solves the two fallback QPs.
        fb = d.copy()
        for i in np.nonzero(~feasible)[0]:
            q, relax = problem_arrays(probs[i]), float(res["cbf_relax"][i])
            fb[i] += min(daqp_fallback_time(q, relax) for _ in range(3))
        d_fb = fb.mean() * 1e9
        ds = np.array(
            [
                min(daqp_solve(problem_arrays(r), with_setup=True)[2] for _ in range(3))
                for r in probs[feasible]
            ]
        )
        ds_feas = ds.mean() * 1e9
        it = res["iterations"]
        lines.append(
            f"{n:>3} {int((~feasible).sum()):>6} {c_all:>9.0f} {d_all:>11.0f} "
            f"{c_all / d_all:>6.2f} {d_fb:>13.0f} {c_all / d_fb:>6.2f} "
            f"{c_feas:>10.0f} {d_feas:>12.0f} {c_feas / d_feas:>6.2f} "
            f"{ds_feas:>15.0f} {c_feas / ds_feas:>6.2f} "
            f"{f'{it.mean():.1f}/{it.max()}':>17}"
        )
    return "\n".join(lines)


if __name__ == "__main__":
    print(run())
