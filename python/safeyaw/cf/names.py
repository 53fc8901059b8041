"""Param and log names of the Crazyflie app (``firmware/app/src/safeyaw_app.c``).

One Python source of truth for the host tools and the udp fake:
``tests/test_cf_names.py`` parses the adapter and checks that :data:`APP_PARAMS` and
:data:`APP_LOGS` list exactly its ``PARAM_ADD`` / ``LOG_ADD`` entries, in order, with
the same types and the same target fields. :data:`FIRMWARE_PARAMS` and
:data:`FIRMWARE_LOGS` are the few crazyflie-firmware names the tools use (they exist
with or without the app): the standard entries that cfclient and common scripts read,
each :class:`FirmwareEntry` naming the crazyflie-firmware file that defines it
(``tests/test_cf_firmware_names.py`` greps a checkout for every one when
``CRAZYFLIE_BASE`` is set).
"""

from __future__ import annotations

from typing import NamedTuple

__all__ = [
    "APP_LOGS",
    "APP_PARAMS",
    "CONTROLLER_OOT",
    "DECKS",
    "FIRMWARE_LOGS",
    "FIRMWARE_PARAMS",
    "PID_GAINS",
    "POSE_LOGS",
    "Entry",
    "FirmwareEntry",
    "full_name",
    "read",
    "resolve",
]

#: ``stabilizer.controller`` value that selects ``controllerOutOfTree`` (the app).
CONTROLLER_OOT = 6


class Entry(NamedTuple):
    """One PARAM or LOG entry: group, name, C macro type, target field in the adapter."""

    group: str
    name: str
    ctype: str
    address: str


class FirmwareEntry(NamedTuple):
    """One crazyflie-firmware PARAM or LOG entry that the udp fake serves.

    ``ctype`` is the firmware's macro type with its flags as written there (e.g.
    ``PARAM_UINT8 | PARAM_RONLY``), ``address`` the fake's field that holds the value
    (``firmware.*``, see :class:`safeyaw.cf.fake.FirmwareState`) and ``source`` the
    firmware file (relative to a crazyflie-firmware checkout) whose
    ``PARAM_GROUP_START`` / ``LOG_GROUP_START`` block defines it.
    """

    group: str
    name: str
    ctype: str
    address: str
    source: str


def full_name(entry: Entry | FirmwareEntry) -> str:
    """``group.name`` as cflib spells it."""
    return f"{entry.group}.{entry.name}"


def resolve(root: dict[str, object], address: str) -> tuple[object, str | int]:
    """(container, key) of an adapter address such as ``g_app.ctl.user.h_diag[0]`` in
    ``root`` (name of the static -> object with the same fields, e.g. cffi structs)."""
    parts = address.replace("]", "").replace("[", ".").split(".")
    obj = root[parts[0]]
    for part in parts[1:-1]:
        obj = obj[int(part)] if part.isdigit() else getattr(obj, part)  # type: ignore[index]
    last = parts[-1]
    return obj, int(last) if last.isdigit() else last


def read(root: dict[str, object], address: str) -> object:
    """The value at an adapter address (see :func:`resolve`)."""
    obj, key = resolve(root, address)
    return obj[key] if isinstance(key, int) else getattr(obj, key)  # type: ignore[index]


def _entries(kind: str, group: str, rows: list[tuple[str, str, str]]) -> list[Entry]:
    return [Entry(group, name, f"{kind}_{ctype}", address) for name, ctype, address in rows]


_U = "g_app.ctl.user."
APP_PARAMS: tuple[Entry, ...] = tuple(
    _entries(
        "PARAM",
        "syYaw",
        [
            ("method", "INT32", _U + "yaw_method"),
            ("alphaObs", "FLOAT", _U + "perception.alpha_obs"),
            ("gamma", "FLOAT", _U + "perception.gamma"),
            ("betaObs", "FLOAT", _U + "perception.beta_obs"),
            ("lambda", "FLOAT", _U + "perception.lambda_per_s"),
            ("sigma", "FLOAT", _U + "perception.sensor.half_fov_rad"),
            ("kappa", "FLOAT", _U + "perception.sensor.kappa_rad"),
            ("rho", "FLOAT", _U + "perception.sensor.range_m"),
            ("quality", "INT32", _U + "perception.sensor.quality"),
            ("epsilon", "FLOAT", _U + "perception.search.penalty"),
            ("increment", "FLOAT", _U + "perception.search.increment_rad"),
            ("hStep", "FLOAT", _U + "perception.search.h_step_rad"),
            ("maxCand", "INT32", _U + "perception.search.max_candidates"),
            ("fixedYaw", "FLOAT", _U + "fixed_yaw_rad"),
            ("laMinSpeed", "FLOAT", _U + "look_ahead_min_speed_m_s"),
            ("shape", "INT32", _U + "yaw_shaping"),
            ("rateMax", "FLOAT", _U + "yaw_rate_max_rad_s"),
            ("accMax", "FLOAT", _U + "yaw_accel_max_rad_s2"),
            ("exploreV", "FLOAT", _U + "explore_speed_m_s"),
            ("exploreR", "FLOAT", _U + "explore_radius_m"),
        ],
    )
    + _entries(
        "PARAM",
        "syQp",
        [
            ("filter", "INT32", _U + "safety_filter"),
            ("zeta", "FLOAT", _U + "cbf_zeta"),
            ("omegaN", "FLOAT", _U + "cbf_omega_n_rad_s"),
            ("reversal", "INT32", _U + "cbf_reversal"),
            ("floor", "INT32", _U + "cbf_floor"),
            ("floorZ", "FLOAT", _U + "cbf_floor_m"),
            ("safetyFactor", "FLOAT", _U + "safety_factor"),
            ("uavRadius", "FLOAT", _U + "uav_radius_m"),
            ("hX", "FLOAT", _U + "h_diag[0]"),
            ("hY", "FLOAT", _U + "h_diag[1]"),
            ("hZ", "FLOAT", _U + "h_diag[2]"),
            ("xi", "FLOAT", _U + "xi"),
            ("clfRate", "FLOAT", _U + "clf.rate_per_s"),
            ("maxIter", "INT32", _U + "qp.max_iter"),
            ("muMinX", "FLOAT", _U + "mu_min_m_s2[0]"),
            ("muMinY", "FLOAT", _U + "mu_min_m_s2[1]"),
            ("muMinZ", "FLOAT", _U + "mu_min_m_s2[2]"),
            ("muMaxX", "FLOAT", _U + "mu_max_m_s2[0]"),
            ("muMaxY", "FLOAT", _U + "mu_max_m_s2[1]"),
            ("muMaxZ", "FLOAT", _U + "mu_max_m_s2[2]"),
        ],
    )
    + _entries(
        "PARAM",
        "syCtl",
        [
            ("mass", "FLOAT", _U + "thrust.mass_kg"),
            ("tiltMax", "FLOAT", _U + "thrust.tilt_max_rad"),
            ("kq", "FLOAT", _U + "attitude.k_q_per_s2"),
            ("kw", "FLOAT", _U + "attitude.k_w_per_s"),
            ("kqYaw", "FLOAT", _U + "attitude.k_q_yaw_per_s2"),
            ("kwYaw", "FLOAT", _U + "attitude.k_w_yaw_per_s"),
            ("telemMs", "UINT16", "g_app.cfg.telemetry_ms"),
            ("trkTimeout", "FLOAT", "g_app.cfg.track_timeout_s"),
        ],
    )
)

_D = "g_app.diag."
APP_LOGS: tuple[Entry, ...] = tuple(
    _entries(
        "LOG",
        "syYaw",
        [
            ("psiD", "FLOAT", _D + "psi_d_rad"),
            ("psiCmd", "FLOAT", _D + "psi_cmd_rad"),
            ("gammaMax", "FLOAT", _D + "gamma_max"),
        ],
    )
    + _entries(
        "LOG",
        "syQp",
        [
            ("status", "INT32", _D + "qp_status"),
            ("delta", "FLOAT", _D + "delta"),
            ("minH", "FLOAT", _D + "min_h_m_s2"),
            ("relax", "FLOAT", _D + "cbf_relax"),
            ("iters", "INT32", _D + "qp_iterations"),
            ("nTracks", "INT32", _D + "n_tracks"),
        ],
    )
    + _entries(
        "LOG",
        "syTime",
        [
            ("us", "UINT32", _D + "us"),
            ("usP50", "UINT32", _D + "us_p50"),
            ("usP99", "UINT32", _D + "us_p99"),
            ("usMax", "UINT32", _D + "us_max"),
            ("cyc", "UINT32", _D + "cycles"),
            ("cycP50", "UINT32", _D + "cyc_p50"),
            ("cycP99", "UINT32", _D + "cyc_p99"),
            ("cycMax", "UINT32", _D + "cyc_max"),
        ],
    )
    + _entries(
        "LOG",
        "syApp",
        [
            ("status", "INT32", _D + "status"),
            ("stepErr", "UINT32", _D + "step_err"),
            ("paramRej", "UINT32", _D + "param_rej"),
            ("lockMiss", "UINT32", _D + "lock_miss"),
            ("rxOk", "UINT32", _D + "rx_ok"),
            ("rxBad", "UINT32", _D + "rx_bad"),
            ("accZ", "FLOAT", _D + "acc_z_m_s2"),
        ],
    )
)

# ---- crazyflie-firmware names (read from crazyflie-firmware 2026.08; facts, not code) ----

_RO = " | PARAM_RONLY"
_STAB = "src/modules/src/stabilizer.c"
_SUP = "src/modules/src/supervisor.c"
_DECK = "src/deck/drivers/src/"


def _fw(
    kind: str, group: str, source: str, rows: list[tuple[str, str, str]]
) -> list[FirmwareEntry]:
    return [
        FirmwareEntry(group, name, f"{kind}_{ctype}", f"firmware.{address}", source)
        for name, ctype, address in rows
    ]


#: Deck presence params (``deck.*``, ``PARAM_UINT8 | PARAM_RONLY``, 1 when the deck's
#: driver initialised) and the driver file of each: every deck driver a default cf2
#: build compiles (Kconfig ``default y``) plus ``bcZRanger`` (Z-ranger V1, ``default n``
#: since the deck is discontinued), which cfclient's flight tab reads unconditionally.
DECKS: dict[str, str] = {
    "bcActiveMarker": "activeMarkerDeck.c",
    "bcAI": "aideck.c",
    "bcBuzzer": "buzzdeck.c",
    "bcCam": "bccam_deck.c",
    "bcColorLedBot": "color_led_deck.c",
    "bcColorLedTop": "color_led_deck.c",
    "bcDWM1000": "locodeck.c",
    "bcFlow": "flowdeck_v1v2.c",
    "bcFlow2": "flowdeck_v1v2.c",
    "bcLedRing": "ledring12.c",
    "bcLighthouse4": "lighthouse.c",
    "bcLoco": "locodeck.c",
    "bcMultiranger": "multiranger.c",
    "bcOA": "oa.c",
    "bcUSD": "usddeck.c",
    "bcZRanger": "zranger.c",
    "bcZRanger2": "zranger2.c",
}

FIRMWARE_PARAMS: tuple[FirmwareEntry, ...] = tuple(
    _fw(
        "PARAM",
        "stabilizer",
        _STAB,
        [("estimator", "UINT8", "estimator"), ("controller", "UINT8", "controller")],
    )
    + [
        FirmwareEntry("deck", name, "PARAM_UINT8" + _RO, f"firmware.deck.{name}", _DECK + src)
        for name, src in DECKS.items()
    ]
    + _fw(
        "PARAM",
        "firmware",
        "src/utils/src/version.vtpl",
        [
            ("revision0", "UINT32" + _RO, "revision0"),
            ("revision1", "UINT16" + _RO, "revision1"),
            ("modified", "UINT8" + _RO, "modified"),
        ],
    )
    + _fw(
        "PARAM",
        "imu_sensors",
        "src/hal/src/sensors_bmi088_bmp3xx.c",
        [("BMP3XX", "UINT8" + _RO, "baro_present")],
    )
    + _fw(
        "PARAM",
        "system",
        "src/modules/src/system.c",
        [("selftestPassed", "INT8" + _RO, "selftest"), ("assertInfo", "UINT8", "assert_info")],
    )
    + _fw("PARAM", "system", "src/modules/src/sysload.c", [("taskDump", "UINT8", "task_dump")])
    + _fw("PARAM", "system", "src/hal/src/storage.c", [("storageStats", "UINT8", "storage_stats")])
    + _fw(
        "PARAM",
        "health",
        "src/modules/src/health.c",
        [("startPropTest", "UINT8", "prop_test"), ("startBatTest", "UINT8", "bat_test")],
    )
    + _fw(
        "PARAM", "commander", "src/modules/src/commander.c", [("enHighLevel", "UINT8", "hl_enable")]
    )
    + _fw(
        "PARAM",
        "flightmode",
        "src/modules/src/crtp_commander_rpyt.c",
        [("althold", "UINT8", "alt_hold")],
    )
)

#: PID gains (``PARAM_FLOAT | PARAM_PERSISTENT``) that cfclient's Tuning tab binds,
#: with the firmware's defaults (``platform_defaults_cf2.h``): group -> (source file,
#: [(name, default)]); ``posCtlPid.thrustBase`` is ``PARAM_UINT16 | PARAM_PERSISTENT``.
_PID_SRC = "src/modules/src/controller/"
_KS = ("kp", "ki", "kd", "kff")
PID_GAINS: dict[str, tuple[str, list[tuple[str, float]]]] = {
    "pid_rate": (
        _PID_SRC + "attitude_pid_controller.c",
        [(f"{a}_{k}", v) for a, vs in (("roll", (250.0, 500.0, 2.5, 0.0)),
         ("pitch", (250.0, 500.0, 2.5, 0.0)), ("yaw", (120.0, 16.7, 0.0, 0.0)))
         for k, v in zip(_KS, vs, strict=True)],
    ),
    "pid_attitude": (
        _PID_SRC + "attitude_pid_controller.c",
        [(f"{a}_{k}", v) for a, vs in (("roll", (6.0, 3.0, 0.0, 0.0)),
         ("pitch", (6.0, 3.0, 0.0, 0.0)), ("yaw", (6.0, 1.0, 0.35, 0.0)))
         for k, v in zip(_KS, vs, strict=True)],
    ),
    "velCtlPid": (
        _PID_SRC + "position_controller_pid.c",
        [(f"v{a}{k}", v) for a, vs in (("x", (25.0, 1.0, 0.0, 0.0)),
         ("y", (25.0, 1.0, 0.0, 0.0)), ("z", (25.0, 15.0, 0.0, 0.0)))
         for k, v in zip(("Kp", "Ki", "Kd", "KFF"), vs, strict=True)],
    ),
    "posCtlPid": (
        _PID_SRC + "position_controller_pid.c",
        [(f"{a}{k}", v) for a, vs in (("x", (2.0, 0.0, 0.0, 0.0)),
         ("y", (2.0, 0.0, 0.0, 0.0)), ("z", (2.0, 0.5, 0.0, 0.0)))
         for k, v in zip(("Kp", "Ki", "Kd", "Kff"), vs, strict=True)]
        + [("thrustBase", 36000.0)],
    ),
}  # fmt: skip

FIRMWARE_PARAMS += tuple(
    FirmwareEntry(
        group,
        name,
        ("PARAM_UINT16" if name == "thrustBase" else "PARAM_FLOAT") + " | PARAM_PERSISTENT",
        f"firmware.{group}.{name}",
        source,
    )
    for group, (source, rows) in PID_GAINS.items()
    for name, _ in rows
)

#: The pose the mixed-reality tool reads: position [m], yaw [deg] (state_t units).
POSE_LOGS: tuple[FirmwareEntry, ...] = tuple(
    _fw(
        "LOG",
        "stateEstimate",
        _STAB,
        [("x", "FLOAT", "x_m"), ("y", "FLOAT", "y_m"), ("z", "FLOAT", "z_m")],
    )
    + _fw("LOG", "stateEstimate", _STAB, [("yaw", "FLOAT", "yaw_deg")])
)

_XYZ = ("x", "y", "z")
FIRMWARE_LOGS: tuple[FirmwareEntry, ...] = tuple(
    _fw(
        "LOG",
        "stabilizer",
        _STAB,
        [
            ("roll", "FLOAT", "roll_deg"),
            ("pitch", "FLOAT", "pitch_deg"),
            ("yaw", "FLOAT", "yaw_deg"),
            ("thrust", "FLOAT", "control_thrust"),
        ],
    )
    + list(POSE_LOGS[:3])
    + _fw(
        "LOG",
        "stateEstimate",
        _STAB,
        [(f"v{a}", "FLOAT", f"v_m_s[{i}]") for i, a in enumerate(_XYZ)],
    )
    + _fw(
        "LOG", "stateEstimate", _STAB, [(f"a{a}", "FLOAT", f"a_g[{i}]") for i, a in enumerate(_XYZ)]
    )
    + _fw(
        "LOG",
        "stateEstimate",
        _STAB,
        [("roll", "FLOAT", "roll_deg"), ("pitch", "FLOAT", "pitch_deg")],
    )
    + list(POSE_LOGS[3:])
    + _fw(
        "LOG",
        "stateEstimate",
        _STAB,
        [(f"q{a}", "FLOAT", f"q_xyzw[{i}]") for i, a in enumerate(("x", "y", "z", "w"))],
    )
    + _fw("LOG", "acc", _STAB, [(a, "FLOAT", f"acc_g[{i}]") for i, a in enumerate(_XYZ)])
    + _fw("LOG", "gyro", _STAB, [(a, "FLOAT", f"gyro_deg_s[{i}]") for i, a in enumerate(_XYZ)])
    + _fw(
        "LOG",
        "controller",
        "src/modules/src/controller/controller_pid.c",
        [(f"{a}", "FLOAT", f"pid_att_deg[{i}]") for i, a in enumerate(("roll", "pitch", "yaw"))]
        + [
            (f"{a}Rate", "FLOAT", f"pid_rate_deg_s[{i}]")
            for i, a in enumerate(("roll", "pitch", "yaw"))
        ],
    )
    + _fw(
        "LOG",
        "posCtl",
        "src/modules/src/controller/position_controller_pid.c",
        [(f"targetV{a.upper()}", "FLOAT", f"pid_target_v_m_s[{i}]") for i, a in enumerate(_XYZ)]
        + [(f"target{a.upper()}", "FLOAT", f"pid_target_m[{i}]") for i, a in enumerate(_XYZ)],
    )
    + _fw(
        "LOG",
        "motor",
        "src/drivers/src/motors.c",
        [(f"m{i + 1}", "UINT16", f"motor[{i}]") for i in range(4)],
    )
    + _fw(
        "LOG",
        "pm",
        "src/hal/src/pm_stm32f4.c",
        [
            ("vbat", "FLOAT", "vbat_v"),
            ("vbatMV", "UINT16", "vbat_mv"),
            ("state", "INT8", "pm_state"),
        ],
    )
    + _fw("LOG", "radio", "src/hal/src/radiolink.c", [("rssi", "UINT8", "rssi")])
    + _fw(
        "LOG",
        "sys",
        _SUP,
        [
            ("canfly", "UINT8", "can_fly"),
            ("isFlying", "UINT8", "is_flying"),
            ("isTumbled", "UINT8", "is_tumbled"),
        ],
    )
    + _fw("LOG", "supervisor", _SUP, [("info", "UINT16", "supervisor_info")])
)
