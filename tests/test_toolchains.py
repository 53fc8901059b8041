"""``.ci/toolchains``, the check `make test` runs first: with the tools missing and no way
to install them it stops at once with one line naming the packages and the command."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SCRIPT = ROOT / ".ci" / "toolchains"


def test_missing_toolchains_stop_with_the_install_line(tmp_path):
    """A PATH with only bash and id: no compiler, no apt-get (so even as root nothing is
    installed): exit status 1 and a single line with every package and the command."""
    for tool in ("bash", "id"):
        (tmp_path / tool).symlink_to(shutil.which(tool))
    res = subprocess.run(
        ["bash", str(SCRIPT)], env={"PATH": str(tmp_path)}, capture_output=True, text=True,
        timeout=30,
    )  # fmt: skip
    assert res.returncode == 1
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    for pkg in ("gcc-arm-none-eabi", "libnewlib-arm-none-eabi", "clang", "libclang-rt-14-dev"):
        assert pkg in lines[0]
    assert "apt-get install" in lines[0]
    assert res.stdout == ""


def test_present_toolchains_pass_quietly():
    if shutil.which("arm-none-eabi-gcc") is None or shutil.which("clang") is None:
        pytest.skip("the toolchains are not installed here")
    res = subprocess.run(
        ["bash", str(SCRIPT)], env={"PATH": os.environ["PATH"]}, capture_output=True,
        text=True, timeout=60,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert res.stdout == res.stderr == ""
