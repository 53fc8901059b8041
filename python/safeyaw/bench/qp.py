"""The CLF-CBF-QP solver (``sy_qp_solve``, eq. ``QPFilter``) on the emulated Cortex-M4.

Problems are ``safeyaw.core.qp.problem_dtype`` records (the byte layout of
``sy_qp_problem_t``, identical on the host and on the M4: 4-byte ints and floats only),
written raw into ``bench_qp_problem``; the result comes back as a ``result_dtype``
record. The problem families are those of :mod:`safeyaw.bench_qp`.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Literal, cast, overload

import numpy as np

from safeyaw.bench.m4 import M4Emulator, RunResult, check_same_as_plain
from safeyaw.bench.perception import BUDGET_S, CLOCK_HZ, read_abi

NS = (2, 10, 20, 30)
#: Issue 3 section 4: emulated cycles per solve, N -> target.
TARGET_CYCLES = {2: 2_000, 20: 8_000}


class M4QP:
    """``sy_qp_solve`` inside the bench ELF (shares an emulator with M4Perception)."""

    def __init__(self, emu: M4Emulator) -> None:
        from safeyaw.core.qp import problem_dtype, result_dtype

        self.emu = emu
        self.problem_dtype, self.result_dtype = problem_dtype, result_dtype
        abi = read_abi(emu)
        sizes = (problem_dtype.itemsize, result_dtype.itemsize)
        if len(abi) < 7 or abi[5:7] != sizes:
            raise RuntimeError(f"bench ABI {abi} lacks QP sizes {sizes}: rebuild with `make m4`")

    @overload
    def run(
        self, problem: np.void, *, count: Literal[True] = ..., flash: bool = ...
    ) -> tuple[int, np.void, RunResult]: ...
    @overload
    def run(
        self, problem: np.void, *, count: bool, flash: bool = ...
    ) -> tuple[int, np.void, RunResult | None]: ...
    def run(
        self, problem: np.void, *, count: bool = True, flash: bool = False
    ) -> tuple[int, np.void, RunResult | None]:
        """Solve one problem record: (status, result record, cycle figures)."""
        self.emu.reset()
        rec = np.asarray(problem, dtype=self.problem_dtype).reshape(1)
        self.emu.write("bench_qp_problem", rec.tobytes())
        self.emu.call("bench_qp_setup", count=False)
        res = self.emu.call("bench_qp_solve", count=count, flash=flash)
        status = int(np.frombuffer(self.emu.read("bench_qp_status"), np.int32)[0])
        out = np.frombuffer(self.emu.read("bench_qp_result"), dtype=self.result_dtype)[0]
        return status, out, (res if count else None)


@dataclass(frozen=True)
class QPRow:
    n: int
    problems: int
    infeasible: int  # SY_QP_INFEASIBLE: the documented fallback ran
    iterations_mean: float
    iterations_max: int
    cycles_mean: float
    cycles_max: int
    cycles_wait_mean: float

    @property
    def us_mean(self) -> float:
        return self.cycles_mean / CLOCK_HZ * 1e6

    @property
    def us_max(self) -> float:
        return self.cycles_max / CLOCK_HZ * 1e6


def run_qp_table(
    bench: M4QP, ns: Iterable[int] = NS, problems: int = 20, seed: int = 7
) -> list[QPRow]:
    """Scenario-family problems (moving spheres around a moving UAV) per N."""
    from safeyaw.bench_qp import make_problems

    rows = []
    for n in ns:
        probs = make_problems("scenario", problems, seed=seed + n, n=n)
        cyc, cyw, its, infeasible = [], [], [], 0
        for rec in probs:
            status, out, res = bench.run(rec, flash=True)
            plain_status, plain_out, _ = bench.run(rec, count=False)
            check_same_as_plain((status, out.tobytes()), (plain_status, plain_out.tobytes()), rec)
            if status < 0:
                raise RuntimeError(f"sy_qp_solve returned {status} (N={n})")
            infeasible += int(status == 1)
            cyc.append(res.cycles)
            cyw.append(cast(int, res.cycles_wait))  # flash: an int
            its.append(int(out["iterations"]))
        rows.append(
            QPRow(
                n,
                problems,
                infeasible,
                float(np.mean(its)),
                int(max(its)),
                float(np.mean(cyc)),
                int(max(cyc)),
                float(np.mean(cyw)),
            )
        )
    return rows


#: cycles, N, status and iterations of the worst problem.
_Worst = tuple[int, int, int, int]


@dataclass(frozen=True)
class QPWorst:
    problems: int
    infeasible: int
    cycles_mean: float
    cycles_max: int
    n_at_max: int
    status_at_max: int
    iterations_at_max: int


def run_qp_worst(bench: M4QP, problems: int = 60, seed: int = 7) -> QPWorst:
    """The worst case over a scenario set: ``problems`` scenario-family problems with N
    drawn uniformly from 1..32 (its own seed, so not the per-N table's problems)."""
    from safeyaw.bench_qp import make_problems

    probs = make_problems("scenario", problems, seed=seed + 999)
    worst: _Worst | None
    cyc, worst, infeasible = [], None, 0
    for rec in probs:
        status, out, res = bench.run(rec)
        plain_status, plain_out, _ = bench.run(rec, count=False)
        check_same_as_plain((status, out.tobytes()), (plain_status, plain_out.tobytes()), rec)
        if status < 0:
            raise RuntimeError(f"sy_qp_solve returned {status} (N={int(rec['n_cbf'])})")
        infeasible += int(status == 1)
        cyc.append(res.cycles)
        if worst is None or res.cycles > worst[0]:
            worst = (res.cycles, int(rec["n_cbf"]), status, int(out["iterations"]))
    # worst: set by the loop (problems >= 1)
    return QPWorst(problems, infeasible, float(np.mean(cyc)), *cast(_Worst, worst))


def format_qp_table(rows: list[QPRow], worst: QPWorst | None = None) -> str:
    lines = [
        "== sy_qp_solve (CLF-CBF-QP) on the emulated Cortex-M4F, same model; scenario problems "
        "(safeyaw.bench_qp)",
        f"{'N':>3s} {'probs':>5s} {'infeas':>6s} {'iters':>9s} {'cycles':>9s} {'max':>9s} "
        f"{'us':>7s} {'max us':>7s} {'% 2ms max':>9s} {'5WS cyc':>9s}",
    ]
    r: QPRow | None  # a row, then the row at N (or None) below
    for r in rows:
        lines.append(
            f"{r.n:3d} {r.problems:5d} {r.infeasible:6d} "
            f"{f'{r.iterations_mean:.1f}/{r.iterations_max}':>9s} {r.cycles_mean:9,.0f} "
            f"{r.cycles_max:9,d} {r.us_mean:7.1f} {r.us_max:7.1f} "
            f"{100 * r.cycles_max / CLOCK_HZ / BUDGET_S:8.1f}% {r.cycles_wait_mean:9,.0f}"
        )
    if worst is not None:
        lines.append(
            f"  worst case over {worst.problems} scenario problems with N in 1..32 "
            f"({worst.infeasible} infeasible): {worst.cycles_max:,d} cycles "
            f"({worst.cycles_max / CLOCK_HZ * 1e6:.1f} us; N={worst.n_at_max}, "
            f"status {worst.status_at_max}, {worst.iterations_at_max} iterations), "
            f"mean {worst.cycles_mean:,.0f}"
        )
    by_n = {r.n: r for r in rows}
    for n, target in TARGET_CYCLES.items():
        r = by_n.get(n)
        if r is not None:
            lines.append(
                f"  target (issue 3: N={n} <= {target:,d} cycles): mean {r.cycles_mean:,.0f} "
                f"{'MET' if r.cycles_mean <= target else 'NOT MET'}, worst {r.cycles_max:,d} "
                f"{'met' if r.cycles_max <= target else 'not met'}"
            )
    return "\n".join(lines)
