"""Subcommands ``safeyaw flash``, ``safeyaw log`` and ``safeyaw obstacles`` (cflib tools).

Every failure the user can fix (a missing file, a wrong URI, no radio, a timeout, the
app not flashed) prints one ``safeyaw <command>: error: ...`` line and exits with 1.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from safeyaw.cf.link import CfError
from safeyaw.reference.controller import YawMethod
from safeyaw.sim.closed_loop import METHODS

if TYPE_CHECKING:
    from safeyaw.sim.scenario import Scenario

__all__ = ["add_parser", "method_params"]

_URI_HELP = "Crazyflie URI: radio://0/80/2M/E7E7E7E7E7, usb://0, udp://127.0.0.1:19850 (fake)"


def _guarded(name: str, run: Callable[[argparse.Namespace], int]) -> Callable[[Any], int]:
    def wrapper(args: argparse.Namespace) -> int:
        try:
            return run(args)
        except (CfError, ValueError, FileNotFoundError) as exc:
            print(f"safeyaw {name}: error: {exc}", file=sys.stderr)
            return 1

    return wrapper


def _flash(args: argparse.Namespace) -> int:
    from safeyaw.cf.flash import flash

    flash(args.binary, args.uri, warm=not args.cold)
    print(f"flashed {args.binary}; select the controller with stabilizer.controller = 6")
    return 0


def _log(args: argparse.Namespace) -> int:
    from safeyaw.cf.logtool import DEFAULT_VARIABLES, log_to_csv

    names = args.vars.split(",") if args.vars else list(DEFAULT_VARIABLES)
    rows = log_to_csv(
        args.uri, args.out, names, args.period_ms, args.duration, args.plot, args.timeout
    )
    print(f"{rows} rows -> {args.out}")
    return 0


def method_params(method: str, scenario: Scenario) -> dict[str, str]:
    """The app params that select a yaw method by its study name (the values cflib sets).

    safety-aware-explore also gets its speed bound and radius of obstacles not yet seen
    from the scenario's obstacles, as the simulator sets them.
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {list(METHODS)}, got {method!r}")
    out = {"syYaw.method": str(int(METHODS[method]))}
    if METHODS[method] == YawMethod.SAFETY_EXPLORE:
        out["syYaw.exploreV"] = repr(float(scenario.obstacles.speed_m_s))
        out["syYaw.exploreR"] = repr(float(scenario.obstacles.radius_m))
    return out


def _obstacles(args: argparse.Namespace) -> int:
    from safeyaw.cf.link import connect
    from safeyaw.cf.mixed_reality import stream_obstacles
    from safeyaw.sim.scenario import apply_overrides, load_scenario

    scenario = apply_overrides(load_scenario(args.scenario), args.overrides)
    obstacles = scenario.obstacle_set(args.flight, args.seed)
    duration = scenario.duration_s if args.duration is None else args.duration
    with connect(args.uri, timeout_s=args.timeout) as cf:
        if args.select_controller:
            cf.param.set_value("stabilizer.controller", 6)
        if args.method is not None:
            for name, value in method_params(args.method, scenario).items():
                cf.param.set_value(name, value)
                print(f"{name} = {value}")
        stats = stream_obstacles(cf, scenario, obstacles, duration, args.send_velocity)
    print(
        f"{stats.frames} frames ({stats.frames_without_pose} without a pose), "
        f"{stats.detections} detections {dict(sorted(stats.sent.items()))}, "
        f"ACK statuses {stats.ack_status}, last track count {stats.track_count}"
    )
    return 0


def add_parser(subparsers: Any) -> None:
    """Register ``flash``, ``log`` and ``obstacles``."""
    p = subparsers.add_parser("flash", help="flash cf2.bin through the cflib bootloader")
    p.add_argument("binary", help="firmware/app/build/cf2.bin or a release .zip")
    p.add_argument("--uri", required=True, help="radio://... or usb://...")
    p.add_argument("--cold", action="store_true", help="Crazyflie already in the bootloader")
    p.set_defaults(func=_guarded("flash", _flash))

    p = subparsers.add_parser("log", help="stream the app's logs to CSV")
    p.add_argument("--uri", required=True, help=_URI_HELP)
    p.add_argument("--out", required=True, help="CSV file")
    p.add_argument("--vars", help="comma-separated group.name list (default: every app log)")
    p.add_argument("--period-ms", type=int, default=10, help="log period (10 ms steps)")
    p.add_argument("--duration", type=float, help="seconds (default: until Ctrl-C)")
    p.add_argument("--plot", action="store_true", help="live plot of the first 4 variables")
    p.add_argument("--timeout", type=float, default=10.0, help="connection timeout [s]")
    p.set_defaults(func=_guarded("log", _log))

    p = subparsers.add_parser("obstacles", help="stream a scenario's virtual obstacles")
    p.add_argument("--uri", required=True, help=_URI_HELP)
    p.add_argument("--scenario", required=True, help="profile name (infinity, sine) or TOML file")
    p.add_argument("--flight", type=int, default=0, help="obstacle set of this study flight")
    p.add_argument("--seed", type=int, help="study seed (default: the scenario's)")
    p.add_argument("--duration", type=float, help="seconds (default: the scenario's)")
    p.add_argument("--send-velocity", action="store_true", help="send the true velocity too")
    p.add_argument(
        "--method",
        choices=list(METHODS),
        help="set syYaw.method first (safety-aware-explore also sets syYaw.exploreV and "
        "exploreR from the scenario's obstacles)",
    )
    p.add_argument(
        "--select-controller", action="store_true", help="set stabilizer.controller = 6 first"
    )
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--timeout", type=float, default=10.0, help="connection timeout [s]")
    p.set_defaults(func=_guarded("obstacles", _obstacles))
