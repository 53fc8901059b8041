"""Angles: the one wrap convention of the package.

Every angle the package wraps goes to (-pi, pi] rad, the C core's convention
(``sy_wrap_pi``: psi_d, psi_cmd and the yaw method outputs are in (-pi, pi]).
"""

from __future__ import annotations

import math
from typing import overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["TWO_PI", "wrap_pi"]

TWO_PI = 2.0 * math.pi


@overload
def wrap_pi(angle: float) -> float: ...
@overload
def wrap_pi(angle: ArrayLike) -> float | NDArray[np.float64]: ...
def wrap_pi(angle: ArrayLike) -> float | NDArray[np.float64]:
    """``angle`` wrapped to (-pi, pi] rad: a float for a scalar, else an array of its shape."""
    a = np.asarray(angle, dtype=np.float64)
    w = np.remainder(a + math.pi, TWO_PI) - math.pi  # in [-pi, pi)
    out: NDArray[np.float64] = np.where(w <= -math.pi, w + TWO_PI, w)
    return float(out) if out.ndim == 0 else out
