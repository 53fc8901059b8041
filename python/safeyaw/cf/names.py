"""Param and log names of the Crazyflie app (``firmware/app/src/safeyaw_app.c``).

One Python source of truth for the host tools and the udp fake:
``tests/test_cf_names.py`` parses the adapter and checks that :data:`APP_PARAMS` and
:data:`APP_LOGS` list exactly its ``PARAM_ADD`` / ``LOG_ADD`` entries, in order, with
the same types and the same target fields. :data:`FIRMWARE_PARAMS` and
:data:`FIRMWARE_LOGS` are the few crazyflie-firmware names the tools use (they exist
with or without the app).
"""

from __future__ import annotations

from typing import NamedTuple

__all__ = [
    "APP_LOGS",
    "APP_PARAMS",
    "CONTROLLER_OOT",
    "FIRMWARE_LOGS",
    "FIRMWARE_PARAMS",
    "POSE_LOGS",
    "Entry",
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


def full_name(entry: Entry) -> str:
    """``group.name`` as cflib spells it."""
    return f"{entry.group}.{entry.name}"


def resolve(root: dict[str, object], address: str) -> tuple[object, str | int]:
    """(container, key) of an adapter address such as ``g_ctl.user.h_diag[0]`` in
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


_U = "g_ctl.user."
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
        ],
    )
    + _entries(
        "PARAM",
        "syQp",
        [
            ("filter", "INT32", _U + "safety_filter"),
            ("zeta", "FLOAT", _U + "cbf_zeta"),
            ("omegaN", "FLOAT", _U + "cbf_omega_n_rad_s"),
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
            ("telemMs", "UINT16", "g_cfg.telemetry_ms"),
            ("trkTimeout", "FLOAT", "g_cfg.track_timeout_s"),
        ],
    )
)

_D = "g_diag."
APP_LOGS: tuple[Entry, ...] = tuple(
    _entries(
        "LOG",
        "syYaw",
        [("psiD", "FLOAT", _D + "psi_d_rad"), ("gammaMax", "FLOAT", _D + "gamma_max")],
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

# crazyflie-firmware names (stabilizer.c, estimator state logs); the address is a label.
FIRMWARE_PARAMS: tuple[Entry, ...] = (
    Entry("stabilizer", "controller", "PARAM_UINT8", "firmware.controller"),
)
#: The pose the mixed-reality tool reads: position [m], yaw [deg] (state_t units).
POSE_LOGS: tuple[Entry, ...] = (
    Entry("stateEstimate", "x", "LOG_FLOAT", "firmware.x_m"),
    Entry("stateEstimate", "y", "LOG_FLOAT", "firmware.y_m"),
    Entry("stateEstimate", "z", "LOG_FLOAT", "firmware.z_m"),
    Entry("stateEstimate", "yaw", "LOG_FLOAT", "firmware.yaw_deg"),
)
FIRMWARE_LOGS: tuple[Entry, ...] = POSE_LOGS
