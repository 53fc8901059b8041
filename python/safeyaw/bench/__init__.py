"""Benchmarks: ``safeyaw bench m4`` (emulated Cortex-M4 cycle estimates of the bench ELF
from ``make m4``), ``safeyaw bench host`` (ns per call, C core vs NumPy reference) and
``safeyaw bench`` (both).

The emulator needs the ``bench`` extra (unicorn, capstone, pyelftools); it is imported
only when the m4 benchmark runs.
"""

from __future__ import annotations

import argparse
import struct
import sys
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # not at run time: the emulator is imported only when the m4 bench runs
    from safeyaw.bench.m4 import M4Emulator
    from safeyaw.bench.perception import TableRow
    from safeyaw.bench.qp import QPRow

__all__ = ["add_parser", "libm_costs", "main_host", "main_m4"]

#: Scalar newlib calls in the bench ELF: (bench symbol, label, x, y).
LIBM_CALLS = (
    ("bench_logf", "logf(2.7)", 2.7, 0.0),
    ("bench_expf", "expf(-1.3)", -1.3, 0.0),
    ("bench_atan2f", "atan2f(0.7, -0.4)", -0.4, 0.7),
    ("bench_sinf", "sinf(1.1)", 1.1, 0.0),
    ("bench_sinf", "sinf(1000)", 1000.0, 0.0),
    ("bench_sqrtf", "sqrtf(2): VSQRT+ld/st", 2.0, 0.0),
    ("bench_fdiv", "0.7 / -0.4: VDIV+ld/st", -0.4, 0.7),
)


def libm_costs(emu: M4Emulator) -> list[tuple[str, int, int, int, int]]:
    """(label, cycles, instructions, cycles at P=1, at P=3) per call, net of the empty
    call ``bench_nop``."""
    nop = emu.call("bench_nop").stats
    out = []
    for symbol, label, x, y in LIBM_CALLS:
        emu.write("bench_scalar_in", struct.pack("<2f", x, y))
        r = emu.call(symbol).stats
        out.append(
            (
                label,
                r.cycles - nop.cycles,
                r.instructions - nop.instructions,
                r.cycles_at(1) - nop.cycles_at(1),
                r.cycles_at(3) - nop.cycles_at(3),
            )
        )
    return out


def main_m4(args: argparse.Namespace) -> int:
    try:
        from safeyaw.bench.perception import M4Perception, format_table, run_table
    except ImportError as exc:  # pragma: no cover - depends on the environment
        print(f"safeyaw bench m4 needs the bench extra (unicorn, capstone): {exc}")
        return 2
    try:
        bench = M4Perception(args.elf)
    except FileNotFoundError as exc:
        print(f"{exc}", file=sys.stderr)
        return 2

    def progress(msg: str) -> None:
        if args.verbose:
            print(msg, file=sys.stderr)

    rows, base = run_table(bench, cases=args.cases, seed=args.seed, progress=progress)
    print(format_table(rows, base, args.cases))
    print()
    print("== newlib per call on the same model (zero wait states, net of call overhead)")
    for label, cycles, instructions, p1, p3 in libm_costs(bench.emu):
        print(
            f"  {label:22s} {cycles:6d} cycles (P=1..3: {p1}..{p3}) {instructions:6d} instructions"
        )
    if not args.no_qp:
        try:
            from safeyaw.bench.qp import M4QP, format_qp_table, run_qp_table, run_qp_worst

            qp = M4QP(bench.emu)
        except ImportError as exc:
            print(f"\n(QP table skipped: {exc})")
        else:
            qp_rows = run_qp_table(qp, problems=args.qp_problems, seed=args.seed)
            worst = run_qp_worst(qp, problems=3 * args.qp_problems, seed=args.seed)
            print()
            print(format_qp_table(qp_rows, worst))
            print(_step_budget(rows, qp_rows))
    if not args.no_controller:
        try:
            from safeyaw.bench.controller import (
                M4Controller,
                format_controller_table,
                run_controller_table,
            )

            ctl = M4Controller(bench.emu)
        except ImportError as exc:
            print(f"\n(controller table skipped: {exc})")
        else:
            ctl_rows = run_controller_table(
                ctl, cases=args.controller_cases, seed=args.seed, progress=progress
            )
            print()
            print(format_controller_table(ctl_rows, args.controller_cases))
    if not args.no_tracks:
        from safeyaw.bench.tracks import M4Tracks, format_tracks_table, run_tracks

        try:
            tracks = M4Tracks(bench.emu)
        except RuntimeError as exc:
            print(f"\n(tracks table skipped: {exc})")
        else:
            print()
            print(format_tracks_table(run_tracks(tracks, seed=args.seed)))
    if args.profile:
        import numpy as np

        from safeyaw.bench.perception import random_case

        case = random_case(np.random.default_rng(args.seed), 2, 9.0)
        _, res = bench.run(case, profile=True)
        print()
        print(f"== profile, N=2 at 9 deg: {res.cycles:,d} cycles, self time per function")
        for name, cycles in res.stats.by_function.most_common(args.profile):
            print(f"  {name:32s} {cycles:8,d} {100 * cycles / res.cycles:5.1f} %")
        st = res.stats
        print(
            f"  code touched: {16 * len(st.by_line):,d} B; hot code issuing 90 % / 99 % of the "
            f"instructions: {st.hot_bytes(0.9):,d} / {st.hot_bytes(0.99):,d} B "
            f"(ART cache: 1,024 B)"
        )
    return 0


def _step_budget(rows: list[TableRow], qp_rows: list[QPRow]) -> str:
    """Perception at the 9 deg increment plus the QP, per N, against the 2 ms budget."""
    from safeyaw.bench.perception import BUDGET_S, CLOCK_HZ

    perception = {r.n: r for r in rows if r.increment_deg == 9.0}
    lines = ["== perception (9 deg) + QP per 500 Hz step, zero wait states (mean / worst QP)"]
    for q in qp_rows:
        p = perception.get(q.n)
        if p is None:
            continue
        mean, worst = p.cycles + q.cycles_mean, p.cycles + q.cycles_max
        lines.append(
            f"  N={q.n:2d}: {mean:9,.0f} / {worst:9,.0f} cycles = "
            f"{100 * mean / CLOCK_HZ / BUDGET_S:5.1f} % / {100 * worst / CLOCK_HZ / BUDGET_S:5.1f} "
            "% of 2 ms"
        )
    return "\n".join(lines)


def main_host(args: argparse.Namespace) -> int:
    from safeyaw.bench.host import format_host, run_host

    print(format_host(run_host(budget_s=args.budget)))
    if args.qp_repeats > 0:
        from safeyaw.bench_qp import run as run_qp_host

        print()
        try:
            print(run_qp_host(repeats=args.qp_repeats))
        except ImportError as exc:  # daqp is a test-only dependency
            print(f"(QP host table skipped: {exc})")
    return 0


def _main_all(args: argparse.Namespace) -> int:
    status = main_m4(args)
    print()
    return main_host(args) or status


#: ``safeyaw bench --help``, for users.
USER_HELP = """\
How long the controller takes. "safeyaw bench m4": cycle estimates of the perception step,
the safety filter's solver, the whole controller step and the obstacle tracks on an
emulated Cortex-M4 (the Crazyflie 2.1's STM32F405 at 168 MHz; build the bench with
"make m4" first). "safeyaw bench host": time per call on this computer, the C core against
the NumPy reference. "safeyaw bench": both.
"""


def add_parser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register ``safeyaw bench [m4|host]``."""
    parser = subparsers.add_parser(
        "bench",
        help="cycle budget on an emulated Cortex-M4 and host timings",
        description=USER_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    _m4_options(parser)
    _host_options(parser)
    parser.set_defaults(func=_main_all)
    sub = parser.add_subparsers(dest="bench_target")
    m4 = sub.add_parser("m4", help="emulated Cortex-M4 table (needs `make m4`)")
    _m4_options(m4)
    m4.set_defaults(func=main_m4)
    host = sub.add_parser("host", help="ns per call, C core vs reference")
    _host_options(host)
    host.set_defaults(func=main_host)


def _m4_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--elf", default=None, help="bench ELF (default firmware/m4/build/...)")
    p.add_argument("--cases", type=int, default=3, help="random inputs per cell (default 3)")
    p.add_argument("--seed", type=int, default=2026)
    p.add_argument(
        "--profile", type=int, default=0, metavar="K", help="print the K costliest core routines"
    )
    p.add_argument("--no-qp", action="store_true", help="skip the QP solver table")
    p.add_argument("--qp-problems", type=int, default=20, help="QP problems per N (default 20)")
    p.add_argument("--no-controller", action="store_true", help="skip the controller table")
    p.add_argument("--no-tracks", action="store_true", help="skip the obstacle-tracks table")
    p.add_argument(
        "--controller-cases",
        type=int,
        default=10,
        help="flight states per N in the controller table (default 10)",
    )
    p.add_argument("-v", "--verbose", action="store_true", help="progress on stderr")


def _host_options(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--qp-repeats",
        type=int,
        default=2000,
        help="QP problems per N in the host QP-vs-DAQP table, 0 to skip (default 2000)",
    )
    p.add_argument(
        "--budget", type=float, default=0.3, help="seconds per host timing (default 0.3)"
    )
