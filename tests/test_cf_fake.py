"""The udp fake Crazyflie driven by a real, unmodified cflib (``safeyaw.cf.fake``).

References: cflib itself (connection sequence, TOC v2, param and log protocols: if
the fake spoke them wrongly cflib would not connect or would decode other values),
the C core's own defaults and validation (``sy_controller_params_default``, kappa >=
sigma), and geometry (one obstacle: psi_d is its bearing).
"""

from __future__ import annotations

import math
import socket
import time

import pytest

cflib = pytest.importorskip("cflib")  # in the test extra; skipped only without it

from safeyaw.cf import protocol as P  # noqa: E402, N812
from safeyaw.cf.fake import FakeCrazyflie, ScriptedFlight  # noqa: E402
from safeyaw.cf.link import (  # noqa: E402
    AppChannel,
    AppMissingError,
    LinkError,
    LinkTimeoutError,
    NoRadioError,
    UriError,
    connect,
)
from safeyaw.cf.names import APP_LOGS, APP_PARAMS, full_name  # noqa: E402
from safeyaw.core._ffi import lib  # noqa: E402

_CTYPES = {
    "FLOAT": "float",
    "INT32": "int32_t",
    "UINT32": "uint32_t",
    "UINT16": "uint16_t",
    "UINT8": "uint8_t",
}


def _ctype(entry) -> str:
    return _CTYPES[entry.ctype.split("_", 1)[1]]


@pytest.fixture(scope="module")
def fake():
    with FakeCrazyflie(flight=ScriptedFlight((0.5, -0.2, 1.0), yaw_rad=0.0)) as f:
        yield f


@pytest.fixture(scope="module")
def cf(fake):
    with connect(fake.uri, timeout_s=15) as c:
        yield c


def _log(cf, names: list[str], seconds: float, period_ms: int = 10) -> list[dict]:
    from cflib.crazyflie.log import LogConfig

    rows: list[dict] = []
    conf = LogConfig("test", period_ms)
    for n in names:
        conf.add_variable(n)
    conf.data_received_cb.add_callback(lambda ts, data, _c: rows.append({"t": ts, **data}))
    cf.log.add_config(conf)
    conf.start()
    time.sleep(seconds)
    conf.stop()
    conf.delete()
    return rows


def test_toc_has_every_app_name_with_its_type(cf) -> None:
    for e in APP_LOGS:
        el = cf.log.toc.get_element(e.group, e.name)
        assert el is not None and el.ctype == _ctype(e), full_name(e)
    for e in APP_PARAMS:
        el = cf.param.toc.get_element(e.group, e.name)
        assert el is not None and el.ctype == _ctype(e), full_name(e)


def test_params_read_the_core_defaults(cf) -> None:
    d = lib.sy_controller_params_default()
    assert float(cf.param.get_value("syYaw.rho")) == pytest.approx(d.perception.sensor.range_m)
    assert float(cf.param.get_value("syQp.zeta")) == pytest.approx(d.cbf_zeta)
    assert int(cf.param.get_value("syYaw.method")) == d.yaw_method
    assert int(cf.param.get_value("stabilizer.controller")) == 0


def _wait(condition, seconds: float = 5.0) -> None:
    end = time.monotonic() + seconds
    while not condition():
        assert time.monotonic() < end, "the fake did not get there in time"
        time.sleep(0.01)


def _set_and_read(cf, name: str, value, settled=None) -> str:
    cf.param.set_value(name, value)
    time.sleep(0.1)  # a few controller ticks: the staging check runs every tick
    if settled is not None:
        _wait(settled)
    got: list[str] = []
    cf.param.add_update_callback(*name.split("."), cb=lambda _n, v: got.append(v))
    cf.param.request_param_update(name)
    end = time.monotonic() + 3
    while not got and time.monotonic() < end:
        time.sleep(0.01)
    assert got, f"no value for {name}"
    return got[-1]


def test_param_write_and_rejected_knob_reverted(cf, fake) -> None:
    assert int(_set_and_read(cf, "stabilizer.controller", 6)) == 6
    assert float(_set_and_read(cf, "syQp.uavRadius", 0.07)) == pytest.approx(0.07)
    kappa = float(cf.param.get_value("syYaw.kappa"))
    before = fake.app.diag.param_rej
    # kappa < sigma makes Q negative: the core refuses the set, the app reverts it

    def rejected(n: int):
        return lambda: fake.app.diag.param_rej >= before + n

    assert float(_set_and_read(cf, "syYaw.kappa", 0.01, rejected(1))) == pytest.approx(kappa)
    assert fake.app.diag.param_rej == before + 1

    # the track timeout goes into the table; a non-positive one is refused
    def applied() -> bool:
        return fake.app.tracks.params.timeout_s == 3.0

    assert float(_set_and_read(cf, "syCtl.trkTimeout", 3.0, applied)) == 3.0
    assert float(_set_and_read(cf, "syCtl.trkTimeout", -1.0, rejected(2))) == 3.0
    assert fake.app.diag.param_rej == before + 2


def test_app_channel_ack_replay_and_one_obstacle_psi_d(cf, fake) -> None:
    assert int(_set_and_read(cf, "stabilizer.controller", 6)) == 6
    ch = AppChannel(cf)
    try:
        ch.send(P.Reset)
        assert ch.wait_for(P.Ack, 2).status == 0
        seq = ch.send(P.Ping)
        ack = ch.wait_for(P.Ack, 2)
        assert (ack.acked_seq, ack.last_seq, ack.status) == (seq, seq, 0)
        # obstacle at bearing 30 deg, 1 m from the hover point (0.5, -0.2, 1)
        bearing = math.radians(30.0)
        pos = (0.5 + math.cos(bearing), -0.2 + math.sin(bearing), 1.0)
        seq = ch.send(P.Detection, id=7, position_m=pos, radius_m=0.1)
        ack = ch.wait_for(P.Ack, 2)
        assert (ack.status, ack.track_count) == (0, 1)
        # a replayed packet (same seq) is refused and changes nothing
        cf.appchannel.send_packet(P.encode(P.Detection(seq, 8, (0.0, 0.0, 1.0), 0.1)))
        ack = ch.wait_for(P.Ack, 2)
        assert (ack.status, ack.track_count) == (int(lib.SY_ERR_PROTOCOL), 1)
        # keep the track alive (1 s timeout) while logging
        rows = []
        for _ in range(3):
            ch.send(P.Detection, id=7, position_m=pos, radius_m=0.1)
            rows += _log(cf, ["syYaw.psiD", "syQp.nTracks", "syApp.rxBad"], 0.3)
        last = rows[-1]
        assert last["syQp.nTracks"] == 1 and last["syApp.rxBad"] >= 1
        assert math.degrees(abs(last["syYaw.psiD"] - bearing)) < 0.5
    finally:
        ch.send(P.Reset)
        ch.close()


def test_log_timing_window(cf) -> None:
    assert int(_set_and_read(cf, "stabilizer.controller", 6)) == 6
    rows = _log(cf, ["syTime.us", "syTime.usP50", "syTime.usP99", "syTime.usMax"], 0.5)
    assert len(rows) >= 10  # 10 ms period (loose: a loaded machine drops some)
    r = rows[-1]
    assert 0 < r["syTime.usP50"] <= r["syTime.usP99"] <= r["syTime.usMax"]
    ts = [row["t"] for row in rows]
    assert ts == sorted(ts)  # ms timestamps


def test_without_the_app_the_tools_say_so() -> None:
    with FakeCrazyflie(with_app=False) as fake:
        with pytest.raises(AppMissingError, match="not flashed"):
            with connect(fake.uri, timeout_s=15):
                pass
        with connect(fake.uri, timeout_s=15, require_app=False) as cf:
            assert cf.param.toc.get_element("syYaw", "rho") is None
            ch = AppChannel(cf)
            ch.send(P.Ping)
            with pytest.raises(LinkTimeoutError):
                ch.wait_for(P.Ack, 0.5)


def test_link_errors() -> None:
    with pytest.raises(UriError, match="uri must look like"):
        with connect("radio:/0/80", timeout_s=1):
            pass
    # a free port with nothing behind it
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    with pytest.raises(LinkError, match="nothing answers"):
        with connect(f"udp://127.0.0.1:{port}", timeout_s=5):
            pass
    # a socket that never answers
    silent = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    silent.bind(("127.0.0.1", 0))
    try:
        with pytest.raises(LinkTimeoutError, match="within 1 s"):
            with connect(f"udp://127.0.0.1:{silent.getsockname()[1]}", timeout_s=1):
                pass
    finally:
        silent.close()


def test_no_radio() -> None:
    from cflib.drivers.crazyradio import get_serials

    if get_serials():  # pragma: no cover - a real radio is attached
        pytest.skip("a Crazyradio is attached")
    with pytest.raises(NoRadioError, match="no Crazyradio"):
        with connect("radio://0/80/2M/E7E7E7E7E7", timeout_s=5):
            pass
