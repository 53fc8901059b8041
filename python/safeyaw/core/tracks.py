"""Obstacle-track table backed by the float32 C core (``firmware/core/src/tracks.c``).

The filter, the prediction and the timeout are documented in
``firmware/core/include/safeyaw/tracks.h``:

- first sighting: the position is taken, the velocity is the measured one or 0;
- a detection with a measured velocity sets position and velocity;
- position-only sightings closer than ``min_dt_s`` (or at the same time) move the
  position by ``gain_pos`` of the error and keep the velocity;
- the second position-only sighting of a track without velocity starts it from two
  points, ``v = (z - x) / dt``;
- later ones run an alpha-beta filter, ``x_p = x + v dt``, ``e = z - x_p``,
  ``x = x_p + gain_pos e``, ``v += gain_vel e / dt``;
- the speed is capped at ``max_speed_m_s`` (status ``CLAMPED``);
- prediction at ``t``: ``tau = t - last_seen``, ``x + v tau``, ``v``; tracks with
  ``tau > timeout_s`` are left out and freed at the next update.

With ``filter="kalman"`` the velocity comes from a constant-velocity Kalman filter per
axis with a manoeuvre test instead (``tracks.h``; derivation and parameters in
``docs/tracks.md``; the float64 reference is :mod:`safeyaw.reference.tracks`).

Inputs are rounded to float32. Negative C statuses raise :class:`safeyaw.SafeyawError`
(a ``ValueError``); shape and finiteness errors raise ``ValueError`` naming the
parameter before the C core is called.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from safeyaw.core._ffi import check, ffi, lib
from safeyaw.errors import Status

__all__ = ["MAX_TRACKS", "ObstacleSet", "Track", "Tracks", "TracksParams"]

MAX_TRACKS = 32  # SY_MAX_OBSTACLES in firmware/core/include/safeyaw/config.h
TRACK_ID_MAX = 65535  # SY_TRACK_ID_MAX
TIME_MAX_S = 1.0e6  # SY_TRACK_TIME_MAX_S
TIMEOUT_MAX_S = 1.0e4  # SY_TRACK_TIMEOUT_MAX_S
SPEED_MAX_MPS = 1.0e3  # SY_TRACK_SPEED_MAX_MPS
SPEED_MIN_MPS = 1.0e-3  # SY_TRACK_SPEED_MIN_MPS
MEAS_STD_MIN_M = 1.0e-4  # SY_TRACK_MEAS_STD_MIN_M
ACCEL_MAX_MPS2 = 1.0e3  # SY_TRACK_ACCEL_MAX_MPS2
GATE_MAX = 1.0e6  # SY_TRACK_GATE_MAX
#: Names of ``filter`` and their ``sy_track_filter_t`` values.
FILTERS = {"alpha-beta": 0, "kalman": 1}


def _finite(name: str, value: object) -> float:
    try:
        x = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(x):
        raise ValueError(f"{name} must be finite, got {x!r}")
    return x


def _vec3(name: str, values: object) -> np.ndarray:
    arr = np.asarray(values, dtype=float)
    if arr.shape != (3,):
        raise ValueError(f"{name} must have shape (3,), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite (no NaN or inf)")
    return arr


@dataclass(frozen=True)
class TracksParams:
    """Parameters of the track table (``sy_tracks_params_t``).

    Parameters
    ----------
    timeout_s : float, s
        Tracks unseen longer than this are dropped, in (0, 1e4].
    gain_pos : float
        Alpha-beta position gain, in (0, 1].
    gain_vel : float
        Alpha-beta velocity gain, in [0, 4 - 2 gain_pos) (the stable range).
    min_dt_s : float, s
        Sightings closer than this do not update the velocity, in [0, 1].
    max_speed_m_s : float, m/s
        Cap of the estimated speed, in [1e-3, 1e3]; with the Kalman filter also the velocity
        std of a new track and of a re-opened one (any speed up to the cap).
    filter : {"alpha-beta", "kalman"}
        The velocity estimator.
    accel_std_m_s2 : float, m/s^2
        Kalman: std of the obstacles' acceleration between manoeuvres, in [0, 1e3].
    meas_std_m : float, m
        Kalman: std of a detected position, in [1e-4, 1].
    gate_nis : float
        Kalman: manoeuvre threshold on the normalised innovation squared of the three
        axes, in (0, 1e6] (11.34: the 99 % point of chi-square with 3 degrees of freedom).
    """

    timeout_s: float = 1.0
    gain_pos: float = 0.7
    gain_vel: float = 0.35
    min_dt_s: float = 1.0e-3
    max_speed_m_s: float = 10.0
    filter: str = "kalman"
    accel_std_m_s2: float = 0.25
    meas_std_m: float = 0.02
    gate_nis: float = 11.34

    _FLOATS = (
        "timeout_s", "gain_pos", "gain_vel", "min_dt_s", "max_speed_m_s", "accel_std_m_s2",
        "meas_std_m", "gate_nis",
    )  # fmt: skip

    def __post_init__(self) -> None:
        if self.filter not in FILTERS:
            raise ValueError(f"filter must be one of {list(FILTERS)}, got {self.filter!r}")
        for name in self._FLOATS:
            object.__setattr__(self, name, _finite(name, getattr(self, name)))
        if not 0.0 < self.timeout_s <= TIMEOUT_MAX_S:
            raise ValueError(f"timeout_s must be in (0, {TIMEOUT_MAX_S:g}] s, got {self.timeout_s}")
        if not 0.0 < self.gain_pos <= 1.0:
            raise ValueError(f"gain_pos must be in (0, 1], got {self.gain_pos}")
        if not 0.0 <= self.gain_vel < 4.0 - 2.0 * self.gain_pos:
            raise ValueError(
                f"gain_vel must be in [0, 4 - 2 gain_pos) = [0, {4.0 - 2.0 * self.gain_pos:g}), "
                f"got {self.gain_vel}"
            )
        if not 0.0 <= self.min_dt_s <= 1.0:
            raise ValueError(f"min_dt_s must be in [0, 1] s, got {self.min_dt_s}")
        if not SPEED_MIN_MPS <= self.max_speed_m_s <= SPEED_MAX_MPS:
            raise ValueError(
                f"max_speed_m_s must be in [{SPEED_MIN_MPS:g}, {SPEED_MAX_MPS:g}] m/s, "
                f"got {self.max_speed_m_s}"
            )
        if not 0.0 <= self.accel_std_m_s2 <= ACCEL_MAX_MPS2:
            raise ValueError(
                f"accel_std_m_s2 must be in [0, {ACCEL_MAX_MPS2:g}] m/s^2, "
                f"got {self.accel_std_m_s2}"
            )
        if not MEAS_STD_MIN_M <= self.meas_std_m <= 1.0:
            raise ValueError(
                f"meas_std_m must be in [{MEAS_STD_MIN_M:g}, 1] m, got {self.meas_std_m}"
            )
        if not 0.0 < self.gate_nis <= GATE_MAX:
            raise ValueError(f"gate_nis must be in (0, {GATE_MAX:g}], got {self.gate_nis}")

    def _to_c(self, ffi_: object = ffi) -> object:
        """Fill an ``sy_tracks_params_t``."""
        c = ffi_.new("sy_tracks_params_t *")  # type: ignore[attr-defined]
        c.timeout_s = self.timeout_s
        c.gain_pos = self.gain_pos
        c.gain_vel = self.gain_vel
        c.min_dt_s = self.min_dt_s
        c.max_speed_m_s = self.max_speed_m_s
        c.filter = FILTERS[self.filter]
        c.accel_std_m_s2 = self.accel_std_m_s2
        c.meas_std_m = self.meas_std_m
        c.gate_nis = self.gate_nis
        return c


@dataclass(frozen=True)
class Track:
    """One live slot of the table (a snapshot).

    Attributes: ``id``; ``position_m`` (3,) m at ``last_seen_s``; ``velocity_m_s`` (3,) m/s;
    ``accel_m_s2`` (3,) m/s^2 (0 in this version); ``radius_m``; ``last_seen_s``, s;
    ``sightings``; ``has_velocity``; ``slot``; Kalman: ``var_pos_m2``,
    ``cov_pos_vel_m2_s``, ``var_vel_m2_s2`` (3,) per axis and ``manoeuvres``.
    """

    id: int
    position_m: np.ndarray
    velocity_m_s: np.ndarray
    accel_m_s2: np.ndarray
    radius_m: float
    last_seen_s: float
    sightings: int
    has_velocity: bool
    slot: int
    var_pos_m2: np.ndarray
    cov_pos_vel_m2_s: np.ndarray
    var_vel_m2_s2: np.ndarray
    manoeuvres: int


@dataclass(frozen=True)
class ObstacleSet:
    """Live tracks predicted to one time (``sy_obstacle_set_t``), in slot order.

    Attributes
    ----------
    id : (N,) ndarray of int
    position_m : (N, 3) ndarray, m
        Predicted centres r_c = x + v tau.
    velocity_m_s : (N, 3) ndarray, m/s
    accel_m_s2 : (N, 3) ndarray, m/s^2
        Zero in this version (constant-velocity model).
    radius_m : (N,) ndarray, m
    tau_s : (N,) ndarray, s
        Time since last seen, >= 0 (eq. Dissipation).
    position_var_m2 : (N,) ndarray, m^2
        Variance of each predicted centre per axis (Kalman filter; 0 with alpha-beta).
    status : Status
        ``OK`` or ``CLAMPED`` (some track was seen after ``t_s``: tau = 0 for it).
    """

    id: np.ndarray
    position_m: np.ndarray
    velocity_m_s: np.ndarray
    accel_m_s2: np.ndarray
    radius_m: np.ndarray
    tau_s: np.ndarray
    status: Status
    position_var_m2: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def count(self) -> int:
        """Number of obstacles N."""
        return len(self.id)


def obstacle_set_from_c(out: object) -> ObstacleSet:
    """Copy an ``sy_obstacle_set_t`` into an :class:`ObstacleSet` (status OK)."""
    return _set_from_c(out, Status.OK)


def _set_from_c(out: object, status: Status) -> ObstacleSet:
    n = int(out.count)  # type: ignore[attr-defined]

    def mat(field: Any) -> np.ndarray:  # field: a cffi float[n][3]
        return np.array([[field[i][k] for k in range(3)] for i in range(n)], dtype=float).reshape(
            n, 3
        )

    return ObstacleSet(
        id=np.array([out.id[i] for i in range(n)], dtype=int),  # type: ignore[attr-defined]
        position_m=mat(out.position_m),  # type: ignore[attr-defined]
        velocity_m_s=mat(out.velocity_m_s),  # type: ignore[attr-defined]
        accel_m_s2=mat(out.accel_m_s2),  # type: ignore[attr-defined]
        radius_m=np.array([out.radius_m[i] for i in range(n)], dtype=float),  # type: ignore[attr-defined]
        tau_s=np.array([out.tau_s[i] for i in range(n)], dtype=float),  # type: ignore[attr-defined]
        status=status,
        position_var_m2=np.array([out.position_var_m2[i] for i in range(n)], dtype=float),  # type: ignore[attr-defined]
    )


class Tracks:
    """The C obstacle-track table (``sy_tracks_t``), caller-owned memory held here.

    Parameters
    ----------
    params : TracksParams, optional
        Filter and timeout parameters; defaults from ``sy_tracks_params_default``.
    """

    def __init__(self, params: TracksParams | None = None) -> None:
        self.params = TracksParams() if params is None else params
        if not isinstance(self.params, TracksParams):
            raise ValueError(f"params must be a TracksParams, got {type(params).__name__}")
        self._c = ffi.new("sy_tracks_t *")
        check(lib.sy_tracks_init(self._c, self.params._to_c()), "Tracks")

    @property
    def cdata(self) -> object:
        """The underlying ``sy_tracks_t *`` (for ``sy_protocol_apply`` and the controller)."""
        return self._c

    @property
    def count(self) -> int:
        """Valid slots (expired tracks included until the next update frees them)."""
        return int(self._c.count)

    @property
    def now_s(self) -> float:
        """Latest update time [s], -1 before the first update."""
        return float(self._c.now_s)

    def __len__(self) -> int:
        return self.count

    def update(
        self,
        id: int,
        position_m: object,
        radius_m: float,
        t_s: float,
        velocity_m_s: object | None = None,
        now_s: float | None = None,
    ) -> Status:
        """Feed one detection (``sy_tracks_update``).

        Parameters
        ----------
        id : int
            Obstacle id, in [0, 65535].
        position_m : (3,) array_like, m
            Detected centre, world frame, each component within +-1e3 m.
        radius_m : float, m
            Obstacle radius, in [0, 1e3].
        t_s : float, s
            Time of the observation, in [0, now_s].
        velocity_m_s : (3,) array_like, m/s, optional
            Measured velocity; estimated by the filter when omitted.
        now_s : float, s, optional
            Update time (monotonic across updates); defaults to ``t_s``.

        Returns
        -------
        Status
            ``OK`` or ``CLAMPED`` (estimated speed capped at ``max_speed_m_s``).

        Raises
        ------
        SafeyawError
            ``ERR_RANGE`` (id, bounds or time order), ``ERR_COUNT`` (table full).
        """
        if isinstance(id, bool) or not isinstance(id, (int, np.integer)):
            raise ValueError(f"id must be an int, got {id!r}")
        d = ffi.new("sy_detection_t *")
        if not 0 <= int(id) <= TRACK_ID_MAX:
            raise ValueError(f"id must be in [0, {TRACK_ID_MAX}], got {id}")
        d.id = int(id)
        d.position_m = [float(x) for x in _vec3("position_m", position_m)]
        d.radius_m = _finite("radius_m", radius_m)
        d.t_s = _finite("t_s", t_s)
        if velocity_m_s is not None:
            d.velocity_m_s = [float(x) for x in _vec3("velocity_m_s", velocity_m_s)]
            d.has_velocity = 1
        now = d.t_s if now_s is None else _finite("now_s", now_s)
        return check(lib.sy_tracks_update(self._c, d, now), "Tracks.update", f"id {id}")

    def predict(self, t_s: float) -> ObstacleSet:
        """Live tracks predicted to ``t_s`` (``sy_tracks_predict``); see the module notes."""
        t = _finite("t_s", t_s)
        out = ffi.new("sy_obstacle_set_t *")
        status = check(lib.sy_tracks_predict(self._c, t, out), "Tracks.predict", f"t_s {t}")
        return _set_from_c(out, status)

    def remove(self, id: int) -> Status:
        """Free the slot of ``id`` (absent ids are fine: idempotent)."""
        if isinstance(id, bool) or not isinstance(id, (int, np.integer)):
            raise ValueError(f"id must be an int, got {id!r}")
        if not 0 <= int(id) <= TRACK_ID_MAX:
            raise ValueError(f"id must be in [0, {TRACK_ID_MAX}], got {id}")
        return check(lib.sy_tracks_remove(self._c, int(id)), "Tracks.remove")

    def clear(self) -> Status:
        """Free every slot (params and the update clock are kept)."""
        return check(lib.sy_tracks_clear(self._c), "Tracks.clear")

    def is_consistent(self) -> bool:
        """``sy_tracks_check``: counts, ids, finiteness and bounds of the whole table."""
        return bool(lib.sy_tracks_check(self._c))

    def tracks(self) -> list[Track]:
        """Snapshots of the valid slots, in slot order."""
        result = []
        for i in range(MAX_TRACKS):
            tr = self._c.track[i]
            if not tr.valid:
                continue
            result.append(
                Track(
                    id=int(tr.id),
                    position_m=np.array(list(tr.position_m), dtype=float),
                    velocity_m_s=np.array(list(tr.velocity_m_s), dtype=float),
                    accel_m_s2=np.array(list(tr.accel_m_s2), dtype=float),
                    radius_m=float(tr.radius_m),
                    last_seen_s=float(tr.last_seen_s),
                    sightings=int(tr.sightings),
                    has_velocity=bool(tr.has_velocity),
                    slot=i,
                    var_pos_m2=np.array(list(tr.var_pos_m2), dtype=float),
                    cov_pos_vel_m2_s=np.array(list(tr.cov_pos_vel_m2_s), dtype=float),
                    var_vel_m2_s2=np.array(list(tr.var_vel_m2_s2), dtype=float),
                    manoeuvres=int(tr.manoeuvres),
                )
            )
        return result

    def snapshot(self) -> bytes:
        """The raw bytes of the C table (to compare before and after a rejected call)."""
        return bytes(ffi.buffer(self._c))
