"""``safeyaw montecarlo``: the paper's Section IV study, flights in a process pool.

Flight i of a run draws its obstacles from ``numpy.random.default_rng([seed, i])``
(:meth:`safeyaw.sim.scenario.Scenario.obstacle_set`), so every method flies the SAME
obstacle sets (paired comparisons) and the results do not depend on the job count or the
order in which the pool finishes flights. Each flight is one call of
:func:`safeyaw.sim.closed_loop.run_flight` (metrics defined there).

Output: one JSON file per run in ``--out`` (``montecarlo-<profile>-<method>-s<seed>-n<N>.json``)
holding the code version, the scenario (every key), its hash, the overrides, the
closed-loop options, every flight's metrics (sorted by method, then flight), a summary per
method with Wilson 95 % intervals of the collision-free and safe rates, and the timing.
The table of rates is printed at the end.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict
from pathlib import Path
from typing import Any, cast

import safeyaw
from safeyaw.sim.closed_loop import METHODS, FlightOptions, run_flight
from safeyaw.sim.scenario import (
    PROFILES,
    Scenario,
    ScenarioError,
    apply_overrides,
    load_scenario,
    scenario_hash,
    scenario_to_dict,
)

__all__ = [
    "add_parser",
    "load_results",
    "mcnemar_exact",
    "paired_counts",
    "run_study",
    "summarise",
    "wilson_interval",
]

Z95 = 1.959963984540054


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (default 95 %); (0, 1) for n = 0."""
    if n <= 0:
        return (0.0, 1.0)
    p = successes / n
    z2 = z * z
    den = 1.0 + z2 / n
    centre = (p + z2 / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / den
    return (max(0.0, centre - half), min(1.0, centre + half))


def mcnemar_exact(b: int, c: int) -> float:
    """Two-sided exact McNemar p-value for a paired binary comparison.

    ``b`` and ``c`` are the discordant pair counts (A succeeded and B failed, and the
    reverse). Under the null hypothesis each discordant pair goes either way with
    probability 1/2, so the p-value is the two-sided binomial tail
    min(1, 2 P[X <= min(b, c)]) with X ~ Bin(b + c, 1/2); 1 when there is no discordant pair.
    """
    for name, v in (("b", b), ("c", c)):
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise ValueError(f"{name} must be an int >= 0, got {v!r}")
    n = b + c
    if n == 0:
        return 1.0
    k = min(b, c)
    # exact integer arithmetic: the tail sum cannot underflow or lose digits
    tail = sum(math.comb(n, i) for i in range(k + 1))
    return min(1.0, 2 * tail / 2**n)


def paired_counts(
    records: list[dict[str, Any]], method_a: str, method_b: str, outcome: str
) -> dict[str, int]:
    """Pair the flights two methods flew on the same obstacle sets.

    Returns the 2 x 2 table of ``outcome`` ("collision_free" or "safe") over the flights
    both methods completed (flights whose worker raised are left out of both):
    ``both``, ``a_only`` (b of McNemar), ``b_only`` (c), ``neither`` and ``pairs``.
    """
    if outcome not in ("collision_free", "safe"):
        raise ValueError(f"outcome must be 'collision_free' or 'safe', got {outcome!r}")
    by: dict[str, dict[int, bool]] = {m: {} for m in (method_a, method_b)}
    for r in records:
        if r["method"] in by and r.get("metrics") is not None:
            by[r["method"]][r["flight"]] = bool(r["metrics"][outcome])
    common = sorted(set(by[method_a]) & set(by[method_b]))
    table = {"both": 0, "a_only": 0, "b_only": 0, "neither": 0, "pairs": len(common)}
    for i in common:
        a, b = by[method_a][i], by[method_b][i]
        key = "both" if a and b else "a_only" if a else "b_only" if b else "neither"
        table[key] += 1
    return table


#: ``safeyaw montecarlo --help``, for users.
USER_HELP = """\
Fly the paper's Section IV study: every yaw method on the same seeded obstacle sets
(flight i of every method meets the same obstacles, so the methods compare in pairs),
in parallel processes; the results do not depend on the number of jobs.

Writes one JSON file per run into --out (montecarlo-<profile>-<method>-s<seed>-n<N>.json)
with the code version, the whole scenario and its hash, the overrides, every flight's
outcome and metrics, each method's collision-free and safe rates with 95 % Wilson
intervals, and where the run's time went; prints the table of rates.

Examples:
  safeyaw montecarlo --profile infinity --flights 100 --out study
  safeyaw montecarlo --profile sine --method look-ahead --set camera.all_round=true
"""


# ------------------------------------------------------------------ workers

_CTX: dict[str, Any] = {}


def _init(scenario: Scenario, seed: int, options: FlightOptions) -> None:
    _CTX.update(scenario=scenario, seed=seed, options=options)


def _one(method: str, flight: int) -> dict[str, Any]:
    return _fly_record(_CTX["scenario"], _CTX["seed"], _CTX["options"], method, flight)


def _fly_record(
    scenario: Scenario, seed: int, options: FlightOptions, method: str, flight: int
) -> dict[str, Any]:
    """One flight's record (the unit of work of both the process pool and Dask)."""
    t0 = time.perf_counter()
    try:
        res = run_flight(scenario, flight, method, seed, options)
    except (ValueError, ArithmeticError) as exc:
        # a negative C status mid-flight (SafeyawError is a ValueError) ends that flight; it
        # is recorded, not raised, so one flight cannot stop a study (and the exception
        # need not be picklable)
        return {
            "method": method,
            "flight": flight,
            "metrics": None,
            "error": f"{type(exc).__name__}: {exc}",
            "wall_s": time.perf_counter() - t0,
        }
    return {
        "method": method,
        "flight": flight,
        "metrics": res.metrics.to_dict(),
        "wall_s": res.wall_s,
        "cost_s": res.cost_s,
    }


def _progress(total: int, enabled: bool, desc: str) -> Any:  # a tqdm bar or None
    if not enabled:
        return None
    try:
        from tqdm import tqdm
    except ImportError:  # the sim extra is not installed: no bar
        return None
    return tqdm(total=total, desc=desc, unit="flight", file=sys.stderr)


def check_study_args(methods: list[str], flights: int, jobs: int) -> None:
    """ValueError naming the argument unless every method is known, flights >= 1 and
    jobs >= 1 (the study runners' shared checks)."""
    for m in methods:
        if m not in METHODS:
            raise ValueError(f"method must be one of {list(METHODS)}, got {m!r}")
    if not (isinstance(flights, int) and flights >= 1):
        raise ValueError(f"flights must be an int >= 1, got {flights!r}")
    if not (isinstance(jobs, int) and jobs >= 1):
        raise ValueError(f"jobs must be an int >= 1, got {jobs!r}")


def run_study(
    scenario: Scenario,
    methods: list[str],
    flights: int,
    seed: int,
    jobs: int = 1,
    options: FlightOptions | None = None,
    progress: bool = False,
    scheduler: str | None = None,
) -> list[dict[str, Any]]:
    """Fly ``flights`` flights per method; returns one record per flight, sorted by
    (method order, flight), identical for any ``jobs``.

    Parameters
    ----------
    scenario : Scenario
    methods : list of str
        Names in :data:`safeyaw.sim.closed_loop.METHODS`.
    flights : int
        Flights per method, >= 1.
    seed : int
        Base seed (flight i uses ``[seed, i]``).
    jobs : int
        Worker processes; 1 runs in this process.
    options : FlightOptions, optional
    progress : bool
        Show a tqdm bar on stderr.
    scheduler : str, optional
        Address of a Dask distributed scheduler (``tcp://host:8786``); the flights then
        run on its workers (``jobs`` is ignored), which need safeyaw installed. Needs the
        ``safeyaw[dask]`` extra. The records are the same as the local runner's.
    """
    options = FlightOptions() if options is None else options
    check_study_args(methods, flights, jobs)
    # interleave methods so a partial run (and the bar's rate) covers every method
    tasks = [(m, i) for i in range(flights) for m in methods]
    bar = _progress(len(tasks), progress, f"{scenario.name} x {len(methods)} method(s)")
    records: list[dict[str, Any]] = []
    try:
        if scheduler is not None:
            records = _run_dask(scheduler, scenario, seed, options, tasks, bar)
        elif jobs == 1:
            _init(scenario, seed, options)
            for m, i in tasks:
                records.append(_one(m, i))
                if bar is not None:
                    bar.update()
        else:
            with ProcessPoolExecutor(
                max_workers=jobs, initializer=_init, initargs=(scenario, seed, options)
            ) as pool:
                futures = [pool.submit(_one, m, i) for m, i in tasks]
                for fut in as_completed(futures):
                    records.append(fut.result())
                    if bar is not None:
                        bar.update()
    finally:
        if bar is not None:
            bar.close()
    order = {m: k for k, m in enumerate(methods)}
    records.sort(key=lambda r: (order[r["method"]], r["flight"]))
    return records


def _run_dask(
    scheduler: str,
    scenario: Scenario,
    seed: int,
    options: FlightOptions,
    tasks: list[tuple[str, int]],
    bar: Any,
) -> list[dict[str, Any]]:
    try:
        from distributed import Client
        from distributed import as_completed as dask_completed
    except ImportError as exc:
        raise ValueError(
            "scheduler needs Dask: pip install 'safeyaw[dask]' (dask[distributed])"
        ) from exc
    records = []
    # cast: distributed ships py.typed but leaves Client and as_completed unannotated
    with cast(Any, Client)(scheduler) as client:
        scattered = client.scatter([scenario, options], broadcast=True)
        futures = [
            client.submit(_fly_record, scattered[0], seed, scattered[1], m, i, pure=False)
            for m, i in tasks
        ]
        for fut in cast(Any, dask_completed)(futures):
            records.append(fut.result())
            if bar is not None:
                bar.update()
    return records


def summarise(records: list[dict[str, Any]], methods: list[str]) -> dict[str, dict[str, Any]]:
    """Per method (flights whose worker raised are counted apart as errors, not in the
    rates; crashed flights are failures in both rates):
    counts, rates and Wilson 95 % intervals of collision-free and safe, the
    share of threatening obstacle sets, medians of the other metrics, mean wall time."""
    out: dict[str, dict[str, Any]] = {}
    for m in methods:
        every = [r for r in records if r["method"] == m]
        rows = [r for r in every if r.get("metrics") is not None]
        n = len(rows)
        s: dict[str, Any] = {
            "flights": n,
            "errors": len(every) - n,
            "error_flights": [r["flight"] for r in every if r.get("metrics") is None],
        }
        s["crashes"] = sum(bool(r["metrics"]["crashed"]) for r in rows)
        for key in ("collision_free", "safe", "threat"):
            k = sum(bool(r["metrics"][key]) for r in rows)
            lo, hi = wilson_interval(k, n)
            s[key] = {"count": k, "rate": k / n if n else None, "wilson95": [lo, hi]}

        def median(key: str, rows: list[dict[str, Any]] = rows) -> float | None:
            vals: list[float] = sorted(
                r["metrics"][key] for r in rows if r["metrics"][key] is not None
            )
            if not vals:
                return None
            mid = len(vals) // 2
            return vals[mid] if len(vals) % 2 else 0.5 * (vals[mid - 1] + vals[mid])

        for key in (
            "min_clearance_m",
            "riskiest_in_view_share",
            "riskiest_in_view_share_in_range",
            "nearest_in_view_share",
            "lead_time_median_s",
            "tracking_rms_m",
        ):
            s[f"median_{key}"] = median(key)
        ticks = sum(sum(r["metrics"]["qp_status_counts"].values()) for r in rows)
        infeasible = sum(r["metrics"]["qp_status_counts"].get("QP_INFEASIBLE", 0) for r in rows)
        s["qp_infeasible_share"] = infeasible / ticks if ticks else None
        s["mean_wall_s"] = sum(r["wall_s"] for r in every) / len(every) if every else None
        out[m] = s
    return out


def format_table(summary: dict[str, dict[str, Any]], title: str = "") -> str:
    """Text table of collision-free and safe rates with Wilson 95 % intervals."""

    def pct(entry: dict[str, Any]) -> str:
        if entry["rate"] is None:
            return "-"
        lo, hi = entry["wilson95"]
        return f"{100 * entry['rate']:5.1f} % [{100 * lo:5.1f}, {100 * hi:5.1f}]"

    lines = [title] if title else []
    head = (
        f"{'method':<20} {'n':>4}  {'collision-free (95 % CI)':<26} {'safe (95 % CI)':<26} "
        f"{'threat':>6} {'clear.':>7} {'in view':>7} {'QP inf.':>7} {'s/flight':>8} {'crashes':>7}"
    )
    lines += [head, "-" * len(head)]
    for m, s in summary.items():
        clear = s["median_min_clearance_m"]
        view = s["median_riskiest_in_view_share"]
        lines.append(
            f"{m:<20} {s['flights']:>4}  {pct(s['collision_free']):<26} {pct(s['safe']):<26} "
            f"{100 * (s['threat']['rate'] or 0):5.0f}% "
            f"{'-' if clear is None else f'{clear:7.3f}':>7} "
            f"{'-' if view is None else f'{100 * view:6.1f}%':>7} "
            f"{100 * (s['qp_infeasible_share'] or 0):6.2f}% {s['mean_wall_s']:8.2f} "
            f"{s['crashes'] + s['errors']:>7}"
        )
    lines.append(
        "clear. = median min clearance [m] (distance - (r_obs + r_uav)); in view = median share "
        "of time the riskiest obstacle is detectable; threat = obstacle sets that would come "
        "within R of the reference with no avoidance; QP inf. = share of steps on the fallback; "
        "crashes = flights that hit the floor, flipped or hit a C error (failures in both rates)."
    )
    return "\n".join(lines)


def cost_split(records: list[dict[str, Any]]) -> dict[str, float]:
    """Summed ``cost_s`` of the flights (where each part of the CPU time went) [s]."""
    total: dict[str, float] = {}
    for r in records:
        for key, v in r.get("cost_s", {}).items():
            total[key] = total.get(key, 0.0) + v
    return total


def format_cost(split: dict[str, float]) -> str:
    """One line: each part's share of the summed flight time."""
    whole = sum(split.values())
    if whole <= 0:
        return "cost: -"
    parts = ", ".join(f"{k} {100 * v / whole:.0f} %" for k, v in split.items())
    return f"cost of {whole:.1f} s flight time: {parts}"


def _git_commit() -> str | None:
    try:
        here = Path(__file__).resolve().parent
        out = subprocess.run(
            ["git", "-C", str(here), "describe", "--always", "--dirty", "--abbrev=12"],
            capture_output=True,
            text=True,
            timeout=5,
            check=False,
        )
        return out.stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        return None


def results_document(
    scenario: Scenario,
    overrides: list[str],
    methods: list[str],
    flights: int,
    seed: int,
    jobs: int,
    options: FlightOptions,
    records: list[dict[str, Any]],
    wall_s: float,
    scheduler: str | None = None,
) -> dict[str, Any]:
    """The JSON document of one run."""
    per_flight = [r["wall_s"] for r in records]
    return {
        "tool": "safeyaw montecarlo",
        "safeyaw_version": safeyaw.__version__,
        "git": _git_commit(),
        "profile": scenario.name,
        "scenario": scenario_to_dict(scenario),
        "scenario_hash": scenario_hash(scenario),
        "overrides": list(overrides),
        "options": asdict(options),
        "methods": methods,
        "flights_per_method": flights,
        "seed": seed,
        "jobs": jobs,
        "scheduler": scheduler,
        "summary": summarise(records, methods),
        "timing": {
            "wall_s": wall_s,
            "flights": len(records),
            "mean_flight_s": sum(per_flight) / len(per_flight) if per_flight else None,
            "max_flight_s": max(per_flight, default=None),
            "cpu_count": os.cpu_count(),
            "cost_split_s": cost_split(records),
        },
        "flights": records,
    }


def load_results(folder: str | Path) -> dict[str, dict[str, Any]]:
    """Read every ``montecarlo-*.json`` of a folder and merge them per profile.

    Runs of one profile merge when they share the scenario hash, the seed and the
    closed-loop options (e.g. one run per method); a method that appears twice, or runs
    that differ in any of those, raise ``ValueError`` naming the files.

    Returns
    -------
    dict
        ``{profile: doc}`` in file-name order, where ``doc`` has the keys of a results
        document (``scenario``, ``scenario_hash``, ``seed``, ``options``, ``methods`` in
        :data:`METHODS` order, ``flights`` = the records, ``summary`` recomputed,
        ``timing.wall_s`` summed) plus ``files``.
    """
    paths = sorted(Path(folder).glob("montecarlo-*.json"))
    if not paths:
        raise ValueError(f"no montecarlo-*.json results in {folder}")
    merged: dict[str, dict[str, Any]] = {}
    for path in paths:
        doc = json.loads(path.read_text())
        prof = doc["profile"]
        if prof not in merged:
            merged[prof] = {**doc, "files": [path.name], "methods": list(doc["methods"])}
            merged[prof]["timing"] = dict(doc["timing"])
            continue
        m = merged[prof]
        for key in ("scenario_hash", "seed", "options"):
            if doc[key] != m[key]:
                raise ValueError(
                    f"{path.name} and {m['files'][0]} are runs of profile {prof} with "
                    f"different {key}; put them in separate folders"
                )
        twice = set(doc["methods"]) & set(m["methods"])
        if twice:
            raise ValueError(f"method(s) {sorted(twice)} of {prof} appear in {m['files']} "
                             f"and {path.name}")  # fmt: skip
        m["methods"] += doc["methods"]
        m["flights"] = m["flights"] + doc["flights"]
        m["files"].append(path.name)
        m["timing"]["wall_s"] += doc["timing"]["wall_s"]
    for m in merged.values():
        m["methods"] = [k for k in METHODS if k in m["methods"]]
        m["summary"] = summarise(m["flights"], m["methods"])
    return merged


# ------------------------------------------------------------------ CLI


def add_study_arguments(
    p: argparse.ArgumentParser, *, profile: str, method: str, flights: int | None
) -> None:
    """The options that pick a study's flights (shared by ``safeyaw montecarlo`` and
    ``safeyaw causes``): --profile, --method, --flights, --seed, --jobs, --set."""
    p.add_argument("--profile", choices=PROFILES, default=profile, help="mission profile")
    what = f"yaw method (default: {method})"
    p.add_argument("--method", choices=[*METHODS, "all"], default=method, help=what)
    default = "study.flights" if flights is None else str(flights)
    p.add_argument(
        "--flights", type=int, default=flights, help=f"flights per method (default: {default})"
    )
    p.add_argument("--seed", type=int, help="base seed (default: study.seed)")
    p.add_argument(
        "--jobs", type=int, default=os.cpu_count() or 1, help="worker processes (default: cores)"
    )
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="scenario override, e.g. --set obstacles.speed_m_s=0.4 (repeatable)",
    )


def add_parser(
    subparsers: argparse._SubParsersAction[argparse.ArgumentParser],
) -> argparse.ArgumentParser:
    """Register ``safeyaw montecarlo``."""
    p = subparsers.add_parser(
        "montecarlo",
        help="Monte Carlo study of the yaw methods (paper Section IV)",
        description=USER_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_study_arguments(p, profile="infinity", method="all", flights=None)
    p.add_argument("--scenario", help="a scenario TOML file instead of a shipped profile")
    p.add_argument("--out", default="results", help="output folder (default: results)")
    p.add_argument("--backend", choices=["core", "reference"], default="core")
    p.add_argument("--duration", type=float, help="fly only the first DURATION s of each flight")
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="run the flights on a Dask scheduler (tcp://host:8786; needs safeyaw[dask])",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_main)
    return p


def _main(args: argparse.Namespace) -> int:
    try:
        scenario = load_scenario(args.scenario or args.profile)
        scenario = apply_overrides(scenario, args.overrides)
        options = FlightOptions(backend=args.backend, duration_s=args.duration)
    except (ScenarioError, ValueError) as exc:
        print(f"safeyaw montecarlo: error: {exc}", file=sys.stderr)
        return 2
    methods = list(METHODS) if args.method == "all" else [args.method]
    flights = scenario.study.flights if args.flights is None else args.flights
    seed = scenario.study.seed if args.seed is None else args.seed
    if flights < 1 or args.jobs < 1 or seed < 0:
        print("safeyaw montecarlo: error: --flights and --jobs must be >= 1, --seed >= 0",
              file=sys.stderr)  # fmt: skip
        return 2
    t0 = time.perf_counter()
    try:
        records = run_study(
            scenario, methods, flights, seed, args.jobs, options, not args.no_progress,
            args.scheduler,
        )  # fmt: skip
    except (ValueError, OSError) as exc:  # no Dask, or no scheduler at that address
        print(f"safeyaw montecarlo: error: {exc}", file=sys.stderr)
        return 2
    wall = time.perf_counter() - t0
    doc = results_document(
        scenario, args.overrides, methods, flights, seed, args.jobs, options, records, wall,
        args.scheduler,
    )  # fmt: skip
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"montecarlo-{scenario.name}-{args.method}-s{seed}-n{flights}.json"
    path.write_text(json.dumps(doc, indent=1, allow_nan=False) + "\n")
    title = (
        f"{scenario.name}: {flights} flights per method, seed {seed}, scenario "
        f"{doc['scenario_hash'][:12]}, {wall:.1f} s wall on {args.jobs} job(s), "
        f"{doc['timing']['mean_flight_s']:.2f} s per flight"
    )
    print(format_table(doc["summary"], title))
    print(format_cost(doc["timing"]["cost_split_s"]))
    print(f"results: {path}")
    return 0
