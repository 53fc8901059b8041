"""Float64 reference of one obstacle track's Kalman filter (``docs/tracks.md``).

Written from the derivation in the docs, in matrix form, not from the C code
(``firmware/core/src/tracks.c`` works per axis on scalars): per axis the state is
x = [p, v], the motion x' = F x with F = [[1, dt], [0, 1]], a white acceleration held over
dt enters as Q = sigma_a^2 [[dt^4/4, dt^3/2], [dt^3/2, dt^2]], and a detection measures
p with variance R, H = [1, 0].

A manoeuvre (a bounce, a turn) is what the constant-velocity model cannot explain: when
the normalised innovation squared of the three axes, sum_k e_k^2 / S_k, exceeds the gate,
the track restarts from its last two detections z' and z, dt apart: x = [z, (z - z') / dt]
with the two-point estimator's covariance [[R, R / dt], [R / dt, 2 R / dt^2]] (p = z, and
v a difference of two independent measurements).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["KalmanParams", "KalmanTrack"]


@dataclass(frozen=True)
class KalmanParams:
    """The filter's parameters (the C ``sy_tracks_params_t`` fields of the same names).

    accel_std_m_s2 [m/s^2] >= 0, meas_std_m [m] > 0, gate_nis > 0, max_speed_m_s [m/s] > 0,
    min_dt_s [s] >= 0 (detections closer in time update without a prediction).
    """

    accel_std_m_s2: float = 0.25
    meas_std_m: float = 0.02
    gate_nis: float = 11.34
    max_speed_m_s: float = 10.0
    min_dt_s: float = 1e-3

    def __post_init__(self) -> None:
        checks = {
            "accel_std_m_s2": self.accel_std_m_s2 >= 0.0,
            "meas_std_m": self.meas_std_m > 0.0,
            "gate_nis": self.gate_nis > 0.0,
            "max_speed_m_s": self.max_speed_m_s > 0.0,
            "min_dt_s": self.min_dt_s >= 0.0,
        }
        for name, ok in checks.items():
            value = getattr(self, name)
            if not (np.isfinite(value) and ok):
                raise ValueError(f"{name} out of range: {value!r}")


@dataclass
class KalmanTrack:
    """One track: per-axis states ``x`` (3, 2) = [p, v] and covariances ``P`` (3, 2, 2).

    Start it with :meth:`start` (first sighting, or a detection that carries a
    velocity), then feed position-only detections to :meth:`update`.
    """

    params: KalmanParams = field(default_factory=KalmanParams)
    x: np.ndarray = field(default_factory=lambda: np.zeros((3, 2)))
    P: np.ndarray = field(default_factory=lambda: np.zeros((3, 2, 2)))
    t_s: float = 0.0
    manoeuvres: int = 0
    z_last: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def start(self, z: ArrayLike, t_s: float, velocity: ArrayLike | None = None) -> None:
        """A detection at ``t_s`` defines the state: p = z, and v = the measured velocity
        (variance R per s^2) or 0 with variance v_max^2 (any speed up to the cap)."""
        r = self.params.meas_std_m**2
        z = np.asarray(z, dtype=float)
        self.x = np.zeros((3, 2))
        self.x[:, 0] = z
        vv = r if velocity is not None else self.params.max_speed_m_s**2
        if velocity is not None:
            self.x[:, 1] = np.asarray(velocity, dtype=float)
        self.P = np.array([np.diag([r, vv]) for _ in range(3)])
        self.t_s = float(t_s)
        self.z_last = z.copy()

    def _propagate(self, P0: np.ndarray, dt: float) -> np.ndarray:
        f = np.array([[1.0, dt], [0.0, 1.0]])
        a2 = self.params.accel_std_m_s2**2
        q = a2 * np.array([[dt**4 / 4.0, dt**3 / 2.0], [dt**3 / 2.0, dt**2]])
        out: np.ndarray = f @ P0 @ f.T + q
        return out

    def update(self, z: ArrayLike, t_s: float) -> bool:
        """A position-only detection at ``t_s`` >= the last one; True if it failed the
        manoeuvre test (the velocity was re-opened)."""
        p = self.params
        dt = float(t_s) - self.t_s
        if dt < max(p.min_dt_s, 1e-4):  # 1e-4 s: SY_TRACK_KALMAN_MIN_DT_S
            dt = 0.0
        z = np.asarray(z, dtype=float)
        f = np.array([[1.0, dt], [0.0, 1.0]])
        h = np.array([1.0, 0.0])
        r = p.meas_std_m**2
        xp = self.x @ f.T  # (3, 2): each row F x
        pp = np.array([self._propagate(self.P[k], dt) for k in range(3)])
        e = z - xp[:, 0]
        s = np.array([h @ pp[k] @ h + r for k in range(3)])
        manoeuvre = dt > 0.0 and not float(np.sum(e**2 / s)) <= p.gate_nis
        if manoeuvre:
            self.x = np.column_stack([z, (z - self.z_last) / dt])
            two_point = np.array([[r, r / dt], [r / dt, 2.0 * r / dt**2]])
            self.P = np.array([two_point for _ in range(3)])
            self.manoeuvres += 1
        else:
            for k in range(3):
                gain = pp[k] @ h / s[k]
                self.x[k] = xp[k] + gain * e[k]
                self.P[k] = (np.eye(2) - np.outer(gain, h)) @ pp[k]
        self.t_s = float(t_s)  # as the C table: the last sighting is this one
        self.z_last = z.copy()
        return manoeuvre

    def predict_variance(self, t_s: float) -> np.ndarray:
        """Variance of the predicted position per axis at ``t_s``: (F P F^T + Q)[0, 0] over
        tau = t_s - the last sighting (m^2)."""
        tau = max(0.0, float(t_s) - self.t_s)
        return np.array([self._propagate(self.P[k], tau)[0, 0] for k in range(3)])

    def predict(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Position and velocity at ``t_s`` (constant velocity from the last sighting)."""
        tau = max(0.0, float(t_s) - self.t_s)
        return self.x[:, 0] + self.x[:, 1] * tau, self.x[:, 1].copy()
