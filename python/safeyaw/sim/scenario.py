"""Scenario files: mission profiles of the paper's Section IV as validated, frozen data.

A scenario is a TOML file (``safeyaw/scenarios/infinity.toml``, ``sine.toml``) with the
tables ``[reference]``, ``[obstacles]``, ``[camera]``, ``[tracks]``, ``[safety]``,
``[yaw]``, ``[timing]``, ``[study]`` and an optional ``[vehicle]`` of overrides of
:class:`~safeyaw.sim.crazyflie.CrazyflieParams`. Every key maps to a field of a frozen
dataclass below with the same name (units in the name); unknown keys and bad values
raise :class:`ScenarioError` naming the dotted key and its valid range.

Barrier radius rule
-------------------
The vehicle is enclosed by a sphere of radius r_uav (``vehicle.uav_radius_m`` =
arm + propeller radius = 0.0685 m, see :mod:`safeyaw.sim.crazyflie`); obstacles are
spheres of radius r_obs (``obstacles.radius_m`` = 0.10 m, the paper). Then

- collision distance   D = r_obs + r_uav                      (0.1685 m),
- barrier radius       R = safety_factor * (r_obs + r_uav)    (1.5 x 0.1685 = 0.2528 m),

and a flight is *collision-free* if the centre distance always stays > D (the true
boundaries never touch) and *safe* if it always stays >= R (the safe set of eq.
``SphericalSafeSet``, safety factor included, is never left). The paper says only that
R "accounts for UAV size" and that the factor 1.5 defines the safe set; scaling the sum
(not r_obs alone) keeps the margin proportional to the whole contact distance.

Reference trajectories
----------------------
Both references fly at a fixed altitude. Progress along the path is ``P(t)`` (s of
"path time"), whose rate rises from 0 to 1 over ``ramp_s`` with the smoothstep
3u^2 - 2u^3 and falls back to 0 over the last ``ramp_s``, so the UAV starts and ends at
rest and r_d, v_d, a_d are continuous. Total time = path time + ramp_s.

- infinity (lemniscate of Gerono): phi = 2 pi P / lap_period_s,
  r_d = [cx + A sin(phi), cy + B sin(2 phi), z], ``laps`` laps.
- sine: X = V P, r_d = [x_start + X, cy + A_y sin(2 pi X / wavelength), z], from
  x_start_m to x_end_m at ``speed_m_s`` along x.

r_d, v_d and a_d are analytic (chain rule through P).
"""

from __future__ import annotations

import hashlib
import json
import math
import tomllib
from dataclasses import dataclass, field, fields, replace
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar, TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from safeyaw.sim.camera import Camera
from safeyaw.sim.crazyflie import CrazyflieParams
from safeyaw.sim.obstacles import ObstacleSet, random_obstacles

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

    from safeyaw.core.tracks import TracksParams

__all__ = [
    "PROFILES",
    "CameraConfig",
    "FlightOutcome",
    "InfinityReference",
    "ObstacleConfig",
    "SafetyConfig",
    "Scenario",
    "ScenarioError",
    "SineReference",
    "StudyConfig",
    "TimingConfig",
    "TracksConfig",
    "apply_overrides",
    "flight_outcome",
    "load_scenario",
    "min_distance_no_avoidance",
    "scenario_from_dict",
    "scenario_hash",
    "scenario_to_dict",
    "threat_share",
    "with_vehicle",
]

PROFILES = ("infinity", "sine")


class ScenarioError(ValueError):
    """A bad scenario file, key or value; ``key`` holds the dotted key."""

    def __init__(self, key: str, message: str) -> None:
        self.key = key
        super().__init__(f"{key}: {message}")


# ------------------------------------------------------------------ validation helpers


def _number(section: str, name: str, value: Any, lo: float, hi: float, *, lo_open: bool = False,
            hi_open: bool = False, integer: bool = False) -> float | int:  # fmt: skip
    key = f"{section}.{name}"
    lb = "(" if lo_open else "["
    ub = ")" if hi_open else "]"
    rng = f"{lb}{lo:g}, {hi:g}{ub}"
    if integer:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(key, f"must be an integer in {rng}, got {value!r}")
    elif isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ScenarioError(key, f"must be a number in {rng}, got {value!r}")
    v = value if integer else float(value)
    ok = math.isfinite(v) and (lo < v if lo_open else lo <= v) and (v < hi if hi_open else v <= hi)
    if not ok:
        raise ScenarioError(key, f"must be in {rng}, got {value!r}")
    return v


def _interval(section: str, name: str, value: Any, lo: float, hi: float) -> tuple[float, float]:
    key = f"{section}.{name}"
    if not (isinstance(value, (list, tuple)) and len(value) == 2):
        raise ScenarioError(key, f"must be a pair [min, max] within [{lo:g}, {hi:g}] m")
    a = _number(section, name, value[0], lo, hi)
    b = _number(section, name, value[1], lo, hi)
    if not a < b:
        raise ScenarioError(key, f"must have min < max, got {list(value)!r}")
    return (a, b)


class _Section:
    """Mixin: validates fields from the class's ``_SPEC`` {name: (lo, hi, options)}."""

    _SECTION: ClassVar[str] = ""
    _SPEC: ClassVar[dict[str, tuple[Any, ...]]] = {}

    def __post_init__(self) -> None:
        for name, spec in self._SPEC.items():
            value = getattr(self, name)
            kind = spec[0]
            v: object
            if kind == "interval":
                v = _interval(self._SECTION, name, value, spec[1], spec[2])
            elif kind == "choice":
                if value not in spec[1]:
                    raise ScenarioError(
                        f"{self._SECTION}.{name}", f"must be one of {list(spec[1])}, got {value!r}"
                    )
                v = value
            elif kind == "bool":
                if not isinstance(value, bool):
                    raise ScenarioError(
                        f"{self._SECTION}.{name}", f"must be true or false, got {value!r}"
                    )
                v = value
            elif kind == "str":
                if not isinstance(value, str):
                    raise ScenarioError(
                        f"{self._SECTION}.{name}", f"must be a string, got {value!r}"
                    )
                v = value
            else:
                lo, hi = spec[1], spec[2]
                opts = spec[3] if len(spec) > 3 else {}
                v = _number(self._SECTION, name, value, lo, hi, integer=(kind == "int"), **opts)
            object.__setattr__(self, name, v)


OPEN_LO = {"lo_open": True}


# ------------------------------------------------------------------ path-time profile


_Arrays3 = tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]


def _progress(t: ArrayLike, ramp_s: float, path_s: float) -> _Arrays3:
    """Path time P(t) and its first two derivatives (smoothstep ramps at both ends)."""
    t = np.asarray(t, dtype=float)
    end = path_s + ramp_s
    tc = np.clip(t, 0.0, end)
    u = np.clip(tc / ramp_s, 0.0, 1.0)
    w = np.clip((end - tc) / ramp_s, 0.0, 1.0)
    p_up = ramp_s * (u**3 - 0.5 * u**4)
    p_down = path_s - ramp_s * (w**3 - 0.5 * w**4)
    mid = 0.5 * ramp_s + (tc - ramp_s)
    rising = tc < ramp_s
    falling = tc > end - ramp_s
    p = np.where(rising, p_up, np.where(falling, p_down, mid))
    rate = np.where(rising, 3 * u**2 - 2 * u**3, np.where(falling, 3 * w**2 - 2 * w**3, 1.0))
    acc = np.where(
        rising, (6 * u - 6 * u**2) / ramp_s, np.where(falling, -(6 * w - 6 * w**2) / ramp_s, 0.0)
    )
    outside = (t < 0.0) | (t > end)
    rate = np.where(outside, 0.0, rate)
    acc = np.where(outside, 0.0, acc)
    return p, rate, acc


class _Reference:
    """Common API of the references: r_d(t), v_d(t), a_d(t) and the path heading."""

    if TYPE_CHECKING:  # what the subclasses define
        ramp_s: float

        @property
        def path_time_s(self) -> float: ...

        def _eval(self, t_s: ArrayLike) -> _Arrays3: ...

        def _heading(self, t_s: ArrayLike) -> NDArray[np.float64]: ...

    @property
    def duration_s(self) -> float:
        """Time from the start at rest to the end at rest (s)."""
        return self.path_time_s + self.ramp_s

    def position(self, t_s: ArrayLike) -> NDArray[np.float64]:
        """r_d at time(s) ``t_s``: (3,) or (T, 3), m."""
        return self._eval(t_s)[0]

    def velocity(self, t_s: ArrayLike) -> NDArray[np.float64]:
        """v_d at time(s) ``t_s``: (3,) or (T, 3), m/s."""
        return self._eval(t_s)[1]

    def acceleration(self, t_s: ArrayLike) -> NDArray[np.float64]:
        """a_d at time(s) ``t_s``: (3,) or (T, 3), m/s^2."""
        return self._eval(t_s)[2]

    def evaluate(self, t_s: ArrayLike) -> _Arrays3:
        """(r_d, v_d, a_d) at time(s) ``t_s``, m, m/s, m/s^2."""
        return self._eval(t_s)

    def path_heading_rad(self, t_s: ArrayLike) -> NDArray[np.float64]:
        """Heading of the path tangent, atan2(dy/dP, dx/dP), rad (defined at rest too).

        This is the look-ahead yaw of the paper's baseline ("psi_d along r_d").
        """
        return self._heading(t_s)

    def _stack(self, x: ArrayLike, y: ArrayLike, z: float) -> NDArray[np.float64]:
        x, y = np.broadcast_arrays(x, y)
        return np.stack([x, y, np.broadcast_to(z, x.shape)], axis=-1)


@dataclass(frozen=True)
class InfinityReference(_Reference, _Section):
    """Infinity-symbol track (lemniscate of Gerono) at fixed altitude.

    Parameters
    ----------
    center_x_m, center_y_m : float, m
        Centre of the figure, in [-50, 50].
    altitude_m : float, m
        Flight altitude, in (0, 10].
    half_length_m : float, m
        A, the x amplitude, in (0, 20].
    half_width_m : float, m
        B, the y amplitude, in (0, 20].
    lap_period_s : float, s
        Path time of one lap, in (0, 600].
    laps : int
        Number of laps, in [1, 100].
    ramp_s : float, s
        Start and stop ramp, in (0, 60]; at most laps * lap_period_s.
    """

    kind: str = "infinity"
    center_x_m: float = 0.0
    center_y_m: float = 0.0
    altitude_m: float = 1.0
    half_length_m: float = 1.5
    half_width_m: float = 0.75
    lap_period_s: float = 10.0
    laps: int = 3
    ramp_s: float = 2.0

    _SECTION: ClassVar[str] = "reference"
    _SPEC: ClassVar[dict[str, tuple[Any, ...]]] = {
        "kind": ("choice", ("infinity",)),
        "center_x_m": ("num", -50.0, 50.0),
        "center_y_m": ("num", -50.0, 50.0),
        "altitude_m": ("num", 0.0, 10.0, OPEN_LO),
        "half_length_m": ("num", 0.0, 20.0, OPEN_LO),
        "half_width_m": ("num", 0.0, 20.0, OPEN_LO),
        "lap_period_s": ("num", 0.0, 600.0, OPEN_LO),
        "laps": ("int", 1, 100),
        "ramp_s": ("num", 0.0, 60.0, OPEN_LO),
    }

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.ramp_s > self.path_time_s:
            raise ScenarioError(
                "reference.ramp_s",
                f"must be in (0, laps * lap_period_s = {self.path_time_s:g}] s, got {self.ramp_s}",
            )

    @property
    def path_time_s(self) -> float:
        """Path time of all laps (s)."""
        return self.laps * self.lap_period_s

    @property
    def omega_rad_s(self) -> float:
        """Phase rate 2 pi / lap_period_s at full speed (rad/s)."""
        return 2.0 * math.pi / self.lap_period_s

    def _eval(self, t_s: ArrayLike) -> _Arrays3:
        p, rate, acc = _progress(t_s, self.ramp_s, self.path_time_s)
        om = self.omega_rad_s
        phi, dphi, ddphi = om * p, om * rate, om * acc
        a, b = self.half_length_m, self.half_width_m
        s1, c1, s2, c2 = np.sin(phi), np.cos(phi), np.sin(2 * phi), np.cos(2 * phi)
        r = self._stack(self.center_x_m + a * s1, self.center_y_m + b * s2, self.altitude_m)
        v = self._stack(a * c1 * dphi, 2 * b * c2 * dphi, 0.0)
        acc3 = self._stack(
            -a * s1 * dphi**2 + a * c1 * ddphi, -4 * b * s2 * dphi**2 + 2 * b * c2 * ddphi, 0.0
        )
        return r, v, acc3

    def _heading(self, t_s: ArrayLike) -> NDArray[np.float64]:
        p, _, _ = _progress(t_s, self.ramp_s, self.path_time_s)
        phi = self.omega_rad_s * p
        return np.arctan2(2 * self.half_width_m * np.cos(2 * phi), self.half_length_m * np.cos(phi))


@dataclass(frozen=True)
class SineReference(_Reference, _Section):
    """Sinusoidal reference along a corridor at fixed altitude.

    Parameters
    ----------
    x_start_m, x_end_m : float, m
        Start and end along x, in [-100, 100], start < end.
    center_y_m : float, m
        Corridor centre line, in [-50, 50].
    altitude_m : float, m
        Flight altitude, in (0, 10].
    amplitude_m : float, m
        A_y, in [0, 20].
    wavelength_m : float, m
        Length of one period along x, in (0, 100].
    speed_m_s : float, m/s
        Progress speed along x at full speed, in (0, 5].
    ramp_s : float, s
        Start and stop ramp, in (0, 60]; at most the path time.
    """

    kind: str = "sine"
    x_start_m: float = 0.5
    x_end_m: float = 14.5
    center_y_m: float = 0.0
    altitude_m: float = 1.0
    amplitude_m: float = 0.6
    wavelength_m: float = 14.0 / 3.0
    speed_m_s: float = 0.5
    ramp_s: float = 2.0

    _SECTION: ClassVar[str] = "reference"
    _SPEC: ClassVar[dict[str, tuple[Any, ...]]] = {
        "kind": ("choice", ("sine",)),
        "x_start_m": ("num", -100.0, 100.0),
        "x_end_m": ("num", -100.0, 100.0),
        "center_y_m": ("num", -50.0, 50.0),
        "altitude_m": ("num", 0.0, 10.0, OPEN_LO),
        "amplitude_m": ("num", 0.0, 20.0),
        "wavelength_m": ("num", 0.0, 100.0, OPEN_LO),
        "speed_m_s": ("num", 0.0, 5.0, OPEN_LO),
        "ramp_s": ("num", 0.0, 60.0, OPEN_LO),
    }

    def __post_init__(self) -> None:
        super().__post_init__()
        if not self.x_end_m > self.x_start_m:
            raise ScenarioError(
                "reference.x_end_m",
                f"must be > x_start_m = {self.x_start_m:g} m, got {self.x_end_m}",
            )
        if self.ramp_s > self.path_time_s:
            raise ScenarioError(
                "reference.ramp_s", f"must be in (0, {self.path_time_s:g}] s, got {self.ramp_s}"
            )

    @property
    def path_time_s(self) -> float:
        """Path time from x_start to x_end at full speed (s)."""
        return (self.x_end_m - self.x_start_m) / self.speed_m_s

    def _eval(self, t_s: ArrayLike) -> _Arrays3:
        p, rate, acc = _progress(t_s, self.ramp_s, self.path_time_s)
        v0 = self.speed_m_s
        x, dx, ddx = v0 * p, v0 * rate, v0 * acc
        k = 2.0 * math.pi / self.wavelength_m
        amp = self.amplitude_m
        s, c = np.sin(k * x), np.cos(k * x)
        r = self._stack(self.x_start_m + x, self.center_y_m + amp * s, self.altitude_m)
        v = self._stack(dx, amp * k * c * dx, 0.0)
        a = self._stack(ddx, -amp * k * k * s * dx**2 + amp * k * c * ddx, 0.0)
        return r, v, a

    def _heading(self, t_s: ArrayLike) -> NDArray[np.float64]:
        p, _, _ = _progress(t_s, self.ramp_s, self.path_time_s)
        k = 2.0 * math.pi / self.wavelength_m
        return np.arctan2(self.amplitude_m * k * np.cos(k * self.speed_m_s * p), 1.0)


_REFERENCES: dict[str, type[InfinityReference] | type[SineReference]] = {
    "infinity": InfinityReference,
    "sine": SineReference,
}


@dataclass(frozen=True)
class ObstacleConfig(_Section):
    """Obstacle generation (see :mod:`safeyaw.sim.obstacles`).

    Parameters
    ----------
    count : int
        Number of obstacles, in [0, 32] (the C core's track capacity).
    radius_m : float, m
        Sphere radius, in (0, 1]; the paper uses 0.10 m.
    speed_m_s : float, m/s
        Speed of every obstacle, in [0, 5].
    motion : {"bounce"}
        Motion model: constant speed with specular bounces off the arena walls.
    arena_x_m, arena_y_m : [min, max], m
        Arena walls, within [-100, 100].
    keepout_m : float, m
        No obstacle starts closer than this to the reference's start point, in [0, 50].
    """

    count: int = 2
    radius_m: float = 0.10
    speed_m_s: float = 0.5
    motion: str = "bounce"
    arena_x_m: tuple[float, float] = (-2.5, 2.5)
    arena_y_m: tuple[float, float] = (-1.75, 1.75)
    keepout_m: float = 1.0

    _SECTION: ClassVar[str] = "obstacles"
    _SPEC: ClassVar[dict[str, tuple[Any, ...]]] = {
        "count": ("int", 0, 32),
        "radius_m": ("num", 0.0, 1.0, OPEN_LO),
        "speed_m_s": ("num", 0.0, 5.0),
        "motion": ("choice", ("bounce",)),
        "arena_x_m": ("interval", -100.0, 100.0),
        "arena_y_m": ("interval", -100.0, 100.0),
        "keepout_m": ("num", 0.0, 50.0),
    }

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ("arena_x_m", "arena_y_m"):
            lo, hi = getattr(self, name)
            if hi - lo <= 2.0 * self.radius_m:
                raise ScenarioError(
                    f"obstacles.{name}", f"span must exceed 2 * radius_m = {2 * self.radius_m:g} m"
                )


@dataclass(frozen=True)
class CameraConfig(_Section):
    """Camera (numbers and sources in :mod:`safeyaw.sim.camera`).

    Parameters
    ----------
    half_fov_deg : float, deg
        sigma, in (0, 90].
    range_m : float, m
        rho, in (0, 20].
    frame_rate_hz : float, Hz
        In (0, 1000].
    noise_std_m : float, m
        Constant position noise standard deviation, in [0, 1].
    noise_per_m : float, m/m
        Range-proportional noise standard deviation, in [0, 1].
    latency_s : float, s
        Capture-to-delivery latency, in [0, 1].
    all_round : bool
        Diagnostic only, never the study: detect every obstacle within the range
        whatever its bearing (a 360 deg sensor with the same range and frame rate), to
        measure how well the controller avoids with perfect coverage. The controller's
        perception still uses half_fov_deg. Default false.
    velocity : bool
        Diagnostic only, never the study: every detection carries the obstacle's true
        velocity (a sensor that measures it; the app channel's DETECTION flag bit 0), so
        the tracks need not estimate it. Default false: position-only detections.
    """

    half_fov_deg: float = 43.5
    range_m: float = 1.5
    frame_rate_hz: float = 8.0
    noise_std_m: float = 0.0
    noise_per_m: float = 0.0
    latency_s: float = 0.0
    all_round: bool = False
    velocity: bool = False

    _SECTION: ClassVar[str] = "camera"
    _SPEC: ClassVar[dict[str, tuple[Any, ...]]] = {
        "half_fov_deg": ("num", 0.0, 90.0, OPEN_LO),
        "range_m": ("num", 0.0, 20.0, OPEN_LO),
        "frame_rate_hz": ("num", 0.0, 1000.0, OPEN_LO),
        "noise_std_m": ("num", 0.0, 1.0),
        "noise_per_m": ("num", 0.0, 1.0),
        "latency_s": ("num", 0.0, 1.0),
        "all_round": ("bool",),
        "velocity": ("bool",),
    }

    @property
    def half_fov_rad(self) -> float:
        """sigma in rad."""
        return math.radians(self.half_fov_deg)

    def camera(self) -> Camera:
        """The :class:`~safeyaw.sim.camera.Camera` with these settings."""
        return Camera(
            self.half_fov_rad, self.range_m, self.frame_rate_hz, self.noise_std_m,
            self.noise_per_m, self.all_round,
        )  # fmt: skip


@dataclass(frozen=True)
class TracksConfig(_Section):
    """The controller's obstacle tracks (``safeyaw.core.tracks``, C ``tracks.h``).

    Parameters
    ----------
    timeout_s : float, s
        Unseen tracks older than this are dropped, in (0, 1e4] (the C range).

    The timeout follows from the camera and the obstacles (it is not tuned on results):
    an obstacle moving at ``obstacles.speed_m_s`` v crosses the camera range rho in
    rho / v (1.5 m / 0.5 m/s = 3 s in both profiles). A track older than that, last seen
    at the edge of the range, may have left the range it was seen in, and by then eq.
    ``Dissipation`` has widened its density peak to 1/sqrt(beta) = rho, at
    tau = ln(beta_obs rho^2) / lambda = ln(10 x 1.5^2) / 1 = 3.1 s with the controller's
    defaults, so it no longer localises the obstacle. Shorter timeouts forget obstacles
    that are still a threat: the first study with the C default of 1 s dropped tracks
    of obstacles that went on to hit the UAV.

    filter : {"alpha-beta", "kalman"}
        The tracks' velocity estimator (``tracks.h``; ``docs/tracks.md``).
    accel_std_m_s2 : float, m/s^2
        Kalman: the obstacles' acceleration the constant-velocity model follows as noise,
        in [0, 1e3]. 0.25 m/s^2: the slow speed changes of a steadily moving obstacle (a
        walking person's pace drifting by 0.5 m/s over 2 s); anything faster, a bounce
        or a turn, is a manoeuvre for ``gate_nis``.
    meas_std_m : float, m
        Kalman: std of a detected position, in [1e-4, 1]. 0.02 m: an AprilTag of 0.14 m at
        the 1.5 m camera range spans about 20 px of the 320 px image (87 deg FOV), so
        half-pixel corner errors put the centre off by about 4 cm in depth and 4 mm
        across; 2 cm is their rounded isotropic mean (the simulated camera itself is
        noise-free unless ``camera.noise_*`` says otherwise).
    gate_nis : float
        Kalman: the manoeuvre test's threshold on the normalised innovation squared of
        the three axes, in (0, 1e6]. 11.34: the 99 % point of chi-square with 3 degrees
        of freedom, so a target that moves as the model says trips it once in 100
        frames (every 12 s at 8 Hz), which costs one two-point restart.
    """

    timeout_s: float = 3.0
    filter: str = "kalman"
    accel_std_m_s2: float = 0.25
    meas_std_m: float = 0.02
    gate_nis: float = 11.34

    _SECTION: ClassVar[str] = "tracks"
    _SPEC: ClassVar[dict[str, tuple[Any, ...]]] = {
        "timeout_s": ("num", 0.0, 1e4, OPEN_LO),
        "filter": ("choice", ("alpha-beta", "kalman")),
        "accel_std_m_s2": ("num", 0.0, 1e3),
        "meas_std_m": ("num", 1e-4, 1.0),
        "gate_nis": ("num", 0.0, 1e6, OPEN_LO),
    }

    def params(self) -> TracksParams:
        """The :class:`safeyaw.core.tracks.TracksParams` of these settings."""
        from safeyaw.core.tracks import TracksParams

        return TracksParams(
            timeout_s=self.timeout_s, filter=self.filter, accel_std_m_s2=self.accel_std_m_s2,
            meas_std_m=self.meas_std_m, gate_nis=self.gate_nis,
        )  # fmt: skip


@dataclass(frozen=True)
class SafetyConfig(_Section):
    """Safety margins (the barrier radius rule is in the module docstring).

    Parameters
    ----------
    safety_factor : float
        Factor on the contact distance that defines the safe set, in [1, 10]; paper: 1.5.
    uncertainty_k : float
        Ours, not the paper's (0: off, the default): each track's barrier radius grows by
        min(k sigma_k(tau), uncertainty_max_m), sigma_k the std of its predicted centre
        (the controller's ``cbf_sigma_k``), in [0, 10]. k = 2: the barrier keeps out the
        centre's 2-sigma disc (95 % of a Gaussian along the line of sight).
    reversal : bool
        Ours, not the paper's (false: the paper's CBF). Default true: each obstacle may
        reverse unseen between detections (the study's obstacles bounce off walls, people
        turn back), so its barrier radius grows by 2 |v_k| tau_k, the farthest a track at
        its speed can be from its constant-velocity prediction after a reversal, and the
        barrier takes no credit for an obstacle moving away (the controller's
        ``cbf_reversal``; docs/tracks.md).
    uncertainty_max_m : float, m
        Bound of the sum of the two margins, in [0, 10]. 0.3 m: about the barrier radius R
        of the study's obstacles, so an old track's barrier at most doubles.
    floor : bool
        Ours, not the paper's (false: off). Default true: the floor barrier, eq. CBF on
        B = z - floor_m as a lower bound of mu_z that never exceeds the nominal's (the
        controller's ``cbf_floor``): the filter's dodges never take the vehicle into the
        floor (docs/controller.md, "Floor barrier").
    floor_m : float, m
        Its height, in [0, 10]. 0.3 m: above the ground effect of the Crazyflie's 45 mm
        propellers (about two diameters) with the vertical tracking error's margin.
    """

    safety_factor: float = 1.5
    uncertainty_k: float = 0.0
    reversal: bool = True
    uncertainty_max_m: float = 0.3
    floor: bool = True
    floor_m: float = 0.3

    _SECTION: ClassVar[str] = "safety"
    _SPEC: ClassVar[dict[str, tuple[Any, ...]]] = {
        "safety_factor": ("num", 1.0, 10.0),
        "uncertainty_k": ("num", 0.0, 10.0),
        "reversal": ("bool",),
        "uncertainty_max_m": ("num", 0.0, 10.0),
        "floor": ("bool",),
        "floor_m": ("num", 0.0, 10.0),
    }


@dataclass(frozen=True)
class YawConfig(_Section):
    """How the yaw reference is flown (``sy_controller_params_t``, controller.h step 4b).

    Parameters
    ----------
    shaping : bool
        Ours, not the paper's: the attitude target follows psi_cmd, the method's psi_d
        with a rate and an acceleration limit (docs/controller.md, "Yaw shaping"). false:
        psi_d itself, as the paper flies it. Default true.
    rate_max_rad_s : float, rad/s
        Rate limit, in (0, 100]. 2.5: the yaw loop's lag behind a ramp, 2 k_w W / k_q
        (k_q = 800 1/s^2, k_w = 40 1/s), stays at 0.25 rad.
    accel_max_rad_s2 : float, rad/s^2
        Acceleration limit, in (0, 1e4]. 23: half of the yaw torque the mixer has around
        hover, 4 k (f_max - m g / 4) = 1.37e-3 N m, over J_zz = 2.93e-5 kg m^2; the other
        half is left to roll and pitch.
    """

    shaping: bool = True
    rate_max_rad_s: float = 2.5
    accel_max_rad_s2: float = 23.0

    _SECTION: ClassVar[str] = "yaw"
    _SPEC: ClassVar[dict[str, tuple[Any, ...]]] = {
        "shaping": ("bool",),
        "rate_max_rad_s": ("num", 0.0, 100.0, OPEN_LO),
        "accel_max_rad_s2": ("num", 0.0, 1e4, OPEN_LO),
    }


@dataclass(frozen=True)
class TimingConfig(_Section):
    """Simulation timing.

    Parameters
    ----------
    physics_dt_s : float, s
        Plant step, in (0, 1e-3] (>= 1 kHz).
    control_dt_s : float, s
        Controller period, in (0, 0.1], an integer multiple of physics_dt_s; 2 ms = 500 Hz.
    hold_s : float, s
        Extra time simulated after the reference ends at rest, in [0, 60].
    """

    physics_dt_s: float = 1e-3
    control_dt_s: float = 2e-3
    hold_s: float = 0.0

    _SECTION: ClassVar[str] = "timing"
    _SPEC: ClassVar[dict[str, tuple[Any, ...]]] = {
        "physics_dt_s": ("num", 0.0, 1e-3, OPEN_LO),
        "control_dt_s": ("num", 0.0, 0.1, OPEN_LO),
        "hold_s": ("num", 0.0, 60.0),
    }

    def __post_init__(self) -> None:
        super().__post_init__()
        ratio = self.control_dt_s / self.physics_dt_s
        if abs(ratio - round(ratio)) > 1e-9 * ratio or round(ratio) < 1:
            raise ScenarioError(
                "timing.control_dt_s",
                f"must be an integer multiple (>= 1) of physics_dt_s = {self.physics_dt_s:g} s, "
                f"got {self.control_dt_s:g} s",
            )

    @property
    def physics_steps_per_control(self) -> int:
        """Plant steps per controller period."""
        return round(self.control_dt_s / self.physics_dt_s)


@dataclass(frozen=True)
class StudyConfig(_Section):
    """Monte Carlo settings.

    Parameters
    ----------
    flights : int
        Flights per method, in [1, 100000]; paper: 100.
    seed : int
        Base seed, in [0, 2**63 - 1]; flight i draws its obstacles from
        ``numpy.random.default_rng([seed, i])``, whatever the job count.
    """

    flights: int = 100
    seed: int = 0

    _SECTION: ClassVar[str] = "study"
    _SPEC: ClassVar[dict[str, tuple[Any, ...]]] = {
        "flights": ("int", 1, 100000),
        "seed": ("int", 0, 2**63 - 1),
    }


_SECTIONS = {
    "obstacles": ObstacleConfig,
    "camera": CameraConfig,
    "tracks": TracksConfig,
    "safety": SafetyConfig,
    "yaw": YawConfig,
    "timing": TimingConfig,
    "study": StudyConfig,
}


@dataclass(frozen=True)
class Scenario:
    """A mission profile: reference, obstacles, sensor, safety, timing, vehicle, study.

    Build it with :func:`load_scenario`, :func:`scenario_from_dict` or
    :func:`apply_overrides`.
    """

    name: str
    description: str
    reference: InfinityReference | SineReference
    obstacles: ObstacleConfig
    camera: CameraConfig
    tracks: TracksConfig
    safety: SafetyConfig
    timing: TimingConfig
    vehicle: CrazyflieParams
    study: StudyConfig
    yaw: YawConfig = field(default_factory=YawConfig)

    def __post_init__(self) -> None:
        # checks that tie two tables together (each table checked its own keys)
        o = self.obstacles
        lo = np.array([o.arena_x_m[0], o.arena_y_m[0]])
        hi = np.array([o.arena_x_m[1], o.arena_y_m[1]])
        t = np.linspace(0.0, self.reference.duration_s, 2001)
        xy = self.reference.position(t)[:, :2]
        if np.any(xy < lo - 1e-9) or np.any(xy > hi + 1e-9):
            raise ScenarioError(
                "reference",
                f"the path spans x [{xy[:, 0].min():.3g}, {xy[:, 0].max():.3g}] m, y "
                f"[{xy[:, 1].min():.3g}, {xy[:, 1].max():.3g}] m; it must stay inside the "
                f"arena obstacles.arena_x_m = {list(o.arena_x_m)}, arena_y_m = "
                f"{list(o.arena_y_m)} (the flight volume)",
            )
        # obstacle centres live in the arena shrunk by the radius; some of it must lie
        # outside the start keep-out, or no obstacle set can be drawn
        corners = np.array(np.meshgrid([lo[0], hi[0]], [lo[1], hi[1]])).reshape(2, -1).T
        corners = np.clip(corners, lo + o.radius_m, hi - o.radius_m)
        far = float(np.max(np.hypot(*(corners - xy[0]).T)))
        if o.count and o.keepout_m >= far:
            raise ScenarioError(
                "obstacles.keepout_m",
                f"must be < {far:.3g} m (the farthest obstacle centre in the arena from the "
                f"start), got {o.keepout_m}",
            )

    @property
    def duration_s(self) -> float:
        """Simulated flight time: the reference plus ``timing.hold_s`` (s)."""
        return self.reference.duration_s + self.timing.hold_s

    @property
    def collision_distance_m(self) -> float:
        """D = r_obs + r_uav: centre distance at which the true boundaries touch (m)."""
        return self.obstacles.radius_m + self.vehicle.uav_radius_m

    @property
    def barrier_radius_m(self) -> float:
        """R = safety_factor * (r_obs + r_uav), the radius of eq. SphericalSafeSet (m)."""
        return self.safety.safety_factor * self.collision_distance_m

    def obstacle_set(self, flight: int, seed: int | None = None) -> ObstacleSet:
        """The obstacles of flight number ``flight`` (reproducible, job-count independent).

        Parameters
        ----------
        flight : int
            Flight index, >= 0.
        seed : int, optional
            Base seed; defaults to ``study.seed``.
        """
        base = self.study.seed if seed is None else seed
        if not (isinstance(flight, int) and flight >= 0):
            raise ValueError(f"flight must be an int >= 0, got {flight!r}")
        o = self.obstacles
        start = self.reference.position(0.0)
        return random_obstacles(
            np.random.default_rng([int(base), flight]),
            o.count,
            o.arena_x_m,
            o.arena_y_m,
            self.reference.altitude_m,
            o.speed_m_s,
            o.radius_m,
            keepout_xy_m=(float(start[0]), float(start[1])),
            keepout_m=o.keepout_m,
        )


# ------------------------------------------------------------------ dict / TOML round trip


_D = TypeVar("_D", bound="DataclassInstance")


def _build(cls: type[_D], section: str, table: Any, key_prefix: str | None = None) -> _D:
    prefix = key_prefix or section
    if not isinstance(table, dict):
        raise ScenarioError(prefix, "must be a table")
    names = [f.name for f in fields(cls)]
    for key in table:
        if key not in names:
            raise ScenarioError(
                f"{prefix}.{key}", f"unknown key; valid keys are {', '.join(sorted(names))}"
            )
    kwargs = dict(table)
    for name in ("arena_x_m", "arena_y_m"):
        if name in kwargs and isinstance(kwargs[name], list):
            kwargs[name] = tuple(kwargs[name])
    try:
        return cls(**kwargs)
    except ScenarioError:
        raise
    except ValueError as exc:  # CrazyflieParams raises plain ValueError naming vehicle.<key>
        msg = str(exc)
        key = msg.split(" ", 1)[0] if msg.startswith(f"{prefix}.") else prefix
        raise ScenarioError(key, msg.split(" ", 1)[1] if key != prefix else msg) from exc


def scenario_from_dict(data: dict[str, Any]) -> Scenario:
    """Build and validate a :class:`Scenario` from a TOML-shaped dict.

    Raises
    ------
    ScenarioError
        Naming the dotted key and its valid range, for unknown tables, unknown keys,
        missing required keys and bad values.
    """
    if not isinstance(data, dict):
        raise ScenarioError("<root>", "must be a table")
    allowed = {"name", "description", "reference", "vehicle", *_SECTIONS}
    for key in data:
        if key not in allowed:
            raise ScenarioError(
                key, f"unknown table or key; valid are {', '.join(sorted(allowed))}"
            )
    for key in ("name", "reference"):
        if key not in data:
            raise ScenarioError(key, "is required")
    name = data["name"]
    description = data.get("description", "")
    if not isinstance(name, str) or not name:
        raise ScenarioError("name", f"must be a non-empty string, got {name!r}")
    if not isinstance(description, str):
        raise ScenarioError("description", f"must be a string, got {description!r}")
    ref_table = data["reference"]
    if not isinstance(ref_table, dict) or "kind" not in ref_table:
        raise ScenarioError("reference.kind", f"is required: one of {list(_REFERENCES)}")
    kind = ref_table["kind"]
    if kind not in _REFERENCES:
        raise ScenarioError("reference.kind", f"must be one of {list(_REFERENCES)}, got {kind!r}")
    reference = _build(_REFERENCES[kind], "reference", ref_table)
    vehicle = _build(CrazyflieParams, "vehicle", data.get("vehicle", {}))
    parts: dict[str, Any] = {s: _build(cls, s, data.get(s, {})) for s, cls in _SECTIONS.items()}
    return Scenario(name=name, description=description, reference=reference, vehicle=vehicle,
                    **parts)  # fmt: skip


def scenario_to_dict(scenario: Scenario) -> dict[str, Any]:
    """The TOML-shaped dict of a scenario (every key, defaults included)."""

    def table(obj: DataclassInstance) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for f in fields(obj):
            v = getattr(obj, f.name)
            out[f.name] = list(v) if isinstance(v, tuple) else v
        return out

    data: dict[str, Any] = {"name": scenario.name, "description": scenario.description}
    data["reference"] = table(scenario.reference)
    for s in _SECTIONS:
        data[s] = table(getattr(scenario, s))
    data["vehicle"] = table(scenario.vehicle)
    return data


def scenario_hash(scenario: Scenario) -> str:
    """SHA-256 (hex) of the canonical JSON of :func:`scenario_to_dict`."""
    text = json.dumps(scenario_to_dict(scenario), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def load_scenario(source: str | Path) -> Scenario:
    """Load a scenario: a profile name shipped with the package, or a TOML file path.

    Parameters
    ----------
    source : str or Path
        ``"infinity"`` or ``"sine"`` (``safeyaw/scenarios/<name>.toml``), or a path.
    """
    if isinstance(source, str) and source in PROFILES:
        text = resources.files("safeyaw").joinpath("scenarios", f"{source}.toml").read_text()
        origin = f"<package>/scenarios/{source}.toml"
    else:
        path = Path(source)
        if not path.is_file():
            raise ScenarioError(
                "<file>", f"{source!s} is neither a profile {list(PROFILES)} nor a file"
            )
        text, origin = path.read_text(), str(path)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError("<file>", f"{origin} is not valid TOML: {exc}") from exc
    return scenario_from_dict(data)


def _parse_value(text: str) -> Any:
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text.strip()


def apply_overrides(scenario: Scenario, overrides: list[str] | tuple[str, ...]) -> Scenario:
    """Return a copy of ``scenario`` with dotted-key overrides applied and re-validated.

    Parameters
    ----------
    scenario : Scenario
        Base scenario.
    overrides : list of str
        Items ``"table.key=value"`` (as ``--set`` on the command line). Values are TOML
        literals (``0.4``, ``3``, ``[0, 15]``, ``"bounce"``); a bare word is a string.
        A key may omit its unit suffix when exactly one key of the table starts with it
        (``obstacles.speed`` means ``obstacles.speed_m_s``).

    Raises
    ------
    ScenarioError
        Naming the key, for malformed items, unknown keys and out-of-range values.
    """
    data = scenario_to_dict(scenario)
    for item in overrides:
        if "=" not in item:
            raise ScenarioError(item, "override must look like table.key=value")
        key, text = (s.strip() for s in item.split("=", 1))
        parts = key.split(".")
        if len(parts) == 1 and parts[0] in ("name", "description"):
            data[parts[0]] = _parse_value(text)
            continue
        if len(parts) != 2 or parts[0] not in data or not isinstance(data[parts[0]], dict):
            tables = [k for k, v in data.items() if isinstance(v, dict)]
            raise ScenarioError(key, f"unknown key; use table.key with table in {tables}")
        table, name = parts
        keys = list(data[table])
        if name not in keys:
            matches = [k for k in keys if k.startswith(name + "_")]
            if len(matches) != 1:
                raise ScenarioError(key, f"unknown key; valid keys are {', '.join(sorted(keys))}")
            name = matches[0]
        data[table][name] = _parse_value(text)
    return scenario_from_dict(data)


# ------------------------------------------------------------------ no-avoidance threat


def min_distance_no_avoidance(
    scenario: Scenario, obstacles: ObstacleSet, dt_s: float = 0.005
) -> float:
    """Smallest centre distance between the obstacles and a UAV that flies r_d(t) exactly.

    Sampled every ``dt_s`` over the whole flight; with closing speeds below 2 m/s the
    sampling misses the true minimum by at most about dt_s * 1 m/s (5 mm by default).

    Returns
    -------
    float, m
        Minimum over time and obstacles of ||r_c,k(t) - r_d(t)|| (inf with no obstacles).
    """
    if obstacles.count == 0:
        return math.inf
    t = np.arange(0.0, scenario.duration_s + 0.5 * dt_s, dt_s)
    rd = scenario.reference.position(t)  # (T, 3)
    rc = obstacles.positions(t)  # (T, N, 3)
    d = np.linalg.norm(rc - rd[:, None, :], axis=-1)
    return float(d.min())


def threat_share(
    scenario: Scenario, flights: int = 100, seed: int | None = None, dt_s: float = 0.005
) -> float:
    """Share of the seeded obstacle sets that come within R of a UAV flying r_d(t).

    This is the issue's "the obstacles must actually threaten the flight" check: with no
    avoidance (perfect tracking of the reference), some obstacle's centre comes closer
    than the barrier radius R = ``scenario.barrier_radius_m`` at some time.

    Parameters
    ----------
    scenario : Scenario
        Profile.
    flights : int
        Obstacle sets 0 .. flights-1 of :meth:`Scenario.obstacle_set`.
    seed : int, optional
        Base seed (defaults to ``study.seed``).
    dt_s : float, s
        Time sampling of :func:`min_distance_no_avoidance`.

    Returns
    -------
    float
        Share in [0, 1].
    """
    r = scenario.barrier_radius_m
    hits = sum(
        min_distance_no_avoidance(scenario, scenario.obstacle_set(i, seed), dt_s) < r
        for i in range(flights)
    )
    return hits / flights


@dataclass(frozen=True)
class FlightOutcome:
    """The two outcomes of a flight (paper, Fig. 3) and the clearance behind them.

    Parameters
    ----------
    min_distance_m : float, m
        Smallest centre distance UAV-obstacle over the flight.
    min_clearance_m : float, m
        min_distance_m - collision distance D (< 0 means the boundaries overlapped).
    collision_free : bool
        min_distance_m > D = r_obs + r_uav: the true boundaries never touched.
    safe : bool
        min_distance_m >= R = safety_factor * D: the safe set was never left.
    """

    min_distance_m: float
    min_clearance_m: float
    collision_free: bool
    safe: bool


def flight_outcome(
    scenario: Scenario, obstacles: ObstacleSet, times_s: ArrayLike, uav_positions_m: ArrayLike
) -> FlightOutcome:
    """Classify a flown trajectory as collision-free and/or safe (rule in the module docstring).

    Parameters
    ----------
    scenario : Scenario
        Gives D and R.
    obstacles : ObstacleSet
        True obstacles of the flight.
    times_s : (T,) array_like, s
        Sample times (use every physics step, or at least every control step).
    uav_positions_m : (T, 3) array_like, m
        UAV positions at those times.
    """
    t = np.asarray(times_s, dtype=float)
    p = np.asarray(uav_positions_m, dtype=float).reshape(len(t), 3)
    if obstacles.count == 0:
        d = math.inf
    else:
        d = float(np.linalg.norm(obstacles.positions(t) - p[:, None, :], axis=-1).min())
    dc, rb = scenario.collision_distance_m, scenario.barrier_radius_m
    return FlightOutcome(d, d - dc, d > dc, d >= rb)


def with_vehicle(scenario: Scenario, **changes: Any) -> Scenario:
    """Copy of ``scenario`` with vehicle fields replaced (validated)."""
    return replace(scenario, vehicle=replace(scenario.vehicle, **changes))
