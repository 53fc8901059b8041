"""Frozen, validated parameter objects shared by ``safeyaw.reference`` and ``safeyaw.core``.

Every constructor raises :class:`ValueError` naming the field and its valid range.
Angles are radians, lengths metres, times seconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

#: Angle steps (H sampling, yaw search) are multiples of this that divide 360 deg.
ANGLE_QUANTUM_RAD = math.radians(0.5)
MAX_POIS = 32  # SY_MAX_POIS in firmware/core/include/safeyaw/config.h
MAX_CANDIDATES = 8  # SY_MAX_CANDIDATES


def _finite(name: str, value: float) -> float:
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return value


def _array(name: str, values: object) -> np.ndarray:
    arr = np.array(values, dtype=float)
    if arr.ndim != 1:
        raise ValueError(f"{name} must be a 1-D array, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite (no NaN or inf)")
    arr.setflags(write=False)
    return arr


def angle_steps(name: str, step_rad: float, min_steps: int, max_steps: int) -> int:
    """Number of steps of ``step_rad`` in a full turn; the step must be a 0.5 deg multiple
    dividing 360 deg, giving between ``min_steps`` and ``max_steps`` steps."""
    step_rad = _finite(name, step_rad)
    quanta = step_rad / ANGLE_QUANTUM_RAD
    k = round(quanta)
    steps = 720 // k if k > 0 else 0
    if k <= 0 or abs(quanta - k) > 1e-4 or 720 % k or not min_steps <= steps <= max_steps:
        raise ValueError(
            f"{name} must be a multiple of 0.5 deg that divides 360 deg, between "
            f"{360 / max_steps:g} and {360 / min_steps:g} deg; got {math.degrees(step_rad):g} deg"
        )
    return steps


@dataclass(frozen=True)
class PointsOfInterest:
    """Points of interest of the density Phi (eq. PolarDensityFunction).

    Parameters
    ----------
    r : (N,) array_like, m
        Range r_k from the UAV's centre of mass, in the horizontal plane, >= 0.
    theta : (N,) array_like, rad
        Bearing theta_k in the inertially aligned body frame.
    alpha : (N,) array_like
        Peak height alpha_k (eq. Peak), >= 0.
    beta : (N,) array_like, 1/m^2
        Dissipation beta_k (eq. Dissipation), > 0.
    """

    r: np.ndarray
    theta: np.ndarray
    alpha: np.ndarray
    beta: np.ndarray

    if TYPE_CHECKING:
        # For the type checker only (the dataclass __init__ is used at run time): the
        # fields take any array_like; __post_init__ stores them as read-only arrays.
        def __init__(
            self, r: ArrayLike, theta: ArrayLike, alpha: ArrayLike, beta: ArrayLike
        ) -> None: ...

    def __post_init__(self) -> None:
        arrays = {k: _array(k, getattr(self, k)) for k in ("r", "theta", "alpha", "beta")}
        n = len(arrays["r"])
        for name, arr in arrays.items():
            if len(arr) != n:
                raise ValueError(f"{name} has {len(arr)} entries but r has {n}")
            object.__setattr__(self, name, arr)
        if np.any(arrays["r"] < 0):
            raise ValueError("r must be >= 0 m")
        if np.any(arrays["alpha"] < 0):
            raise ValueError("alpha must be >= 0")
        if np.any(arrays["beta"] <= 0):
            raise ValueError("beta must be > 0 1/m^2")

    @property
    def count(self) -> int:
        """Number of points N."""
        return len(self.r)


@dataclass(frozen=True)
class Sensor:
    """Camera model: half-FOV sigma, quality fall-off kappa, range rho.

    Parameters
    ----------
    half_fov : float, rad
        sigma, in (0, pi).
    kappa : float, rad
        kappa of eq. PolarQualityFunction, in [sigma, pi] (Q >= 0 needs kappa >= sigma).
    range : float, m
        rho, > 0.
    quality : {"cosine", "binary"}
        eq. PolarQualityFunction or eq. BinaryQualityFunction.
    """

    half_fov: float
    kappa: float
    range: float
    quality: str = "cosine"

    def __post_init__(self) -> None:
        sigma = _finite("half_fov", self.half_fov)
        kappa = _finite("kappa", self.kappa)
        rho = _finite("range", self.range)
        if not 0.0 < sigma < math.pi:
            raise ValueError(f"half_fov must be in (0, pi) rad, got {sigma!r}")
        if not sigma <= kappa <= math.pi:
            raise ValueError(
                f"kappa must be in [half_fov, pi] = [{sigma:g}, pi] rad, got {kappa!r}"
            )
        if not rho > 0.0:
            raise ValueError(f"range must be > 0 m, got {rho!r}")
        if self.quality not in ("cosine", "binary"):
            raise ValueError(f"quality must be 'cosine' or 'binary', got {self.quality!r}")
        object.__setattr__(self, "half_fov", sigma)
        object.__setattr__(self, "kappa", kappa)
        object.__setattr__(self, "range", rho)


@dataclass(frozen=True)
class YawSearch:
    """Yaw search settings (eqs. ObjectiveFunction5, DesiredYaw).

    Parameters
    ----------
    increment : float, rad
        Search grid step (the paper flies 9 deg): a 0.5 deg multiple dividing 360 deg,
        from 1 to 90 deg.
    penalty : float
        epsilon, the weight of the wrapped rate penalty, >= 0 [Gamma units / rad^2].
    h_step : float, rad
        Sampling step of H in the C core (the reference integrates adaptively):
        same rule as ``increment``, from 1 to 22.5 deg.
    max_candidates : int
        Grid local maxima refined, in [1, 8].
    """

    increment: float = math.radians(9.0)
    penalty: float = 0.0
    h_step: float = math.radians(9.0)
    max_candidates: int = 4
    search_steps: int = field(init=False, repr=False)
    grid_nodes: int = field(init=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "search_steps", angle_steps("increment", self.increment, 4, 360))
        object.__setattr__(self, "grid_nodes", angle_steps("h_step", self.h_step, 16, 360))
        penalty = _finite("penalty", self.penalty)
        if penalty < 0:
            raise ValueError(f"penalty must be >= 0, got {penalty!r}")
        object.__setattr__(self, "penalty", penalty)
        count = self.max_candidates
        if (
            isinstance(count, bool)
            or not isinstance(count, int)
            or not 1 <= count <= MAX_CANDIDATES
        ):
            raise ValueError(f"max_candidates must be an int in [1, {MAX_CANDIDATES}]")
