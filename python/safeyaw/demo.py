"""``safeyaw demo``: the perception example and a quick Monte Carlo study, with figures.

Part 1, like the paper's Fig. 1 and Fig. 4: a UAV at the origin sees three obstacles with
different CBF margins h (risk, eq. Peak) and times since they were last seen tau
(confidence, eq. Dissipation). The demo computes the density Phi, the objective
Gamma(psi) and the desired yaw psi_d with the C core, overlays the float64 reference,
and writes PNG figures.

Part 2, a small version of the paper's Section IV: ``--flights`` flights (default 5) per
yaw method on both mission profiles, with the same seeded obstacle sets for every method
(:func:`safeyaw.montecarlo.run_study`), the table of rates printed, the results written
to ``<out>/study/`` and the study's figures and McNemar test (:mod:`safeyaw.plot`) to
``<out>``. With five flights the intervals are wide: it shows the pipeline, not the
result (``safeyaw montecarlo --flights 100`` is the study).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from pathlib import Path

import numpy as np

import safeyaw.core as core
import safeyaw.reference as ref
from safeyaw.params import PointsOfInterest, Sensor, YawSearch

#: Demo obstacles: range [m], bearing [deg], CBF value h [m/s^2], time unseen tau [s].
OBSTACLES = [
    (1.2, 40.0, 1.0, 0.0),  # close and closing: high risk, just seen
    (2.2, 150.0, 4.0, 1.5),  # moderate risk, not seen for 1.5 s: wide peak
    (1.8, -100.0, 12.0, 0.2),  # far from its barrier: low risk
]
ALPHA_OBS, GAMMA, BETA_OBS, LAMBDA = 1.0, 0.5, 10.0, 1.0


def demo_scene() -> tuple[PointsOfInterest, Sensor, YawSearch]:
    """The demo's points of interest, the flight camera and search settings."""
    r, theta_deg, h, tau = (np.array(col, dtype=float) for col in zip(*OBSTACLES, strict=True))
    alpha = core.risk_peak(h, ALPHA_OBS, GAMMA)
    beta = core.confidence(tau, BETA_OBS, LAMBDA)
    pois = PointsOfInterest(r, np.radians(theta_deg), alpha, beta)
    sensor = Sensor(math.radians(33.0), math.radians(45.0), 3.0)
    return pois, sensor, YawSearch()


def _density_figure(pois: PointsOfInterest, sensor: Sensor, psi_d: float, path: Path) -> None:
    import matplotlib.pyplot as plt

    r = np.linspace(0.0, sensor.range, 150)
    theta = np.linspace(-math.pi, math.pi, 361)
    rr, tt = np.meshgrid(r, theta)
    phi = np.asarray(core.density(rr.ravel(), tt.ravel(), pois)).reshape(rr.shape)
    fig = plt.figure(figsize=(6.0, 5.2))
    ax = fig.add_subplot(projection="polar")
    mesh = ax.pcolormesh(tt, rr, phi, shading="auto", cmap="magma")
    fig.colorbar(mesh, ax=ax, pad=0.1, label="risk density Phi")
    ax.scatter(pois.theta, pois.r, marker="o", s=60, facecolors="none", edgecolors="cyan")
    for k in range(pois.count):
        ax.annotate(
            f"{k}",
            (pois.theta[k], pois.r[k]),
            color="cyan",
            xytext=(6, 6),
            textcoords="offset points",
        )
    wedge = np.linspace(psi_d - sensor.half_fov, psi_d + sensor.half_fov, 50)
    ax.plot(
        np.r_[psi_d, wedge, psi_d],
        np.r_[0.0, np.full(50, sensor.range), 0.0],
        color="lime",
        lw=1.5,
        label="FOV at psi_d",
    )
    ax.set_title("Density Phi around the UAV (eq. PolarDensityFunction)")
    ax.legend(loc="lower left", bbox_to_anchor=(-0.15, -0.12))
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)


def _objective_figure(
    pois: PointsOfInterest, sensor: Sensor, search: YawSearch, psi_d: float, path: Path
) -> None:
    import matplotlib.pyplot as plt

    psi = np.linspace(-math.pi, math.pi, 721)
    g_c = np.asarray(core.objective(psi, pois, sensor, search))
    g_ref = np.asarray(ref.objective(psi, pois, sensor))
    grid = -math.pi + search.increment * np.arange(search.search_steps)
    fig, ax = plt.subplots(figsize=(7.0, 3.6))
    ax.plot(np.degrees(psi), g_ref, color="0.6", lw=3, label="reference (float64)")
    ax.plot(np.degrees(psi), g_c, color="C0", lw=1.2, label="C core (float32)")
    ax.plot(
        np.degrees(grid),
        core.objective(grid, pois, sensor, search),
        "k.",
        ms=4,
        label=f"search grid ({math.degrees(search.increment):g} deg)",
    )
    ax.axvline(
        math.degrees(psi_d), color="C3", ls="--", label=f"psi_d = {math.degrees(psi_d):.2f} deg"
    )
    for k in range(pois.count):
        ax.axvline(math.degrees(pois.theta[k]), color="C2", lw=0.8, alpha=0.6)
    ax.set_xlabel("camera yaw psi [deg]")
    ax.set_ylabel("observed risk Gamma(psi)")
    ax.set_xlim(-180, 180)
    ax.set_title("Objective Gamma (eq. ObjectiveFunction4) and its global maximiser")
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)


def _behaviour_figure(path: Path) -> None:
    """Like the paper's Fig. 4: alpha sets the peak height, beta its width."""
    import matplotlib.pyplot as plt

    x = np.linspace(-2.0, 2.0, 401)
    fig, axes = plt.subplots(1, 2, figsize=(8.0, 3.0), sharey=True)
    for alpha in (0.25, 0.5, 1.0):
        pois = PointsOfInterest([0.0], [0.0], [alpha], [4.0])
        axes[0].plot(
            x,
            core.density(np.abs(x), np.where(x < 0, math.pi, 0.0), pois),
            label=f"alpha = {alpha}",
        )
    for beta in (1.0, 4.0, 16.0):
        pois = PointsOfInterest([0.0], [0.0], [1.0], [beta])
        axes[1].plot(
            x,
            core.density(np.abs(x), np.where(x < 0, math.pi, 0.0), pois),
            label=f"beta = {beta} 1/m^2",
        )
    axes[0].set_title("risk: peak height alpha (eq. Peak)")
    axes[1].set_title("confidence: width beta (eq. Dissipation)")
    for ax in axes:
        ax.set_xlabel("distance from the point of interest [m]")
        ax.legend(fontsize=8)
    axes[0].set_ylabel("Phi")
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)


def run(out: Path) -> dict[str, float]:
    """Compute the demo scene, write the figures into ``out`` and return the key numbers."""
    import matplotlib

    matplotlib.use("Agg")
    out.mkdir(parents=True, exist_ok=True)
    pois, sensor, search = demo_scene()
    psi_c, gamma_c = core.desired_yaw(pois, sensor, search, 0.0)
    psi_r, gamma_r = ref.desired_yaw(pois, sensor, search, 0.0)
    _density_figure(pois, sensor, psi_c, out / "density.png")
    _objective_figure(pois, sensor, search, psi_c, out / "objective.png")
    _behaviour_figure(out / "density_behaviour.png")
    return {
        "psi_d_core_deg": math.degrees(psi_c),
        "psi_d_reference_deg": math.degrees(psi_r),
        "gamma_core": gamma_c,
        "gamma_reference": gamma_r,
    }


def quick_study(
    out: Path, flights: int, jobs: int, duration_s: float | None = None, progress: bool = True
) -> list[str]:
    """Part 2 of the demo (module docstring); returns the printed text blocks."""
    from safeyaw.montecarlo import format_table, results_document, run_study
    from safeyaw.plot import format_mcnemar, plot_study
    from safeyaw.sim.closed_loop import METHODS, FlightOptions
    from safeyaw.sim.scenario import PROFILES, load_scenario

    folder = out / "study"
    folder.mkdir(parents=True, exist_ok=True)
    for old in folder.glob("montecarlo-*.json"):
        old.unlink()  # runs of an earlier demo would merge with these
    options = FlightOptions(duration_s=duration_s)
    methods = list(METHODS)
    blocks = []
    for prof in PROFILES:
        scenario = load_scenario(prof)
        seed = scenario.study.seed
        t0 = time.perf_counter()
        records = run_study(scenario, methods, flights, seed, jobs, options, progress)
        wall = time.perf_counter() - t0
        doc = results_document(scenario, [], methods, flights, seed, jobs, options, records, wall)
        path = folder / f"montecarlo-{prof}-all-s{seed}-n{flights}.json"
        path.write_text(json.dumps(doc, indent=1, allow_nan=False) + "\n")
        title = f"{prof}: {flights} flights per method, seed {seed}, {wall:.1f} s on {jobs} job(s)"
        blocks.append(format_table(doc["summary"], title))
        print(blocks[-1], flush=True)
    res = plot_study(folder, out)
    blocks.append(format_mcnemar(res["mcnemar"]))
    print(blocks[-1])
    for note in res["notes"]:
        print(f"note: {note}")
    print(f"study results: {folder}/; figures: {', '.join(res['files'])} in {out}/")
    return blocks


def main(args: argparse.Namespace) -> int:
    if args.flights < 0 or args.jobs < 1:
        print("safeyaw demo: error: --flights must be >= 0 and --jobs >= 1")
        return 2
    out = Path(args.out)
    result = run(out)
    pois, _, _ = demo_scene()
    print("obstacle  r [m]  bearing [deg]  h [m/s^2]  tau [s]  alpha    beta [1/m^2]")
    for k, (r, th, h, tau) in enumerate(OBSTACLES):
        print(
            f"{k:8d}  {r:5.2f}  {th:13.1f}  {h:9.1f}  {tau:7.1f}  {pois.alpha[k]:.4f}"
            f"   {pois.beta[k]:.3f}"
        )
    print(
        f"psi_d: C core {result['psi_d_core_deg']:.3f} deg, reference "
        f"{result['psi_d_reference_deg']:.3f} deg; Gamma-bar {result['gamma_core']:.5f} "
        f"(reference {result['gamma_reference']:.5f})"
    )
    print(f"figures: {out}/density.png, objective.png, density_behaviour.png")
    if args.flights:
        quick_study(out, args.flights, args.jobs, args.duration, not args.no_progress)
    return 0


def add_parser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    parser = subparsers.add_parser(
        "demo", help="perception example and a quick Monte Carlo study, with figures"
    )
    parser.add_argument("--out", default="figures", help="output folder (default: figures)")
    parser.add_argument(
        "--flights", type=int, default=5, help="study flights per method and profile (0: none)"
    )
    parser.add_argument(
        "--jobs", type=int, default=os.cpu_count() or 1, help="worker processes (default: cores)"
    )
    parser.add_argument("--duration", type=float, help="fly only the first DURATION s (tests)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.set_defaults(func=main)
