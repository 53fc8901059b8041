"""The perception step (``sy_perception_step``) on the emulated Cortex-M4 and on the host.

Inputs go through the flat buffers of ``firmware/m4/bench.h``; the layouts below mirror
``bench_perception_in_t`` / ``bench_perception_out_t`` and are checked against
``bench_abi`` in the ELF.
"""

from __future__ import annotations

import math
import os
import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Literal, cast, overload

import numpy as np

from safeyaw.bench.m4 import M4Emulator, RunResult, check_same_as_plain
from safeyaw.bench.timing import FlashModel

MAX_POIS = 32
ABI_MAGIC = 0x53594231
ABI_VERSION = 3
_IN = struct.Struct(f"<ifff{MAX_POIS}f{MAX_POIS}f{MAX_POIS}f{MAX_POIS}f")
_OUT = struct.Struct("<ifffiiff")

#: Clock and control rate of the Crazyflie 2.1 (STM32F405 at 168 MHz, 500 Hz loop).
CLOCK_HZ = 168e6
BUDGET_S = 1.0 / 500.0
#: The paper's measured perception time (Section IV).
PAPER_US = 371.0


@dataclass(frozen=True)
class PerceptionCase:
    """One perception-step input (float32 values, as the firmware sees them)."""

    r_m: np.ndarray
    theta_rad: np.ndarray
    h: np.ndarray
    tau_s: np.ndarray
    psi_prev_rad: float = 0.0
    increment_rad: float = 0.0  # <= 0: the core's default
    h_step_rad: float = 0.0  # <= 0: the core's default

    @property
    def count(self) -> int:
        return len(self.r_m)


def random_case(
    rng: np.random.Generator, n: int, increment_deg: float = 0.0, h_step_deg: float = 0.0
) -> PerceptionCase:
    """Realistic obstacles: r 0.3-3 m, any bearing, h 0-20 m/s^2, tau 0-2 s."""
    f32 = np.float32
    return PerceptionCase(
        r_m=rng.uniform(0.3, 3.0, n).astype(f32),
        theta_rad=rng.uniform(-math.pi, math.pi, n).astype(f32),
        h=rng.uniform(0.0, 20.0, n).astype(f32),
        tau_s=rng.uniform(0.0, 2.0, n).astype(f32),
        psi_prev_rad=float(f32(rng.uniform(-math.pi, math.pi))),
        increment_rad=float(f32(math.radians(increment_deg))) if increment_deg else 0.0,
        h_step_rad=float(f32(math.radians(h_step_deg))) if h_step_deg else 0.0,
    )


@dataclass(frozen=True)
class PerceptionOutput:
    status: int
    psi_d_rad: float
    gamma_bar: float
    gamma_max: float
    evaluations: int
    grid_nodes: int
    increment_rad: float
    h_step_rad: float

    @property
    def search_points(self) -> int:
        return round(2 * math.pi / self.increment_rad)


def read_abi(emu: M4Emulator) -> tuple[int, ...]:
    """``bench_abi``: magic, version, SY_MAX_POIS, then struct sizes (see bench.h)."""
    raw = emu.read("bench_abi")
    return struct.unpack(f"<{len(raw) // 4}I", raw)


def _pad(values: np.ndarray) -> list[float]:
    out = [0.0] * MAX_POIS
    out[: len(values)] = [float(v) for v in values]
    return out


class M4Perception:
    """``sy_perception_step`` inside the bench ELF."""

    def __init__(self, elf: str | os.PathLike[str] | None = None) -> None:
        self.emu = M4Emulator(elf)
        abi = read_abi(self.emu)[:5]
        expected = (ABI_MAGIC, ABI_VERSION, MAX_POIS, _IN.size, _OUT.size)
        if abi != expected:
            raise RuntimeError(f"bench ABI {abi} != {expected}: rebuild with `make m4`")

    @overload
    def run(
        self,
        case: PerceptionCase,
        *,
        count: Literal[True] = ...,
        flash: bool | FlashModel = ...,
        profile: bool = ...,
    ) -> tuple[PerceptionOutput, RunResult]: ...
    @overload
    def run(
        self,
        case: PerceptionCase,
        *,
        count: bool,
        flash: bool | FlashModel = ...,
        profile: bool = ...,
    ) -> tuple[PerceptionOutput, RunResult | None]: ...
    def run(
        self,
        case: PerceptionCase,
        *,
        count: bool = True,
        flash: bool | FlashModel = False,
        profile: bool = False,
    ) -> tuple[PerceptionOutput, RunResult | None]:
        """Emulate one step; returns its output and (``count=True``) the cycle figures."""
        self.emu.reset()
        blob = _IN.pack(
            case.count,
            case.increment_rad,
            case.h_step_rad,
            case.psi_prev_rad,
            *_pad(case.r_m),
            *_pad(case.theta_rad),
            *_pad(case.h),
            *_pad(case.tau_s),
        )
        self.emu.write("bench_perception_in", blob)
        self.emu.call("bench_perception_setup", count=False)
        result = self.emu.call("bench_perception_step", count=count, flash=flash, profile=profile)
        self.emu.call("bench_perception_collect", count=False)
        out = PerceptionOutput(*_OUT.unpack(self.emu.read("bench_perception_out")))
        return out, (result if count else None)


def host_step(case: PerceptionCase) -> PerceptionOutput:
    """The same step through the host build of the C core (cffi)."""
    from safeyaw.core import ffi, lib

    params = ffi.new("sy_perception_params_t *", lib.sy_perception_params_default())
    if case.increment_rad > 0:
        params.search.increment_rad = case.increment_rad
    if case.h_step_rad > 0:
        params.search.h_step_rad = case.h_step_rad
    inp = ffi.new("sy_perception_input_t *")
    inp.count = case.count
    for i in range(case.count):
        inp.r_m[i] = float(case.r_m[i])
        inp.theta_rad[i] = float(case.theta_rad[i])
        inp.h[i] = float(case.h[i])
        inp.tau_s[i] = float(case.tau_s[i])
    work = ffi.new("sy_perception_work_t *")
    res = ffi.new("sy_yaw_result_t *")
    status = lib.sy_perception_step(params, inp, case.psi_prev_rad, work, res)
    return PerceptionOutput(
        int(status),
        res.psi_d_rad,
        res.gamma_bar,
        res.gamma_max,
        res.evaluations,
        work.grid_nodes,
        params.search.increment_rad,
        params.search.h_step_rad,
    )


# --- the emulated benchmark table ------------------------------------------------------------

NS = (1, 2, 5, 10, 20)
INCREMENTS_DEG = (9.0, 3.0, 1.0)


@dataclass(frozen=True)
class TableRow:
    n: int
    increment_deg: float
    grid_nodes: int  # M, samples of H
    search_points: int  # S, yaw grid points
    instructions: float  # mean over the cases
    cycles: float  # zero wait states, mean
    cycles_max: int
    cycles_wait: float  # 5 wait states + crude ART cache, cold, mean
    cycles_wait_warm: int  # the same, first case run again with the caches it left
    stack_bytes: int
    cycles_p1: float  # the zero-wait mean had P been 1 or 3
    cycles_p3: float

    @property
    def us(self) -> float:
        return self.cycles / CLOCK_HZ * 1e6

    @property
    def budget_share(self) -> float:
        return self.cycles / CLOCK_HZ / BUDGET_S

    @property
    def paper_ratio(self) -> float:
        return self.us / PAPER_US

    @property
    def us_wait(self) -> float:
        return self.cycles_wait / CLOCK_HZ * 1e6


def run_table(
    bench: M4Perception,
    ns: Sequence[int] = NS,
    increments_deg: Sequence[float] = INCREMENTS_DEG,
    cases: int = 3,
    seed: int = 2026,
    progress: Callable[[str], None] | None = None,
) -> tuple[list[TableRow], dict[float, TableRow]]:
    """Emulate the grid of (N, increment); ``cases`` seeded random inputs per cell.

    Returns the rows and, per increment, an N = 0 baseline row (validation, defaults,
    the search over an empty density), used for the per-(node, obstacle) column.
    """
    rng = np.random.default_rng(seed)
    rows, base = [], {}
    for inc in increments_deg:
        for n in (0, *ns):
            ins, cyc, cyw, p1, p3, stack = [], [], [], [], [], 0
            out = None
            warm = 0
            for k in range(cases):
                case = random_case(rng, n, inc)
                cache = FlashModel()
                out, res = bench.run(case, flash=cache)
                check_same_as_plain(out, bench.run(case, count=False)[0], case)
                if k == 0:
                    warm = cast(int, bench.run(case, flash=cache)[1].cycles_wait)  # flash: an int
                if out.status < 0:
                    raise RuntimeError(f"sy_perception_step returned {out.status} (N={n})")
                ins.append(res.instructions)
                cyc.append(res.cycles)
                cyw.append(cast(int, res.cycles_wait))  # flash: an int
                p1.append(res.stats.cycles_at(1))
                p3.append(res.stats.cycles_at(3))
                stack = max(stack, res.stack_bytes)
            row = TableRow(
                n,
                inc,
                cast(PerceptionOutput, out).grid_nodes,  # the loop ran (cases >= 1)
                cast(PerceptionOutput, out).search_points,
                float(np.mean(ins)),
                float(np.mean(cyc)),
                int(max(cyc)),
                float(np.mean(cyw)),
                warm,
                stack,
                float(np.mean(p1)),
                float(np.mean(p3)),
            )
            if progress:
                progress(f"N={n:2d} increment={inc:g} deg: {row.cycles:,.0f} cycles")
            if n == 0:
                base[inc] = row
            else:
                rows.append(row)
    rows.sort(key=lambda r: (r.n, -r.increment_deg))
    return rows, base


def linear_fit(rows: list[TableRow]) -> tuple[np.ndarray, float]:
    """Least squares cycles = c0 + c1 N M + c2 S over the N >= 1 cells.

    Returns the coefficients and the largest relative residual."""
    a = np.array([[1.0, r.n * r.grid_nodes, r.search_points] for r in rows])
    y = np.array([r.cycles for r in rows])
    coef, *_ = np.linalg.lstsq(a, y, rcond=None)
    resid = np.abs(a @ coef - y) / y
    return coef, float(resid.max())


def format_table(rows: list[TableRow], base: dict[float, TableRow], cases: int) -> str:
    lines = [
        "== sy_perception_step on an emulated Cortex-M4F (STM32F405, 168 MHz), bench ELF "
        "built by `make m4`",
        f"   mean of {cases} seeded random inputs per cell: r 0.3-3 m, any bearing, h 0-20, "
        "tau 0-2 s, sy_perception_params_default()",
        "   cycles: Cortex-M4 TRM timing model, P = 2, zero flash wait states (estimates); "
        "5WS: 5 wait states, crude 1 KB ART cache, cold (warm: same input again)",
        "   M = H samples, S = search points; dc/(M dN): cycles per added (node, obstacle) "
        "from the previous N at the same increment",
        f"{'N':>3s} {'inc':>4s} {'M':>4s} {'S':>4s} {'instr':>9s} {'cycles':>9s} {'max':>9s} "
        f"{'us':>7s} {'% 2ms':>6s} {'x371us':>7s} {'5WS cyc':>9s} {'5WS us':>7s} "
        f"{'5WS warm':>9s} {'dc/(MdN)':>8s} {'stack':>5s}",
    ]
    prev: dict[float, TableRow] = {}
    for r in rows:
        p = prev.get(r.increment_deg)
        per = (r.cycles - p.cycles) / (r.grid_nodes * (r.n - p.n)) if p else float("nan")
        prev[r.increment_deg] = r
        per_s = f"{per:8.1f}" if p else f"{'-':>8s}"
        lines.append(
            f"{r.n:3d} {r.increment_deg:3g}° {r.grid_nodes:4d} {r.search_points:4d} "
            f"{r.instructions:9,.0f} {r.cycles:9,.0f} {r.cycles_max:9,d} {r.us:7.1f} "
            f"{100 * r.budget_share:5.1f}% {r.paper_ratio:7.3f} {r.cycles_wait:9,.0f} "
            f"{r.us_wait:7.1f} {r.cycles_wait_warm:9,d} {per_s} {r.stack_bytes:5d}"
        )
    for inc, b in sorted(base.items(), reverse=True):
        lines.append(
            f"  N=0 at {inc:g}°: {b.cycles:,.0f} cycles ({b.us:.1f} us), 5WS {b.cycles_wait:,.0f}"
        )
    coef, worst = linear_fit(rows)
    lines.append(
        f"  fit over N >= 1: cycles = {coef[0]:,.0f} + {coef[1]:.1f} M N + {coef[2]:.1f} S "
        f"(largest relative residual {100 * worst:.1f} %)"
    )
    two = next((r for r in rows if r.n == 2 and r.increment_deg == 9.0), None)
    if two is not None:
        lines.append(
            f"  N=2 at 9°: {two.cycles:,.0f} cycles = {two.us:.1f} us "
            f"(P = 1..3: {two.cycles_p1:,.0f}..{two.cycles_p3:,.0f} cycles)"
        )
    return "\n".join(lines)
