"""One closed-loop flight of the paper's Section IV: plant, camera, C tracks, controller.

Loop (one control period of ``timing.control_dt_s``, 2 ms = 500 Hz)
-------------------------------------------------------------------
1. Camera frames fall at k / ``camera.frame_rate_hz``. A frame is taken at the first
   control tick at or after its nominal time (at most one control period late: with 8 Hz
   and 500 Hz even frames are exact and odd ones 1 ms late), from the UAV's true pose
   and the obstacles' true positions at that tick, with the whole-disc-in-FOV rule of
   :mod:`safeyaw.sim.camera`. Its detections are delivered ``camera.latency_s`` later
   (at the first tick at or after capture + latency) to the C track table
   (:class:`safeyaw.core.tracks.Tracks`, position only: the velocity is estimated by the
   tracks' alpha-beta filter), stamped with the capture time.
2. The tracks are predicted to the tick (``sy_tracks_predict``) **straight into the
   controller's input struct**: the controller sees only the tracks, never the truth.
3. The controller (``backend="core"``: ``sy_controller_step`` through cffi with reused
   structs; ``backend="reference"``: :func:`safeyaw.reference.controller_step`, float64,
   for cross-checks) gets the plant state and r_d, v_d, a_d of the scenario's reference at
   the tick, and returns four motor forces.
4. The plant (:func:`safeyaw.sim.plant.step`, RK4 at ``timing.physics_dt_s``) is advanced
   by ``physics_steps_per_control`` steps holding those forces as motor commands.

Start: at rest at r_d(0), motors at hover thrust, yaw 0 (world +x: the corridor axis of
the sine profile, the long axis of the infinity figure), the same for every method.

Controller parameters (:func:`controller_params`)
-------------------------------------------------
Defaults of :class:`~safeyaw.reference.controller.ControllerParams` except what the
scenario fixes: vehicle mass (f_d), inertia (attitude law), mixer geometry and motor
limit, ``uav_radius_m`` and ``safety.safety_factor`` (so the controller's barrier radius
is the scenario's R), the perception sensor = the simulated camera (sigma, rho; kappa =
max(45 deg, sigma), since Q >= 0 needs kappa >= sigma), the yaw method, and
``fixed_yaw_rad`` = 0 (the start yaw). The attitude gains are the controller's defaults
unless ``FlightOptions.attitude_gains`` says otherwise.

Metrics (:class:`FlightMetrics`), all from the truth, sampled at every control tick
-----------------------------------------------------------------------------------
- ``collision_free``: min centre distance > D = r_obs + r_uav (the boundaries never touch);
  ``safe``: min centre distance >= R = safety_factor * D (see :mod:`safeyaw.sim.scenario`);
  ``min_distance_m`` and ``min_clearance_m`` = min distance - D. Between 2 ms samples the
  true minimum is missed by at most about (v_rel dt)^2 / (2 D) < 0.1 mm.
- ``riskiest_in_view_share``: share of ticks at which the riskiest obstacle, the one with
  the smallest TRUE h_k (eq. ``CBF`` with the true relative state, evaluated at the
  controller's filtered mu of that tick), is detectable (whole disc in the FOV and range);
  ``riskiest_in_view_share_in_range``: the same over the ticks where that obstacle is
  within the camera range rho (only then can any yaw see it), None if never;
  ``nearest_in_view_share``: the same with the nearest obstacle (smallest distance).
- Detection lead time: an *encounter* is a maximal interval with an obstacle's true
  centre distance < ``FlightOptions.encounter_m`` (default R + 0.5 m). Its lead time is
  onset time minus the birth time of the obstacle's track live at the onset (a track is
  born at a detection that follows no detection of that obstacle within the tracks'
  ``tracks.timeout_s``, the C table's expiry rule). Without a live track at the onset the lead
  time is minus the delay to the first detection inside the encounter, or None if the
  obstacle was never detected during it. Per flight: ``encounters``,
  ``encounters_tracked_at_onset``, ``encounters_never_detected``, ``lead_time_min_s``,
  ``lead_time_median_s`` (over encounters with a lead time) and the list ``lead_times_s``.
- ``qp_status_counts``: ticks per QP status name (OK, QP_INFEASIBLE, QP_ITERATION_LIMIT);
  ``status_counts``: ticks per controller status name.
- ``tracking_rms_m``: RMS over the ticks of |r - r_d| (3-D); ``tracking_max_m``.
- ``crashed`` (with ``crash`` = "ground", "flipped" or "controller error: ..."): the flight
  ended early because the UAV reached the floor (z <= 0), turned upside down (body z
  pointing down) or the C controller returned an error status. A crashed flight counts as
  neither collision-free nor safe (conservative: the mission failed); the metrics cover
  the ticks flown. ``min_altitude_m``: lowest altitude flown.
- ``threat``: with no avoidance (a UAV flying r_d exactly) some obstacle would come
  within R over the scenario's whole duration, even when ``duration_s`` truncates the
  flight (:func:`safeyaw.sim.scenario.min_distance_no_avoidance`).

Cost
----
About 40 us per control tick on one core of the development machine: the plant's two
RK4 steps in Python (~18 us), the C step (perception grid search, QP) and the cffi
traffic; the camera (8 Hz) and the vectorised metrics are a few per cent. A 32 s flight
takes 0.5-1 s.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np

from safeyaw.errors import SafeyawError, Status
from safeyaw.params import Sensor
from safeyaw.reference.control import AttitudeParams, MixerParams
from safeyaw.reference.controller import (
    ControllerParams,
    ControllerState,
    Setpoint,
    VehicleState,
    YawMethod,
)
from safeyaw.sim.camera import disc_in_fov, disc_in_range
from safeyaw.sim.obstacles import ObstacleSet
from safeyaw.sim.plant import list_stepper, make_state, quat_from_yaw
from safeyaw.sim.scenario import Scenario, min_distance_no_avoidance

__all__ = [
    "METHODS",
    "FlightMetrics",
    "FlightOptions",
    "FlightResult",
    "controller_params",
    "fly",
    "run_flight",
]

#: CLI names of the yaw methods (paper, Section IV).
METHODS: dict[str, YawMethod] = {
    "safety-aware": YawMethod.SAFETY_AWARE,
    "fixed": YawMethod.FIXED,
    "look-ahead": YawMethod.LOOK_AHEAD,
    "nearest": YawMethod.NEAREST,
}
BACKENDS = ("core", "reference")
_KAPPA_MIN_RAD = math.radians(45.0)  # sy_sensor_default's kappa
#: The floor of the arena (world z up): a UAV at or below it has crashed [m].
GROUND_Z_M = 0.0


@dataclass(frozen=True)
class FlightOptions:
    """Knobs of the closed loop that are not part of the scenario file.

    Parameters
    ----------
    backend : {"core", "reference"}
        The C core (what flies) or the float64 reference controller.
    duration_s : float or None, s
        Simulate only the first ``duration_s`` of the flight (tests, quick looks);
        None: the scenario's whole duration.
    encounter_m : float or None, m
        Encounter distance of the lead-time metric; None: R + 0.5 m.
    attitude_gains : (k_q, k_w) or None
        Attitude gains [1/s^2, 1/s]; None: the controller defaults.
    record : bool
        Keep the time series in :attr:`FlightResult.trace`.
    """

    backend: str = "core"
    duration_s: float | None = None
    encounter_m: float | None = None
    attitude_gains: tuple[float, float] | None = None
    record: bool = False

    def __post_init__(self) -> None:
        if self.backend not in BACKENDS:
            raise ValueError(f"backend must be one of {list(BACKENDS)}, got {self.backend!r}")
        if self.duration_s is not None and not (
            math.isfinite(self.duration_s) and self.duration_s > 0
        ):
            raise ValueError(f"duration_s must be > 0 s or None, got {self.duration_s!r}")
        if self.encounter_m is not None and not self.encounter_m > 0:
            raise ValueError(f"encounter_m must be > 0 m or None, got {self.encounter_m!r}")


@dataclass(frozen=True)
class FlightMetrics:
    """Per-flight metrics (definitions in the module docstring)."""

    collision_free: bool
    safe: bool
    min_distance_m: float
    min_clearance_m: float
    riskiest_in_view_share: float | None
    riskiest_in_view_share_in_range: float | None
    nearest_in_view_share: float | None
    encounters: int
    encounters_tracked_at_onset: int
    encounters_never_detected: int
    lead_time_min_s: float | None
    lead_time_median_s: float | None
    lead_times_s: list[float | None]
    qp_status_counts: dict[str, int]
    status_counts: dict[str, int]
    tracking_rms_m: float
    tracking_max_m: float
    threat: bool
    detections: int
    duration_s: float
    crashed: bool
    crash: str | None
    min_altitude_m: float

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (inf becomes None)."""

        def clean(v):
            if isinstance(v, float) and not math.isfinite(v):
                return None
            if isinstance(v, list):
                return [clean(x) for x in v]
            return v

        return {k: clean(v) for k, v in asdict(self).items()}


@dataclass
class FlightResult:
    """A flight's metrics, its wall time and (with ``record``) its time series.

    ``trace`` keys: t_s (T,), r_m (T, 3), r_d_m (T, 3), v_m_s (T, 3), yaw_rad, psi_d_rad,
    mu_m_s2 (T, 3), qp_status, obstacles_m (T, N, 3) (truth), tracked (T,) count of tracks
    the controller saw, detections: list of (t_capture, id); with the core backend also
    perception: per tick the controller's perception input (r_k, theta_k, h_k, tau_k)
    arrays, from which the risk density of that tick follows.

    ``cost_s`` splits ``wall_s`` [s]: camera_tracks (frames, detections, track updates),
    controller (track prediction and the controller step, cffi included), plant (RK4),
    metrics, other (setup, logging, the trace).
    """

    metrics: FlightMetrics
    wall_s: float
    trace: dict[str, Any] | None = field(default=None, repr=False)
    cost_s: dict[str, float] = field(default_factory=dict)


def controller_params(
    scenario: Scenario, method: str | YawMethod, options: FlightOptions | None = None
) -> ControllerParams:
    """Controller parameters for a scenario and yaw method (rules in the module docstring)."""
    options = FlightOptions() if options is None else options
    if isinstance(method, str):
        if method not in METHODS:
            raise ValueError(f"method must be one of {list(METHODS)}, got {method!r}")
        ym = METHODS[method]
    else:
        ym = YawMethod(method)
    veh = scenario.vehicle
    cam = scenario.camera
    base = ControllerParams()
    sigma = cam.half_fov_rad
    sensor = Sensor(
        half_fov=sigma,
        kappa=max(_KAPPA_MIN_RAD, sigma),
        range=cam.range_m,
        quality=base.perception.sensor.quality,
    )
    att = base.attitude
    k_q, k_w = options.attitude_gains or (att.k_q_per_s2, att.k_w_per_s)
    return replace(
        base,
        safety_factor=scenario.safety.safety_factor,
        uav_radius_m=veh.uav_radius_m,
        perception=replace(base.perception, sensor=sensor),
        yaw_method=ym,
        fixed_yaw_rad=0.0,
        thrust=replace(
            base.thrust,
            mass_kg=veh.mass_kg,
            min_vertical_force_n=0.1 * veh.mass_kg * base.thrust.gravity_m_s2,
        ),
        attitude=AttitudeParams(k_q_per_s2=k_q, k_w_per_s=k_w, inertia_kg_m2=veh.inertia_kg_m2),
        mixer=MixerParams(
            arm_m=veh.arm_m,
            thrust_to_torque_m=veh.thrust_to_torque_m,
            thrust_max_n=veh.thrust_max_n,
        ),
    )


# ------------------------------------------------------------------ controller steppers


class _CoreStepper:
    """sy_controller_step with every struct allocated once; tracks predicted in place."""

    def __init__(self, params: ControllerParams, tracks) -> None:
        from safeyaw.core._ffi import ffi, lib
        from safeyaw.core.controller import controller_params_to_c

        self._lib = lib
        self._c_params = controller_params_to_c(params)
        self._state = ffi.new("sy_controller_state_t *")
        self._work = ffi.new("sy_controller_work_t *")
        self._out = ffi.new("sy_controller_output_t *")
        self._inp = ffi.new("sy_controller_input_t *")
        self._obs = ffi.addressof(self._inp[0], "obstacles")
        self._tracks = tracks.cdata
        self._inp.has_yaw_d = 0
        status = lib.sy_controller_state_init(self._state, 0.0)
        if status < 0:
            raise SafeyawError(status, "closed_loop", "sy_controller_state_init")

    def step(self, t, s, rd, vd, ad):
        lib, inp, out = self._lib, self._inp, self._out
        status = lib.sy_tracks_predict(self._tracks, t, self._obs)
        if status < 0:
            raise SafeyawError(status, "closed_loop", f"sy_tracks_predict at t = {t:.3f} s")
        inp.t_s = t
        inp.r_m = s[0:3]
        inp.v_m_s = s[3:6]
        inp.q = s[6:10]
        inp.w_rad_s = s[10:13]
        inp.r_d_m = rd
        inp.v_d_m_s = vd
        inp.a_d_m_s2 = ad
        status = lib.sy_controller_step(self._c_params, self._state, self._work, inp, out)
        if status < 0:
            raise SafeyawError(status, "closed_loop", f"sy_controller_step at t = {t:.3f} s")
        return (
            list(out.motor_force_n),
            list(out.mu_m_s2),
            out.psi_d_rad,
            out.diag.qp_status,
            status,
            self._obs.count,
        )

    def perception_input(self) -> tuple[np.ndarray, ...]:
        """The last step's perception input: r_k [m], theta_k [rad], h_k [m/s^2], tau_k [s]."""
        pin = self._work.perception_in
        n = pin.count
        return tuple(np.array(list(a)[:n]) for a in (pin.r_m, pin.theta_rad, pin.h, pin.tau_s))


class _ReferenceStepper:
    """safeyaw.reference.controller_step on the same tracks (float64, slow)."""

    def __init__(self, params: ControllerParams, tracks) -> None:
        from safeyaw.reference.controller import controller_step

        self._step = controller_step
        self._params = params
        self._tracks = tracks
        self._state = ControllerState()

    def step(self, t, s, rd, vd, ad):
        obs = self._tracks.predict(t)
        vehicle = VehicleState(r_m=s[0:3], v_m_s=s[3:6], q=s[6:10], w_rad_s=s[10:13])
        sp = Setpoint(r_d_m=rd, v_d_m_s=vd, a_d_m_s2=ad)
        out = self._step(vehicle, sp, obs, t, self._state, self._params)
        self._state = out.state
        return (
            out.motor_force_n.tolist(),
            out.mu_m_s2.tolist(),
            out.psi_d_rad,
            int(out.diag.qp_status),
            int(out.status),
            obs.count,
        )


# ------------------------------------------------------------------ the flight


def fly(
    scenario: Scenario,
    obstacles: ObstacleSet,
    method: str | YawMethod = "safety-aware",
    options: FlightOptions | None = None,
    noise_rng: np.random.Generator | None = None,
) -> FlightResult:
    """Fly one flight against a given obstacle set (loop in the module docstring).

    Parameters
    ----------
    scenario : Scenario
    obstacles : ObstacleSet
        The true obstacles (the controller never sees them, only the tracks).
    method : str or YawMethod
        One of :data:`METHODS`.
    options : FlightOptions, optional
    noise_rng : numpy.random.Generator, optional
        Camera noise source; required only if the scenario's camera noise is on.

    Returns
    -------
    FlightResult
    """
    from safeyaw.core.tracks import Tracks, TracksParams

    options = FlightOptions() if options is None else options
    wall0 = time.perf_counter()
    params = controller_params(scenario, method, options)
    tim = scenario.timing
    dt_c = tim.control_dt_s
    n_sub = tim.physics_steps_per_control
    duration = scenario.duration_s if options.duration_s is None else options.duration_s
    duration = min(duration, scenario.duration_s)
    n_ticks = math.floor(duration / dt_c + 1e-9) + 1
    t = np.arange(n_ticks) * dt_c
    ref = scenario.reference
    rd_all, vd_all, ad_all = ref.evaluate(t)
    rd_l, vd_l, ad_l = rd_all.tolist(), vd_all.tolist(), ad_all.tolist()

    # camera frames -> capture ticks; delivery ticks with the latency
    cam_cfg = scenario.camera
    camera = cam_cfg.camera()
    frames = camera.frame_times(-0.5 / camera.frame_rate_hz, float(t[-1]))  # from t = 0
    capture_tick = np.ceil(frames / dt_c - 1e-6).astype(int)
    capture_tick = capture_tick[capture_tick < n_ticks]
    is_capture = np.zeros(n_ticks, dtype=bool)
    is_capture[capture_tick] = True
    latency_ticks = math.ceil(cam_cfg.latency_s / dt_c - 1e-6)
    radius = obstacles.radius_m
    n_obs = obstacles.count
    noisy = cam_cfg.noise_std_m > 0 or cam_cfg.noise_per_m > 0
    if noisy and noise_rng is None:
        raise ValueError("camera noise is on: pass noise_rng")

    tracks = Tracks(TracksParams(timeout_s=scenario.tracks.timeout_s))
    stepper = (_CoreStepper if options.backend == "core" else _ReferenceStepper)(params, tracks)
    veh = scenario.vehicle
    hover = veh.hover_thrust_per_motor_n
    s = make_state(rd_all[0], quaternion=quat_from_yaw(0.0), motor_forces_n=[hover] * 4)
    s_l = s.tolist()
    advance = list_stepper(veh, tim.physics_dt_s, n_sub)

    pos_log = np.empty((n_ticks, 3))
    vel_log = np.empty((n_ticks, 3))
    q_log = np.empty((n_ticks, 4))
    mu_log = []
    psi_log = []
    qp_log = []
    st_log = []
    ntr_log = []
    detections: list[tuple[float, int]] = []
    pending: list[tuple[int, list]] = []  # (delivery tick, detections)
    if n_obs:
        truth_at_capture = obstacles.positions(t[capture_tick])  # (F, N, 3)
    frame_index = {int(k): i for i, k in enumerate(capture_tick)}
    upd = tracks.update
    record_perception = options.record and options.backend == "core"
    perception_log: list[tuple[np.ndarray, ...]] = []
    crash: str | None = None
    clock = time.perf_counter
    cost_sense = cost_control = cost_plant = 0.0  # s, the split of FlightResult.cost_s
    for k in range(n_ticks):
        tk = float(t[k])
        pos_log[k] = s_l[0:3]
        vel_log[k] = s_l[3:6]
        q_log[k] = s_l[6:10]
        if s_l[2] <= GROUND_Z_M or s_l[7] * s_l[7] + s_l[8] * s_l[8] > 0.5:
            crash = "ground" if s_l[2] <= GROUND_Z_M else "flipped"
            break
        c0 = clock()
        if is_capture[k] and n_obs:
            dets = camera.detect(
                tk, s_l[0:3], _yaw(s_l), truth_at_capture[frame_index[k]], radius, noise_rng
            )
            if dets:
                pending.append((k + latency_ticks, dets))
                detections.extend((tk, d.obstacle_id) for d in dets)
        while pending and pending[0][0] <= k:
            _, dets = pending.pop(0)
            for d in dets:
                upd(d.obstacle_id, d.position_m, radius, d.time_s, now_s=tk)
        c1 = clock()
        cost_sense += c1 - c0
        try:
            motors, mu, psi_d, qp_status, status, n_tr = stepper.step(
                tk, s_l, rd_l[k], vd_l[k], ad_l[k]
            )
        except SafeyawError as exc:
            crash = f"controller error: {exc}"
            break
        c2 = clock()
        cost_control += c2 - c1
        if record_perception:
            perception_log.append(stepper.perception_input())
        mu_log.append(mu)
        psi_log.append(psi_d)
        qp_log.append(qp_status)
        st_log.append(status)
        ntr_log.append(n_tr)
        if k + 1 < n_ticks:
            s_l = advance(s_l, motors)
        cost_plant += clock() - c2

    # keep the ticks that have a control output (all of them unless the flight crashed)
    n_done = len(mu_log)
    t, pos_log, vel_log, q_log = t[:n_done], pos_log[:n_done], vel_log[:n_done], q_log[:n_done]
    rd_all = rd_all[:n_done]
    mu_arr = np.array(mu_log).reshape(n_done, 3)
    c3 = clock()
    metrics = _metrics(
        scenario, obstacles, options, t, pos_log, vel_log, q_log, mu_arr, rd_all, qp_log,
        st_log, detections, crash,
    )  # fmt: skip
    trace = None
    if options.record:
        trace = {
            "t_s": t,
            "r_m": pos_log,
            "r_d_m": rd_all,
            "v_m_s": vel_log,
            "yaw_rad": _yaw_array(q_log),
            "psi_d_rad": np.array(psi_log),
            "mu_m_s2": mu_arr,
            "qp_status": np.array(qp_log),
            "obstacles_m": obstacles.positions(t) if n_obs else np.zeros((n_ticks, 0, 3)),
            "tracked": np.array(ntr_log),
            "detections": detections,
        }
        if record_perception:
            trace["perception"] = perception_log
    wall = time.perf_counter() - wall0
    cost = {"camera_tracks": cost_sense, "controller": cost_control, "plant": cost_plant,
            "metrics": clock() - c3}  # fmt: skip
    cost["other"] = wall - sum(cost.values())
    return FlightResult(metrics, wall, trace, cost)


def run_flight(
    scenario: Scenario,
    flight: int,
    method: str | YawMethod = "safety-aware",
    seed: int | None = None,
    options: FlightOptions | None = None,
) -> FlightResult:
    """Flight number ``flight`` of a study: obstacles from ``default_rng([seed, flight])``
    (:meth:`Scenario.obstacle_set`), camera noise from ``default_rng([seed, flight, 1])``,
    so every method flies the same obstacles, whatever the job count."""
    base = scenario.study.seed if seed is None else seed
    obstacles = scenario.obstacle_set(flight, base)
    rng = np.random.default_rng([int(base), int(flight), 1])
    return fly(scenario, obstacles, method, options, rng)


# ------------------------------------------------------------------ metrics


def _yaw(s) -> float:
    w, x, y, z = s[6:10]
    return math.atan2(2.0 * (x * y + w * z), 1.0 - 2.0 * (y * y + z * z))


def _yaw_array(q: np.ndarray) -> np.ndarray:
    """Yaw of body x projected on the plane, for (T, 4) quaternions [w, x, y, z]."""
    w, x, y, z = np.asarray(q).T
    return np.arctan2(2.0 * (x * y + w * z), 1.0 - 2.0 * (y * y + z * z))


def _share(mask: np.ndarray, where: np.ndarray | None = None) -> float | None:
    if where is not None:
        mask = mask[where]
    return float(np.mean(mask)) if mask.size else None


def _metrics(
    scenario, obstacles, options, t, pos, vel, q, mu, rd, qp_log, st_log, detections, crash
):
    n = obstacles.count
    ok = crash is None
    dc, rb = scenario.collision_distance_m, scenario.barrier_radius_m
    err = np.linalg.norm(pos - rd, axis=1)
    qp_counts: dict[str, int] = {}
    for code, cnt in zip(*np.unique(np.array(qp_log), return_counts=True), strict=True):
        qp_counts[Status(int(code)).name] = int(cnt)
    st_counts: dict[str, int] = {}
    for code, cnt in zip(*np.unique(np.array(st_log), return_counts=True), strict=True):
        st_counts[Status(int(code)).name] = int(cnt)
    common = {
        "qp_status_counts": qp_counts,
        "status_counts": st_counts,
        "tracking_rms_m": float(np.sqrt(np.mean(err**2))),
        "tracking_max_m": float(err.max()),
        "detections": len(detections),
        "duration_s": float(t[-1]),
        "crashed": not ok,
        "crash": crash,
        "min_altitude_m": float(pos[:, 2].min()),
    }
    if n == 0:
        return FlightMetrics(
            collision_free=ok, safe=ok, min_distance_m=math.inf, min_clearance_m=math.inf,
            riskiest_in_view_share=None, riskiest_in_view_share_in_range=None,
            nearest_in_view_share=None, encounters=0, encounters_tracked_at_onset=0,
            encounters_never_detected=0, lead_time_min_s=None, lead_time_median_s=None,
            lead_times_s=[], threat=False, **common,
        )  # fmt: skip
    rc = obstacles.positions(t)  # (T, N, 3)
    vc = obstacles.velocities(t)
    d = rc - pos[:, None, :]
    dist = np.linalg.norm(d, axis=-1)  # (T, N)
    dmin = float(dist.min())
    # true h_k at the controller's mu (eq. CBF), as the controller would with perfect tracks
    p = controller_params(scenario, YawMethod.FIXED, options)
    k1 = 2.0 * p.cbf_zeta * p.cbf_omega_n_rad_s
    k0 = p.cbf_omega_n_rad_s**2
    u = d / np.maximum(dist, 1e-9)[..., None]
    w = vc - vel[:, None, :]
    uw = np.einsum("tnk,tnk->tn", u, w)
    curv = (np.einsum("tnk,tnk->tn", w, w) - uw**2) / np.maximum(dist, 1e-9)
    h = curv - np.einsum("tnk,tk->tn", u, mu) + k1 * uw + k0 * (dist - rb)
    # visibility of every obstacle at every tick (the camera's rule, truth)
    cam = scenario.camera
    yaw = _yaw_array(q)
    rel = d[..., :2].reshape(-1, 2)
    if cam.all_round:
        vis = disc_in_range(rel, obstacles.radius_m, cam.range_m).reshape(len(t), n)
    else:
        vis = disc_in_fov(
            rel, obstacles.radius_m, np.repeat(yaw, n), cam.half_fov_rad, cam.range_m
        ).reshape(len(t), n)
    rows = np.arange(len(t))
    risky = np.argmin(h, axis=1)
    near = np.argmin(dist, axis=1)
    in_range = dist[rows, risky] + obstacles.radius_m <= cam.range_m
    # encounters and lead times
    enc_m = rb + 0.5 if options.encounter_m is None else options.encounter_m
    timeout = scenario.tracks.timeout_s
    det_times: dict[int, list[float]] = {}
    for td, i in detections:
        det_times.setdefault(i, []).append(td)
    leads: list[float | None] = []
    tracked_at_onset = never = 0
    for i in range(n):
        close = dist[:, i] < enc_m
        if not close.any():
            continue
        edges = np.diff(close.astype(int), prepend=0, append=0)
        onsets = np.flatnonzero(edges == 1)
        ends = np.flatnonzero(edges == -1)  # exclusive
        dts = np.array(det_times.get(i, []))
        births = dts[np.r_[True, np.diff(dts) > timeout]] if dts.size else dts
        for a, b in zip(onsets, ends, strict=True):
            t_on, t_end = t[a], t[b - 1]
            before = dts[dts <= t_on + 1e-9]
            if before.size and t_on - before[-1] <= timeout:
                birth = births[births <= t_on + 1e-9][-1]
                leads.append(float(t_on - birth))
                tracked_at_onset += 1
                continue
            during = dts[(dts > t_on) & (dts <= t_end + 1e-9)]
            if during.size:
                leads.append(float(t_on - during[0]))
            else:
                leads.append(None)
                never += 1
    valid = [x for x in leads if x is not None]
    threat = min_distance_no_avoidance(scenario, obstacles) < rb
    return FlightMetrics(
        collision_free=ok and dmin > dc,
        safe=ok and dmin >= rb,
        min_distance_m=dmin,
        min_clearance_m=dmin - dc,
        riskiest_in_view_share=_share(vis[rows, risky]),
        riskiest_in_view_share_in_range=_share(vis[rows, risky], in_range),
        nearest_in_view_share=_share(vis[rows, near]),
        encounters=len(leads),
        encounters_tracked_at_onset=tracked_at_onset,
        encounters_never_detected=never,
        lead_time_min_s=min(valid) if valid else None,
        lead_time_median_s=float(np.median(valid)) if valid else None,
        lead_times_s=leads,
        threat=bool(threat),
        **common,
    )
