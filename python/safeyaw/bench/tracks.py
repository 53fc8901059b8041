"""Emulated cycles of the obstacle tracks: one update and one prediction per table size.

``bench_tracks_setup`` (firmware/m4/bench.c, not timed) fills a table of N tracks, each
from two detections 1/8 s apart so it has a velocity; ``bench_tracks_update`` then feeds
one position-only detection of the last track 1/8 s later (the slot search runs through
the whole table, then the expiry pass and the filter), ``bench_tracks_predict`` predicts
every track. Both filters; cycles on the TRM model with zero wait states and with the
5-wait-state flash model, as the other tables.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import Literal, cast, overload

import numpy as np

from safeyaw.bench.m4 import M4Emulator, RunResult, check_same_as_plain
from safeyaw.bench.perception import CLOCK_HZ

__all__ = ["NS", "TARGET_CYCLES", "M4Tracks", "TracksRow", "format_tracks_table", "run_tracks"]

MAX_OBSTACLES = 32  # SY_MAX_OBSTACLES
NS = (2, 20, 32)
FILTERS = {"alpha-beta": 0, "kalman": 1}
#: Issue 13: update and predict each within this at 32 tracks (zero wait states).
TARGET_CYCLES = 5_000
_IN = struct.Struct(f"<ii{3 * MAX_OBSTACLES}f{3 * MAX_OBSTACLES}f3f")


class M4Tracks:
    """The tracks' bench entry points inside the bench ELF."""

    def __init__(self, emu: M4Emulator) -> None:
        self.emu = emu
        size = emu.symbols.get("bench_tracks_in", (0, 0))[1]
        if size != _IN.size:
            raise RuntimeError(
                f"bench_tracks_in is {size} B, expected {_IN.size}: rebuild with `make m4`"
            )

    @overload
    def run(
        self, n: int, filter_: str, entry: str, rng: np.random.Generator, *,
        count: Literal[True] = ..., flash: bool = ...,
    ) -> tuple[int, RunResult]: ...  # fmt: skip
    @overload
    def run(
        self, n: int, filter_: str, entry: str, rng: np.random.Generator, *, count: bool,
        flash: bool = ...,
    ) -> tuple[int, RunResult | None]: ...  # fmt: skip
    def run(
        self, n: int, filter_: str, entry: str, rng: np.random.Generator, *, count: bool = True,
        flash: bool = False,
    ) -> tuple[int, RunResult | None]:  # fmt: skip
        """Set up a table of ``n`` random tracks and time ``entry`` ("update" or "predict")."""
        pos = np.zeros((MAX_OBSTACLES, 3), np.float32)
        vel = np.zeros((MAX_OBSTACLES, 3), np.float32)
        pos[:n] = rng.uniform(-3.0, 3.0, (n, 3))
        vel[:n] = rng.uniform(-0.7, 0.7, (n, 3))
        nxt = pos[n - 1] + vel[n - 1] * 0.125 + rng.normal(0.0, 0.01, 3)
        data = _IN.pack(n, FILTERS[filter_], *pos.ravel(), *vel.ravel(), *nxt)
        self.emu.reset()
        self.emu.write("bench_tracks_in", data)
        self.emu.call("bench_tracks_setup", count=False)
        setup = struct.unpack("<i", self.emu.read("bench_tracks_status", 4))[0]
        if setup < 0:
            raise RuntimeError(f"bench_tracks_setup: a table update returned {setup} (N={n})")
        res = self.emu.call(f"bench_tracks_{entry}", count=count, flash=flash)
        status = struct.unpack("<i", self.emu.read("bench_tracks_status", 4))[0]
        return status, (res if count else None)


@dataclass(frozen=True)
class TracksRow:
    n: int
    filter: str
    entry: str
    cases: int
    cycles_mean: float
    cycles_max: int
    cycles_wait_mean: float

    @property
    def us_max(self) -> float:
        return self.cycles_max / CLOCK_HZ * 1e6


def run_tracks(bench: M4Tracks, cases: int = 5, seed: int = 2026) -> list[TracksRow]:
    """``cases`` seeded tables per (N, filter, entry); the counted run must compute what
    the run without hooks computes, and every call must succeed."""
    rows = []
    for filter_ in FILTERS:
        for entry in ("update", "predict"):
            for n in NS:
                cyc, cyw = [], []
                for k in range(cases):
                    status, res = bench.run(n, filter_, entry, np.random.default_rng([seed, n, k]),
                                            flash=True)  # fmt: skip
                    plain, _ = bench.run(
                        n, filter_, entry, np.random.default_rng([seed, n, k]), count=False
                    )
                    check_same_as_plain(status, plain, (n, filter_, entry, k))
                    if status < 0:
                        raise RuntimeError(f"bench_tracks_{entry} returned {status} (N={n})")
                    cyc.append(res.cycles)
                    cyw.append(cast(int, res.cycles_wait))  # flash: an int
                rows.append(TracksRow(n, filter_, entry, cases, float(np.mean(cyc)), int(max(cyc)),
                                      float(np.mean(cyw))))  # fmt: skip
    return rows


def format_tracks_table(rows: list[TracksRow]) -> str:
    lines = [
        "== obstacle tracks on the emulated Cortex-M4F, same model: one sy_tracks_update "
        "(a detection of the last of N tracks) and one sy_tracks_predict (all N)",
        f"   {'filter':10s} {'call':8s} {'N':>3s} {'cycles mean':>12s} {'max':>7s} "
        f"{'us max':>7s} {'5 wait states':>14s}",
    ]
    for r in rows:
        lines.append(
            f"   {r.filter:10s} {r.entry:8s} {r.n:3d} {r.cycles_mean:12,.0f} {r.cycles_max:7,d} "
            f"{r.us_max:7.1f} {r.cycles_wait_mean:14,.0f}"
        )
    at32 = [r for r in rows if r.n == 32 and r.filter == "kalman"]
    worst = max((r.cycles_max for r in at32), default=0)
    verdict = "MET" if at32 and worst <= TARGET_CYCLES else "NOT MET"
    lines.append(
        f"  target (issue 13: update and predict at N = 32, Kalman, <= {TARGET_CYCLES:,d} "
        f"cycles): {verdict}, worst {worst:,d}"
    )
    return "\n".join(lines)
