"""Dynamic spherical obstacles with exact, seeded trajectories.

Motion model ("bounce")
-----------------------
Each obstacle is a sphere of radius r (0.10 m in the paper) whose centre moves in the
horizontal plane at a fixed altitude, at constant speed, and reflects specularly off the
walls of a rectangular arena (its surface touches the wall at the bounce). Obstacles
pass through each other (no obstacle-obstacle contact). Per axis the motion is the
triangle-wave fold of free flight,

    u = x0 - lo + v t,  m = u mod 2L,  x(t) = lo + (m if m <= L else 2L - m),

with lo = wall + r and L = arena width - 2r, so position, velocity and acceleration (zero
between bounces) are exact at any time, with no integration and no time stepping.

Generation
----------
:func:`random_obstacles` draws from a ``numpy.random.Generator`` (seeded via
``numpy.random.default_rng(seed)``): start positions uniform in the arena, rejecting any
closer than ``keepout_m`` (centre to centre) to the UAV's start point, headings uniform
in [0, 2 pi), and every obstacle at the same ``speed_m_s``. The draw order is fixed
(positions, then headings, obstacle by obstacle), so a seed always gives the same set.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["ObstacleSet", "random_obstacles"]


@dataclass(frozen=True, eq=False)
class ObstacleSet:
    """A set of bouncing spheres (see the module docstring).

    Parameters
    ----------
    start_xy_m : (N, 2) ndarray, m
        Centres at t = 0, inside [x_min + r, x_max - r] x [y_min + r, y_max - r].
    velocity_xy_m_s : (N, 2) ndarray, m/s
        Velocities at t = 0.
    altitude_m : float, m
        Height of every centre.
    radius_m : float, m
        Sphere radius, > 0.
    arena_x_m, arena_y_m : (2,) tuple of float, m
        Arena walls [min, max]; each span must exceed 2 radius_m.
    """

    start_xy_m: NDArray[np.float64]
    velocity_xy_m_s: NDArray[np.float64]
    altitude_m: float
    radius_m: float
    arena_x_m: tuple[float, float]
    arena_y_m: tuple[float, float]
    if TYPE_CHECKING:  # set by __post_init__, not dataclass fields at run time
        _lo: NDArray[np.float64] = field(init=False, repr=False)
        _span: NDArray[np.float64] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        p = np.array(self.start_xy_m, dtype=float).reshape(-1, 2)
        v = np.array(self.velocity_xy_m_s, dtype=float).reshape(-1, 2)
        if p.shape != v.shape:
            raise ValueError("start_xy_m and velocity_xy_m_s must have the same shape (N, 2)")
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(v))):
            raise ValueError("obstacle start and velocity must be finite")
        r = float(self.radius_m)
        if not r > 0.0:
            raise ValueError(f"obstacles.radius_m must be > 0 m, got {r!r}")
        lo = np.array([self.arena_x_m[0], self.arena_y_m[0]], dtype=float) + r
        hi = np.array([self.arena_x_m[1], self.arena_y_m[1]], dtype=float) - r
        if np.any(hi <= lo):
            raise ValueError("each arena span must exceed 2 * radius_m")
        if np.any(p < lo - 1e-12) or np.any(p > hi + 1e-12):
            raise ValueError("obstacle start positions must keep the sphere inside the arena")
        p.setflags(write=False)
        v.setflags(write=False)
        object.__setattr__(self, "start_xy_m", p)
        object.__setattr__(self, "velocity_xy_m_s", v)
        object.__setattr__(self, "radius_m", r)
        object.__setattr__(self, "altitude_m", float(self.altitude_m))
        object.__setattr__(self, "_lo", lo)
        object.__setattr__(self, "_span", hi - lo)

    @property
    def count(self) -> int:
        """Number of obstacles N."""
        return len(self.start_xy_m)

    def _fold(self, t: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Folded coordinates: (position (..., N, 2), velocity sign (..., N, 2))."""
        t = np.asarray(t, dtype=float)[..., None, None]
        span = self._span
        u = self.start_xy_m - self._lo + self.velocity_xy_m_s * t
        m = np.mod(u, 2.0 * span)
        back = m > span
        np.subtract(2.0 * span, m, out=m, where=back)  # the way back: 2 span - m
        m += self._lo
        return m, np.where(back, -1.0, 1.0)

    def positions(self, t_s: ArrayLike) -> NDArray[np.float64]:
        """Centres at time(s) ``t_s``: (N, 3) for a scalar time, (T, N, 3) for (T,) times, m."""
        xy, _ = self._fold(t_s)
        z = np.full((*xy.shape[:-1], 1), self.altitude_m)
        return np.concatenate([xy, z], axis=-1)

    def velocities(self, t_s: ArrayLike) -> NDArray[np.float64]:
        """Velocities at time(s) ``t_s`` (shapes as :meth:`positions`), m/s.

        At a bounce instant the post-bounce velocity is returned.
        """
        _, sign = self._fold(t_s)
        vxy = sign * self.velocity_xy_m_s
        return np.concatenate([vxy, np.zeros((*vxy.shape[:-1], 1))], axis=-1)

    def positions_velocities(
        self, t_s: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """:meth:`positions` and :meth:`velocities` at once (one fold of the motion)."""
        xy, sign = self._fold(t_s)
        p = np.empty((*xy.shape[:-1], 3))
        p[..., :2] = xy
        p[..., 2] = self.altitude_m
        v = np.zeros_like(p)
        np.multiply(sign, self.velocity_xy_m_s, out=v[..., :2])
        return p, v

    def accelerations(self, t_s: ArrayLike) -> NDArray[np.float64]:
        """Accelerations at time(s) ``t_s``: zero between bounces (shapes as above), m/s^2."""
        shape = (*np.shape(t_s), self.count, 3)
        return np.zeros(shape)


def random_obstacles(
    rng: np.random.Generator | int,
    count: int,
    arena_x_m: tuple[float, float],
    arena_y_m: tuple[float, float],
    altitude_m: float,
    speed_m_s: float,
    radius_m: float = 0.10,
    keepout_xy_m: tuple[float, float] = (0.0, 0.0),
    keepout_m: float = 0.0,
    max_tries: int = 10000,
) -> ObstacleSet:
    """Draw a reproducible set of bouncing obstacles.

    Parameters
    ----------
    rng : numpy.random.Generator or int
        Random source, or a seed for ``numpy.random.default_rng``.
    count : int
        Number of obstacles, >= 0.
    arena_x_m, arena_y_m : (2,) tuple of float, m
        Arena walls.
    altitude_m : float, m
        Height of the obstacle centres.
    speed_m_s : float, m/s
        Speed of every obstacle, >= 0.
    radius_m : float, m
        Sphere radius.
    keepout_xy_m : (2,) tuple of float, m
        Centre of the start keep-out disc (the UAV's start point).
    keepout_m : float, m
        No obstacle starts with its centre closer than this to ``keepout_xy_m``.
    max_tries : int
        Rejection-sampling budget per obstacle.

    Returns
    -------
    ObstacleSet
    """
    if not isinstance(rng, np.random.Generator):
        rng = np.random.default_rng(rng)
    if not (isinstance(count, int) and count >= 0):
        raise ValueError(f"obstacles.count must be an int >= 0, got {count!r}")
    if not (math.isfinite(speed_m_s) and speed_m_s >= 0.0):
        raise ValueError(f"obstacles.speed_m_s must be >= 0 m/s, got {speed_m_s!r}")
    lo = np.array([arena_x_m[0], arena_y_m[0]], dtype=float) + radius_m
    hi = np.array([arena_x_m[1], arena_y_m[1]], dtype=float) - radius_m
    if np.any(hi <= lo):
        raise ValueError("each arena span must exceed 2 * obstacles.radius_m")
    keep = np.asarray(keepout_xy_m, dtype=float)
    start = np.empty((count, 2))
    heading = np.empty(count)
    for i in range(count):
        for _ in range(max_tries):
            p = lo + (hi - lo) * rng.random(2)
            if math.hypot(*(p - keep)) >= keepout_m:
                break
        else:
            raise ValueError(
                f"could not place obstacle {i} outside the {keepout_m} m start keep-out "
                f"in {max_tries} tries; enlarge the arena or reduce obstacles.keepout_m"
            )
        start[i] = p
        heading[i] = 2.0 * math.pi * rng.random()
    vel = speed_m_s * np.column_stack([np.cos(heading), np.sin(heading)])
    return ObstacleSet(
        start, vel, altitude_m, radius_m,
        cast("tuple[float, float]", tuple(arena_x_m)),
        cast("tuple[float, float]", tuple(arena_y_m)),
    )  # fmt: skip
