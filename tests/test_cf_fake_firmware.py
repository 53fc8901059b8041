"""The firmware's standard entries on the udp fake Crazyflie, read by a real cflib
(``names.FIRMWARE_PARAMS`` / ``FIRMWARE_LOGS``, issue 16).

References: the scripted flight (position, yaw, battery: the values put in), the
firmware's units and conventions (attitude in degrees, legacy pitch sign checked
against the nose direction of the quaternion, ``pm.vbat`` in volts), the C core's own
motor mixer (``sy_controller_output_t.motor_force_n``, an independent computation of
the per-motor forces the fake's force-torque distribution must reproduce) and the
firmware's param protocol (read-only params get no write answer, set-by-name errors).
"""

from __future__ import annotations

import math
import socket
import struct
import time
from typing import Any

import pytest

cflib = pytest.importorskip("cflib")  # in the test extra; skipped only without it

from safeyaw.cf import fake as F  # noqa: E402, N812
from safeyaw.cf.fake import FakeCrazyflie, ScriptedFlight, firmware_attitude_deg  # noqa: E402
from safeyaw.cf.link import connect  # noqa: E402
from safeyaw.cf.names import DECKS, FIRMWARE_LOGS, FIRMWARE_PARAMS, full_name  # noqa: E402

POSITION_M = (0.4, -0.3, 1.2)
YAW_DEG = 0.0  # the app holds yaw 0 without obstacles: no yaw torque at the hover


def _log(cf: Any, names: list[str], seconds: float = 0.3) -> dict[str, float]:
    from cflib.crazyflie.log import LogConfig

    rows: list[dict[str, float]] = []
    conf = LogConfig("fw", 20)
    for n in names:
        conf.add_variable(n)
    conf.data_received_cb.add_callback(lambda _ts, data, _c: rows.append(data))
    cf.log.add_config(conf)
    conf.start()
    time.sleep(seconds)
    conf.stop()
    conf.delete()
    assert rows, f"no data for {names}"
    return rows[-1]


@pytest.fixture(scope="module")
def fake() -> Any:
    flight = ScriptedFlight(POSITION_M, math.radians(YAW_DEG), vbat_drain_s=3.0)
    with FakeCrazyflie(flight=flight, decks=["bcFlow2"]) as f:
        yield f


@pytest.fixture(scope="module")
def cf(fake: Any) -> Any:
    with connect(fake.uri, timeout_s=15) as c:
        yield c


def test_toc_has_every_firmware_name_with_its_type_and_access(cf: Any) -> None:
    ctypes = {"FLOAT": "float", "UINT32": "uint32_t", "UINT16": "uint16_t", "UINT8": "uint8_t"}
    ctypes |= {"INT8": "int8_t", "INT32": "int32_t"}
    for toc, entries in ((cf.log.toc, FIRMWARE_LOGS), (cf.param.toc, FIRMWARE_PARAMS)):
        for e in entries:
            el = toc.get_element(e.group, e.name)
            base = e.ctype.split("|")[0].strip().split("_", 1)[1]
            assert el is not None and el.ctype == ctypes[base], full_name(e)
            if toc is cf.param.toc:
                ro = "PARAM_RONLY" in e.ctype
                assert el.get_readable_access() == ("RO" if ro else "RW"), full_name(e)


def test_decks_read_as_the_scenario_says(cf: Any) -> None:
    for name in DECKS:
        assert int(cf.param.get_value(f"deck.{name}")) == (name == "bcFlow2"), name
    with pytest.raises(ValueError, match="unknown deck"):
        FakeCrazyflie(decks=["bcWarpDrive"])


def test_pose_attitude_and_battery(cf: Any) -> None:
    r = _log(cf, ["stateEstimate.x", "stateEstimate.y", "stateEstimate.z", "stateEstimate.yaw"])
    assert [r[f"stateEstimate.{a}"] for a in "xyz"] == pytest.approx(POSITION_M, abs=1e-6)
    r |= _log(cf, ["stabilizer.roll", "stabilizer.pitch", "stabilizer.yaw", "stateEstimate.qw"])
    assert (r["stabilizer.roll"], r["stabilizer.pitch"]) == (0.0, 0.0)
    assert r["stabilizer.yaw"] == r["stateEstimate.yaw"] == pytest.approx(YAW_DEG)
    assert r["stateEstimate.qw"] == pytest.approx(math.cos(math.radians(YAW_DEG) / 2))
    r = _log(cf, ["acc.x", "acc.y", "acc.z", "gyro.z", "stateEstimate.az"])
    assert (r["acc.x"], r["acc.y"], r["acc.z"], r["gyro.z"]) == (0.0, 0.0, 1.0, 0.0)  # g, deg/s
    assert r["stateEstimate.az"] == 0.0  # world acceleration without gravity
    # the battery drains 4.1 -> 3.7 V over 3 s of flight (the fixture's flight)
    v1 = _log(cf, ["pm.vbat", "pm.vbatMV", "pm.state"], 0.2)
    time.sleep(0.3)
    v2 = _log(cf, ["pm.vbat", "pm.state"], 0.2)
    assert 3.7 <= v2["pm.vbat"] < v1["pm.vbat"] <= 4.1
    assert abs(v1["pm.vbatMV"] - 1000 * v1["pm.vbat"]) <= 50  # logged at another instant
    assert v1["pm.state"] == v2["pm.state"] == F.PM_BATTERY


def test_legacy_pitch_sign_and_euler_angles() -> None:
    """Nose up 10 deg (rotation about body y by -10 deg): the firmware logs +10."""
    for pitch_up_deg in (10.0, -25.0):
        half = math.radians(-pitch_up_deg) / 2
        q = [math.cos(half), 0.0, math.sin(half), 0.0]  # w, x, y, z
        w, x, y, z = q
        nose_z = 2 * (x * z - w * y)  # z of the rotated body x axis
        roll, pitch, yaw = firmware_attitude_deg(q)
        assert math.copysign(1.0, pitch) == math.copysign(1.0, nose_z)
        assert (roll, pitch, yaw) == pytest.approx((0.0, pitch_up_deg, 0.0), abs=1e-9)
    half = math.radians(120.0) / 2
    assert firmware_attitude_deg([math.cos(half), 0, 0, math.sin(half)])[2] == pytest.approx(120)
    half = math.radians(20.0) / 2
    assert firmware_attitude_deg([math.cos(half), math.sin(half), 0, 0])[0] == pytest.approx(20)


def test_motors_are_the_cores_motor_forces(cf: Any, fake: Any) -> None:
    assert int(cf.param.get_value("stabilizer.controller")) == 0  # the app's controller
    names = ["motor.m1", "motor.m2", "motor.m3", "motor.m4", "stabilizer.thrust"]
    r = _log(cf, names)
    out = fake.app.ctl.out
    want = [f / F.THRUST_MAX_N * 65535 for f in out.motor_force_n]
    assert [r[n] for n in names[:4]] == pytest.approx(want, abs=2)
    assert 4 * F.THRUST_MAX_N * min(want) / 65535 > 0.8 * fake.app.ctl.active.thrust.mass_kg * 9.81
    # control_t is a union: in force-torque mode the legacy .thrust is .torqueY's bits
    assert r["stabilizer.thrust"] == pytest.approx(out.tau_n_m[1], abs=1e-6)
    flying = _log(cf, ["sys.canfly", "sys.isFlying", "sys.isTumbled", "supervisor.info"])
    assert (flying["sys.canfly"], flying["sys.isFlying"], flying["sys.isTumbled"]) == (1, 1, 0)
    assert int(flying["supervisor.info"]) & 0x0013 == 0x0013  # can arm, armed, flying


def test_pid_logs_follow_the_setpoint_while_the_pid_runs(cf: Any) -> None:
    cf.param.set_value("stabilizer.controller", 1)
    try:
        time.sleep(0.1)
        names = ["posCtl.targetX", "posCtl.targetY", "posCtl.targetZ", "controller.yaw"]
        r = _log(cf, names)
        assert [r[n] for n in names[:3]] == pytest.approx(POSITION_M, abs=1e-6)
        assert r["controller.yaw"] == pytest.approx(YAW_DEG)
        m = _log(cf, ["motor.m1", "motor.m4", "stabilizer.thrust"])
        hover = int(F.CF_MASS_KG * 9.81 / 4 / F.THRUST_MAX_N * 65535)
        assert m["motor.m1"] == m["motor.m4"] == pytest.approx(hover, abs=1)
        assert m["stabilizer.thrust"] == m["motor.m1"]  # legacy mode: thrust in PWM units
    finally:
        cf.param.set_value("stabilizer.controller", 0)
        time.sleep(0.1)


def test_default_values_and_set_by_name(cf: Any, fake: Any) -> None:
    from safeyaw.core._ffi import lib

    got: dict[str, Any] = {}
    cf.param.get_default_value("syQp.zeta", lambda n, v: got.__setitem__(n, v))
    cf.param.get_default_value("deck.bcFlow2", lambda n, v: got.__setitem__(n, v))
    end = time.monotonic() + 3
    while len(got) < 2 and time.monotonic() < end:
        time.sleep(0.01)
    assert got["syQp.zeta"] == pytest.approx(lib.sy_controller_params_default().cbf_zeta)
    assert got["deck.bcFlow2"] is None  # read-only: no default (ENOENT)
    cf.param.set_value_raw("system.assertInfo", 0x08, 1)  # as cfclient's console button
    end = time.monotonic() + 3
    while fake.app.firmware.assert_info != 1 and time.monotonic() < end:
        time.sleep(0.01)
    assert fake.app.firmware.assert_info == 1


def _raw(sock: socket.socket, packet: bytes, timeout_s: float = 0.5) -> bytes | None:
    sock.send(packet)
    sock.settimeout(timeout_s)
    try:
        while True:
            data = sock.recv(64)
            if data[:1] != b"\xff" and data[0] >> 4 in (2, 13):  # param, platform
                return data
    except TimeoutError:
        return None


def test_raw_protocol_answers() -> None:
    """Without cflib: the platform's version commands, a write to a read-only param
    (no answer, no change) and set-by-name errors, as the firmware answers them."""
    with FakeCrazyflie(decks=["bcLighthouse4"]) as fake:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.connect(fake._sock.getsockname())
            assert _raw(sock, bytes([0xDD, 0])) == bytes([0xDD, 0]) + struct.pack("<i", 12)
            assert (
                _raw(sock, bytes([0xDD, 1])) == bytes([0xDD, 1]) + F.FIRMWARE_TAG.encode() + b"\0"
            )
            tag = _raw(sock, bytes([0xDD, 2]))
            assert tag == bytes([0xDD, 2]) + b"Crazyflie 2.1\0"
            ident = next(i for i, v in enumerate(fake._params) if v.entry.name == "bcLighthouse4")
            write = bytes([0x2E]) + struct.pack("<HB", ident, 0)
            assert _raw(sock, write) is None
            assert fake.app.firmware.deck.bcLighthouse4 == 1
            by_name = bytes([0x2F, 0]) + b"deck\0bcLighthouse4\0"
            assert _raw(sock, by_name + bytes([0x08, 0])) == by_name + bytes([F.EACCES])
            assert _raw(sock, by_name.replace(b"bcL", b"bcX") + bytes([8, 0]))[-1] == F.ENOENT
            by_name = bytes([0x2F, 0]) + b"system\0assertInfo\0"
            assert _raw(sock, by_name + bytes([0x06]) + struct.pack("<f", 1.0))[-1] == F.EINVAL
            assert _raw(sock, by_name + bytes([0x08, 1]))[-1] == 0
            assert fake.app.firmware.assert_info == 1
        finally:
            sock.close()


def test_landed_motors_stop() -> None:
    with FakeCrazyflie(flight=ScriptedFlight(flying=False)) as fake:
        with connect(fake.uri, timeout_s=15) as cf:
            r = _log(cf, ["motor.m1", "motor.m2", "sys.isFlying", "supervisor.info", "pm.vbat"])
    assert (r["motor.m1"], r["motor.m2"], r["sys.isFlying"]) == (0, 0, 0)
    assert int(r["supervisor.info"]) & 0x0012 == 0  # neither armed nor flying
    assert r["pm.vbat"] == pytest.approx(4.1)  # on the ground the battery holds


def _wait_cb(call: Any, *args: Any) -> Any:
    got: list[Any] = []
    call(*args, lambda _name, value: got.append(value))
    end = time.monotonic() + 3
    while not got and time.monotonic() < end:
        time.sleep(0.01)
    assert got, f"no answer to {call.__name__}{args}"
    return got[0]


def test_persistent_pid_gains(cf: Any) -> None:
    """The Tuning tab's gains: persistent (extended type), the firmware's defaults, a
    store that keeps the value stored and a clear that removes it (param_logic.c)."""
    name = "pid_rate.roll_kp"
    assert cf.param.toc.get_element_by_complete_name(name).is_persistent()
    assert not cf.param.toc.get_element_by_complete_name("syQp.zeta").is_persistent()
    assert float(cf.param.get_value(name)) == 250.0
    state = _wait_cb(cf.param.persistent_get_state, name)
    assert (state.is_stored, state.default_value) == (False, 250.0)
    cf.param.set_value(name, 300.0)
    time.sleep(0.2)
    assert _wait_cb(cf.param.persistent_store, name) is True
    state = _wait_cb(cf.param.persistent_get_state, name)
    assert (state.is_stored, state.default_value, state.stored_value) == (True, 250.0, 300.0)
    assert _wait_cb(cf.param.persistent_clear, name) is True
    assert _wait_cb(cf.param.persistent_clear, name) is False  # nothing stored any more
    assert _wait_cb(cf.param.persistent_get_state, name).is_stored is False
