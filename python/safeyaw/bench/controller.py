"""The whole controller step (``sy_controller_step``) on the emulated Cortex-M4 and on the host.

One step is CBF rows, perception input, the yaw reference, the LQR position law, the
CLF-CBF-QP, the attitude target and law and the mixer, with
``sy_controller_params_default()`` (9 deg yaw increment) except the yaw method. Inputs go
through ``bench_controller_in_t`` (layout mirrored below and checked against ``bench_abi``);
the flat outputs come back from ``bench_controller_out_t`` and the core's whole
``sy_controller_output_t`` record from ``bench_controller_output``.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, replace
from typing import Any, Literal, cast, overload

import numpy as np
from numpy.typing import ArrayLike

from safeyaw.bench.m4 import M4Emulator, RunResult, check_same_as_plain
from safeyaw.bench.perception import BUDGET_S, CLOCK_HZ, PAPER_US, read_abi

MAX_OBSTACLES = 32
_K = MAX_OBSTACLES
_IN = struct.Struct(f"<iiifff3f3f3f4f3f3f3f3ff{3 * _K}f{3 * _K}f{_K}f{_K}f")
_OUT = struct.Struct("<if3ff3fii")

#: sy_yaw_method_t: (value, label).
METHODS = (
    (0, "safety-aware"),
    (1, "fixed"),
    (2, "look-ahead"),
    (3, "nearest"),
    (4, "safety-aware-explore"),
)
NS = (2, 10, 20)
#: Issue 3 section 4: N = 2, safety-aware, 9 deg: <= 30,000 cycles (stretch 20,000).
TARGET_CYCLES = 30_000
STRETCH_CYCLES = 20_000
#: Issue 14 section 3: safety-aware-explore, worst state: N = 2 <= 30,000, N = 20 <= 160,000.
EXPLORE_TARGETS = {2: 30_000, 20: 160_000}


@dataclass(frozen=True)
class ControllerCase:
    """One controller-step input (float32 values, as the firmware sees them)."""

    yaw_method: int
    t_s: float
    t_prev_s: float
    psi_prev_rad: float
    mu_prev_m_s2: tuple[float, ...]
    r_m: tuple[float, ...]
    v_m_s: tuple[float, ...]
    q: tuple[float, ...]
    w_rad_s: tuple[float, ...]
    r_d_m: tuple[float, ...]
    v_d_m_s: tuple[float, ...]
    a_d_m_s2: tuple[float, ...]
    position_m: np.ndarray  # (N, 3)
    velocity_m_s: np.ndarray  # (N, 3)
    radius_m: np.ndarray  # (N,)
    tau_s: np.ndarray  # (N,)
    yaw_d_rad: float = 0.0
    has_yaw_d: int = 0

    @property
    def count(self) -> int:
        return len(self.radius_m)


@dataclass(frozen=True)
class ControllerResult:
    status: int
    psi_d_rad: float
    mu_m_s2: tuple[float, float, float]
    thrust_n: float
    tau_n_m: tuple[float, float, float]
    qp_status: int
    qp_iterations: int


def _f32(x: ArrayLike) -> tuple[float, ...]:
    return tuple(float(v) for v in np.asarray(x, dtype=np.float32).ravel())


def random_case(
    rng: np.random.Generator, n: int, yaw_method: int = 0, close_share: float = 0.2
) -> ControllerCase:
    """A realistic flight state: near hover (tilt ~3 deg rms, any yaw), speed <= 1 m/s, the
    reference within 0.3 m and 1 m/s, the setpoint yaw (SY_YAW_FIXED) the current heading,
    obstacles of radius 0.05-0.25 m within +-0.5 m of the UAV's height whose barrier surface
    (R_k = 1.5 (radius + 0.0685 m)) is 0.5-3 m away, a share ``close_share`` of them
    0.05-0.5 m away; obstacle speed <= 1 m/s, tau 0-0.5 s."""
    f32 = np.float32
    r = rng.uniform([-2.0, -2.0, 0.5], [2.0, 2.0, 1.5])
    v = rng.uniform(-1.0, 1.0, 3) * [1.0, 1.0, 0.3]
    yaw = rng.uniform(-math.pi, math.pi)
    tilt = rng.normal(0.0, 0.05, 2)
    half = 0.5 * np.array([tilt[0], tilt[1], yaw])
    cr, cp, cy = np.cos(half)
    sr, sp, sy = np.sin(half)
    q = np.array(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )
    w = rng.normal(0.0, 0.1, 3)
    r_d = r + rng.uniform(-0.3, 0.3, 3)
    v_d = v + rng.uniform(-0.3, 0.3, 3)
    a_d = rng.uniform(-0.5, 0.5, 3)
    radius = rng.uniform(0.05, 0.25, n)
    barrier = 1.5 * (radius + 0.0685)
    close = rng.random(n) < close_share
    gap = np.where(close, rng.uniform(0.05, 0.5, n), rng.uniform(0.5, 3.0, n))
    bearing = rng.uniform(-math.pi, math.pi, n)
    dist = barrier + gap
    dz = rng.uniform(-0.5, 0.5, n)
    dz = np.clip(dz, -0.8 * dist, 0.8 * dist)
    horiz = np.sqrt(dist**2 - dz**2)
    pos = r + np.stack([horiz * np.cos(bearing), horiz * np.sin(bearing), dz], axis=1)
    vel = rng.uniform(-1.0, 1.0, (n, 3)) / math.sqrt(3.0)
    return ControllerCase(
        yaw_method=yaw_method,
        t_s=float(f32(1.0)),
        t_prev_s=float(f32(0.998)),
        psi_prev_rad=float(f32(yaw)),
        mu_prev_m_s2=_f32(rng.uniform(-0.5, 0.5, 3)),
        r_m=_f32(r),
        v_m_s=_f32(v),
        q=_f32(q),
        w_rad_s=_f32(w),
        r_d_m=_f32(r_d),
        v_d_m_s=_f32(v_d),
        a_d_m_s2=_f32(a_d),
        position_m=pos.astype(f32).reshape(n, 3),
        velocity_m_s=vel.astype(f32).reshape(n, 3),
        radius_m=radius.astype(f32),
        tau_s=rng.uniform(0.0, 0.5, n).astype(f32),
        yaw_d_rad=float(f32(yaw)),
        has_yaw_d=1,
    )


def _pack(case: ControllerCase) -> bytes:
    n = case.count
    pos = np.zeros((_K, 3), np.float32)
    vel = np.zeros((_K, 3), np.float32)
    rad = np.zeros(_K, np.float32)
    tau = np.zeros(_K, np.float32)
    pos[:n], vel[:n], rad[:n], tau[:n] = (
        case.position_m,
        case.velocity_m_s,
        case.radius_m,
        case.tau_s,
    )
    return _IN.pack(
        case.yaw_method,
        n,
        case.has_yaw_d,
        case.t_s,
        case.t_prev_s,
        case.psi_prev_rad,
        *case.mu_prev_m_s2,
        *case.r_m,
        *case.v_m_s,
        *case.q,
        *case.w_rad_s,
        *case.r_d_m,
        *case.v_d_m_s,
        *case.a_d_m_s2,
        case.yaw_d_rad,
        *(float(x) for x in pos.ravel()),
        *(float(x) for x in vel.ravel()),
        *(float(x) for x in rad),
        *(float(x) for x in tau),
    )


def _result(values: tuple[Any, ...]) -> ControllerResult:
    return ControllerResult(
        values[0], values[1], values[2:5], values[5], values[6:9], values[9], values[10]
    )


class M4Controller:
    """``sy_controller_step`` inside the bench ELF (shares an emulator with M4Perception)."""

    def __init__(self, emu: M4Emulator) -> None:
        from safeyaw.core import ffi

        self.emu = emu
        self.output_size = ffi.sizeof("sy_controller_output_t")
        abi = read_abi(emu)
        expected = (MAX_OBSTACLES, _IN.size, _OUT.size, self.output_size)
        if len(abi) < 11 or abi[7:11] != expected:
            raise RuntimeError(
                f"bench ABI {abi} lacks controller sizes {expected}: rebuild with `make m4`"
            )

    @overload
    def run(
        self, case: ControllerCase, *, count: Literal[True] = ..., flash: bool = ...
    ) -> tuple[ControllerResult, bytes, RunResult]: ...
    @overload
    def run(
        self, case: ControllerCase, *, count: bool, flash: bool = ...
    ) -> tuple[ControllerResult, bytes, RunResult | None]: ...
    def run(
        self, case: ControllerCase, *, count: bool = True, flash: bool = False
    ) -> tuple[ControllerResult, bytes, RunResult | None]:
        """Emulate one step: (flat result, raw sy_controller_output_t, cycle figures)."""
        self.emu.reset()
        self.emu.write("bench_controller_in", _pack(case))
        self.emu.call("bench_controller_setup", count=False)
        res = self.emu.call("bench_controller_step", count=count, flash=flash)
        out = _result(_OUT.unpack(self.emu.read("bench_controller_out")))
        raw = self.emu.read("bench_controller_output", self.output_size)
        return out, raw, (res if count else None)


def host_step(case: ControllerCase) -> tuple[ControllerResult, bytes]:
    """The same step through the host build of the C core (cffi): (result, raw output)."""
    from safeyaw.core import ffi, lib

    params = ffi.new("sy_controller_params_t *", lib.sy_controller_params_default())
    params.yaw_method = case.yaw_method
    state = ffi.new("sy_controller_state_t *")
    if lib.sy_controller_state_init(state, case.psi_prev_rad) != 0:
        raise ValueError(f"sy_controller_state_init rejected psi_prev {case.psi_prev_rad}")
    state.mu_prev_m_s2 = list(case.mu_prev_m_s2)
    state.t_prev_s = case.t_prev_s
    state.steps = 1 if case.t_prev_s >= 0 else 0
    c = ffi.new("sy_controller_input_t *")
    c.t_s = case.t_s
    c.r_m, c.v_m_s, c.q, c.w_rad_s = (
        list(case.r_m),
        list(case.v_m_s),
        list(case.q),
        list(case.w_rad_s),
    )
    c.r_d_m, c.v_d_m_s, c.a_d_m_s2 = list(case.r_d_m), list(case.v_d_m_s), list(case.a_d_m_s2)
    c.yaw_d_rad, c.has_yaw_d = case.yaw_d_rad, case.has_yaw_d
    o = c.obstacles
    o.count = case.count
    for k in range(case.count):
        o.id[k] = k
        o.position_m[k] = [float(x) for x in case.position_m[k]]
        o.velocity_m_s[k] = [float(x) for x in case.velocity_m_s[k]]
        o.accel_m_s2[k] = [0.0, 0.0, 0.0]
        o.radius_m[k] = float(case.radius_m[k])
        o.tau_s[k] = float(case.tau_s[k])
    work = ffi.new("sy_controller_work_t *")
    out = ffi.new("sy_controller_output_t *")
    status = int(lib.sy_controller_step(params, state, work, c, out))
    result = ControllerResult(
        status,
        out.psi_d_rad,
        tuple(out.mu_m_s2),
        out.thrust_n,
        tuple(out.tau_n_m),
        int(out.diag.qp_status),
        int(out.diag.qp_iterations),
    )
    return result, bytes(ffi.buffer(out))


# --- the emulated benchmark table ------------------------------------------------------------


@dataclass(frozen=True)
class ControllerRow:
    n: int
    method: str
    cases: int
    degraded: int  # status > 0 (QP fallback or iteration limit, or a clamp)
    iterations_max: int
    cycles_mean: float
    cycles_max: int
    cycles_wait_mean: float  # 5 wait states + crude ART cache, cold
    cycles: tuple[int, ...] = ()  # every state's cycles, in state order

    def spread(self, target: int) -> str:
        """Median, 90th percentile and how many states exceed ``target`` cycles."""
        if not self.cycles:
            return "spread not recorded"
        c = np.asarray(self.cycles)
        above = int(np.count_nonzero(c > target))
        return (
            f"median {np.median(c):,.0f}, p90 {np.percentile(c, 90):,.0f}, "
            f"{above} of {c.size} states above {target:,d}"
        )

    @property
    def us_mean(self) -> float:
        return self.cycles_mean / CLOCK_HZ * 1e6

    @property
    def us_max(self) -> float:
        return self.cycles_max / CLOCK_HZ * 1e6


def run_controller_table(
    bench: M4Controller,
    ns: Iterable[int] = NS,
    methods: Sequence[tuple[int, str]] = METHODS,
    cases: int = 3,
    seed: int = 2026,
    progress: Callable[[str], None] | None = None,
) -> list[ControllerRow]:
    """``cases`` seeded random flight states per (N, yaw method); the same states for every
    method at one N."""
    rows = []
    for n in ns:
        rng = np.random.default_rng(seed + 1000 * n)
        base = [random_case(rng, n) for _ in range(cases)]
        for value, label in methods:
            cyc, cyw, its, degraded = [], [], [], 0
            for b in base:
                case = replace(b, yaw_method=value)
                out, raw, res = bench.run(case, flash=True)
                check_same_as_plain(raw, bench.run(case, count=False)[1], case)
                if out.status < 0:
                    raise RuntimeError(f"sy_controller_step returned {out.status} (N={n})")
                degraded += int(out.status > 0)
                cyc.append(res.cycles)
                cyw.append(cast(int, res.cycles_wait))  # flash: an int
                its.append(out.qp_iterations)
            row = ControllerRow(
                n,
                label,
                cases,
                degraded,
                int(max(its)),
                float(np.mean(cyc)),
                int(max(cyc)),
                float(np.mean(cyw)),
                tuple(int(c) for c in cyc),
            )
            if progress:
                progress(f"controller N={n:2d} {label}: {row.cycles_mean:,.0f} cycles")
            rows.append(row)
    return rows


def target_verdict(rows: list[ControllerRow]) -> str:
    row = next((r for r in rows if r.n == 2 and r.method == "safety-aware"), None)
    if row is None:
        return "  target (N=2 safety-aware <= 30,000 cycles): not measured"
    met = row.cycles_max <= TARGET_CYCLES
    stretch = row.cycles_max <= STRETCH_CYCLES
    lines = [
        f"  target (issue 3: N=2, safety-aware, 9°, <= {TARGET_CYCLES:,d} cycles = "
        f"{TARGET_CYCLES / CLOCK_HZ * 1e6:.0f} us): {'MET' if met else 'NOT MET'}, "
        f"worst {row.cycles_max:,d} cycles ({row.us_max:.1f} us, mean {row.cycles_mean:,.0f}); "
        f"stretch <= {STRETCH_CYCLES:,d}: {'met' if stretch else 'not met'}; "
        f"{row.spread(TARGET_CYCLES)}"
    ]
    for n, target in EXPLORE_TARGETS.items():
        ex = next((r for r in rows if r.n == n and r.method == "safety-aware-explore"), None)
        if ex is not None:
            lines.append(
                f"  target (issue 14: N={n}, safety-aware-explore, worst state <= {target:,d}): "
                f"{'MET' if ex.cycles_max <= target else 'NOT MET'}, worst {ex.cycles_max:,d} "
                f"(mean {ex.cycles_mean:,.0f}; {ex.spread(target)})"
            )
    return "\n".join(lines)


def format_controller_table(rows: list[ControllerRow], cases: int) -> str:
    lines = [
        "== sy_controller_step (whole step: CBF rows, yaw, LQR, CLF-CBF-QP, attitude, mixer) "
        "on the emulated Cortex-M4F, same model",
        f"   sy_controller_params_default() (9° increment) but the yaw method; {cases} seeded "
        "flight states per N (near hover, obstacles' barrier 0.5-3 m away, 20 % 0.05-0.5 m)",
        "   degr: status > 0 (QP fallback, iteration limit or a clamp, mostly the mixer's yaw "
        "scaling); x371us: mean against "
        "the paper's perception time",
        f"{'N':>3s} {'yaw method':>20s} {'degr':>4s} {'it max':>6s} {'cycles':>9s} "
        f"{'max':>9s} {'us':>7s} {'max us':>7s} {'% 2ms':>6s} {'x371us':>7s} {'5WS cyc':>9s}",
    ]
    for r in rows:
        lines.append(
            f"{r.n:3d} {r.method:>20s} {r.degraded:4d} {r.iterations_max:6d} "
            f"{r.cycles_mean:9,.0f} {r.cycles_max:9,d} {r.us_mean:7.1f} {r.us_max:7.1f} "
            f"{100 * r.cycles_mean / CLOCK_HZ / BUDGET_S:5.1f}% {r.us_mean / PAPER_US:7.3f} "
            f"{r.cycles_wait_mean:9,.0f}"
        )
    lines.append(target_verdict(rows))
    return "\n".join(lines)
