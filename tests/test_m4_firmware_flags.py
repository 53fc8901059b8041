"""The core compiled the way the flown firmware compiles it gives the bits the tests test.

crazyflie-firmware compiles app code as GNU C11 at -Os (``firmware/flags.mk``), and in
GNU mode GCC contracts ``a * b + c`` into fused multiply-adds unless told not to. The
bench ELF of ``firmware/m4`` (ISO C99, the build every emulated test and cycle figure
uses, itself bit-identical to the host build: tests/test_m4_emulated.py) is compared with
the same sources built with the firmware's language and flags plus the core's FP flags
(``build/fw``), which is what ``firmware/app/src/Kbuild`` gives the core, on the bench's
seeded perception, QP and whole-step cases under the emulator: every output byte equal.
The same build without the FP flags (``build/fw-contract``, the app as it was) is the
negative control: it must differ somewhere, or this test could not see the difference.
"""

from __future__ import annotations

import importlib.util
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from test_m4_emulated import _require

pytestmark = [pytest.mark.emulator, pytest.mark.arm]

ROOT = Path(__file__).resolve().parent.parent
M4 = ROOT / "firmware" / "m4"


def _flags(name: str) -> list[str]:
    text = (ROOT / "firmware" / "flags.mk").read_text()
    m = re.search(rf"^{name}\s*:=\s*(.*)$", text, re.M)
    assert m, f"{name} not in firmware/flags.mk"
    return m.group(1).split()


def test_app_kbuild_compiles_the_core_with_the_fp_flags():
    """Every flag of SY_CORE_FP_FLAGS is on a ccflags-y line of the app's Kbuild."""
    kbuild = (ROOT / "firmware" / "app" / "src" / "Kbuild").read_text()
    lines = [ln.split("#")[0] for ln in kbuild.splitlines() if ln.startswith("ccflags-y")]
    given = " ".join(lines).split()
    fp = _flags("SY_CORE_FP_FLAGS")
    assert fp and all(flag in given for flag in fp), (fp, given)


@pytest.fixture(scope="module")
def elves() -> dict[str, Path]:
    _require(shutil.which("arm-none-eabi-gcc") is not None, "arm-none-eabi-gcc not installed")
    for mod in ("unicorn", "capstone", "elftools"):
        _require(importlib.util.find_spec(mod) is not None, f"{mod} not installed")
    for target in ("elf", "elf-fw"):
        make = ["make", "-C", str(M4), target]
        subprocess.run(make, check=True, capture_output=True, timeout=900)
    return {
        "bench": M4 / "build" / "safeyaw_m4.elf",
        "firmware": M4 / "build" / "fw" / "safeyaw_m4.elf",
        "contracted": M4 / "build" / "fw-contract" / "safeyaw_m4.elf",
    }


def _outputs(elf: Path) -> list[bytes]:
    """Every output of the seeded cases, as bytes: perception (repr of the flat result),
    QP (status and result record), whole step (raw sy_controller_output_t)."""
    from safeyaw.bench.controller import M4Controller
    from safeyaw.bench.controller import random_case as controller_case
    from safeyaw.bench.m4 import M4Emulator
    from safeyaw.bench.perception import M4Perception
    from safeyaw.bench.perception import random_case as perception_case
    from safeyaw.bench.qp import M4QP
    from safeyaw.bench_qp import make_problems

    perception = M4Perception(elf)
    out = []
    rng = np.random.default_rng(20261222)
    for n in (1, 2, 5, 10, 20, 32):
        for inc in (9.0, 3.0):
            res, _ = perception.run(perception_case(rng, n, inc), count=False)
            out.append(repr(res).encode())
    emu = M4Emulator(elf)
    qp = M4QP(emu)
    for n in (2, 10, 20):
        for rec in make_problems("scenario", 8, seed=31 + n, n=n):
            status, res, _ = qp.run(rec, count=False)
            out.append(bytes([status & 0xFF]) + res.tobytes())
    ctl = M4Controller(emu)
    for n in (0, 2, 10, 20):
        for method in (0, 1, 2, 3):
            _, raw, _ = ctl.run(controller_case(rng, n, method), count=False)
            out.append(raw)
    return out


def test_firmware_flags_give_the_bench_builds_bits(elves):
    bench = _outputs(elves["bench"])
    firmware = _outputs(elves["firmware"])
    contracted = _outputs(elves["contracted"])
    assert len(bench) == len(firmware) == len(contracted) == 12 + 24 + 16
    same = [a == b for a, b in zip(bench, firmware, strict=True)]
    assert all(same), f"{same.count(False)} of {len(same)} outputs differ with the app's flags"
    differ = sum(a != c for a, c in zip(bench, contracted, strict=True))
    print(f"\nwithout -ffp-contract=off: {differ} of {len(bench)} outputs differ")
    assert differ > 0, "the contracted build gives the same bits: the control cannot fail"
