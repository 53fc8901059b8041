"""Build every libFuzzer target (fuzz/fuzz_*.c, through ``make fuzz/build/<name>``) and run
each for FUZZ_SECONDS; any crash, sanitizer report or invariant violation fails.

FUZZ_SECONDS comes from the environment: default 60 s per target when CI is set (issue 3:
"CI runs each for about a minute"), 10 s otherwise. Skipped when clang cannot build a
libFuzzer binary. The executions of each run are printed (``-s`` shows them).
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
TARGETS = sorted(p.stem for p in (ROOT / "fuzz").glob("fuzz_*.c"))
SECONDS = int(os.environ.get("FUZZ_SECONDS", "60" if os.environ.get("CI") else "10"))


def _libfuzzer_available(tmp: Path) -> bool:
    clang = shutil.which(os.environ.get("FUZZ_CC", "clang"))
    if clang is None:
        return False
    src = tmp / "probe.c"
    src.write_text(
        "#include <stddef.h>\n#include <stdint.h>\n"
        "int LLVMFuzzerTestOneInput(const uint8_t *d, size_t n) { (void)d; (void)n; return 0; }\n"
    )
    probe = subprocess.run(
        [clang, "-fsanitize=fuzzer,address,undefined", str(src), "-o", str(tmp / "probe")],
        capture_output=True,
    )
    return probe.returncode == 0


@pytest.fixture(scope="module")
def fuzz_ready(tmp_path_factory):
    if shutil.which("make") is None or not _libfuzzer_available(tmp_path_factory.mktemp("probe")):
        pytest.skip("clang with libFuzzer (and make) not available")


def test_targets_exist():
    for name in ("fuzz_qp", "fuzz_perception", "fuzz_controller_step", "fuzz_tracks"):
        assert name in TARGETS


@pytest.mark.slow
@pytest.mark.parametrize("name", TARGETS)
def test_fuzz_target(name, fuzz_ready, tmp_path):
    build = subprocess.run(
        ["make", "-s", f"fuzz/build/{name}"], cwd=ROOT, capture_output=True, text=True
    )
    assert build.returncode == 0, build.stdout + build.stderr
    corpus = tmp_path / "corpus"
    corpus.mkdir()
    dirs = [str(corpus)]
    seed = ROOT / "fuzz" / f"corpus_{name}"
    if seed.is_dir():
        dirs.append(str(seed))
    run = subprocess.run(
        [
            str(ROOT / "fuzz" / "build" / name),
            f"-max_total_time={SECONDS}",
            "-print_final_stats=1",
            f"-artifact_prefix={tmp_path}/",
            *dirs,
        ],
        capture_output=True,
        text=True,
        timeout=SECONDS * 3 + 120,
    )
    log = run.stderr
    execs = re.search(r"stat::number_of_executed_units:\s*(\d+)", log)
    print(f"\n{name}: {execs.group(1) if execs else '?'} executions in {SECONDS} s")
    findings = sorted(
        p.name
        for p in tmp_path.iterdir()
        if p.name.startswith(("crash-", "leak-", "timeout-", "oom-"))
    )
    assert run.returncode == 0 and not findings, f"{name}: {findings}\n{log[-4000:]}"
    assert execs and int(execs.group(1)) > 0
