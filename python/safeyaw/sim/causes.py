"""Why a flight collided: the cause of each collision, named from the flight's own record.

``safeyaw causes`` flies a study's flights, flies every colliding one again with its time
series recorded (the same flight: the loop is deterministic), and names what went wrong
before the contact. The collision is the first tick at which some obstacle's true centre
distance falls to D = r_obs + r_uav; that obstacle is the *collider*, and the *encounter*
is the interval before it during which the collider was within E = R + 0.5 m (the
lead-time metric's encounter distance). A collision can have several of these causes:

``late``
    First detection too late for the filter's reach: at the first tick of the collider's
    track that was live at the contact (or at the contact, if no track was live), the
    barrier margin d - R was already below the distance needed to cancel the true
    closing speed v_c at the QP's largest horizontal acceleration a_box (the box bound
    ``mu_max``, 3 m/s^2): d - R < v_c^2 / (2 a_box).
``velocity``
    Velocity error in the encounter: at some encounter tick the collider's track
    velocity is off the truth by more than half the obstacle speed (the error that makes
    a head-on closing speed look half or 1.5 times what it is). The ``bounce`` column
    counts the collisions whose collider bounced off a wall during the encounter.
``infeasible``
    Some QP of the encounter was infeasible and the controller flew the fallback.
``box``
    Some component of the filtered mu sat at the QP's box bound during the encounter.
``boxed-in``
    Two or more obstacles within E of the UAV at the contact.
``saturation``
    The mixer saturated or the attitude rule clamped f_d during the encounter.
``crash``
    Not a collision: the flight hit the floor, flipped or met a controller error.

The *primary* cause is the first that applies in the order above (``late``, ``velocity``,
``infeasible``, ``boxed-in``, ``box``, ``saturation``, else ``other``), so the primary
column sums to the collisions.

Reproduce the all-round table of the docs::

    safeyaw causes --profile sine --method fixed --flights 30 --set camera.all_round=true
"""

from __future__ import annotations

import argparse
import json
import sys
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any, cast

import numpy as np

from safeyaw.errors import Status
from safeyaw.reference.controller import ControllerFlag
from safeyaw.sim.closed_loop import METHODS, FlightOptions, controller_params, run_flight
from safeyaw.sim.obstacles import ObstacleSet
from safeyaw.sim.scenario import (
    Scenario,
    ScenarioError,
    apply_overrides,
    load_scenario,
)

__all__ = ["CAUSES", "CollisionCause", "classify", "flight_cause", "format_table", "study_causes"]

#: Causes in the order that picks the primary one (module docstring).
CAUSES = ("late", "velocity", "infeasible", "boxed-in", "box", "saturation")
_QP_INFEASIBLE = int(Status.QP_INFEASIBLE)
_SATURATION = ControllerFlag.MIX_SATURATED | ControllerFlag.ATTITUDE_CLAMPED
_BOX_TOL = 1e-3  # m/s^2: mu within this of a box bound counts as at the bound


@dataclass(frozen=True)
class CollisionCause:
    """The diagnosis of one failing flight (module docstring for the causes).

    ``flight``, ``method``; ``crash`` (crash text, or None for a collision); ``causes``
    (names that apply), ``primary``; the collider ``obstacle``, the contact time
    ``t_contact_s``, the encounter onset ``t_onset_s``; ``lead_s`` (contact minus the
    birth of the collider's live track, None without one); ``margin_m`` and
    ``stop_m`` (d - R and v_c^2 / (2 a_box) at that birth); ``velocity_error_m_s``, the
    largest over the encounter ticks with a track (None without one); ``bounce`` (the
    collider bounced during the encounter); ``qp_infeasible_ticks``
    in the encounter; ``obstacles_near`` at the contact.
    """

    flight: int
    method: str
    crash: str | None
    causes: tuple[str, ...]
    primary: str
    obstacle: int | None = None
    t_contact_s: float | None = None
    t_onset_s: float | None = None
    lead_s: float | None = None
    margin_m: float | None = None
    stop_m: float | None = None
    velocity_error_m_s: float | None = None
    bounce: bool = False
    qp_infeasible_ticks: int = 0
    obstacles_near: int = 0


def classify(
    scenario: Scenario, obstacles: ObstacleSet, trace: dict[str, Any], flight: int, method: str
) -> CollisionCause | None:
    """Diagnose a recorded flight; None if it neither collided nor crashed.

    ``trace`` is :attr:`safeyaw.sim.closed_loop.FlightResult.trace` of a flight flown
    with ``FlightOptions(record=True)``.
    """
    t = trace["t_s"]
    r = trace["r_m"]
    rc = trace["obstacles_m"]  # (T, N, 3)
    dc, rb = scenario.collision_distance_m, scenario.barrier_radius_m
    enc = rb + 0.5
    n_obs = obstacles.count
    if n_obs == 0:
        return None
    dist = np.linalg.norm(rc - r[:, None, :], axis=-1)
    hit = np.flatnonzero(dist.min(axis=1) <= dc)
    if not hit.size:
        return None
    kc = int(hit[0])
    i = int(np.argmin(dist[kc]))
    # encounter onset: the first tick of the last run of ticks within E before the contact
    far = np.flatnonzero(dist[: kc + 1, i] >= enc)
    k0 = int(far[-1]) + 1 if far.size else 0
    # the collider's track at each tick up to the contact
    live = np.array([i in tr[0] for tr in trace["tracks"][: kc + 1]], dtype=bool)
    kb = None
    if live[kc]:
        dead = np.flatnonzero(~live)
        kb = int(dead[-1]) + 1 if dead.size else 0
    vc_true = obstacles.velocities(t[: kc + 1])[:, i]  # (K, 3)
    v_uav = trace["v_m_s"]
    p = controller_params(scenario, "fixed")
    a_box = float(min(abs(p.mu_min_m_s2[0]), p.mu_max_m_s2[0], abs(p.mu_min_m_s2[1]),
                      p.mu_max_m_s2[1]))  # fmt: skip
    k_first = kc if kb is None else kb
    rel = rc[k_first, i] - r[k_first]
    u = rel / max(float(np.linalg.norm(rel)), 1e-9)
    closing = max(0.0, -float(np.dot(u, vc_true[k_first] - v_uav[k_first])))
    margin = float(dist[k_first, i] - rb)
    stop = closing**2 / (2.0 * a_box)
    causes = []
    if kb is None or margin < stop:
        causes.append("late")
    # the tracked velocity's largest error over the encounter ticks with a live track
    v_err = None
    speed = float(np.linalg.norm(obstacles.velocity_xy_m_s[i]))
    errs = []
    for k in range(k0, kc + 1):
        if live[k]:
            ids, _, vel, _ = trace["tracks"][k]
            j = int(np.flatnonzero(ids == i)[0])
            errs.append(float(np.linalg.norm(vel[j] - vc_true[k])))
    if errs:
        v_err = max(errs)
        if v_err > 0.5 * speed:
            causes.append("velocity")
    bounce = not np.allclose(vc_true[k0 : kc + 1], vc_true[k0])
    enc_ticks = slice(k0, kc + 1)
    n_inf = int(np.count_nonzero(trace["qp_status"][enc_ticks] == _QP_INFEASIBLE))
    if n_inf:
        causes.append("infeasible")
    near = int(np.count_nonzero(dist[kc] < enc))
    if near >= 2:
        causes.append("boxed-in")
    mu = trace["mu_m_s2"][enc_ticks]
    lo, hi = np.asarray(p.mu_min_m_s2), np.asarray(p.mu_max_m_s2)
    if np.any((mu <= lo + _BOX_TOL) | (mu >= hi - _BOX_TOL)):
        causes.append("box")
    if np.any(trace["flags"][enc_ticks] & int(_SATURATION)):
        causes.append("saturation")
    primary = next((c for c in CAUSES if c in causes), "other")
    return CollisionCause(
        flight=flight, method=method, crash=None, causes=tuple(causes), primary=primary,
        obstacle=i, t_contact_s=float(t[kc]), t_onset_s=float(t[k0]),
        lead_s=None if kb is None else float(t[kc] - t[kb]), margin_m=margin, stop_m=stop,
        velocity_error_m_s=v_err, bounce=bool(bounce), qp_infeasible_ticks=n_inf,
        obstacles_near=near,
    )  # fmt: skip


def flight_cause(
    scenario: Scenario, flight: int, method: str, seed: int, options: FlightOptions | None = None
) -> CollisionCause | None:
    """Fly one study flight; if it failed, fly it again recorded and diagnose it."""
    options = FlightOptions() if options is None else options
    m = run_flight(scenario, flight, method, seed, options).metrics
    if m.collision_free:
        return None
    if m.crashed:
        return CollisionCause(flight, method, m.crash, ("crash",), "crash")
    rec = run_flight(scenario, flight, method, seed, replace(options, record=True))
    assert rec.metrics == m, "the recorded flight must be the same flight"
    trace = cast("dict[str, Any]", rec.trace)  # recorded: not None
    return classify(scenario, scenario.obstacle_set(flight, seed), trace, flight, method)


#: ``safeyaw causes --help``, for users.
USER_HELP = """\
Why the flights of a study collided. Flies the study's flights, flies each colliding one
again with its time series recorded, and names the causes of each collision from that
record (a collision can have several; the first that applies is its primary cause):

  late        the colliding obstacle was first tracked inside the distance needed to
              brake at the safety filter's largest horizontal acceleration
  velocity    its track's velocity was off by more than half its speed during the
              encounter (the column "bounce": it bounced off a wall meanwhile)
  infeasible  the safety filter's problem was infeasible at some step
  boxed-in    two or more obstacles were within R + 0.5 m at the contact
  box         the filtered acceleration sat at its bound
  saturation  the motors saturated or the thrust was clamped
  crash       not a collision: the flight hit the floor, flipped or stopped on an error

The encounter is the time before the contact during which that obstacle was within
R + 0.5 m. Prints one row per method: flights, collisions, and per cause the collisions
it applies to with, in brackets, those where it is the primary cause.

Example (every obstacle in range seen whatever the yaw):
  safeyaw causes --profile sine --method fixed --flights 30 --set camera.all_round=true
"""

_CTX: dict[str, Any] = {}


def _init(scenario: Scenario, seed: int, options: FlightOptions) -> None:
    _CTX.update(scenario=scenario, seed=seed, options=options)


def _one(method: str, flight: int) -> CollisionCause | None:
    return flight_cause(_CTX["scenario"], flight, method, _CTX["seed"], _CTX["options"])


def study_causes(
    scenario: Scenario, methods: list[str], flights: int, seed: int, jobs: int = 1,
    options: FlightOptions | None = None,
) -> dict[str, list[CollisionCause | None]]:  # fmt: skip
    """Per method, one entry per flight: its :class:`CollisionCause`, or None if it was
    collision-free."""
    options = FlightOptions() if options is None else options
    from safeyaw.montecarlo import check_study_args

    check_study_args(methods, flights, jobs)
    tasks = [(m, i) for m in methods for i in range(flights)]
    if jobs == 1:
        _init(scenario, seed, options)
        out = [_one(m, i) for m, i in tasks]
    else:
        with ProcessPoolExecutor(jobs, initializer=_init, initargs=(scenario, seed, options)) as ex:
            out = list(ex.map(_one, *zip(*tasks, strict=True)))
    return {m: out[k * flights : (k + 1) * flights] for k, m in enumerate(methods)}


def format_table(results: dict[str, list[CollisionCause | None]], title: str = "") -> str:
    """Per method: flights, collisions, crashes, and per cause the collisions it applies
    to (and, in brackets, those where it is the primary cause)."""
    head = ["method", "flights", "collided", "crashed", *CAUSES, "other", "bounce"]
    rows = [head]
    for m, res in results.items():
        bad = [c for c in res if c is not None]
        col = [c for c in bad if c.crash is None]
        row = [m, str(len(res)), str(len(col)), str(len(bad) - len(col))]
        for cause in CAUSES:
            n_any = sum(cause in c.causes for c in col)
            n_pri = sum(c.primary == cause for c in col)
            row.append(f"{n_any} ({n_pri})")
        row.append(str(sum(c.primary == "other" for c in col)))
        row.append(str(sum(c.bounce for c in col)))
        rows.append(row)
    widths = [max(len(r[j]) for r in rows) for j in range(len(head))]
    lines = [title] if title else []
    for r in rows:
        lines.append("  ".join(x.rjust(w) if j else x.ljust(w) for j, (x, w) in
                               enumerate(zip(r, widths, strict=True))))  # fmt: skip
    lines.append(
        "cause: collisions it applies to (as the primary cause); definitions: safeyaw causes --help"
    )
    return "\n".join(lines)


def add_parser(
    subparsers: argparse._SubParsersAction[argparse.ArgumentParser],
) -> argparse.ArgumentParser:
    """Register ``safeyaw causes``."""
    from safeyaw.montecarlo import add_study_arguments

    p = subparsers.add_parser(
        "causes",
        help="why the flights of a study collided (late detection, velocity error, ...)",
        description=USER_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_study_arguments(p, profile="sine", method="fixed", flights=30)
    p.add_argument("--out", help="also write the per-flight diagnoses to this JSON file")
    p.set_defaults(func=_main)
    return p


def _main(args: argparse.Namespace) -> int:
    try:
        scenario = apply_overrides(load_scenario(args.profile), args.overrides)
        seed = scenario.study.seed if args.seed is None else args.seed
        methods = list(METHODS) if args.method == "all" else [args.method]
        results = study_causes(scenario, methods, args.flights, seed, args.jobs)
    except (ScenarioError, ValueError) as exc:
        print(f"safeyaw causes: error: {exc}", file=sys.stderr)
        return 2
    sets = ", ".join(args.overrides) or "no overrides"
    print(format_table(results, f"{scenario.name}, seed {seed}, {args.flights} flights ({sets})"))
    if args.out:
        doc = {
            "profile": scenario.name, "overrides": args.overrides, "seed": seed,
            "flights": args.flights,
            "diagnoses": {m: [None if c is None else asdict(c) for c in res]
                          for m, res in results.items()},
        }  # fmt: skip
        Path(args.out).write_text(json.dumps(doc, indent=1) + "\n")
    return 0
