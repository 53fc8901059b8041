"""cfclient, the Crazyflie user's everyday window, on the udp fake Crazyflie (issue 16).

The real cfclient (``pip install 'safeyaw[gui]'``; skipped without it) runs in this
process on Qt's offscreen platform (no X server): its main window scans, finds the fake
on loopback, connects with its own Connect button and runs its own connection sequence
and tabs; every tab is shown once. The test fails on any exception anywhere (Qt slots
through ``sys.excepthook``, threads through ``threading.excepthook``, cflib callbacks
through its error log), on any warning or error cfclient or cflib log (``not in TOC``
among them) and on any Qt message outside the allow-list below. It then reads the
``sy*`` params through cfclient's own param model (its Parameters tab), checks the
battery and the attitude cfclient displays and that every default log config cfclient
ships is valid against the fake's TOC, and saves a screenshot of the Parameters tab
(``SAFEYAW_DOCS_SCREENSHOT=1``: to ``docs/cfclient-params.png``).

References: the C core's param defaults (``sy_controller_params_default``), the
scripted flight (position, yaw, battery), the firmware's units (attitude in degrees,
``pm.vbat`` in volts). cfclient's startup request for the firmware release list (a web
request to GitHub from its bootloader dialog) is switched off: the test talks to
loopback only.
"""

from __future__ import annotations

import importlib.util
import logging
import math
import os
import socket
import sys
import threading
import time
import traceback
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

if importlib.util.find_spec("cfclient") is None:
    pytest.skip(
        "cfclient is not installed (the optional extra: pip install 'safeyaw[gui]')",
        allow_module_level=True,
    )

from safeyaw.cf.fake import FakeCrazyflie, ScriptedFlight
from safeyaw.cf.names import APP_PARAMS, full_name

# cflib's udp scan leaves the socket of every probed port with nothing behind it unclosed
# (its ``except Exception: pass``): cflib's leak, not an exception of cfclient or the fake
pytestmark = pytest.mark.filterwarnings("ignore:unclosed <socket:ResourceWarning")

ROOT = Path(__file__).resolve().parent.parent
SCREENSHOT = ROOT / "docs" / "cfclient-params.png"
SCAN_PORTS = range(19850, 19860)  # cflib's udp driver scans 127.0.0.1:19850..19859
POSITION_M = (0.5, -0.2, 1.0)
YAW_DEG = 30.0

# Qt messages that are not the fake's doing, each with the reason. Anything else fails.
ALLOWED_QT = {
    "QOpenGLWidget: Failed to create context": "offscreen platform: no OpenGL",
    "QOpenGLWidget is not supported on this platform.": "offscreen platform: no OpenGL",
    "This plugin does not support propagateSizeHints()": "offscreen platform",
    # FlightTab._all_params_updated runs in cflib's packet thread and fills the
    # assist-mode combo box from there: cfclient's own, the same on a real Crazyflie.
    "QObject::setParent: Cannot set parent, new parent is in a different thread": "cfclient",
}


class _Problems:
    """Everything that went wrong anywhere: exceptions, warnings, Qt messages."""

    def __init__(self) -> None:
        self.items: list[str] = []
        self.allowed: dict[str, int] = {}
        self.lock = threading.Lock()

    def add(self, text: str) -> None:
        with self.lock:
            self.items.append(text)

    def qt(self, text: str, origin: str) -> None:
        for allowed in ALLOWED_QT:
            if text.strip().startswith(allowed):
                with self.lock:
                    self.allowed[allowed] = self.allowed.get(allowed, 0) + 1
                return
        self.add(f"{origin}: {text}")


class _LogHandler(logging.Handler):
    def __init__(self, problems: _Problems) -> None:
        super().__init__(level=logging.WARNING)
        self.problems = problems

    def emit(self, record: logging.LogRecord) -> None:
        text = record.getMessage()
        if record.exc_info:
            text += "\n" + "".join(traceback.format_exception(*record.exc_info))
        if record.name.startswith("vispy"):  # vispy forwards Qt's messages to its log
            self.problems.qt(text, f"log {record.name}")
        else:
            self.problems.add(f"log {record.name} {record.levelname}: {text}")


def _scan_port() -> int | None:
    """A free port that cflib's udp scan probes, or None."""
    for port in SCAN_PORTS:
        probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            probe.bind(("127.0.0.1", port))
        except OSError:
            continue
        finally:
            probe.close()
        return port
    return None


@pytest.fixture(scope="module")
def problems() -> _Problems:
    return _Problems()


@pytest.fixture(scope="module")
def client(tmp_path_factory: pytest.TempPathFactory, problems: _Problems) -> Iterator[Any]:
    """cfclient's main window connected to a fake, with every tab shown once."""
    mp = pytest.MonkeyPatch()
    config = tmp_path_factory.mktemp("cfclient-config")
    mp.setenv("XDG_CONFIG_HOME", str(config))
    mp.setenv("QT_QPA_PLATFORM", "offscreen")
    mp.setattr(sys, "excepthook", lambda *e: problems.add("".join(traceback.format_exception(*e))))
    mp.setattr(
        threading,
        "excepthook",
        lambda a: problems.add(
            f"thread {a.thread.name if a.thread else '?'}: "
            + "".join(traceback.format_exception(a.exc_type, a.exc_value, a.exc_traceback))
        ),
    )
    handler = _LogHandler(problems)
    logging.getLogger().addHandler(handler)

    import cfclient
    from PyQt6.QtCore import QtMsgType, qInstallMessageHandler
    from PyQt6.QtWidgets import QApplication

    mp.setattr(cfclient, "config_path", str(config / "cfclient"))
    import cfclient.ui.dialogs.bootloader as bootloader

    # the bootloader dialog asks GitHub for the firmware releases at startup: not here
    mp.setattr(bootloader.FirmwareDownloader, "get_firmware_releases", lambda self: None)

    def on_qt_message(mode: QtMsgType, _context: object, message: str) -> None:
        where = threading.current_thread().name
        if mode in (QtMsgType.QtCriticalMsg, QtMsgType.QtFatalMsg):
            problems.add(f"Qt {mode.name} ({where}): {message}")
        elif mode == QtMsgType.QtWarningMsg:
            problems.qt(message, f"Qt warning ({where})")

    app = QApplication.instance() or QApplication(["cfclient"])
    app.setStyle("Fusion")
    previous = qInstallMessageHandler(on_qt_message)

    port = _scan_port()
    flight = ScriptedFlight(POSITION_M, math.radians(YAW_DEG))
    fake = FakeCrazyflie(port or 0, flight=flight).start()

    from cfclient.ui.main import MainUI, UIState
    from cfclient.utils.ui import UiUtils

    window = MainUI()
    qInstallMessageHandler(on_qt_message)  # vispy installs its own while the tabs load
    app.setFont(UiUtils.FONT)
    window.resize(1400, 1000)
    window.show()

    def pump(seconds: float, until: Callable[[], bool] | None = None) -> bool:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            app.processEvents()
            if until is not None and until():
                return True
            time.sleep(0.01)
        return until is None

    try:
        # cfclient's own scan at startup (loopback ports 19850..19859) finds the fake
        combo = window.interfaceCombo

        def listed() -> int:
            return combo.findText(fake.uri)

        if port is not None:
            assert pump(15, lambda: listed() >= 0), f"the scan did not find {fake.uri}"
        else:  # every scanned port is taken: pick the fake's address by hand
            pump(15, lambda: window.uiState == UIState.DISCONNECTED)
            window._connectivity_manager.set_interfaces([fake.uri], 0)
        combo.setCurrentIndex(listed())
        window.connectButton.click()
        cf = window.cf
        ok = pump(30, lambda: window.uiState == UIState.CONNECTED and cf.param.is_updated)
        assert ok, f"cfclient did not connect to {fake.uri}"
        for tab in window.loaded_tab_toolboxes.values():
            window._tab_toolbox_show_as_tab(tab)
        for i in range(window.tab_widget.count()):
            window.tab_widget.setCurrentIndex(i)
            pump(0.3)
        window.tab_widget.setCurrentWidget(window.loaded_tab_toolboxes["Flight Control"])
        pump(1.5)
        yield window, fake, pump
    finally:
        try:
            if window.uiState == UIState.CONNECTED:
                window.connectButton.click()  # Disconnect
                pump(5, lambda: window.uiState == UIState.DISCONNECTED)
            window.close()
            for thread in (
                window.scanner,
                window._bootloader_dialog.clt,
                window._bootloader_dialog.firmware_downloader,
            ):
                thread.quit()
                thread.wait(2000)
            pump(0.2)
        finally:
            fake.stop()
            qInstallMessageHandler(previous)
            logging.getLogger().removeHandler(handler)
            mp.undo()


def test_cfclient_runs_without_an_exception(client: Any, problems: _Problems) -> None:
    _window, fake, pump = client
    pump(1.0)
    assert not problems.items, "\n\n".join(problems.items)
    assert fake.packets_in > 100 and fake.packets_out > 100


def test_sy_params_through_cfclients_param_model(client: Any) -> None:
    """The Parameters tab's model: every app param with its type, access and the
    value the C core starts with."""
    from safeyaw.cf.names import read
    from safeyaw.core._ffi import lib

    window, fake, pump = client
    tab = window.loaded_tab_toolboxes["Parameters"]
    model = {
        f"{group.name}.{child.name}": child
        for group in tab._model._nodes
        for child in group.children
    }

    def all_values() -> bool:
        return all(not model[full_name(e)].is_updating for e in APP_PARAMS)

    assert pump(5, all_values), "cfclient's param model has no values"
    defaults = lib.sy_controller_params_default()
    assert float(model["syYaw.rho"].value) == pytest.approx(defaults.perception.sensor.range_m)
    ctypes = {"FLOAT": "float", "INT32": "int32_t", "UINT16": "uint16_t"}
    for e in APP_PARAMS:
        node = model[full_name(e)]
        assert node.ctype == ctypes[e.ctype.split("_", 1)[1]], full_name(e)
        assert node.access == "RW", full_name(e)
        want = float(read(fake.app.roots, e.address))
        assert float(node.value) == pytest.approx(want, rel=1e-4, abs=1e-9), full_name(e)
    # the firmware's own params, read-only where the firmware says so
    assert model["deck.bcZRanger"].access == "RO" and model["deck.bcZRanger"].value == "0"
    assert model["stabilizer.controller"].access == "RW"
    assert int(model["imu_sensors.BMP3XX"].value) == 1


def test_battery_and_attitude_arrive(client: Any) -> None:
    window, _fake, pump = client
    flight = window.loaded_tab_toolboxes["Flight Control"]
    window.tab_widget.setCurrentWidget(flight)

    def shown() -> bool:
        return window._aff_volts.text() != "" and flight.estimateYaw.text() != ""

    assert pump(5, shown)
    volts = float(window._aff_volts.text())  # pm.vbat, once a second
    assert 3.7 <= volts <= 4.2
    assert abs(window.batteryBar.value() - 1000 * volts) <= 1
    estimate = {
        "X": POSITION_M[0],
        "Y": POSITION_M[1],
        "Z": POSITION_M[2],
        "Roll": 0.0,
        "Pitch": 0.0,
        "Yaw": YAW_DEG,
    }
    for label, want in estimate.items():
        assert float(getattr(flight, f"estimate{label}").text()) == pytest.approx(want, abs=0.01)

    # motors: the flight tab's bars show the app controller's motor commands
    def motors() -> list[int]:
        return [getattr(flight, f"actualM{i}").value() for i in range(1, 5)]

    assert pump(3, lambda: all(m > 0 for m in motors())), motors()
    assert all(m <= 65535 for m in motors())


def test_cfclients_default_log_configs_are_valid(client: Any) -> None:
    """The log configs cfclient ships (stabilizer, PID tuning) against the fake's TOC,
    and one of them running: stabilizer.roll/pitch/yaw in degrees."""
    window, _fake, pump = client
    configs = window.logConfigReader.getLogConfigs()
    assert configs and all(c.valid for c in configs), [c.name for c in configs if not c.valid]
    stabilizer = next(c for c in configs if c.name == "stabilizer")
    rows: list[dict[str, float]] = []
    stabilizer.data_received_cb.add_callback(lambda _ts, data, _conf: rows.append(data))
    stabilizer.start()
    try:
        assert pump(3, lambda: len(rows) >= 2), "no stabilizer log data"
    finally:
        stabilizer.stop()
    assert rows[-1]["stabilizer.yaw"] == pytest.approx(YAW_DEG, abs=1e-3)
    assert rows[-1]["stabilizer.roll"] == 0.0 and rows[-1]["stabilizer.pitch"] == 0.0


def test_parameters_tab_screenshot(client: Any, tmp_path: Path) -> None:
    """The Parameters tab with the app's groups open and one of its params selected."""
    from PyQt6.QtWidgets import QAbstractItemView

    window, _fake, pump = client
    tab = window.loaded_tab_toolboxes["Parameters"]
    window.tab_widget.setCurrentWidget(tab)
    tree, proxy = tab.paramTree, tab.proxyModel
    tree.collapseAll()
    groups = {str(proxy.index(r, 0).data()): proxy.index(r, 0) for r in range(proxy.rowCount())}
    for name in ("syCtl", "syQp", "syYaw"):
        tree.expand(groups[name])
    yaw = groups["syYaw"]
    rows = {str(proxy.index(r, 0, yaw).data()): r for r in range(proxy.rowCount(yaw))}
    tree.setCurrentIndex(proxy.index(rows["rho"], 0, yaw))
    tree.scrollTo(groups["syCtl"], QAbstractItemView.ScrollHint.PositionAtTop)
    pump(1.0)
    out = SCREENSHOT if os.environ.get("SAFEYAW_DOCS_SCREENSHOT") else tmp_path / SCREENSHOT.name
    out.parent.mkdir(parents=True, exist_ok=True)
    assert window.grab().save(str(out))
    assert out.stat().st_size > 10_000


def test_what_a_user_clicks(client: Any) -> None:
    """The panels' controls write params the fake has: the console's buttons, a value
    set in the Parameters tab (selecting a param asks for its default and, for a
    persistent one, its stored state), a Tuning slider moved."""
    window, fake, pump = client
    fw = fake.app.firmware
    console = window.loaded_tab_toolboxes["Console"]
    window.tab_widget.setCurrentWidget(console)
    for button in ("_dumpSystemLoadButton", "_dumpAssertInformation", "_storageStatsButton"):
        getattr(console, button).click()
    assert pump(3, lambda: (fw.task_dump, fw.assert_info, fw.storage_stats) == (1, 1, 1))

    tab = window.loaded_tab_toolboxes["Parameters"]
    window.tab_widget.setCurrentWidget(tab)
    proxy = tab.proxyModel

    def select(group: str, name: str) -> None:
        rows = {str(proxy.index(r, 0).data()): r for r in range(proxy.rowCount())}
        parent = proxy.index(rows[group], 0)
        tab.paramTree.expand(parent)
        children = {str(proxy.index(r, 0, parent).data()): r for r in range(proxy.rowCount(parent))}
        tab.paramTree.setCurrentIndex(proxy.index(children[name], 0, parent))

    select("syQp", "uavRadius")
    assert pump(3, lambda: tab.defaultValue.text() not in ("", "-"))
    assert float(tab.defaultValue.text()) == pytest.approx(float(tab.currentValue.text()))
    tab.currentValue.setText("0.07")
    tab.setParamButton.click()
    assert pump(3, lambda: abs(fake.app.ctl.user.uav_radius_m - 0.07) < 1e-6)
    select("pid_rate", "roll_kp")
    assert pump(3, lambda: tab.persistentFrame.isVisibleTo(tab))
    assert tab.storedValue.text() == "Not stored"

    tuning = window.loaded_tab_toolboxes["Tuning"]
    window.tab_widget.setCurrentWidget(tuning)
    pump(0.2)
    tuning.mappers["pid_rate.roll_kp"].slider.slider.setValue(30000)  # 300.0
    assert pump(3, lambda: fw.pid_rate.roll_kp == pytest.approx(300.0))


def test_no_exception_in_any_of_it(client: Any, problems: _Problems) -> None:
    """Last: nothing went wrong while the tests above used cfclient either."""
    _window, _fake, pump = client
    pump(0.5)
    assert not problems.items, "\n\n".join(problems.items)
