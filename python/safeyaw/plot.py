"""``safeyaw plot DIR``: figures and the paired significance test of a Monte Carlo study.

Reads every ``montecarlo-*.json`` in DIR (:func:`safeyaw.montecarlo.load_results`) and
writes, into ``--out`` (default DIR):

- ``success_rates.png``: collision-free and safe rates per method and profile with
  Wilson 95 % intervals (like the paper's Fig. 3(c, d)), the paper's safety-aware rates
  marked;
- ``trajectories-<profile>.png``: one example flight seen from above, safety-aware and
  the best heuristic on the same obstacle set: reference, flown path, obstacle paths,
  the obstacles at the closest approach and the camera's FOV wedge at intervals (like
  Fig. 3(a, b));
- ``yaw_barrier-<profile>.png``: psi_d and the flown yaw, and the distance to the
  nearest safe-set boundary, min_k |r_c,k - r| - R, over time, with the same distance
  for a UAV that flies r_d exactly (like Fig. 5(b, c));
- ``mcnemar.json`` and ``mcnemar.txt``: the exact McNemar test of safety-aware against
  the best heuristic (the heuristic with the most successes of that outcome) per
  profile and outcome.

The results files hold per-flight metrics, not time series. The example flights are
therefore flown again, from the scenario, seed and options stored in the results file
(flights are deterministic), and their metrics are checked against the stored ones: a
mismatch means the code changed since the study ran and is reported.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from safeyaw.montecarlo import load_results, mcnemar_exact, paired_counts
from safeyaw.sim.closed_loop import METHODS, FlightOptions, FlightResult, run_flight
from safeyaw.sim.scenario import Scenario, scenario_from_dict

if TYPE_CHECKING:
    from matplotlib.axes import Axes

__all__ = ["add_parser", "best_heuristic", "example_flight", "mcnemar_table", "plot_study"]

#: The paper's method (reproduced as written) and ours beside it.
PAPER_METHOD = "safety-aware"
OURS = "safety-aware-explore"
HEURISTICS = [m for m in METHODS if m not in (PAPER_METHOD, OURS)]
OUTCOMES = ("collision_free", "safe")
#: The paper's safety-aware rates (Section IV): {profile: {outcome: rate}}.
PAPER_RATES = {"infinity": {"collision_free": 0.96, "safe": 0.89}, "sine": {"collision_free": 0.88}}


def best_heuristic(summary: dict[str, dict[str, Any]], outcome: str) -> str | None:
    """The heuristic with the most successes of ``outcome`` (ties: :data:`METHODS` order)."""
    cands = [m for m in HEURISTICS if m in summary]
    if not cands:
        return None
    return max(cands, key=lambda m: (summary[m][outcome]["count"], -HEURISTICS.index(m)))


def _comparisons(summary: dict[str, Any], outcome: str) -> list[tuple[str, str]]:
    """(method, against) pairs: the paper's method and ours against the best heuristic,
    and ours against the paper's method, as far as the run has them."""
    heur = best_heuristic(summary, outcome)
    pairs = [(m, heur) for m in (PAPER_METHOD, OURS) if m in summary and heur is not None]
    if OURS in summary and PAPER_METHOD in summary:
        pairs.append((OURS, PAPER_METHOD))
    return pairs


def mcnemar_table(results: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """Exact McNemar tests per profile and outcome: safety-aware (the paper's) and
    safety-aware-explore (ours) against the best heuristic, and ours against the paper's.

    Each row: profile, outcome, method, heuristic (the method it is compared with: the best
    heuristic or safety-aware), pairs, the 2 x 2 counts (``ours_only`` = b, flights only
    ``method`` passed; ``heuristic_only`` = c), both rates, their difference and the
    two-sided p-value. Methods the run lacks are skipped.
    """
    rows = []
    for prof, doc in results.items():
        for outcome in OUTCOMES:
            for method, heur in _comparisons(doc["summary"], outcome):
                t = paired_counts(doc["flights"], method, heur, outcome)
                n = t["pairs"]
                ours = (t["both"] + t["a_only"]) / n if n else math.nan
                theirs = (t["both"] + t["b_only"]) / n if n else math.nan
                rows.append(
                    {
                        "profile": prof,
                        "outcome": outcome,
                        "method": method,
                        "heuristic": heur,
                        "pairs": n,
                        "both": t["both"],
                        "ours_only": t["a_only"],
                        "heuristic_only": t["b_only"],
                        "neither": t["neither"],
                        "rate_ours": ours,
                        "rate_heuristic": theirs,
                        "difference": ours - theirs,
                        "p_value": mcnemar_exact(t["a_only"], t["b_only"]),
                    }
                )
    return rows


def format_mcnemar(rows: list[dict[str, Any]]) -> str:
    """Text table of :func:`mcnemar_table`."""
    head = (
        f"{'profile':<9} {'outcome':<15} {'method':<20} {'vs':<12} {'pairs':>5} {'rate':>6} "
        f"{'theirs':>6} {'diff':>7} {'b':>4} {'c':>4} {'p (exact)':>10}"
    )
    lines = [
        "McNemar (exact binomial, two-sided): safety-aware (the paper's) and "
        "safety-aware-explore (ours) vs the best heuristic, ours vs the paper's",
        head,
    ]
    lines.append("-" * len(head))
    for r in rows:
        lines.append(
            f"{r['profile']:<9} {r['outcome']:<15} {r['method']:<20} {r['heuristic']:<12} "
            f"{r['pairs']:>5} "
            f"{100 * r['rate_ours']:5.1f}% {100 * r['rate_heuristic']:5.1f}% "
            f"{100 * r['difference']:+6.1f}% {r['ours_only']:>4} {r['heuristic_only']:>4} "
            f"{r['p_value']:>10.3g}"
        )
    lines.append(
        "b = flights only the method passed, c = flights only the one it is compared with; "
        "p = min(1, 2 P[Bin(b + c, 1/2) <= min(b, c)])."
    )
    return "\n".join(lines)


# ------------------------------------------------------------------ example flights


def _scenario_and_options(doc: dict[str, Any]) -> tuple[Scenario, FlightOptions]:
    opts = dict(doc["options"])
    if opts.get("attitude_gains") is not None:
        opts["attitude_gains"] = tuple(opts["attitude_gains"])
    opts["record"] = True
    return scenario_from_dict(doc["scenario"]), FlightOptions(**opts)


def example_flight(doc: dict[str, Any], outcome: str = "collision_free") -> int:
    """The flight to show: the first where safety-aware-explore (or, without it in the
    run, safety-aware) passed ``outcome`` and the best heuristic failed it, else the first
    where they differ, else flight 0."""
    heur = best_heuristic(doc["summary"], outcome)
    ours = OURS if OURS in doc["summary"] else PAPER_METHOD
    if ours not in doc["summary"] or heur is None:
        return 0
    res: dict[int, dict[str, bool]] = {}
    for r in doc["flights"]:
        if r["method"] in (ours, heur) and r.get("metrics") is not None:
            res.setdefault(r["flight"], {})[r["method"]] = bool(r["metrics"][outcome])
    pairs = sorted(i for i, v in res.items() if len(v) == 2)
    for want in ((True, False), None):
        for i in pairs:
            a, b = res[i][ours], res[i][heur]
            if (want is None and a != b) or (a, b) == want:
                return i
    return pairs[0] if pairs else 0


def refly(doc: dict[str, Any], method: str, flight: int) -> tuple[FlightResult, list[str]]:
    """Fly ``flight`` of ``method`` again with its time series; returns the result and a
    list of stored metrics it does not reproduce (empty when the code is unchanged)."""
    scenario, options = _scenario_and_options(doc)
    res = run_flight(scenario, flight, method, doc["seed"], options)
    stored = next(
        (r["metrics"] for r in doc["flights"] if r["method"] == method and r["flight"] == flight),
        None,
    )
    differ = []
    if stored is not None:
        now = res.metrics.to_dict()
        for key in ("collision_free", "safe", "crashed", "min_distance_m", "detections"):
            a, b = now[key], stored[key]
            if isinstance(a, float) and isinstance(b, float):
                same = math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12)
            else:
                same = a == b
            if not same:
                differ.append(f"{key}: stored {b}, now {a}")
    return res, differ


def _barrier_distance(trace: dict[str, Any], positions: np.ndarray, rb: float) -> np.ndarray:
    obs = trace["obstacles_m"]
    if obs.shape[1] == 0:
        return np.full(len(positions), np.inf)
    dist: np.ndarray = np.linalg.norm(obs - positions[:, None, :], axis=-1).min(axis=1) - rb
    return dist


def _fov_wedge(
    ax: Axes, xy: tuple[float, float], yaw: float, sigma: float, rho: float, **kw: Any
) -> None:
    from matplotlib.patches import Wedge

    ax.add_patch(Wedge(xy, rho, math.degrees(yaw - sigma), math.degrees(yaw + sigma), **kw))


def _trajectory_panel(ax: Axes, scenario: Scenario, res: FlightResult, title: str) -> None:
    from matplotlib.patches import Circle, Rectangle

    tr = cast("dict[str, Any]", res.trace)  # refly records the time series
    r, rd, obs = tr["r_m"], tr["r_d_m"], tr["obstacles_m"]
    o = scenario.obstacles
    ax.add_patch(
        Rectangle(
            (o.arena_x_m[0], o.arena_y_m[0]),
            o.arena_x_m[1] - o.arena_x_m[0],
            o.arena_y_m[1] - o.arena_y_m[0],
            fill=False,
            ec="0.5",
            lw=0.8,
        )
    )
    cam = scenario.camera
    step = max(1, round(2.0 / (tr["t_s"][1] - tr["t_s"][0]))) if len(tr["t_s"]) > 1 else 1
    # loop indices (ints), then the closest approach's (NumPy integers)
    k: int | np.integer[Any]
    i: int | np.integer[Any]
    for k in range(0, len(r), step):
        _fov_wedge(
            ax,
            r[k, :2],
            tr["yaw_rad"][k],
            cam.half_fov_rad,
            cam.range_m,
            fc="gold",
            ec="none",
            alpha=0.15,
        )
    for i in range(obs.shape[1]):
        ax.plot(obs[:, i, 0], obs[:, i, 1], color="C1", lw=0.5, alpha=0.5)
    ax.plot(rd[:, 0], rd[:, 1], "g--", lw=1.0, label="reference r_d")
    ax.plot(r[:, 0], r[:, 1], color="C0", lw=1.2, label="flown r")
    if obs.shape[1]:
        dist = np.linalg.norm(obs - r[:, None, :], axis=-1)
        k, i = np.unravel_index(np.argmin(dist), dist.shape)
        for j in range(obs.shape[1]):
            ax.add_patch(Circle(obs[k, j, :2], o.radius_m, fc="C1", ec="k", lw=0.5, alpha=0.8))
            ax.add_patch(
                Circle(
                    obs[k, j, :2], scenario.barrier_radius_m, fill=False, ec="C1", ls=":", lw=0.6
                )
            )
        ax.add_patch(Circle(r[k, :2], scenario.vehicle.uav_radius_m, fc="C0", ec="k", lw=0.5))
        _fov_wedge(
            ax,
            r[k, :2],
            tr["yaw_rad"][k],
            cam.half_fov_rad,
            cam.range_m,
            fc="none",
            ec="goldenrod",
            lw=1.0,
        )
        ax.plot(
            [],
            [],
            "o",
            color="C1",
            label=f"obstacles at closest approach (t = {tr['t_s'][k]:.1f} s)",
        )
    m = res.metrics
    verdict = "collision-free" if m.collision_free else "COLLISION"
    if m.crashed:
        verdict = f"crashed ({m.crash})"
    ax.set_title(f"{title}: {verdict}, min clearance {m.min_clearance_m:.3f} m", fontsize=9)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


def _example_figures(prof: str, doc: dict[str, Any], out: Path, flight: int | None) -> list[str]:
    import matplotlib.pyplot as plt

    heur = best_heuristic(doc["summary"], "collision_free")
    methods = [m for m in (PAPER_METHOD, OURS, heur) if m is not None and m in doc["summary"]]
    if not methods:
        return []
    flight = example_flight(doc) if flight is None else flight
    scenario, _ = _scenario_and_options(doc)
    flown = {}
    notes = []
    for m in methods:
        flown[m], differ = refly(doc, m, flight)
        if differ:
            notes.append(f"{prof} {m} flight {flight} does not reproduce: {'; '.join(differ)}")
    o = scenario.obstacles
    aspect = (o.arena_x_m[1] - o.arena_x_m[0]) / (o.arena_y_m[1] - o.arena_y_m[0])
    n = len(methods)
    if aspect > 3.0:  # a corridor: panels one above the other
        fig, axes = plt.subplots(n, 1, figsize=(11.0, 2.6 * n + 0.6), squeeze=False)
        axes = axes[:, 0]
    else:
        fig, axes = plt.subplots(1, n, figsize=(6.5 * n, 4.8), squeeze=False)
        axes = axes[0]
    for ax, m in zip(axes, methods, strict=True):
        _trajectory_panel(ax, scenario, flown[m], m)
    axes[0].legend(fontsize=7, loc="upper left")
    fig.suptitle(
        f"{prof}: flight {flight} (seed {doc['seed']}), seen from above; "
        "gold wedges: camera FOV every 2 s"
    )
    fig.tight_layout()
    fig.savefig(out / f"trajectories-{prof}.png", dpi=110)
    plt.close(fig)

    rb = scenario.barrier_radius_m
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8.0, 5.6), sharex=True)
    for c, m in enumerate(methods):
        tr = cast("dict[str, Any]", flown[m].trace)  # refly records the time series
        t = tr["t_s"]
        # unwrapped, so a turn through +-180 deg reads as the turn it is
        a1.plot(
            t, np.degrees(np.unwrap(tr["psi_d_rad"])), color=f"C{c}", lw=1.0, label=f"{m}: psi_d"
        )
        a1.plot(
            t,
            np.degrees(np.unwrap(tr["yaw_rad"])),
            color=f"C{c}",
            lw=0.6,
            ls=":",
            label=f"{m}: yaw",
        )
        a2.plot(t, _barrier_distance(tr, tr["r_m"], rb), color=f"C{c}", lw=1.0, label=m)
    tr = cast("dict[str, Any]", flown[methods[0]].trace)
    a2.plot(
        tr["t_s"],
        _barrier_distance(tr, tr["r_d_m"], rb),
        "g--",
        lw=0.8,
        label="r_d without avoidance",
    )
    a2.axhline(0.0, color="k", lw=0.6)
    a2.axhline(scenario.collision_distance_m - rb, color="r", lw=0.6, ls="--", label="collision")
    a1.set_ylabel("yaw, unwrapped [deg]")
    a1.legend(fontsize=7, ncol=2)
    a2.set_ylabel("min_k |r_c,k - r| - R [m]")
    a2.set_xlabel("t [s]")
    a2.set_ylim(-0.2, 1.5)  # the close-range part, as in Fig. 5(c)
    a2.legend(fontsize=7, ncol=2)
    fig.suptitle(f"{prof}: flight {flight}: yaw reference and distance to the nearest safe set")
    fig.tight_layout()
    fig.savefig(out / f"yaw_barrier-{prof}.png", dpi=110)
    plt.close(fig)
    return notes


def _success_figure(results: dict[str, dict[str, Any]], path: Path) -> None:
    import matplotlib.pyplot as plt

    profs = list(results)
    fig, axes = plt.subplots(1, len(profs), figsize=(5.2 * len(profs), 3.8), squeeze=False)
    for ax, prof in zip(axes[0], profs, strict=True):
        summ = results[prof]["summary"]
        methods = list(summ)
        x = np.arange(len(methods))
        for j, (outcome, label) in enumerate(
            zip(OUTCOMES, ("collision-free", "safe"), strict=True)
        ):
            rate = np.array([100 * (summ[m][outcome]["rate"] or 0.0) for m in methods])
            lo = np.array([100 * summ[m][outcome]["wilson95"][0] for m in methods])
            hi = np.array([100 * summ[m][outcome]["wilson95"][1] for m in methods])
            ax.bar(
                x + (j - 0.5) * 0.38,
                rate,
                0.38,
                yerr=np.clip([rate - lo, hi - rate], 0, None),
                capsize=3,
                color=f"C{j}",
                label=label,
            )
            paper = PAPER_RATES.get(prof, {}).get(outcome)
            if paper is not None and PAPER_METHOD in methods:
                ax.plot(
                    methods.index(PAPER_METHOD) + (j - 0.5) * 0.38,
                    100 * paper,
                    "k*",
                    ms=9,
                    label=f"paper, {label}",
                )
        n = max(summ[m]["flights"] for m in methods)
        ax.set_xticks(x, methods, fontsize=8)
        ax.set_ylim(0, 105)
        ax.set_ylabel("flights [%]")
        ax.set_title(f"{prof}: {n} flights per method, Wilson 95 % intervals", fontsize=9)
        ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_study(
    folder: str | Path,
    out: str | Path | None = None,
    flight: int | None = None,
    examples: bool = True,
) -> dict[str, Any]:
    """Write the figures and the McNemar files of the study in ``folder`` (see the module
    docstring); returns ``{"files": [...], "mcnemar": rows, "notes": [...]}``.

    Parameters
    ----------
    folder : str or Path
        Folder with ``montecarlo-*.json`` files.
    out : str or Path, optional
        Output folder (default: ``folder``).
    flight : int, optional
        Example flight index (default: :func:`example_flight` per profile).
    examples : bool
        Fly and draw the example flights (False: rates and McNemar only).
    """
    import matplotlib

    matplotlib.use("Agg")
    results = load_results(folder)
    out = Path(folder if out is None else out)
    out.mkdir(parents=True, exist_ok=True)
    _success_figure(results, out / "success_rates.png")
    files = ["success_rates.png"]
    notes: list[str] = []
    if examples:
        for prof, doc in results.items():
            notes += _example_figures(prof, doc, out, flight)
            files += [f"trajectories-{prof}.png", f"yaw_barrier-{prof}.png"]
    rows = mcnemar_table(results)
    (out / "mcnemar.json").write_text(json.dumps(rows, indent=1) + "\n")
    (out / "mcnemar.txt").write_text(format_mcnemar(rows) + "\n")
    files += ["mcnemar.json", "mcnemar.txt"]
    return {"files": files, "mcnemar": rows, "notes": notes}


#: ``safeyaw plot --help``, for users.
USER_HELP = """\
Figures and the paired significance test of a Monte Carlo study. Reads every
montecarlo-*.json in FOLDER and writes into --out (default FOLDER):

  success_rates.png          collision-free and safe rates per method and profile, 95 %
                             Wilson intervals, the paper's rates marked (its Fig. 3(c, d))
  trajectories-PROFILE.png   one example flight from above: safety-aware (the paper's),
                             safety-aware-explore (ours) and the best heuristic on the same
                             obstacles, with the camera's field of view at intervals (its
                             Fig. 3(a, b))
  yaw_barrier-PROFILE.png    the yaw reference and the flown yaw, and the distance to the
                             nearest safe-set boundary over time (its Fig. 5(b, c))
  mcnemar.json, mcnemar.txt  exact McNemar tests per profile and outcome: safety-aware and
                             safety-aware-explore against the best heuristic, and
                             safety-aware-explore against safety-aware

The example flights are flown again from the stored scenario and seed, and their outcome
is checked against the stored one (a mismatch means the code changed since the study).
"""


def add_parser(
    subparsers: argparse._SubParsersAction[argparse.ArgumentParser],
) -> argparse.ArgumentParser:
    """Register ``safeyaw plot``."""
    p = subparsers.add_parser(
        "plot",
        help="figures and McNemar test of a Monte Carlo study",
        description=USER_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("folder", help="folder with montecarlo-*.json results")
    p.add_argument("--out", help="output folder (default: the results folder)")
    p.add_argument("--flight", type=int, help="example flight index (default: chosen per profile)")
    p.add_argument("--no-examples", action="store_true", help="skip the example flights")
    p.set_defaults(func=_main)
    return p


def _main(args: argparse.Namespace) -> int:
    if args.flight is not None and args.flight < 0:
        print("safeyaw plot: error: --flight must be >= 0", file=sys.stderr)
        return 2
    try:
        res = plot_study(args.folder, args.out, args.flight, not args.no_examples)
    except (ValueError, OSError) as exc:
        print(f"safeyaw plot: error: {exc}", file=sys.stderr)
        return 2
    print(format_mcnemar(res["mcnemar"]))
    for note in res["notes"]:
        print(f"note: {note}", file=sys.stderr)
    out = Path(args.out or args.folder)
    print(f"wrote {', '.join(str(out / f) for f in res['files'])}")
    return 0
