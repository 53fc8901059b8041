"""``safeyaw animate``: one closed-loop flight as a GIF (or MP4), seen from above.

The flight is flown with :func:`safeyaw.sim.closed_loop.run_flight` (the same seeded
obstacle set a study with that seed and flight number flies) with its time series
recorded. Each frame shows

- left: the arena, the reference, the path flown so far, the true obstacles (filled,
  with their safe-set circle R dotted), where the controller's tracks put them (x), and
  the camera's FOV wedge at the flown yaw, with psi_d as a line;
- right: the risk density Phi around the UAV (eq. ``PolarDensityFunction``, inertial
  bearings, out to the camera range) built from the controller's own perception input
  of that tick: alpha_k from h_k (eq. ``Peak``), beta_k from tau_k (eq.
  ``Dissipation``), with the same FOV wedge.

Frames are taken every ``speed / fps`` seconds of flight time, from t = 0, so a flight
of T s gives floor(T fps / speed) + 1 frames. GIFs use matplotlib's PillowWriter (Pillow
is a matplotlib dependency); ``.mp4`` needs ``ffmpeg`` on the PATH.
"""

from __future__ import annotations

import argparse
import math
import shutil
import sys
from pathlib import Path
from typing import cast

import numpy as np

from safeyaw.reference.explore import explore_density
from safeyaw.sim.closed_loop import (
    METHODS,
    FlightOptions,
    FlightResult,
    controller_params,
    run_flight,
)
from safeyaw.sim.scenario import (
    PROFILES,
    Scenario,
    ScenarioError,
    apply_overrides,
    load_scenario,
)

__all__ = ["add_parser", "frame_ticks", "render"]

#: Density grid of the right panel: radii and bearings (coarse: drawn every frame).
_N_RADII, _N_BEARINGS = 30, 90


def frame_ticks(t_s: np.ndarray, fps: float, speed: float) -> np.ndarray:
    """Indices into ``t_s`` (uniform ticks from 0) of the frames, every speed/fps s.

    Parameters
    ----------
    t_s : (T,) ndarray, s
        Tick times of the flight.
    fps : float, 1/s
        Frames per second of the animation, in (0, 60].
    speed : float
        Flight seconds per animation second, in (0, 100].
    """
    if not (math.isfinite(fps) and 0.0 < fps <= 60.0):
        raise ValueError(f"fps must be in (0, 60] frames/s, got {fps!r}")
    if not (math.isfinite(speed) and 0.0 < speed <= 100.0):
        raise ValueError(f"speed must be in (0, 100] flight s per animation s, got {speed!r}")
    dt = float(t_s[1] - t_s[0]) if len(t_s) > 1 else 1.0
    period = speed / fps
    n = math.floor(float(t_s[-1]) / period + 1e-9) + 1
    ticks: np.ndarray = np.minimum(np.round(np.arange(n) * period / dt).astype(int), len(t_s) - 1)
    return ticks


def _density(
    scenario: Scenario,
    method: str,
    perception: tuple[np.ndarray, ...],
    rr: np.ndarray,
    tt: np.ndarray,
) -> np.ndarray:
    import safeyaw.core as core
    from safeyaw.params import PointsOfInterest

    r, theta, h, tau = perception[:4]
    if len(r) == 0:
        return np.zeros(rr.shape)
    p = controller_params(scenario, method).perception
    pois = PointsOfInterest(
        r,
        theta,
        core.risk_peak(h, p.alpha_obs, p.gamma),
        core.confidence(tau, p.beta_obs, p.lambda_per_s),
    )
    return np.asarray(core.density(rr.ravel(), tt.ravel(), pois)).reshape(rr.shape)


def render(
    scenario: Scenario,
    result: FlightResult,
    method: str,
    path: str | Path,
    fps: float = 10.0,
    speed: float = 1.0,
) -> int:
    """Write the animation of a recorded flight; returns the number of frames.

    Parameters
    ----------
    scenario : Scenario
    result : FlightResult
        Flown with ``FlightOptions(record=True)`` and the core backend.
    method : str
        The yaw method it flew (its perception parameters build the density).
    path : str or Path
        ``.gif`` or ``.mp4``.
    fps, speed : float
        See :func:`frame_ticks`.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib import animation
    from matplotlib.patches import Circle, Rectangle, Wedge

    path = Path(path)
    tr = result.trace
    if tr is None or "perception" not in tr:
        raise ValueError("result must be recorded (FlightOptions(record=True), core backend)")
    suffix = path.suffix.lower()
    # cast: matplotlib's stubs declare fps an int; the writers take a float frame rate
    writer: animation.AbstractMovieWriter
    if suffix == ".gif":
        writer = animation.PillowWriter(fps=cast(int, fps))
    elif suffix == ".mp4":
        if shutil.which("ffmpeg") is None:
            raise ValueError("out: .mp4 needs ffmpeg on the PATH; use a .gif")
        writer = animation.FFMpegWriter(fps=cast(int, fps))
    else:
        raise ValueError(f"out must end in .gif or .mp4, got {path.name!r}")
    ticks = frame_ticks(tr["t_s"], fps, speed)
    t, r, rd, obs, yaw = tr["t_s"], tr["r_m"], tr["r_d_m"], tr["obstacles_m"], tr["yaw_rad"]
    psi_d = tr["psi_d_rad"]
    cam, o = scenario.camera, scenario.obstacles
    sigma, rho = cam.half_fov_rad, cam.range_m
    rr, tt = np.meshgrid(
        np.linspace(0.0, rho, _N_RADII), np.linspace(-math.pi, math.pi, _N_BEARINGS)
    )

    span_x, span_y = o.arena_x_m[1] - o.arena_x_m[0], o.arena_y_m[1] - o.arena_y_m[0]
    fig = plt.figure(figsize=(11.0, 4.6))
    ax = fig.add_axes((0.05, 0.1, 0.58, 0.8))
    axp = fig.add_axes((0.68, 0.1, 0.28, 0.75), projection="polar")
    ax.add_patch(Rectangle((o.arena_x_m[0], o.arena_y_m[0]), span_x, span_y, fill=False, ec="0.5"))
    ax.plot(rd[:, 0], rd[:, 1], "g--", lw=0.8)
    (flown,) = ax.plot([], [], color="C0", lw=1.2)
    discs = [Circle((0, 0), o.radius_m, fc="C1", ec="k", lw=0.5) for _ in range(obs.shape[1])]
    rings = [
        Circle((0, 0), scenario.barrier_radius_m, fill=False, ec="C1", ls=":", lw=0.6)
        for _ in range(obs.shape[1])
    ]
    for patch in discs + rings:
        ax.add_patch(patch)
    (tracked,) = ax.plot([], [], "kx", ms=5, label="tracks (controller)")
    # add_patch returns its argument (typed as a Patch)
    uav = cast(
        Circle, ax.add_patch(Circle((0, 0), scenario.vehicle.uav_radius_m, fc="C0", ec="k", lw=0.5))
    )
    fov = cast(Wedge, ax.add_patch(Wedge((0, 0), rho, 0, 1, fc="gold", ec="goldenrod", alpha=0.35)))
    (psi_line,) = ax.plot([], [], color="C3", lw=1.0, label="psi_d")
    ax.set_xlim(o.arena_x_m[0] - 0.2, o.arena_x_m[1] + 0.2)
    ax.set_ylim(o.arena_y_m[0] - 0.2, o.arena_y_m[1] + 0.2)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(fontsize=7, loc="upper right")
    title = ax.set_title("")
    mesh = axp.pcolormesh(tt, rr, np.zeros(rr.shape), shading="auto", cmap="magma")
    axp.set_ylim(0, rho)
    axp.set_title("risk density Phi (inertial bearing)", fontsize=8)
    axp.tick_params(labelsize=6)
    (wedge_p,) = axp.plot([], [], color="gold", lw=1.5)
    (psi_p,) = axp.plot([], [], color="C3", lw=1.0)
    (explore_p,) = axp.plot([], [], color="cyan", lw=1.0)
    bearings_rad = np.linspace(-math.pi, math.pi, 181)

    def draw(k: int) -> None:
        flown.set_data(r[: k + 1, 0], r[: k + 1, 1])
        for i, (disc, ring) in enumerate(zip(discs, rings, strict=True)):
            disc.center = ring.center = tuple(obs[k, i, :2])
        rng_k, th_k, _, _, explore = tr["perception"][k]
        tracked.set_data(r[k, 0] + rng_k * np.cos(th_k), r[k, 1] + rng_k * np.sin(th_k))
        uav.center = tuple(r[k, :2])
        fov.set_center(tuple(r[k, :2]))
        fov.set_theta1(math.degrees(yaw[k] - sigma))
        fov.set_theta2(math.degrees(yaw[k] + sigma))
        end = r[k, :2] + rho * np.array([math.cos(psi_d[k]), math.sin(psi_d[k])])
        psi_line.set_data([r[k, 0], end[0]], [r[k, 1], end[1]])
        phi = _density(scenario, method, tr["perception"][k], rr, tt)
        mesh.set_array(phi.ravel())
        mesh.set_clim(0.0, max(float(phi.max()), 1e-6))
        arc = np.linspace(yaw[k] - sigma, yaw[k] + sigma, 30)
        wedge_p.set_data(np.r_[yaw[k], arc, yaw[k]], np.r_[0.0, np.full(30, rho), 0.0])
        psi_p.set_data([psi_d[k], psi_d[k]], [0.0, rho])
        if len(explore):  # safety-aware-explore: E(theta), scaled to the range, in cyan
            e_th, _ = explore_density(bearings_rad, explore)
            scale = max(float(np.max(explore)), 1e-12)
            explore_p.set_data(bearings_rad, rho * np.asarray(e_th) / scale)
            axp.set_title(f"risk density Phi, exploration E (cyan, max {scale:.2g})", fontsize=8)
        title.set_text(
            f"{scenario.name}, {method}: t = {t[k]:5.2f} s, {len(rng_k)} track(s), "
            f"yaw {math.degrees(yaw[k]):6.1f} deg"
        )

    path.parent.mkdir(parents=True, exist_ok=True)
    with writer.saving(fig, str(path), dpi=80):
        for k in ticks:
            draw(int(k))
            writer.grab_frame()
    plt.close(fig)
    return len(ticks)


#: ``safeyaw animate --help``, for users.
USER_HELP = """\
One simulated flight as a GIF (or MP4 with ffmpeg on the PATH), seen from above: the same
obstacles a study with that seed and flight number meets. Left: the arena, the reference,
the path flown, the true obstacles with their safe-set circles, where the controller's
tracks put them, the camera's field of view and the yaw reference. Right: the risk density
around the UAV that the controller's perception built at that moment (the paper's
eqs. PolarDensityFunction, Peak and Dissipation), with the same field of view.

A frame every SPEED / FPS seconds of flight time.

Example: safeyaw animate --profile sine --method safety-aware --flight 3 --out flight.gif
"""


def add_parser(
    subparsers: argparse._SubParsersAction[argparse.ArgumentParser],
) -> argparse.ArgumentParser:
    """Register ``safeyaw animate``."""
    p = subparsers.add_parser(
        "animate",
        help="render one flight as a GIF or MP4",
        description=USER_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--profile", choices=PROFILES, default="infinity", help="mission profile")
    p.add_argument("--scenario", help="a scenario TOML file instead of a shipped profile")
    p.add_argument("--method", choices=list(METHODS), default="safety-aware", help="yaw method")
    p.add_argument("--flight", type=int, default=0, help="flight number (default: 0)")
    p.add_argument("--seed", type=int, help="base seed (default: study.seed)")
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="scenario override (repeatable)",
    )
    p.add_argument("--duration", type=float, help="animate only the first DURATION s")
    p.add_argument("--fps", type=float, default=10.0, help="frames per second (default: 10)")
    p.add_argument(
        "--speed", type=float, default=1.0, help="flight seconds per animation second (default: 1)"
    )
    p.add_argument("--out", default="flight.gif", help="output .gif or .mp4 (default: flight.gif)")
    p.set_defaults(func=_main)
    return p


def _main(args: argparse.Namespace) -> int:
    try:
        if args.flight < 0:
            raise ValueError(f"flight must be >= 0, got {args.flight}")
        scenario = apply_overrides(load_scenario(args.scenario or args.profile), args.overrides)
        options = FlightOptions(duration_s=args.duration, record=True)
        result = run_flight(scenario, args.flight, args.method, args.seed, options)
        frames = render(scenario, result, args.method, args.out, args.fps, args.speed)
    except (ScenarioError, ValueError) as exc:
        print(f"safeyaw animate: error: {exc}", file=sys.stderr)
        return 2
    m = result.metrics
    print(
        f"{args.out}: {frames} frames; flight {args.flight} {args.method}: "
        f"collision-free {m.collision_free}, safe {m.safe}, min clearance "
        f"{m.min_clearance_m:.3f} m"
    )
    return 0
