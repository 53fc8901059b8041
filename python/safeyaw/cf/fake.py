"""A local ``udp://`` fake Crazyflie that an unmodified cflib connects to.

What it is
----------
:class:`FakeCrazyflie` serves one UDP socket (``udp://127.0.0.1:PORT``; cflib's udp
driver puts one raw CRTP packet, header byte + payload, in each datagram). It speaks
the CRTP services cflib's connection sequence and the safeyaw tools use:

- link control (port 15): the "Bitcraze Crazyflie" source string, echo, null packets;
- platform (port 13): the version commands (CRTP protocol version 12, the version tag
  ``safeyaw-fake``, the device type "Crazyflie 2.1") and the app channel (channel 2);
- memory (port 4): zero memories;
- log (port 5): TOC v2, create/append/start/stop/delete/reset blocks, periodic data
  with a 24-bit millisecond timestamp;
- param (port 2): TOC v2, read, write (none for a read-only param, as the firmware),
  and on the misc channel set-by-name, the default value, the extended type and the
  persistent store/state/clear (v2 forms; the store is in memory). Commander,
  high-level commander, localization and console packets are accepted and ignored.

Behind it, :class:`FakeApp` runs the app's adapter, the C the Crazyflie runs
(``firmware/app/src/sy_adapter.c``, compiled into :mod:`safeyaw._core` with the host
shim ``firmware/app/host/sy_shim_host.c``): app-channel packets go through
``sy_adapter_receive`` (``sy_protocol_handle``: decoder, replay rule, obstacle tracks;
the ACK), and the "stabilizer" tick runs ``sy_adapter_fly`` at 500 Hz: the param staging
(a rejected knob set is reverted and counted in ``syApp.paramRej``), the diagnostics,
the timing window (p50/p99/max over 256 steps, refreshed every 100 ms) and the optional
telemetry packets. The fake's Python is only what the firmware glue
(``safeyaw_app.c``) is on the Crazyflie: the state and setpoint, the controller
selection, the task loop. Params and logs are the app's names and types (:mod:`safeyaw.cf.names`).

Beside the app's, the fake serves the crazyflie-firmware entries cfclient and common
scripts read (``names.FIRMWARE_PARAMS`` / ``FIRMWARE_LOGS``, each with the firmware
file that defines it): ``deck.*`` presence params (0 but the ``decks`` named),
``pm.*``, ``stabilizer.*``, ``stateEstimate.*``, ``acc.*``, ``gyro.*``, ``controller.*``,
``posCtl.*``, ``motor.m1..m4``, ``radio.rssi``, ``sys.*``, ``supervisor.info``,
``firmware.*``, ``imu_sensors.BMP3XX``, the console's ``system.*`` / ``health.*``
triggers and the PID gains cfclient's Tuning tab binds, in the firmware's units
(attitude in degrees with the legacy pitch sign, ``pm.vbat`` in volts): values from
the scripted flight, the app's controller output and :class:`FirmwareState`
(:data:`VALUE_SOURCES` says where each comes from; docs/cfclient.md has the table).

What it is not (say so when quoting results)
--------------------------------------------
- No plant and no estimator: the pose is scripted (:class:`ScriptedFlight`, by
  default a hover at (0, 0, 1) m, yaw 0) and the commander's setpoint is that pose.
  The controller runs while ``stabilizer.controller`` selects the app's controller,
  as on the Crazyflie: 6, or 0 (auto-select, which a firmware built with
  ``CONFIG_CONTROLLER_OOT`` resolves to the out-of-tree controller); its torques go
  nowhere.
- No PID controller: while the PID is the active controller (``stabilizer.controller``
  1, or 0 without the app) ``controller.*`` / ``posCtl.target*`` are those of a PID at
  zero tracking error and the motors hold the hover thrust; the PID gains are stored but
  change nothing. ``motor.m1..m4`` are the force-torque distribution of the app's
  thrust and torques without ``motors.c``'s battery compensation; ``stabilizer.thrust``
  is ``control.thrust``, which in force-torque mode aliases ``torqueY`` (a union), as on
  the Crazyflie. ``stabilizer.controller`` reads 0 after boot (a firmware with the app
  resolves auto-select at boot and reads 6).
- Decks are presence params only (no deck memories or services: cfclient's Lighthouse
  and Loco tabs raise when ``bcLighthouse4`` / ``bcLoco`` read 1); no console text, no
  memories, and none of the rest of the firmware's TOC (``kalman.*``, ``ring.*``, ...).
- Both firmware tasks run in one thread, so the sharing is race-free by construction
  and ``syApp.lockMiss`` stays 0; compute times are host microseconds, and the DWT
  cycle logs (``syTime.cyc*``) are 0 (no cycle counter on the host).
- Replay (hardware in the loop, ``hil/``): as in the adapter, a REPLAY_STEP runs in
  the next 500 Hz tick while the motors are stopped (``ScriptedFlight(flying=False)``)
  on a separate replay controller state with the active params, and its
  REPLAY_RESULT goes back over the app channel.
- ``with_app=False`` is a Crazyflie without the app: no ``sy*`` params or logs, app
  channel packets dropped, so the tools' "app not flashed" errors can be tested.

Run one by hand: ``python -m safeyaw.cf.fake --port 19850`` then point any tool at
``udp://127.0.0.1:19850`` (cfclient's Scan finds it: cflib scans 19850-19859).
"""

from __future__ import annotations

import argparse
import math
import select
import socket
import struct
import threading
import time
import zlib
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import cast

from safeyaw.cf.names import (
    APP_LOGS,
    APP_PARAMS,
    CONTROLLER_OOT,
    DECKS,
    FIRMWARE_LOGS,
    FIRMWARE_PARAMS,
    PID_GAINS,
    Entry,
    FirmwareEntry,
    resolve,
)
from safeyaw.cf.protocol import MTU

__all__ = [
    "VALUE_SOURCES",
    "FakeApp",
    "FakeCrazyflie",
    "FirmwareState",
    "ScriptedFlight",
    "firmware_attitude_deg",
    "motor_pwm",
]

CRTP_PROTOCOL_VERSION = 12  # >= 4: TOC and param v2, as current firmware
PORT_PARAM, PORT_MEM, PORT_LOG, PORT_PLATFORM, PORT_LINK = 2, 4, 5, 13, 15
APP_CHANNEL = 2
STEP_HZ = 500  # SY_ADAPTER_RATE_HZ (sy_adapter.h; tests/test_adapter.py checks these)
STATS_PERIOD_S = 0.1  # SY_ADAPTER_STATS_MS
G_M_S2 = 9.81  # SY_ADAPTER_G_M_S2
LOG_MAX_BLOCKS, LOG_MAX_OPS = 16, 128  # log.c capacities
# What the platform service's version commands answer (platformservice.c): the tag a
# production build reports for V_STAG, and platform_cf2.c's device type name.
FIRMWARE_TAG = "safeyaw-fake"
DEVICE_TYPE_NAME = "Crazyflie 2.1"
# platform_defaults_cf2.h, default build (battery-compensated thrust, 2.1+ propellers)
ARM_LENGTH_M = 0.046
THRUST_MAX_N = 0.12  # per motor
THRUST2TORQUE_M = 0.0069928948992470565
CF_MASS_KG = 0.029
BAT_LOW_VOLTAGE_V = 3.2  # DEFAULT_BAT_LOW_VOLTAGE
RSSI = 40  # radio.rssi: the magnitude of -40 dBm, a strong link (scripted constant)
PM_BATTERY, PM_LOW_POWER = 0, 3  # pm.state values (pm_stm32f4.c)

# CRTP type ids (param.h / log.h): TOC type byte and struct format.
_TYPES = {
    "PARAM_FLOAT": (0x06, "<f"),
    "PARAM_INT32": (0x02, "<i"),
    "PARAM_UINT16": (0x09, "<H"),
    "PARAM_UINT8": (0x08, "<B"),
    "PARAM_INT8": (0x00, "<b"),
    "PARAM_UINT32": (0x0A, "<I"),
    "LOG_FLOAT": (0x07, "<f"),
    "LOG_INT32": (0x06, "<i"),
    "LOG_UINT32": (0x03, "<I"),
    "LOG_UINT16": (0x02, "<H"),
    "LOG_UINT8": (0x01, "<B"),
    "LOG_INT8": (0x04, "<b"),
}
PARAM_EXTENDED, PARAM_RONLY = 0x10, 0x40  # param.h: bits of the TOC type byte
# param.h misc commands (the v2 forms of CRTP protocol >= 11)
MISC_SETBYNAME, MISC_PERSISTENT_STORE, MISC_PERSISTENT_GET_STATE = 0, 3, 4
MISC_PERSISTENT_CLEAR, MISC_GET_EXTENDED_TYPE_V2, MISC_GET_DEFAULT_VALUE_V2 = 5, 7, 8
EXTENDED_PERSISTENT = 1  # extended type of a PARAM_PERSISTENT param
ENOENT, EACCES, EINVAL = 2, 13, 22
# Log fetch types (cflib LogTocElement ids) -> struct format.
_LOG_FETCH = {1: "<B", 2: "<H", 3: "<I", 4: "<b", 5: "<h", 6: "<i", 7: "<f", 8: "<e"}


def _header(port: int, channel: int) -> int:
    return (port & 0x0F) << 4 | 0x0C | (channel & 0x03)


@dataclass(frozen=True)
class ScriptedFlight:
    """The fake's pose: a hover at ``position_m`` with yaw ``yaw_rad``, or any
    ``position_fn(t) -> (x, y, z)`` [m] (velocity by a central difference).

    The setpoint the fake's commander streams is this pose (position mode, no yaw
    setpoint), so the controller sees zero tracking error. ``flying=False``: on the
    ground with no setpoint (the motors stopped), where the app runs replayed steps.
    The attitude is level at ``yaw_rad`` (no roll or pitch whatever the path).

    The battery (``pm.vbat``) drains linearly from ``vbat_full_v`` to ``vbat_empty_v``
    over ``vbat_drain_s`` of flight and stays there; on the ground it holds
    ``vbat_full_v``.
    """

    position_m: tuple[float, float, float] = (0.0, 0.0, 1.0)
    yaw_rad: float = 0.0
    position_fn: Callable[[float], tuple[float, float, float]] | None = None
    flying: bool = True
    vbat_full_v: float = 4.1
    vbat_empty_v: float = 3.7
    vbat_drain_s: float = 420.0

    def pose(self, t_s: float) -> tuple[list[float], list[float]]:
        """Position [m] and velocity [m/s] at ``t_s``."""
        if self.position_fn is None:
            return list(self.position_m), [0.0, 0.0, 0.0]
        h = 1e-3
        p = [float(v) for v in self.position_fn(t_s)]
        a, b = self.position_fn(t_s + h), self.position_fn(max(t_s - h, 0.0))
        dt = h + min(h, t_s)
        return p, [(float(x) - float(y)) / dt for x, y in zip(a, b, strict=True)]

    def acceleration(self, t_s: float) -> list[float]:
        """Acceleration [m/s^2] at ``t_s`` (second difference of ``position_fn``)."""
        if self.position_fn is None:
            return [0.0, 0.0, 0.0]
        h = 1e-2
        t = max(t_s, h)
        a, b, c = self.position_fn(t + h), self.position_fn(t), self.position_fn(t - h)
        return [
            (float(x) - 2.0 * float(y) + float(z)) / (h * h)
            for x, y, z in zip(a, b, c, strict=True)
        ]

    def vbat_v(self, t_s: float) -> float:
        """Battery voltage [V] at ``t_s``."""
        if not self.flying or self.vbat_drain_s <= 0:
            return self.vbat_full_v
        f = min(max(t_s / self.vbat_drain_s, 0.0), 1.0)
        return self.vbat_full_v + f * (self.vbat_empty_v - self.vbat_full_v)


class _Namespace:
    """Attribute holder for the firmware state's groups."""


#: Where the fake takes each firmware value from (by field of :class:`FirmwareState`);
#: docs/cfclient.md's table lists it beside the name, type and firmware file.
VALUE_SOURCES: dict[str, str] = {
    "estimator": "1 (complementary: auto-select without a positioning deck); writable",
    "controller": "0 at boot; writable, 0 or 6 runs the app's controller",
    "deck": "0, or 1 for a deck named in `FakeCrazyflie(decks=...)` / `--deck`",
    "revision0": "0, as a production build reports it (version tag: platform service)",
    "revision1": "0, as a production build reports it",
    "modified": "0",
    "baro_present": "1 (the CF2.1's BMP388)",
    "selftest": "1",
    "assert_info": "0; writable, no effect (no assert information on the console)",
    "task_dump": "0; writable, no effect (the fake prints nothing on the console)",
    "storage_stats": "0; writable, no effect",
    "prop_test": "0; writable, no effect (no propeller test)",
    "bat_test": "0; writable, no effect (no battery test)",
    "hl_enable": "0; writable, no effect (high-level commander ignored)",
    "alt_hold": "0; writable, no effect",
    **{
        group: (
            "the firmware's default gain; writable and storable (persistent, in memory), "
            "no effect (the fake runs no PID)"
        )
        for group in PID_GAINS
    },
    "roll_deg": "scripted attitude: 0 (level) [deg]",
    "pitch_deg": "scripted attitude: 0 (level), legacy sign: nose up positive [deg]",
    "yaw_deg": "scripted yaw [deg]",
    "control_thrust": (
        "`control.thrust`: with the app's controller the union member aliases "
        "`torqueY` [N m] (force-torque mode); hover motor PWM with the PID; 0 landed"
    ),
    "x_m": "scripted position [m]",
    "y_m": "scripted position [m]",
    "z_m": "scripted position [m]",
    "v_m_s": "scripted velocity [m/s]",
    "a_g": "scripted acceleration, gravity excluded [g]",
    "q_xyzw": "scripted attitude quaternion",
    "acc_g": "specific force in the body frame: 1 g up plus the scripted acceleration [g]",
    "gyro_deg_s": "0 (constant scripted attitude) [deg/s]",
    "pid_att_deg": (
        "PID attitude target at zero tracking error (level, scripted yaw) while the PID "
        "is the active controller; else its last value (0 from boot) [deg]"
    ),
    "pid_rate_deg_s": "0 (PID rate target at zero tracking error) [deg/s]",
    "pid_target_v_m_s": "setpoint velocity while the PID is active, else its last value [m/s]",
    "pid_target_m": "setpoint position while the PID is active, else its last value [m]",
    "motor": (
        "force-torque distribution of the app's thrust and torques (or the hover "
        "thrust with the PID), force / THRUST_MAX * 65535, no battery compensation; "
        "0 landed"
    ),
    "vbat_v": "scripted battery, 4.1 V draining to 3.7 V over 420 s of flight [V]",
    "vbat_mv": "pm.vbat in mV",
    "pm_state": "0 (battery), 3 (low power) below 3.2 V",
    "rssi": "40 (constant: the magnitude of -40 dBm)",
    "can_fly": "1",
    "is_flying": "1 while the scripted flight flies",
    "is_tumbled": "0",
    "supervisor_info": "bit field: can arm, can fly, high-level commander idle; armed, flying",
}


def firmware_attitude_deg(q_wxyz: list[float]) -> tuple[float, float, float]:
    """(roll, pitch, yaw) [deg] of a unit quaternion as the firmware logs them: ZYX Euler
    angles, pitch with the legacy CF2 sign (nose up positive, ``kalman_core.c``)."""
    w, x, y, z = q_wxyz
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - x * z))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return math.degrees(roll), 0.0 - math.degrees(pitch), math.degrees(yaw)  # no -0.0


# Rotors M1..M4 of the CF2 X frame: body position (x forward, y left) in units of
# arm / sqrt(2) and the sign of the rotor's reaction torque about body z.
_ROTORS = ((1.0, -1.0, -1.0), (-1.0, -1.0, 1.0), (-1.0, 1.0, -1.0), (1.0, 1.0, 1.0))


def motor_pwm(thrust_n: float, torque_n_m: tuple[float, float, float]) -> list[int]:
    """``motor.m1..m4`` for a force-torque command: the per-rotor forces that produce
    ``thrust_n`` and ``torque_n_m`` on the CF2 X frame, negative ones cut to 0, scaled by
    ``65535 / THRUST_MAX``; above 65535 all four are lowered by the excess (as
    ``powerDistributionCap``). Battery compensation (``motors.c``) is not applied."""
    d = ARM_LENGTH_M / math.sqrt(2.0)
    tx, ty, tz = torque_n_m
    raw = []
    for px, py, spin in _ROTORS:
        f = 0.25 * thrust_n + tx * py / (4.0 * d) - ty * px / (4.0 * d)
        f += spin * tz / (4.0 * THRUST2TORQUE_M)
        raw.append(int(max(f, 0.0) / THRUST_MAX_N * 65535.0))
    excess = max(0, max(raw) - 65535)
    return [max(m - excess, 0) for m in raw]


class FirmwareState:
    """The crazyflie-firmware variables the fake serves (``names.FIRMWARE_PARAMS`` and
    ``names.FIRMWARE_LOGS``), in the firmware's units; :data:`VALUE_SOURCES` says where
    each value comes from. ``decks``: deck presence params set to 1."""

    def __init__(self, decks: Iterable[str] = ()) -> None:
        present = set(decks)
        unknown = present - set(DECKS)
        if unknown:
            raise ValueError(f"unknown deck(s) {sorted(unknown)}; known: {sorted(DECKS)}")
        # params
        self.estimator = 1
        self.controller = 0  # stabilizer.controller: 0 = auto-select at boot
        self.deck = _Namespace()
        for name in DECKS:
            setattr(self.deck, name, int(name in present))
        self.revision0 = self.revision1 = self.modified = 0
        self.baro_present = self.selftest = 1
        self.task_dump = self.storage_stats = self.prop_test = self.bat_test = 0
        self.assert_info = 0
        self.hl_enable = self.alt_hold = 0
        for group, (_source, gains) in PID_GAINS.items():
            ns = _Namespace()
            for name, default in gains:
                setattr(ns, name, default)
            setattr(self, group, ns)
        # logs
        self.x_m = self.y_m = self.z_m = 0.0
        self.roll_deg = self.pitch_deg = self.yaw_deg = 0.0
        self.control_thrust = 0.0
        self.v_m_s = [0.0, 0.0, 0.0]
        self.a_g = [0.0, 0.0, 0.0]
        self.q_xyzw = [0.0, 0.0, 0.0, 1.0]
        self.acc_g = [0.0, 0.0, 1.0]
        self.gyro_deg_s = [0.0, 0.0, 0.0]
        self.pid_att_deg = [0.0, 0.0, 0.0]
        self.pid_rate_deg_s = [0.0, 0.0, 0.0]
        self.pid_target_v_m_s = [0.0, 0.0, 0.0]
        self.pid_target_m = [0.0, 0.0, 0.0]
        self.motor = [0, 0, 0, 0]
        self.vbat_v = 0.0
        self.vbat_mv = 0
        self.pm_state = PM_BATTERY
        self.rssi = RSSI
        self.can_fly, self.is_flying, self.is_tumbled = 1, 0, 0
        self.supervisor_info = 0

    def update(
        self,
        flight: ScriptedFlight,
        t_s: float,
        r: list[float],
        v: list[float],
        app_control: tuple[float, float, float, float] | None,
    ) -> None:
        """One stabilizer tick: the scripted pose, battery and supervisor, and the
        controller's outputs. ``app_control``: (thrustSi [N], torque x, y, z [N m]) when
        the app's controller ran this tick, None when the PID is the active controller.
        Lists are updated in place: the log and param entries hold them."""
        yaw = flight.yaw_rad
        q = [math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw)]
        self.q_xyzw[:] = [q[1], q[2], q[3], q[0]]
        self.roll_deg, self.pitch_deg, self.yaw_deg = firmware_attitude_deg(q)
        self.x_m, self.y_m, self.z_m = r
        self.v_m_s[:] = v
        a = flight.acceleration(t_s) if flight.flying else [0.0, 0.0, 0.0]
        self.a_g[:] = [c / G_M_S2 for c in a]
        cy, sy = math.cos(yaw), math.sin(yaw)
        fx, fy, fz = self.a_g[0], self.a_g[1], self.a_g[2] + 1.0
        self.acc_g[:] = [cy * fx + sy * fy, -sy * fx + cy * fy, fz]
        self.vbat_v = flight.vbat_v(t_s)
        self.vbat_mv = int(self.vbat_v * 1000.0)  # pm_stm32f4.c truncates
        self.pm_state = PM_LOW_POWER if self.vbat_v < BAT_LOW_VOLTAGE_V else PM_BATTERY
        self.is_flying = int(flight.flying)
        self.supervisor_info = 0x0001 | 0x0008 | 0x0400  # can arm, can fly, HL idle
        if flight.flying:
            self.supervisor_info |= 0x0002 | 0x0010  # armed, flying
        if not flight.flying:
            self.motor[:] = [0, 0, 0, 0]
            self.control_thrust = 0.0
        elif app_control is not None:
            thrust, tx, ty, tz = app_control
            self.motor[:] = motor_pwm(thrust, (tx, ty, tz))
            self.control_thrust = ty  # control_t union: legacy .thrust aliases .torqueY
        else:  # PID at zero tracking error: level hover at the setpoint
            hover = motor_pwm(CF_MASS_KG * G_M_S2, (0.0, 0.0, 0.0))
            self.motor[:] = hover
            self.control_thrust = float(hover[0])
            self.pid_att_deg[:] = [0.0, 0.0, self.yaw_deg]
            self.pid_rate_deg_s[:] = [0.0, 0.0, 0.0]
            self.pid_target_m[:] = r
            self.pid_target_v_m_s[:] = v


class _Var:
    """A param or log entry bound to its storage."""

    def __init__(self, entry: Entry | FirmwareEntry, root: dict[str, object]) -> None:
        self.entry = entry
        base, *flags = (f.strip() for f in entry.ctype.split("|"))
        unknown = set(flags) - {"PARAM_RONLY", "PARAM_PERSISTENT"}
        if unknown:
            raise ValueError(f"{entry.group}.{entry.name}: unsupported flags {sorted(unknown)}")
        self.type_id, self.fmt = _TYPES[base]
        self.read_only = "PARAM_RONLY" in flags
        self.persistent = "PARAM_PERSISTENT" in flags  # announced as an extended type
        self.type_id |= (PARAM_RONLY if self.read_only else 0) | (
            PARAM_EXTENDED if self.persistent else 0
        )
        self.stored: bytes | None = None  # the persistent store (in memory)
        self._obj, self._key = resolve(root, entry.address)
        self.default = self.get()  # paramGetDefault: the value at boot

    def get(self) -> float | int:
        if isinstance(self._key, int):
            return cast("float | int", self._obj[self._key])  # type: ignore[index]
        return cast("float | int", getattr(self._obj, self._key))

    def set(self, value: float | int) -> None:
        if isinstance(self._key, int):
            self._obj[self._key] = value  # type: ignore[index]
        else:
            setattr(self._obj, self._key, value)

    def packed(self, fmt: str | None = None) -> bytes:
        return _pack(fmt or self.fmt, self.get())


def _pack(fmt: str, value: float | int) -> bytes:
    """``value`` in ``fmt``: floats as they are, integers wrapped (unsigned) or
    saturated (signed) to the field, as the log's type conversion."""
    if fmt in ("<f", "<e"):
        return struct.pack(fmt, float(value))
    bits = 8 * struct.calcsize(fmt)
    value = int(value)
    if fmt[1].isupper():
        value &= (1 << bits) - 1
    else:
        value = max(-(1 << (bits - 1)), min((1 << (bits - 1)) - 1, value))
    return struct.pack(fmt, value)


class FakeApp:
    """The app on the host: the adapter's C (``firmware/app/src/sy_adapter.c``, the code
    the Crazyflie app runs, compiled into :mod:`safeyaw._core` with its host shim) plus
    this glue, which stands in for the firmware's: the scripted pose as the state and
    setpoint, the controller selection, and the firmware values of :class:`FirmwareState`.

    ``ctl``, ``cfg``, ``diag`` and ``tracks`` are the adapter's own structs (cffi), so
    the params and logs read and write the memory the C steps with.

    Parameters
    ----------
    flight : ScriptedFlight, optional
        The scripted pose and setpoint.
    installed : bool
        False: the firmware has no app (auto-select picks the PID controller).
    decks : iterable of str
        Deck presence params (``names.DECKS``) that read 1.
    """

    def __init__(
        self,
        flight: ScriptedFlight | None = None,
        installed: bool = True,
        decks: Iterable[str] = (),
    ) -> None:
        from safeyaw.core._ffi import ffi, lib

        self._ffi, self._lib = ffi, lib
        self.flight = ScriptedFlight() if flight is None else flight
        self.installed = installed
        self.shim = ffi.new("sy_shim_t *")
        lib.sy_shim_host_set_time_us(self.shim, 0)
        self.adapter = ffi.new("sy_adapter_t *")
        lib.sy_adapter_init(self.adapter, self.shim)
        lib.sy_adapter_controller_init(self.adapter)
        lib.sy_adapter_reset(self.adapter, self.flight.yaw_rad)
        app = self.adapter[0]
        self.ctl, self.cfg, self.diag, self.tracks = app.ctl, app.cfg, app.diag, app.tracks
        self.firmware = FirmwareState(decks)
        self._tx = ffi.new("uint8_t[]", MTU)
        self.roots = {"g_app": app, "firmware": self.firmware}

    def _packet(self, length: int) -> bytes | None:
        return bytes(self._ffi.buffer(self._tx, length)) if length > 0 else None

    # ---- app task ----

    def receive(self, packet: bytes, now_s: float) -> list[bytes]:
        """One app-channel packet (``sy_adapter_receive``); returns the replies."""
        length = self._lib.sy_adapter_receive(
            self.adapter, packet, len(packet), now_s, self._tx, len(self._tx)
        )
        reply = self._packet(length)
        return [] if reply is None else [reply]

    def apply_track_timeout(self) -> None:
        """A changed ``syCtl.trkTimeout`` into the table (``sy_adapter_apply_track_timeout``)."""
        self._lib.sy_adapter_apply_track_timeout(self.adapter)

    def telemetry_packet(self) -> bytes | None:
        """The TELEMETRY packet of the latest step (``sy_adapter_telemetry_packet``)."""
        return self._packet(
            self._lib.sy_adapter_telemetry_packet(self.adapter, self._tx, len(self._tx))
        )

    def replay_result_packets(self) -> list[bytes]:
        """The posted REPLAY_RESULT packet, if any (``sy_adapter_replay_packet``)."""
        reply = self._packet(
            self._lib.sy_adapter_replay_packet(self.adapter, self._tx, len(self._tx))
        )
        return [] if reply is None else [reply]

    def update_stats(self) -> None:
        """p50 / p99 / max of the timing window (``sy_adapter_update_stats``)."""
        self._lib.sy_adapter_update_stats(self.adapter)

    # ---- stabilizer task ----

    def controller_tick(self, now_s: float) -> None:
        """One 500 Hz tick of ``controllerOutOfTree`` with the scripted pose."""
        lib, ctl = self._lib, self.ctl
        r, v = self.flight.pose(now_s)
        fw = self.firmware
        lib.sy_shim_host_set_time_us(self.shim, int(now_s * 1e6))
        if not self.installed or int(fw.controller) not in (0, CONTROLLER_OOT):
            ctl.running = 0
            fw.update(self.flight, now_s, r, v, None)
            return
        if not self.flight.flying:  # no setpoint: motors stopped, fresh state, replay
            lib.sy_adapter_idle(self.adapter, self.flight.yaw_rad)
            fw.update(self.flight, now_s, r, v, self._command())
            return
        self.diag.acc_z_m_s2 = G_M_S2  # hover: the body z specific force is 1 g
        inp = ctl.input
        inp.r_m, inp.v_m_s = r, v
        half = 0.5 * self.flight.yaw_rad
        inp.q = [math.cos(half), 0.0, 0.0, math.sin(half)]
        inp.w_rad_s = [0.0, 0.0, 0.0]
        inp.r_d_m, inp.v_d_m_s, inp.a_d_m_s2 = r, v, [0.0, 0.0, 0.0]
        inp.has_yaw_d = 0
        lib.sy_adapter_fly(self.adapter, now_s)
        fw.update(self.flight, now_s, r, v, self._command())

    def _command(self) -> tuple[float, float, float, float]:
        """thrustSi [N] and torque x, y, z [N m] the adapter holds."""
        t = self.ctl.torque_n_m
        return (float(self.ctl.thrust_n), float(t[0]), float(t[1]), float(t[2]))


class _LogBlock:
    def __init__(self) -> None:
        self.items: list[tuple[_Var, str]] = []  # variable, fetch format
        self.period_s = 0.0
        self.next_s = math.inf


class FakeCrazyflie:
    """The UDP CRTP endpoint (see the module docstring); a context manager.

    Parameters
    ----------
    port : int
        UDP port on ``host``; 0 picks a free one (see :attr:`uri`).
    with_app : bool
        False: a Crazyflie without the safeyaw app (no ``sy*`` names, app channel
        dropped).
    flight : ScriptedFlight, optional
    host : str
    decks : iterable of str
        Decks that read as present (``deck.<name>`` = 1, names from ``names.DECKS``);
        only the presence param: the deck's own services are not emulated.
    """

    def __init__(
        self,
        port: int = 0,
        with_app: bool = True,
        flight: ScriptedFlight | None = None,
        host: str = "127.0.0.1",
        decks: Iterable[str] = (),
    ) -> None:
        self.with_app = with_app
        self.app = FakeApp(flight, installed=with_app, decks=decks)
        roots = self.app.roots
        params = (APP_PARAMS if with_app else ()) + FIRMWARE_PARAMS
        logs = (APP_LOGS if with_app else ()) + FIRMWARE_LOGS
        self._params = [_Var(e, roots) for e in params]
        self._logs = [_Var(e, roots) for e in logs]
        self._blocks: dict[int, _LogBlock] = {}
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind((host, port))
        self._peer: tuple[str, int] | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._t0 = time.monotonic()
        self.packets_in = 0
        self.packets_out = 0

    @property
    def uri(self) -> str:
        """``udp://host:port`` for cflib."""
        host, port = self._sock.getsockname()
        return f"udp://{host}:{port}"

    def now_s(self) -> float:
        """The fake's clock (``usecTimestamp``) [s] since start."""
        return time.monotonic() - self._t0

    # ---- lifetime ----

    def start(self) -> FakeCrazyflie:
        """Serve in a daemon thread."""
        self._thread = threading.Thread(target=self._serve, name="FakeCrazyflie", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop serving and close the socket."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
        self._sock.close()

    def __enter__(self) -> FakeCrazyflie:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ---- the loop ----

    def _serve(self) -> None:
        dt_step = 1.0 / STEP_HZ
        packet: bytes | None
        next_step = next_stats = next_tel = self.now_s()
        while not self._stop.is_set():
            now = self.now_s()
            due = min([next_step, next_stats, next_tel] + [b.next_s for b in self._blocks.values()])
            ready, _, _ = select.select([self._sock], [], [], max(0.0, min(due - now, 0.05)))
            if ready:
                try:
                    data, peer = self._sock.recvfrom(64)
                except OSError:
                    continue
                self._peer = peer
                self.packets_in += 1
                if data:
                    self._handle(data[0], data[1:])
            now = self.now_s()
            if now >= next_step:
                self.app.controller_tick(now)
                next_step = max(next_step + dt_step, now - dt_step)
                for packet in self.app.replay_result_packets():
                    self._send(PORT_PLATFORM, APP_CHANNEL, packet)
            self.app.apply_track_timeout()
            if now >= next_stats:
                self.app.update_stats()
                next_stats = now + STATS_PERIOD_S
            period_ms = int(self.app.cfg.telemetry_ms)
            if now >= next_tel:
                if self.with_app and period_ms > 0:
                    packet = self.app.telemetry_packet()
                    if packet is not None:
                        self._send(PORT_PLATFORM, APP_CHANNEL, packet)
                next_tel = now + (period_ms / 1000.0 if period_ms > 0 else 0.05)
            for ident, block in list(self._blocks.items()):
                if now >= block.next_s:
                    self._send_log(ident, block, now)
                    block.next_s = max(block.next_s + block.period_s, now)

    def _send(self, port: int, channel: int, payload: bytes) -> None:
        if self._peer is None:
            return
        try:
            self._sock.sendto(bytes([_header(port, channel)]) + payload, self._peer)
            self.packets_out += 1
        except OSError:
            pass

    def _handle(self, header: int, data: bytes) -> None:
        port, channel = header >> 4, header & 0x03
        if header == 0xFF:  # null packet (scan probe)
            self._sock.sendto(b"\xff", self._peer)  # type: ignore[arg-type]
        elif port == PORT_LINK:
            if channel == 0:  # echo
                self._send(PORT_LINK, 0, data)
            elif channel == 1:  # source
                self._send(PORT_LINK, 1, b"Bitcraze Crazyflie")
        elif port == PORT_PLATFORM:
            if channel == 1 and data:  # version commands (platformservice.c)
                if data[0] == 0:  # protocol version, an int
                    self._send(PORT_PLATFORM, 1, b"\x00" + struct.pack("<i", CRTP_PROTOCOL_VERSION))
                elif data[0] == 1:  # firmware version: the tag
                    self._send(PORT_PLATFORM, 1, b"\x01" + FIRMWARE_TAG.encode() + b"\0")
                elif data[0] == 2:  # device type name
                    self._send(PORT_PLATFORM, 1, b"\x02" + DEVICE_TYPE_NAME.encode() + b"\0")
            elif channel == APP_CHANNEL and self.with_app:
                for reply in self.app.receive(data, self.now_s()):
                    self._send(PORT_PLATFORM, APP_CHANNEL, reply)
        elif port == PORT_MEM:
            if channel == 0 and data[:1] == b"\x01":  # number of memories
                self._send(PORT_MEM, 0, bytes([1, 0]))
        elif port == PORT_LOG:
            self._handle_log(channel, data)
        elif port == PORT_PARAM:
            self._handle_param(channel, data)

    # ---- TOC (shared by log and param) ----

    def _toc(self, port: int, entries: list[_Var], data: bytes, log: bool) -> None:
        if not data:
            return
        cmd = data[0]
        if cmd == 3:  # info v2: count, crc, capacities
            names = b"".join(
                bytes([v.type_id]) + f"{v.entry.group}\0{v.entry.name}\0".encode() for v in entries
            )
            extra = bytes([LOG_MAX_BLOCKS, LOG_MAX_OPS]) if log else b""
            self._send(
                port, 0, bytes([3]) + struct.pack("<HI", len(entries), zlib.crc32(names)) + extra
            )
        elif cmd == 2 and len(data) >= 3:  # item v2
            ident = data[1] | data[2] << 8
            if ident < len(entries):
                v = entries[ident]
                name = f"{v.entry.group}\0{v.entry.name}\0".encode()
                self._send(port, 0, bytes([2, data[1], data[2], v.type_id]) + name)

    # ---- param ----

    def _handle_param(self, channel: int, data: bytes) -> None:
        if channel == 0:
            self._toc(PORT_PARAM, self._params, data, log=False)
            return
        if channel == 3:
            self._handle_param_misc(data)
            return
        if channel not in (1, 2) or len(data) < 2:
            return
        ident = data[0] | data[1] << 8
        if ident >= len(self._params):
            return
        var = self._params[ident]
        if channel == 2:  # write: the new value, then the value as stored (echo)
            size = struct.calcsize(var.fmt)
            if len(data) < 2 + size or var.read_only:
                return  # param_logic.c: a write to a read-only param gets no answer
            var.set(struct.unpack(var.fmt, data[2 : 2 + size])[0])
            self._send(PORT_PARAM, 2, data[:2] + var.packed())
        else:
            self._send(PORT_PARAM, 1, data[:2] + b"\x00" + var.packed())

    def _handle_param_misc(self, data: bytes) -> None:
        """The misc channel: set by name, the extended type, the default value and the
        persistent store (in memory: it lasts as long as the fake), as param_logic.c
        answers them (v2 forms)."""
        if data[:1] == bytes([MISC_SETBYNAME]):
            self._set_by_name(data)
            return
        if len(data) < 3:
            return
        cmd, ident, head = data[0], data[1] | data[2] << 8, data[:3]
        var = self._params[ident] if ident < len(self._params) else None
        if cmd == MISC_GET_DEFAULT_VALUE_V2:
            if var is None or var.read_only:  # read-only params have no default
                self._send(PORT_PARAM, 3, head + bytes([ENOENT]))
            else:
                self._send(PORT_PARAM, 3, head + b"\x00" + _pack(var.fmt, var.default))
        elif cmd == MISC_GET_EXTENDED_TYPE_V2:
            if var is None or not var.persistent:
                self._send(PORT_PARAM, 3, head + bytes([ENOENT]))
            else:
                self._send(PORT_PARAM, 3, head + bytes([0, EXTENDED_PERSISTENT]))
        elif cmd == MISC_PERSISTENT_GET_STATE:
            if var is None:
                self._send(PORT_PARAM, 3, head + bytes([ENOENT]))
            elif var.stored is None:
                self._send(PORT_PARAM, 3, head + b"\x00" + _pack(var.fmt, var.default))
            else:
                self._send(PORT_PARAM, 3, head + b"\x01" + _pack(var.fmt, var.default) + var.stored)
        elif cmd == MISC_PERSISTENT_STORE:
            ok = var is not None and var.persistent
            if ok:
                var.stored = var.packed()  # type: ignore[union-attr]
            self._send(PORT_PARAM, 3, head + bytes([0 if ok else ENOENT]))
        elif cmd == MISC_PERSISTENT_CLEAR:
            ok = var is not None and var.stored is not None
            if ok:
                var.stored = None  # type: ignore[union-attr]
            self._send(PORT_PARAM, 3, head + bytes([0 if ok else ENOENT]))

    def _set_by_name(self, data: bytes) -> None:
        """``paramSetByName``: group, name (NUL-terminated), type byte, value; answered
        with the names and an error byte (0, ENOENT, EINVAL for another type, EACCES if
        read-only)."""
        parts = data[1:].split(b"\0", 2)
        if len(parts) < 3 or not parts[2]:
            return
        group, name, rest = parts[0].decode(errors="replace"), parts[1].decode("latin-1"), parts[2]
        var = next(
            (v for v in self._params if (v.entry.group, v.entry.name) == (group, name)), None
        )
        if var is None:
            err = ENOENT
        elif rest[0] != var.type_id & ~(PARAM_RONLY | PARAM_EXTENDED):
            err = EINVAL
        elif var.read_only:
            err = EACCES
        elif len(rest) < 1 + struct.calcsize(var.fmt):
            return
        else:
            var.set(struct.unpack(var.fmt, rest[1 : 1 + struct.calcsize(var.fmt)])[0])
            err = 0
        head = data[: 1 + len(parts[0]) + 1 + len(parts[1]) + 1]
        self._send(PORT_PARAM, 3, head + bytes([err]))

    # ---- log ----

    def _handle_log(self, channel: int, data: bytes) -> None:
        if channel == 0:
            self._toc(PORT_LOG, self._logs, data, log=True)
            return
        if channel != 1 or not data:
            return
        cmd = data[0]
        ident = data[1] if len(data) > 1 else 0
        err = 0
        block: _LogBlock | None
        if cmd in (6, 7):  # create / append v2: (fetch byte, id u16)*
            if cmd == 6 and ident in self._blocks:
                err = 17  # EEXIST
            elif cmd == 7 and ident not in self._blocks:
                err = 2  # ENOENT
            else:
                block = self._blocks.setdefault(ident, _LogBlock())
                items = []
                body = data[2:]
                for k in range(0, len(body) - 2, 3):
                    fetch, var_id = body[k], body[k + 1] | body[k + 2] << 8
                    if var_id >= len(self._logs) or (fetch & 0x0F) not in _LOG_FETCH:
                        err = 2
                        break
                    items.append((self._logs[var_id], _LOG_FETCH[fetch & 0x0F]))
                size = sum(struct.calcsize(f) for _, f in block.items + items)
                if not err and size > 26:
                    err = 7  # E2BIG
                if err and cmd == 6:
                    del self._blocks[ident]
                elif not err:
                    block.items.extend(items)
        elif cmd == 3:  # start: period in 10 ms units
            block = self._blocks.get(ident)
            if block is None or len(data) < 3 or data[2] == 0:
                err = 2
            else:
                block.period_s = data[2] / 100.0
                block.next_s = self.now_s()
        elif cmd == 4:  # stop
            if ident in self._blocks:
                self._blocks[ident].next_s = math.inf
            else:
                err = 2
        elif cmd == 2:  # delete
            err = 0 if self._blocks.pop(ident, None) is not None else 2
        elif cmd == 5:  # reset
            self._blocks.clear()
            ident = 0
        else:
            err = 8  # ENOEXEC
        self._send(PORT_LOG, 1, bytes([cmd, ident, err]))

    def _send_log(self, ident: int, block: _LogBlock, now_s: float) -> None:
        ms = int(now_s * 1000.0) & 0xFFFFFF
        payload = bytes([ident, ms & 0xFF, (ms >> 8) & 0xFF, ms >> 16])
        payload += b"".join(var.packed(fmt) for var, fmt in block.items)
        self._send(PORT_LOG, 2, payload)


def main(argv: list[str] | None = None) -> int:
    """``python -m safeyaw.cf.fake``: serve until interrupted."""
    p = argparse.ArgumentParser(
        prog="python -m safeyaw.cf.fake", description=__doc__.split("\n")[0]
    )
    p.add_argument("--port", type=int, default=19850, help="UDP port (default 19850)")
    p.add_argument("--no-app", action="store_true", help="a Crazyflie without the safeyaw app")
    p.add_argument("--hover", type=float, nargs=3, default=(0.0, 0.0, 1.0), metavar=("X", "Y", "Z"))
    p.add_argument("--yaw-deg", type=float, default=0.0)
    p.add_argument("--on-ground", action="store_true", help="motors stopped: replays run")
    p.add_argument(
        "--deck",
        action="append",
        default=[],
        choices=sorted(DECKS),
        metavar="NAME",
        help="a deck whose presence param reads 1 (repeatable; e.g. bcFlow2)",
    )
    args = p.parse_args(argv)
    flight = ScriptedFlight(
        tuple(args.hover), math.radians(args.yaw_deg), flying=not args.on_ground
    )
    fake = FakeCrazyflie(args.port, with_app=not args.no_app, flight=flight, decks=args.deck)
    with fake:
        decks = ", ".join(args.deck) or "none"
        print(
            f"fake Crazyflie at {fake.uri} (app: {not args.no_app}, decks: {decks}); Ctrl-C to stop"
        )
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            pass
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
