"""The bench ELF on the emulated Cortex-M4 against the host build of the same C core.

Why results may differ at all: both builds are float32 and neither contracts a*b+c into
a fused multiply-add (the M4 build is -std=c99, whose default is -ffp-contract=off; the
host build passes -ffp-contract=off), and -Os versus -O2 does not change IEEE results.
The C libraries differ (newlib's and glibc's expf disagree by one ulp on about 10 % of
arguments), but the core no longer calls them in these paths: exp, log and atan2 are its
own (fastmath.h) and sqrtf is correctly rounded on both. So the results are bit-identical
in practice; the psi_d check still accepts a 1e-4 rad difference, or an emulated psi_d
that the host's own Gamma-bar rates as good as its own, in case a libm call returns.
"""

from __future__ import annotations

import importlib.util
import math
import os
import shutil
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytestmark = [pytest.mark.emulator, pytest.mark.arm]

ROOT = Path(__file__).resolve().parent.parent
M4 = ROOT / "firmware" / "m4"
FLT_EPS = float(np.finfo(np.float32).eps)
GAMMA_RTOL = 64 * FLT_EPS
PSI_ATOL = 1e-4


def _require(ok: bool, why: str) -> None:
    if not ok:
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(f"{why} (required when CI=true)")
        pytest.skip(why)


@pytest.fixture(scope="module")
def elf() -> Path:
    _require(shutil.which("arm-none-eabi-gcc") is not None, "arm-none-eabi-gcc not installed")
    for mod in ("unicorn", "capstone", "elftools"):
        _require(importlib.util.find_spec(mod) is not None, f"{mod} not installed")
    subprocess.run(["make", "-C", str(M4), "elf"], check=True, capture_output=True, timeout=600)
    return M4 / "build" / "safeyaw_m4.elf"


@pytest.fixture(scope="module")
def bench(elf):
    from safeyaw.bench.perception import M4Perception

    return M4Perception(elf)


@pytest.fixture(scope="module")
def host():
    try:
        from safeyaw.core import ffi, lib
    except ImportError as exc:
        _require(False, f"safeyaw.core (the cffi build) not importable: {exc}")
    return ffi, lib


def _host_gamma_bar(host, case, psi: float) -> float:
    """Gamma-bar(psi) of the host core for the step's own alpha, beta, sensor, search."""
    ffi, lib = host
    p = lib.sy_perception_params_default()
    search = ffi.new("sy_search_t *", p.search)
    if case.increment_rad > 0:
        search.increment_rad = case.increment_rad
    n = case.count
    pois = ffi.new("sy_pois_t *")
    pois.count = n
    h = ffi.new("float[]", [float(v) for v in case.h] or [0.0])
    tau = ffi.new("float[]", [float(v) for v in case.tau_s] or [0.0])
    assert lib.sy_risk_peak(h, n, p.alpha_obs, p.gamma, pois.alpha) >= 0
    assert lib.sy_confidence(tau, n, p.beta_obs, p.lambda_per_s, pois.beta_per_m2) >= 0
    for i in range(n):
        pois.r_m[i] = float(case.r_m[i])
        pois.theta_rad[i] = float(case.theta_rad[i])
    sensor = ffi.new("sy_sensor_t *", p.sensor)
    work = ffi.new("sy_perception_work_t *")
    assert lib.sy_objective_prepare(pois, sensor, search, work) >= 0
    psi_c, out = ffi.new("float[1]", [psi]), ffi.new("float[1]")
    assert lib.sy_objective_eval(work, psi_c, 1, out) >= 0
    d = math.remainder(psi - case.psi_prev_rad, 2 * math.pi)
    return out[0] - search.penalty * d * d


def test_psi_d_equals_host_core(bench, host):
    from safeyaw.bench.perception import host_step, random_case

    rng = np.random.default_rng(20261214)
    exact = flat = 0
    cases = 300
    for _ in range(cases):
        n = int(rng.integers(0, 33))
        inc = float(rng.choice([9.0, 4.5, 3.0, 1.0, 6.0, 12.0]))
        case = random_case(rng, n, inc)
        m4, _ = bench.run(case, count=False)
        ref = host_step(case)
        assert m4.status == ref.status, (case, m4, ref)
        assert m4.grid_nodes == ref.grid_nodes
        assert m4.increment_rad == ref.increment_rad
        assert math.isfinite(m4.psi_d_rad) and -math.pi < m4.psi_d_rad <= math.pi
        scale = max(abs(ref.gamma_bar), abs(ref.gamma_max), 1e-30)
        assert abs(m4.gamma_bar - ref.gamma_bar) <= GAMMA_RTOL * scale, (case, m4, ref)
        assert abs(m4.gamma_max - ref.gamma_max) <= GAMMA_RTOL * scale
        dpsi = abs(math.remainder(m4.psi_d_rad - ref.psi_d_rad, 2 * math.pi))
        if m4.psi_d_rad == ref.psi_d_rad:
            exact += 1
        if dpsi <= PSI_ATOL:
            continue
        # A flat top: the host rates the emulated psi_d as good as its own.
        flat += 1
        at_m4 = _host_gamma_bar(host, case, m4.psi_d_rad)
        assert at_m4 >= ref.gamma_bar - GAMMA_RTOL * scale, (case, m4, ref, at_m4)
        assert dpsi < math.radians(0.5)
    assert exact >= 0.9 * cases, f"only {exact}/{cases} bit-identical psi_d"
    assert flat <= 0.05 * cases


def test_counted_run_is_deterministic_and_fully_modelled(bench, elf):
    from safeyaw.bench.perception import M4Perception, random_case

    case = random_case(np.random.default_rng(3), 5, 9.0)
    fast, _ = bench.run(case, count=False)  # caches uninstrumented code in unicorn
    out1, r1 = bench.run(case, flash=True)
    out2, r2 = bench.run(case, flash=True)
    out3, r3 = M4Perception(elf).run(case, flash=True)  # a fresh emulator
    assert out1 == out2 == out3 == fast  # hooks do not change results (no store corruption)
    assert r1.stats == r3.stats  # every instruction hooked although code was cached
    assert r1.stats.unknown == {}, f"instructions outside the timing table: {r1.stats.unknown}"
    assert (r1.instructions, r1.cycles, r1.cycles_wait) == (
        r2.instructions,
        r2.cycles,
        r2.cycles_wait,
    )
    assert r1.cycles > r1.instructions > 0
    assert r1.cycles_wait > r1.cycles
    assert r1.stats.cycles_at(1) < r1.cycles < r1.stats.cycles_at(3)


def test_emulated_stack_within_static_bound(bench, elf):
    """The deepest stack seen in emulation never exceeds the static worst case."""
    from safeyaw.bench.perception import random_case

    spec = importlib.util.spec_from_file_location("stack_report", M4 / "stack_report.py")
    sr = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("stack_report", sr)
    spec.loader.exec_module(sr)
    ci = sr.read_callgraphs(sorted((M4 / "build").rglob("*.ci")))
    static = sr.worst("bench_perception_step", ci, sr.read_binary(elf, "arm-none-eabi-objdump"))
    assert not static.problems
    rng = np.random.default_rng(11)
    deepest = 0
    for n in (0, 1, 7, 32):
        _, res = bench.run(random_case(rng, n, 3.0))
        deepest = max(deepest, res.stack_bytes)
    assert 0 < deepest <= static.total


def test_startup_copies_data_zeroes_bss_and_enables_fpu(elf):
    from unicorn import UC_PROT_ALL

    from safeyaw.bench.m4 import M4Emulator

    emu = M4Emulator(elf)
    vectors = struct.unpack("<2I", emu.read("vector_table", 8))
    assert vectors[0] == emu.initial_sp
    assert vectors[1] == emu.address("Reset_Handler") | 1
    emu.uc.mem_map(0xE000_E000, 0x1000, UC_PROT_ALL)  # System Control Space (CPACR)
    sdata, edata = emu.address("_sdata"), emu.address("_edata")
    sbss, ebss = emu.address("_sbss"), emu.address("_ebss")
    image = bytes(emu.uc.mem_read(sdata, edata - sdata))
    emu.uc.mem_write(sdata, b"\xa5" * (edata - sdata))
    emu.uc.mem_write(sbss, b"\x5a" * (ebss - sbss))
    emu.uc.reg_write(_sp(), emu.initial_sp)
    emu.uc.emu_start(emu.address("Reset_Handler") | 1, emu.address("main"), count=1_000_000)
    assert bytes(emu.uc.mem_read(sdata, edata - sdata)) == image
    assert bytes(emu.uc.mem_read(sbss, ebss - sbss)) == b"\0" * (ebss - sbss)
    cpacr = struct.unpack("<I", emu.uc.mem_read(0xE000_ED88, 4))[0]
    assert cpacr & (0xF << 20) == 0xF << 20


def _sp():
    from unicorn.arm_const import UC_ARM_REG_SP

    return UC_ARM_REG_SP


def test_table_and_cli_smoke(bench, capsys):
    import argparse

    import safeyaw.bench as sb
    from safeyaw.bench.perception import format_table, run_table

    rows, base = run_table(bench, ns=(1, 2), increments_deg=(9.0,), cases=1)
    text = format_table(rows, base, cases=1)
    assert [(r.n, r.increment_deg) for r in rows] == [(1, 9.0), (2, 9.0)]
    assert all(r.cycles_wait >= r.cycles_wait_warm >= r.cycles > r.instructions for r in rows)
    assert "x371us" in text and "fit over N >= 1" in text

    parser = argparse.ArgumentParser(prog="safeyaw")
    sb.add_parser(parser.add_subparsers(dest="command", required=True))
    assert parser.parse_args(["bench"]).func is sb._main_all
    assert parser.parse_args(["bench", "m4", "--cases", "1"]).func is sb.main_m4
    assert parser.parse_args(["bench", "host"]).func is sb.main_host
    costs = {row[0]: row[1] for row in sb.libm_costs(bench.emu)}
    assert costs["sqrtf(2): VSQRT+ld/st"] >= 14 and costs["0.7 / -0.4: VDIV+ld/st"] >= 14


@pytest.mark.parametrize("family", ["scenario", "uniform", "nasty"])
def test_qp_result_bit_identical_to_host(bench, host, family):
    """sy_qp_solve uses no libm beyond sqrtf (a correctly rounded VSQRT on the M4 and
    SQRTSS on the host) and no contraction: the whole result record matches bit for bit."""
    from safeyaw.bench.qp import M4QP
    from safeyaw.bench_qp import make_problems
    from safeyaw.core.qp import solve_batch

    qp = M4QP(bench.emu)
    problems = make_problems(family, 60, seed=12)
    for problem, ref in zip(problems, solve_batch(problems), strict=True):
        status, out, _ = qp.run(problem, count=False)
        assert status == ref["status"]
        assert out.tobytes() == ref.tobytes(), (family, out, ref)


def _controller_cases():
    """Seeded flight states over N and every yaw method, plus edge cases: the first step
    (t_prev = -1), no setpoint yaw, obstacles inside their barrier, an empty set, N = 32,
    a saturated mixer."""
    from dataclasses import replace

    from safeyaw.bench.controller import METHODS, random_case

    rng = np.random.default_rng(20261215)
    cases = []
    for n in (0, 1, 2, 5, 10, 20, 32):
        for method, _ in METHODS:
            for _ in range(3):
                cases.append(random_case(rng, n, method))
    cases.append(replace(random_case(rng, 2, 0), t_prev_s=-1.0))
    cases.append(replace(random_case(rng, 3, 1), has_yaw_d=0))
    cases.append(random_case(rng, 10, 0, close_share=1.0))
    inside = random_case(rng, 4, 3)
    pos = inside.position_m.copy()
    pos[0] = np.asarray(inside.r_m, np.float32) + np.float32(0.05)
    cases.append(replace(inside, position_m=pos))
    # rolled 60 deg and spinning: the attitude law asks more than the mixer has (SY_CLAMPED)
    rolled = random_case(rng, 2, 2)
    half = math.radians(30.0)
    cases.append(
        replace(rolled, q=(math.cos(half), math.sin(half), 0.0, 0.0), w_rad_s=(5.0, 0.0, 3.0))
    )
    return cases


def test_controller_step_bit_identical_to_host(bench, host):
    """sy_controller_step uses no libm beyond sqrtf (VSQRT / SQRTSS, correctly rounded):
    exp, atan2, sin and cos are the core's own fastmath/table code, so with no contraction
    on either build the whole sy_controller_output_t record matches bit for bit."""
    from safeyaw.bench.controller import M4Controller, host_step

    ctl = M4Controller(bench.emu)
    statuses = set()
    for case in _controller_cases():
        m4, raw, _ = ctl.run(case, count=False)
        ref, ref_raw = host_step(case)
        assert m4.status >= 0, (case, m4)
        assert m4 == ref, (case, m4, ref)
        assert raw == ref_raw, case
        assert all(math.isfinite(v) for v in (m4.psi_d_rad, m4.thrust_n, *m4.mu_m_s2))
        statuses.add(m4.status)
    assert 0 in statuses and 3 in statuses  # SY_OK and SY_CLAMPED both exercised


def test_controller_step_error_matches_host(bench, host):
    """A NaN input ends in SY_ERR_NONFINITE on both, and the output stays untouched."""
    from dataclasses import replace

    from safeyaw.bench.controller import M4Controller, host_step, random_case

    ctl = M4Controller(bench.emu)
    case = random_case(np.random.default_rng(5), 2)
    bad = replace(case, r_m=(float("nan"), *case.r_m[1:]))
    m4, raw, _ = ctl.run(bad, count=False)
    ref, ref_raw = host_step(bad)
    assert m4.status == ref.status == -2
    assert raw == ref_raw == bytes(len(raw))


def test_controller_table_smoke(bench):
    from safeyaw.bench.controller import (
        M4Controller,
        format_controller_table,
        run_controller_table,
    )

    ctl = M4Controller(bench.emu)
    rows = run_controller_table(ctl, ns=(2,), cases=1)
    assert [r.method for r in rows] == [
        "safety-aware", "fixed", "look-ahead", "nearest", "safety-aware-explore"
    ]  # fmt: skip
    assert all(r.cycles_wait_mean > r.cycles_mean > 0 for r in rows)
    # The yaw search dominates: the baselines skip it; the exploration term adds to it.
    assert all(rows[0].cycles_mean > r.cycles_mean for r in rows[1:4])
    assert rows[4].cycles_mean > rows[0].cycles_mean
    text = format_controller_table(rows, 1)
    assert "x371us" in text and "target (issue 3: N=2, safety-aware" in text
    assert "target (issue 14: N=2, safety-aware-explore" in text
    assert ("MET" in text) or ("NOT MET" in text)


def test_counted_runs_compute_what_plain_runs_compute(bench):
    """The counting and flash hooks must not change the emulated results. unicorn's memory
    hooks have broken predicated (IT-block) loads and stores here: 21 of 120 controller-step
    runs once differed with the flash hook on. Every bench table now checks each counted
    run against a plain one; this test covers the three entry points over their cases."""
    from safeyaw.bench.controller import M4Controller
    from safeyaw.bench.perception import random_case
    from safeyaw.bench.qp import M4QP
    from safeyaw.bench_qp import make_problems

    ctl = M4Controller(bench.emu)
    for case in _controller_cases():
        _, counted, _ = ctl.run(case, count=True, flash=True)
        _, plain, _ = ctl.run(case, count=False)
        assert counted == plain, case
    qp = M4QP(bench.emu)
    for problem in make_problems("scenario", 40, seed=31):
        status, counted, _ = qp.run(problem, count=True, flash=True)
        plain_status, plain, _ = qp.run(problem, count=False)
        assert (status, counted.tobytes()) == (plain_status, plain.tobytes())
    rng = np.random.default_rng(41)
    for n in (1, 2, 10, 32):
        for inc in (9.0, 3.0):
            case = random_case(rng, n, inc)
            assert bench.run(case, count=True, flash=True)[0] == bench.run(case, count=False)[0]


def test_tracks_bench_predicts_what_the_host_predicts(elf):
    """The tracks bench's table (N = 20, Kalman) predicted on the emulated M4: the same
    sy_obstacle_set_t bytes as the host core given the same detections; the update
    succeeds; and the table rows run (cycles grow with N for the prediction)."""
    from safeyaw.bench.m4 import M4Emulator
    from safeyaw.bench.tracks import M4Tracks, run_tracks
    from safeyaw.core import ffi, lib

    emu = M4Emulator(elf)
    bench = M4Tracks(emu)
    n = 20
    status, _ = bench.run(n, "kalman", "predict", np.random.default_rng(5), count=False)
    assert status == 0
    m4_set = emu.read("bench_tracks_set", ffi.sizeof("sy_obstacle_set_t"))
    rng = np.random.default_rng(5)
    pos = rng.uniform(-3.0, 3.0, (n, 3)).astype(np.float32)
    vel = rng.uniform(-0.7, 0.7, (n, 3)).astype(np.float32)
    params = ffi.new("sy_tracks_params_t *", lib.sy_tracks_params_default())
    params.filter = 1
    params.timeout_s = 10.0
    tracks = ffi.new("sy_tracks_t *")
    assert lib.sy_tracks_init(tracks, params) == 0
    for dt, t in ((-0.125, 0.875), (0.0, 1.0)):
        for i in range(n):
            d = ffi.new("sy_detection_t *")
            d.id = i
            d.position_m = [float(np.float32(pos[i, k] + vel[i, k] * np.float32(dt)))
                            for k in range(3)]  # fmt: skip
            d.radius_m = 0.1
            d.t_s = t
            assert lib.sy_tracks_update(tracks, d, t) == 0
    out = ffi.new("sy_obstacle_set_t *")
    assert lib.sy_tracks_predict(tracks, 1.2, out) == 0
    assert bytes(ffi.buffer(out)) == m4_set
    status, _ = bench.run(n, "kalman", "update", np.random.default_rng(5), count=False)
    assert status == 0
    rows = {(r.filter, r.entry, r.n): r for r in run_tracks(bench, cases=1)}
    assert rows["kalman", "predict", 32].cycles_max > rows["kalman", "predict", 2].cycles_max
