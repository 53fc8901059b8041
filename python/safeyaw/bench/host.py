"""Host timing: ns per call of ``safeyaw.core`` (float32 C through cffi) against
``safeyaw.reference`` (float64 NumPy), both measured in the same run."""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import cast

import numpy as np

from safeyaw.params import PointsOfInterest, Sensor, YawSearch


@dataclass(frozen=True)
class HostTiming:
    function: str
    n: int
    core_ns: float
    reference_ns: float

    @property
    def ratio(self) -> float:
        """How many times faster the C core is than the reference."""
        return self.reference_ns / self.core_ns


_Call = Callable[[], object]


def _ns_per_call(fn: _Call, budget_s: float, repeats: int = 3) -> float:
    """Best of ``repeats`` runs, each of as many calls as fit in ``budget_s / repeats``."""
    fn()  # warm up (imports, caches)
    calls = 1
    while True:
        t0 = time.perf_counter_ns()
        for _ in range(calls):
            fn()
        dt = time.perf_counter_ns() - t0
        if dt >= 0.02e9 or calls >= 1 << 20:
            break
        calls *= 4
    per_run = max(1, int(calls * (budget_s / repeats) * 1e9 / max(dt, 1)))
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter_ns()
        for _ in range(per_run):
            fn()
        best = min(best, (time.perf_counter_ns() - t0) / per_run)
    return best


def _cases(n: int, seed: int) -> dict[str, tuple[object, ...]]:
    rng = np.random.default_rng(seed)
    pois = PointsOfInterest(
        r=rng.uniform(0.3, 3.0, n),
        theta=rng.uniform(-math.pi, math.pi, n),
        alpha=rng.uniform(0.0, 1.0, n),
        beta=rng.uniform(1.0, 10.0, n),
    )
    sensor = Sensor(half_fov=math.radians(30.0), kappa=math.radians(60.0), range=3.0)
    search = YawSearch()
    angles = np.linspace(-math.pi, math.pi, 360, endpoint=False)
    h = rng.uniform(0.0, 20.0, n)
    tau = rng.uniform(0.0, 2.0, n)
    return {
        "desired_yaw": (pois, sensor, search, 0.1),
        "objective": (angles, pois, sensor),
        "radial_integral": (angles, pois, sensor),
        "density": (np.full(360, 1.0), angles, pois),
        "quality": (angles, sensor),
        "risk_peak": (h, 1.0, 0.5),
        "confidence": (tau, 10.0, 1.0),
    }


def run_host(ns: Iterable[int] = (2, 20), budget_s: float = 0.3, seed: int = 7) -> list[HostTiming]:
    """Time every shared function of the two implementations on the same inputs."""
    from safeyaw import core, reference

    out = []
    for n in ns:
        for name, args in _cases(n, seed).items():
            c_fn, r_fn = getattr(core, name, None), getattr(reference, name, None)
            if c_fn is None or r_fn is None:
                continue
            # mypy cannot infer a lambda with defaults (they bind this iteration's values)
            c_ns = _ns_per_call(cast(_Call, lambda f=c_fn, a=args: f(*a)), budget_s)
            r_ns = _ns_per_call(cast(_Call, lambda f=r_fn, a=args: f(*a)), budget_s)
            out.append(HostTiming(name, n, c_ns, r_ns))
    return out


def format_host(rows: list[HostTiming]) -> str:
    lines = [
        "== host: ns per call, safeyaw.core (float32 C via cffi) vs safeyaw.reference "
        "(float64 NumPy), same run",
        "   (arrays of 360 angles where the function takes angles; N obstacles)",
        f"{'function':16s} {'N':>3s} {'core ns':>11s} {'reference ns':>13s} {'ref/core':>9s}",
    ]
    for r in rows:
        lines.append(
            f"{r.function:16s} {r.n:3d} {r.core_ns:11.0f} {r.reference_ns:13.0f} {r.ratio:8.1f}x"
        )
    return "\n".join(lines)
