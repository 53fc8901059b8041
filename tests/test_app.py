"""The out-of-tree Crazyflie app (``firmware/app``).

Static checks of the adapter (PARAM/LOG names, every tuning knob, the OOT folder
convention) run everywhere. The real firmware build runs only when the environment
variable ``CRAZYFLIE_BASE`` points at a crazyflie-firmware checkout (kept outside
this repo); otherwise it is skipped with the reason.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
APP = ROOT / "firmware" / "app"
ADAPTER = APP / "src" / "safeyaw_app.c"  # the glue: the PARAM/LOG tables
ADAPTER_LOGIC = APP / "src" / "sy_adapter.h"  # the structs they point into
CORE_INCLUDE = ROOT / "firmware" / "core" / "include" / "safeyaw"
# log.c / param_logic.c: strlen(name) + strlen(group) + 2 > 26 asserts at boot.
NAME_LIMIT = 24

_GROUP = re.compile(r"^(PARAM|LOG)_GROUP_START\((\w+)\)(.*?)^\1_GROUP_STOP\(\2\)", re.S | re.M)
_ENTRY = re.compile(r"^\s*(PARAM|LOG)_ADD\w*\(\s*([\w |]+?)\s*,\s*(\w+)\s*,\s*&([\w.\[\]]+)", re.M)


def _source() -> str:
    return ADAPTER.read_text()


def _entries(kind: str) -> list[tuple[str, str, str, str]]:
    """(group, name, type, address) of every PARAM or LOG entry."""
    out = []
    for m in _GROUP.finditer(_source()):
        if m.group(1) != kind:
            continue
        for e in _ENTRY.finditer(m.group(3)):
            out.append((m.group(2), e.group(3), e.group(2), e.group(4)))
    return out


def _field_types() -> dict[str, set[str]]:
    """C type(s) of every struct member name in the core headers and the adapter."""
    types: dict[str, set[str]] = {}
    decl = re.compile(r"^\s*(float|int|int32_t|uint32_t|uint16_t|uint8_t)\s+([\w\s,\[\]]+);", re.M)
    texts = [p.read_text() for p in sorted(CORE_INCLUDE.glob("*.h"))] + [
        _source(),
        ADAPTER_LOGIC.read_text(),
    ]
    for text in texts:
        for m in decl.finditer(text):
            for name in m.group(2).split(","):
                name = re.sub(r"\[.*?\]", "", name).strip()
                if name:
                    types.setdefault(name, set()).add(m.group(1))
    return types


def _member(address: str) -> str:
    return re.sub(r"\[\d+\]", "", address).split(".")[-1]


def test_groups_exist():
    kinds = {(kind, g) for kind, g, _ in _GROUP.findall(_source())}
    assert {("PARAM", "syYaw"), ("PARAM", "syQp"), ("PARAM", "syCtl")} <= kinds
    assert {("LOG", "syYaw"), ("LOG", "syQp"), ("LOG", "syTime")} <= kinds


@pytest.mark.parametrize("kind", ["PARAM", "LOG"])
def test_group_plus_name_fits(kind):
    entries = _entries(kind)
    assert entries, f"no {kind} entries parsed"
    too_long = [f"{g}.{n}" for g, n, _, _ in entries if len(g) + len(n) > NAME_LIMIT]
    assert not too_long, f"group + name > {NAME_LIMIT} characters: {too_long}"
    seen = [(g, n) for g, n, _, _ in entries]
    assert len(seen) == len(set(seen)), "duplicate names in a group"


def test_every_knob_has_a_param():
    """Issue 5: alpha_obs, gamma, beta_obs, lambda, sigma, kappa, rho, epsilon,
    increment, zeta, omega_n, radii, QP weights, the yaw method, the filter switch."""
    fields = {a for _, _, _, a in _entries("PARAM")}
    knobs = [
        "perception.alpha_obs",
        "perception.gamma",
        "perception.beta_obs",
        "perception.lambda_per_s",
        "sensor.half_fov_rad",
        "sensor.kappa_rad",
        "sensor.range_m",
        "search.penalty",
        "search.increment_rad",
        "cbf_zeta",
        "cbf_omega_n_rad_s",
        "uav_radius_m",
        "safety_factor",
        "h_diag[0]",
        "h_diag[1]",
        "h_diag[2]",
        "user.xi",
        "yaw_method",
        "safety_filter",
    ]
    missing = [k for k in knobs if not any(a.endswith(k) for a in fields)]
    assert not missing, f"knobs without a PARAM: {missing}"
    # They point into the staged PARAM copy, never the set the controller flies.
    ctl = [a for a in fields if a.startswith("g_app.ctl.")]
    assert ctl and all(a.startswith("g_app.ctl.user.") for a in ctl)


def test_every_required_log():
    logs = {(g, n): a for g, n, _, a in _entries("LOG")}
    addresses = set(logs.values())
    for field in [
        "psi_d_rad",
        "gamma_max",
        "qp_status",
        "delta",
        "min_h_m_s2",
        "n_tracks",
        "us",
        "us_p50",
        "us_p99",
        "us_max",
        "cycles",
        "cyc_p50",
        "cyc_p99",
        "cyc_max",
    ]:
        assert f"g_app.diag.{field}" in addresses, field
    assert all(a.startswith("g_app.diag.") for a in addresses), "logs read the diagnostics only"


@pytest.mark.parametrize("kind", ["PARAM", "LOG"])
def test_entry_types_match_the_fields(kind):
    sizes = {
        "PARAM_FLOAT": {"float"},
        "PARAM_INT32": {"int", "int32_t"},
        "PARAM_UINT32": {"uint32_t"},
        "PARAM_UINT16": {"uint16_t"},
        "PARAM_UINT8": {"uint8_t"},
        "LOG_FLOAT": {"float"},
        "LOG_INT32": {"int", "int32_t"},
        "LOG_UINT32": {"uint32_t"},
        "LOG_UINT16": {"uint16_t"},
        "LOG_UINT8": {"uint8_t"},
    }
    types = _field_types()
    for group, name, ctype, address in _entries(kind):
        base = ctype.split("|")[0].strip()
        member = _member(address)
        assert member in types, f"{group}.{name}: no declaration of {member}"
        assert types[member] <= sizes[base], f"{group}.{name}: {base} vs {types[member]}"


def test_params_and_logs_at_the_bottom():
    src = _source()
    first_table = min(src.index("PARAM_GROUP_START"), src.index("LOG_GROUP_START"))
    assert "appMain" in src[:first_table]
    assert re.search(r"^\w[^;]*\([^;]*\)\s*\{", src[first_table:], re.M) is None


def test_adapter_contract():
    glue = _source()
    logic = (APP / "src" / "sy_adapter.c").read_text()
    for needle in [
        "void controllerOutOfTreeInit(void)",
        "bool controllerOutOfTreeTest(void)",
        "void controllerOutOfTree(control_t *control",
        "void appMain(void)",
        "RATE_DO_EXECUTE(SY_APP_RATE_HZ",
        "control->controlMode = controlModeForceTorque;",
        "sy_adapter_fly(",
        "sy_adapter_idle(",
        "sy_adapter_receive(",
        "appchannelReceiveDataPacket(",
        "appchannelSendDataPacket(",
        "usecTimestamp()",
        "DWT->CYCCNT",
    ]:
        assert needle in glue, needle
    # The core is called from the adapter only, which calls no firmware function.
    for needle in ["sy_controller_step(", "sy_tracks_predict(", "sy_protocol_handle(",
                   "sy_protocol_encode(", "sy_protocol_replay_input("]:  # fmt: skip
        assert needle in logic and needle not in glue, needle
    includes = re.findall(r'#include [<"]([^>"]+)[>"]', logic)
    assert includes == ["sy_adapter.h", "math.h", "string.h"], includes
    assert re.search(r"#define SY_APP_RATE_HZ\s+SY_ADAPTER_RATE_HZ\b", glue)
    # The stabilizer side never waits for the lock: its shim call passes NO_WAIT,
    # which the firmware shim turns into a zero timeout.
    assert "xSemaphoreTake(shim->lock, wait ? SY_APP_LOCK_WAIT : 0)" in glue
    fly = logic[logic.index("void sy_adapter_fly(") :]
    fly = fly[: fly.index("\n}\n")]
    assert "sy_shim_lock(a->shim, SY_SHIM_NO_WAIT)" in fly and "SY_SHIM_WAIT)" not in fly
    # controlMode is written before the rate gate, i.e. on every tick.
    body = glue[glue.index("void controllerOutOfTree(control_t") :]
    assert body.index("controlModeForceTorque") < body.index("RATE_DO_EXECUTE")
    # No blocking calls on the stabilizer side.
    ctl = body[: body.index("/* ---- app task")]
    for blocking in ["vTaskDelay", "portMAX_DELAY", "appchannelReceive", "DEBUG_PRINT"]:
        assert blocking not in ctl, blocking
    # Unit conversions are present: deg -> rad for the gyro, the quaternion reorder.
    assert re.search(r"gyro\.x \* SY_APP_DEG2RAD", glue)
    assert "in->q[0] = state->attitudeQuaternion.w;" in glue


def test_oot_folder_convention():
    makefile = (APP / "Makefile").read_text()
    assert "CRAZYFLIE_BASE" in makefile
    assert "include $(CRAZYFLIE_BASE)/tools/make/oot.mk" in makefile
    assert (APP / "Kbuild").read_text().split() == ["obj-y", "+=", "src/"]
    config = (APP / "app-config").read_text().split()
    assert "CONFIG_APP_ENABLE=y" in config and "CONFIG_CONTROLLER_OOT=y" in config
    kbuild = (APP / "src" / "Kbuild").read_text()
    assert "$(src)/../../core" in kbuild and "$(SY_CORE_DIR)/src/%.c" in kbuild
    # The core is compiled in place: the app's own C is the glue and the adapter.
    sources = sorted(p.name for p in (APP / "src").glob("*.[ch]"))
    assert sources == ["safeyaw_app.c", "sy_adapter.c", "sy_adapter.h"], sources
    assert "obj-y += safeyaw_app.o" in kbuild and "obj-y += sy_adapter.o" in kbuild
    ignore = (APP / ".gitignore").read_text()
    assert "/build/" in ignore and "/src/*.o" in ignore


# ---- the real build (needs a crazyflie-firmware checkout) ----

_USAGE = re.compile(r"^(Flash|RAM)\s*\|\s*(\d+)/(\d+)", re.M)


@pytest.fixture(scope="module")
def firmware_base() -> Path:
    base = os.environ.get("CRAZYFLIE_BASE")
    if not base:
        pytest.skip("CRAZYFLIE_BASE is not set (no crazyflie-firmware checkout to build against)")
    path = Path(base)
    if not (path / "tools" / "make" / "oot.mk").is_file():
        pytest.skip(f"CRAZYFLIE_BASE={base} is not a crazyflie-firmware checkout")
    if shutil.which("arm-none-eabi-gcc") is None:
        pytest.skip("arm-none-eabi-gcc not installed")
    return path


@pytest.mark.arm
@pytest.mark.slow
def test_firmware_build(firmware_base):
    jobs = str(os.cpu_count() or 2)
    proc = subprocess.run(
        ["make", "-C", str(APP), f"CRAZYFLIE_BASE={firmware_base}", f"-j{jobs}"],
        capture_output=True,
        text=True,
        timeout=1200,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    binary = APP / "build" / "cf2.bin"
    assert binary.is_file() and binary.stat().st_size > 100_000
    usage = {m.group(1): (int(m.group(2)), int(m.group(3))) for m in _USAGE.finditer(proc.stdout)}
    if usage:  # printed on a full link; an up-to-date build may skip it
        for region, (used, total) in usage.items():
            assert used < total, f"{region} {used}/{total}"
