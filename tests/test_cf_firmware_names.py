"""The crazyflie-firmware names the udp fake serves (``names.FIRMWARE_PARAMS``,
``names.FIRMWARE_LOGS``, issue 16).

Everywhere: the table is well formed (names fit the firmware's limit, known types, one
storage field and one value source per entry) and docs/cfclient.md lists every entry.
With ``CRAZYFLIE_BASE`` (a crazyflie-firmware checkout, as the app build in
``tests/test_app.py``): every (group, name, type) is greped in the firmware file the
table names, the deck list against the deck drivers' Kconfig defaults, and the
platform constants the fake uses against ``platform_defaults_cf2.h``. Reference: the
firmware sources themselves.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest

from safeyaw.cf import fake as F  # noqa: N812
from safeyaw.cf.names import (
    APP_LOGS,
    APP_PARAMS,
    DECKS,
    FIRMWARE_LOGS,
    FIRMWARE_PARAMS,
    PID_GAINS,
    POSE_LOGS,
    FirmwareEntry,
    full_name,
    resolve,
)
from test_app import NAME_LIMIT

ROOT = Path(__file__).resolve().parent.parent
DOC = ROOT / "docs" / "cfclient.md"
ENTRIES = FIRMWARE_PARAMS + FIRMWARE_LOGS


def _flags(ctype: str) -> set[str]:
    return {t.strip() for t in ctype.split("|")}


def _field(entry: FirmwareEntry) -> str:
    """The FirmwareState attribute behind an address: ``firmware.v_m_s[0]`` -> ``v_m_s``."""
    return re.split(r"[.\[]", entry.address)[1]


def doc_row(e: FirmwareEntry) -> str:
    """The entry's row in docs/cfclient.md's table."""
    kind = "param" if e.ctype.startswith("PARAM") else "log"
    ctype = e.ctype.replace(" | ", " \\| ")
    return (
        f"| `{full_name(e)}` | {kind} | `{ctype}` | `{e.source}` | {F.VALUE_SOURCES[_field(e)]} |"
    )


def test_table_is_well_formed() -> None:
    app = {(e.group, e.name) for e in APP_PARAMS + APP_LOGS}
    for kind, entries in (("PARAM", FIRMWARE_PARAMS), ("LOG", FIRMWARE_LOGS)):
        names = [(e.group, e.name) for e in entries]
        assert len(names) == len(set(names)), f"duplicate {kind} names"
        for e in entries:
            flags = _flags(e.ctype)
            base = next(f for f in flags if f not in ("PARAM_RONLY", "PARAM_PERSISTENT"))
            assert base.startswith(kind + "_") and base in F._TYPES, full_name(e)
            assert flags <= {base, "PARAM_RONLY", "PARAM_PERSISTENT"}, f"{full_name(e)}: {flags}"
            assert len(e.group) + len(e.name) <= NAME_LIMIT
            assert (e.group, e.name) not in app and not re.match(r"sy[A-Z]", e.group)
            assert e.source.startswith("src/") and e.address.startswith("firmware.")
            assert _field(e) in F.VALUE_SOURCES, full_name(e)
    assert set(POSE_LOGS) <= set(FIRMWARE_LOGS)
    # each address is a field of the fake's FirmwareState
    state = F.FirmwareState()
    for e in ENTRIES:
        obj, key = resolve({"firmware": state}, e.address)
        value = obj[key] if isinstance(key, int) else getattr(obj, key)  # type: ignore[index]
        assert isinstance(value, int | float), full_name(e)
    assert set(F.VALUE_SOURCES) == {_field(e) for e in ENTRIES}
    assert {e.name for e in FIRMWARE_PARAMS if e.group == "deck"} == set(DECKS)


def test_the_doc_lists_every_entry() -> None:
    text = DOC.read_text()
    missing = [full_name(e) for e in ENTRIES if doc_row(e) not in text]
    assert not missing, f"docs/cfclient.md lacks (or has stale) rows for {missing}"
    assert "cfclient-params.png" in text


# ---- against a crazyflie-firmware checkout ----


@pytest.fixture(scope="module")
def firmware_base() -> Path:
    base = os.environ.get("CRAZYFLIE_BASE")
    if not base:
        pytest.skip(
            "CRAZYFLIE_BASE is not set (no crazyflie-firmware checkout to check the fake's "
            "firmware names against)"
        )
    path = Path(base)
    if not (path / "src" / "modules" / "interface" / "param.h").is_file():
        pytest.skip(f"CRAZYFLIE_BASE={base} is not a crazyflie-firmware checkout")
    return path


def _declared(text: str, kind: str, group: str) -> dict[str, set[str]]:
    """name -> type flags of every ``{kind}_ADD*`` in the ``{kind}_GROUP_START(group)``
    blocks of a firmware source (comments removed)."""
    text = re.sub(r"/\*.*?\*/|//[^\n]*", "", text, flags=re.S)
    start = re.compile(rf"\b{kind}_GROUP_START\(\s*{group}\s*\)")
    stop = re.compile(rf"\b{kind}_GROUP_STOP\(")
    add = re.compile(rf"\b{kind}_ADD\w*\(\s*([\w\s|]+?)\s*,\s*(\w+)\s*,")
    found: dict[str, set[str]] = {}
    for m in start.finditer(text):
        end = stop.search(text, m.end())
        block = text[m.end() : end.start() if end else len(text)]
        for a in add.finditer(block):
            found[a.group(2)] = _flags(a.group(1))
    return found


@pytest.mark.parametrize("entry", ENTRIES, ids=[f"{e.ctype[:3]}-{full_name(e)}" for e in ENTRIES])
def test_entry_is_in_the_firmware(firmware_base: Path, entry: FirmwareEntry) -> None:
    source = firmware_base / entry.source
    assert source.is_file(), f"{entry.source} is not in {firmware_base}"
    kind = "PARAM" if entry.ctype.startswith("PARAM") else "LOG"
    declared = _declared(source.read_text(errors="replace"), kind, entry.group)
    assert entry.name in declared, f"no {kind}_ADD of {full_name(entry)} in {entry.source}"
    assert declared[entry.name] == _flags(entry.ctype), f"{full_name(entry)}: type differs"


def test_decks_are_the_default_build_plus_zranger(firmware_base: Path) -> None:
    drivers = firmware_base / "src" / "deck" / "drivers" / "src"
    kbuild = (drivers / "Kbuild").read_text()
    kconfig = (drivers / "Kconfig").read_text()
    objects = re.findall(r"obj-\$\(CONFIG_(\w+)\)\s*\+=\s*(\w+)\.o", kbuild)
    defaults = dict(
        re.findall(r"^config (\w+)\n(?:[ \t]+.*\n)*?[ \t]+default (\w+)", kconfig, re.M)
    )
    by_file = {f"{obj}.c": option for option, obj in objects}
    for deck, file in DECKS.items():
        option = by_file.get(file)
        assert option is not None, f"{file} ({deck}) is not built by the Kbuild"
        expected = "n" if deck == "bcZRanger" else "y"
        assert defaults.get(option) == expected, f"{deck}: CONFIG_{option} default"


def test_platform_constants(firmware_base: Path) -> None:
    text = (
        firmware_base / "src" / "platform" / "interface" / "platform_defaults_cf2.h"
    ).read_text()

    def value(name: str, *after: str) -> float:
        """The number of the first ``#define name`` past each of ``after`` in turn."""
        start = 0
        for marker in after:
            start = text.index(marker, start)
        m = re.compile(rf"#define\s+{name}\s+([-\d.]+)f?").search(text, start)
        assert m is not None, name
        return float(m.group(1))

    assert value("ARM_LENGTH") == F.ARM_LENGTH_M
    assert value("DEFAULT_BAT_LOW_VOLTAGE") == F.BAT_LOW_VOLTAGE_V
    # without the thrust upgrade kit
    assert value("CF_MASS", "CONFIG_CRAZYFLIE_THRUST_UPGRADE_KIT", "#else") == F.CF_MASS_KG
    # the default propellers (2.1+) with battery compensation (Kconfig defaults)
    plus = "#if defined(CONFIG_CRAZYFLIE_21_PLUS)"
    assert value("THRUST_MAX", plus) == F.THRUST_MAX_N
    assert value("THRUST2TORQUE", plus) == F.THRUST2TORQUE_M


def _pid_macro(group: str, name: str) -> str:
    """The platform_defaults_cf2.h macro of a PID gain's default: pid_rate.roll_kp ->
    PID_ROLL_RATE_KP, pid_attitude.yaw_kd -> PID_YAW_KD, velCtlPid.vzKFF -> PID_VEL_Z_KFF,
    posCtlPid.xKff -> PID_POS_X_KFF, posCtlPid.thrustBase -> PID_VEL_THRUST_BASE."""
    if name == "thrustBase":
        return "PID_VEL_THRUST_BASE"
    if group in ("pid_rate", "pid_attitude"):
        axis, gain = name.split("_")
        rate = "_RATE" if group == "pid_rate" else ""
        return f"PID_{axis.upper()}{rate}_{gain.upper()}"
    m = re.fullmatch(r"v?([xyz])(K\w+)", name)
    assert m is not None, name
    kind = "VEL" if group == "velCtlPid" else "POS"
    return f"PID_{kind}_{m[1].upper()}_{m[2].upper()}"


def test_pid_gain_defaults(firmware_base: Path) -> None:
    text = (
        firmware_base / "src" / "platform" / "interface" / "platform_defaults_cf2.h"
    ).read_text()
    for group, (_source, gains) in PID_GAINS.items():
        for name, default in gains:
            macro = _pid_macro(group, name)
            m = re.search(rf"#define\s+{macro}\s+([-\d.]+)f?\b", text)
            assert m is not None, f"{group}.{name}: no {macro}"
            assert float(m[1]) == default, f"{group}.{name} = {default}, {macro} = {m[1]}"
