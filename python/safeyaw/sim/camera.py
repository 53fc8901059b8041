"""The body-fixed camera and the paper's detection rule.

Model
-----
The camera looks along the body x axis. As in the paper, sensing is modelled in the
horizontal plane: the camera axis has the inertial yaw psi of body x projected on the
plane (:func:`safeyaw.sim.plant.yaw_from_quat`), the field of view is the wedge
psi +/- sigma with apex at the UAV's centre of mass, cut at the range rho. The lens
offset (about 2 cm ahead of the centre of mass on the AI-deck) and the vertical field of
view are neglected; obstacles fly at the UAV's altitude in both mission profiles.

Detection rule (Section IV: "obstacles could only be detected if their boundaries existed
entirely within the sensor FOV"): an obstacle of radius r at horizontal distance d and
bearing offset phi = wrap(theta - psi) is detected iff

1. d > r (the camera is outside the disc),
2. |phi| + asin(r / d) <= sigma (the disc is inside the wedge: the centre's distance to
   each edge ray, d sin(sigma - |phi|), is at least r), and
3. d + r <= rho (the farthest point of the disc is within range).

For sigma <= 90 deg the wedge cut at rho is convex, so 1-3 are exact for "the whole disc
lies inside the FOV and the range".

Numbers (defaults; every one is a scenario key under ``[camera]``)
---------------------------------------------------------------
half_fov_deg = 43.5
    The AI-deck 1.1's Himax HM01B0 with its stock lens is specified by Bitcraze with an
    87 deg field of view; half of it is sigma. (The product page could not be re-read in
    the session that wrote this; check it before quoting the number.) The perception
    sensor's kappa must be >= sigma (``safeyaw.params.Sensor``).
range_m = 1.5
    Distance at which an AprilTag on the obstacle is still decodable: with a 320 px wide
    image the focal length is f = 160 px / tan(43.5 deg) = 169 px; a 0.14 m tag (the
    largest square on the 0.2 m sphere's silhouette) spans f * 0.14 / d px, and a
    tag36h11 (8 cells across with its border) needs about 2 px per cell, 16 px, so
    d <= 1.48 m. Rounded to 1.5 m.
frame_rate_hz = 8.0
    The paper's measured AI-deck -> WiFi -> off-board AprilTag rate was 7-8 FPS; the
    study uses the upper value so the simulated product sees what the flown one saw.
noise_std_m = 0.0, noise_per_m = 0.0, latency_s = 0.0
    Optional isotropic horizontal position noise with standard deviation
    noise_std_m + noise_per_m * d, and a delivery latency (the closed loop applies it;
    the detection carries its capture time). Off by default as in the paper's simulation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from safeyaw.angles import wrap_pi

__all__ = ["Camera", "Detection", "disc_in_fov", "disc_in_range"]


@dataclass(frozen=True)
class Detection:
    """One obstacle seen in one frame.

    Parameters
    ----------
    obstacle_id : int
        Index of the obstacle in its :class:`~safeyaw.sim.obstacles.ObstacleSet`.
    position_m : (3,) ndarray, m
        Estimated world position of the obstacle centre (truth plus noise, if any).
    time_s : float, s
        Capture time of the frame.
    range_m : float, m
        True horizontal distance from the UAV to the obstacle centre.
    bearing_rad : float, rad
        True inertial bearing of the obstacle centre from the UAV, in [-pi, pi).
    velocity_m_s : (3,) ndarray or None, m/s
        The obstacle's true velocity, when the frame carries it (the diagnostic
        ``camera.velocity``: a sensor that measures velocity, like the app channel's
        DETECTION flag bit 0); None for a position-only detection.
    """

    obstacle_id: int
    position_m: NDArray[np.float64]
    time_s: float
    range_m: float
    bearing_rad: float
    velocity_m_s: NDArray[np.float64] | None = None


def disc_in_range(rel_xy_m: ArrayLike, radius_m: float, range_m: float) -> NDArray[np.bool_]:
    """Rules 1 and 3 of the module docstring (outside the disc, whole disc within the
    range), vectorised over (N, 2) relative centres [m]; (N,) bool."""
    rel = np.atleast_2d(np.asarray(rel_xy_m, dtype=float))
    d = np.hypot(rel[:, 0], rel[:, 1])
    inside: NDArray[np.bool_] = (d > radius_m) & (d + radius_m <= range_m)
    return inside


def disc_in_fov(
    rel_xy_m: ArrayLike,
    radius_m: float,
    yaw_rad: float | NDArray[np.float64],
    half_fov_rad: float,
    range_m: float,
) -> NDArray[np.bool_]:
    """Whole-disc-in-FOV test (rules 1-3 in the module docstring), vectorised.

    Parameters
    ----------
    rel_xy_m : (N, 2) array_like, m
        Obstacle centres relative to the UAV in the horizontal plane (world axes).
    radius_m : float, m
        Disc radius.
    yaw_rad : float or (N,) ndarray, rad
        Inertial yaw of the camera axis.
    half_fov_rad : float, rad
        sigma.
    range_m : float, m
        rho.

    Returns
    -------
    (N,) ndarray of bool
        True where the whole disc lies inside the wedge and the range.
    """
    rel = np.atleast_2d(np.asarray(rel_xy_m, dtype=float))
    out = disc_in_range(rel, radius_m, range_m)
    if not np.any(out):
        return out
    d = np.hypot(rel[:, 0], rel[:, 1])
    phi = np.abs(wrap_pi(np.arctan2(rel[:, 1], rel[:, 0]) - yaw_rad))
    half_angle = np.arcsin(np.clip(radius_m / np.maximum(d, radius_m), 0.0, 1.0))
    in_fov: NDArray[np.bool_] = out & (phi + half_angle <= half_fov_rad)
    return in_fov


class Camera:
    """Frame-based camera; see the module docstring for the rule and the numbers.

    Parameters
    ----------
    half_fov_rad : float, rad
        sigma, in (0, pi/2].
    range_m : float, m
        rho, > 0.
    frame_rate_hz : float, Hz
        Frames per second, in (0, 1000]. Frame k is captured at k / frame_rate_hz.
    noise_std_m : float, m
        Constant part of the position noise standard deviation, >= 0.
    noise_per_m : float, m/m
        Range-proportional part of the noise standard deviation, >= 0.
    all_round : bool
        Diagnostic: detect within the range whatever the bearing (rule 2 off).
    """

    def __init__(
        self,
        half_fov_rad: float,
        range_m: float,
        frame_rate_hz: float,
        noise_std_m: float = 0.0,
        noise_per_m: float = 0.0,
        all_round: bool = False,
    ) -> None:
        checks = [
            ("half_fov_rad", half_fov_rad, 0.0 < half_fov_rad <= math.pi / 2, "(0, pi/2] rad"),
            ("range_m", range_m, range_m > 0.0, "> 0 m"),
            ("frame_rate_hz", frame_rate_hz, 0.0 < frame_rate_hz <= 1000.0, "(0, 1000] Hz"),
            ("noise_std_m", noise_std_m, noise_std_m >= 0.0, ">= 0 m"),
            ("noise_per_m", noise_per_m, noise_per_m >= 0.0, ">= 0"),
        ]
        for name, value, ok, rng in checks:
            if not (math.isfinite(value) and ok):
                raise ValueError(f"camera {name} must be in {rng}, got {value!r}")
        self.half_fov_rad = float(half_fov_rad)
        self.range_m = float(range_m)
        self.frame_rate_hz = float(frame_rate_hz)
        self.noise_std_m = float(noise_std_m)
        self.noise_per_m = float(noise_per_m)
        self.all_round = bool(all_round)

    @property
    def frame_period_s(self) -> float:
        """Time between frames (s)."""
        return 1.0 / self.frame_rate_hz

    def frame_times(self, t0_s: float, t1_s: float) -> NDArray[np.float64]:
        """Capture times k / frame_rate_hz that fall in (t0_s, t1_s] (s).

        Parameters
        ----------
        t0_s, t1_s : float, s
            Interval, exclusive at the start and inclusive at the end, so consecutive
            intervals see every frame exactly once (pass t0_s < 0 to include t = 0).
        """
        f = self.frame_rate_hz
        k0 = math.floor(t0_s * f + 1e-9) + 1
        k1 = math.floor(t1_s * f + 1e-9)
        return np.arange(k0, k1 + 1) / f

    def visible(
        self,
        uav_position_m: ArrayLike,
        yaw_rad: float,
        obstacle_positions_m: ArrayLike,
        radius_m: float,
    ) -> NDArray[np.bool_]:
        """Boolean mask of obstacles whose whole disc is in view (no noise, no frame timing).

        Parameters
        ----------
        uav_position_m : (3,) array_like, m
            UAV position (world).
        yaw_rad : float, rad
            Inertial yaw of the camera axis.
        obstacle_positions_m : (N, 3) array_like, m
            Obstacle centres (world).
        radius_m : float, m
            Obstacle radius.
        """
        obs = np.atleast_2d(np.asarray(obstacle_positions_m, dtype=float))
        rel = obs[:, :2] - np.asarray(uav_position_m, dtype=float)[:2]
        return self._seen(rel, radius_m, yaw_rad)

    def _seen(self, rel: NDArray[np.float64], radius_m: float, yaw_rad: float) -> NDArray[np.bool_]:
        if self.all_round:
            return disc_in_range(rel, radius_m, self.range_m)
        return disc_in_fov(rel, radius_m, yaw_rad, self.half_fov_rad, self.range_m)

    def detect(
        self,
        time_s: float,
        uav_position_m: ArrayLike,
        yaw_rad: float,
        obstacle_positions_m: ArrayLike,
        radius_m: float,
        rng: np.random.Generator | None = None,
        obstacle_velocities_m_s: NDArray[np.float64] | None = None,
    ) -> list[Detection]:
        """Detections of one frame captured at ``time_s``.

        Parameters
        ----------
        time_s : float, s
            Capture time (use :meth:`frame_times` to find frames).
        uav_position_m : (3,) array_like, m
            UAV position (world).
        yaw_rad : float, rad
            Inertial yaw of the camera axis.
        obstacle_positions_m : (N, 3) array_like, m
            True obstacle centres at ``time_s``.
        radius_m : float, m
            Obstacle radius.
        rng : numpy.random.Generator, optional
            Source of the position noise; required when the noise is non-zero.
        obstacle_velocities_m_s : (N, 3) array_like, m/s, optional
            True obstacle velocities at ``time_s``: each detection then carries its
            obstacle's (noise-free) velocity.

        Returns
        -------
        list of Detection
            One per obstacle in view, in obstacle order.
        """
        obs = np.atleast_2d(np.asarray(obstacle_positions_m, dtype=float))
        uav = np.asarray(uav_position_m, dtype=float)
        rel = obs[:, :2] - uav[:2]
        seen = np.flatnonzero(self._seen(rel, radius_m, yaw_rad))
        noisy = self.noise_std_m > 0.0 or self.noise_per_m > 0.0
        if noisy and rng is None and len(seen):
            raise ValueError("camera noise is on: pass rng (a numpy.random.Generator)")
        out: list[Detection] = []
        for i in seen:
            d = float(math.hypot(rel[i, 0], rel[i, 1]))
            pos = obs[i].copy()
            if noisy:
                # rng is not None here: checked above whenever a detection is noisy
                pos[:2] += cast(np.random.Generator, rng).normal(
                    0.0, self.noise_std_m + self.noise_per_m * d, size=2
                )
            pos.setflags(write=False)
            bearing = float(wrap_pi(math.atan2(rel[i, 1], rel[i, 0])))
            vel = None
            if obstacle_velocities_m_s is not None:
                vel = np.array(obstacle_velocities_m_s[i], dtype=float)
                vel.setflags(write=False)
            out.append(Detection(int(i), pos, float(time_s), d, bearing, vel))
        return out
