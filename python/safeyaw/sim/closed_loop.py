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
4. The plant (RK4 at ``timing.physics_dt_s``, :mod:`safeyaw.sim.plant`) is advanced
   by ``physics_steps_per_control`` steps holding those forces as motor commands.

Two implementations of this loop give the same flight to the last bit
(tests/test_sim_compiled.py). The default (``FlightOptions.plant = "compiled"``, core
backend) runs steps 2-4 and the logging in C (``sim/_plant.c``, the plant's float64
arithmetic operation for operation): one C call flies every tick between two camera
events, and Python runs step 1 at the capture and delivery ticks. The reference
(``plant = "python"``, and always with ``backend = "reference"``) runs every tick in
Python on :func:`safeyaw.sim.plant.list_stepper`.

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
On one core of the development machine a 32 s flight (16,000 ticks) takes about 0.05 s
on the infinity track and 0.1 s in the sine corridor with the compiled loop: the C
controller step and the plant a few us per tick, the camera and track updates at 8 Hz,
and the vectorised metrics over every tick and obstacle (most of the sine flight's time,
20 obstacles). The reference loop takes 0.3-0.5 s, most of it the Python plant.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from typing import TYPE_CHECKING, Any, NamedTuple, TypedDict, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from safeyaw.core._ffi import ffi, lib
from safeyaw.errors import SafeyawError, Status
from safeyaw.params import Sensor
from safeyaw.reference.control import MixerParams
from safeyaw.reference.controller import (
    ControllerParams,
    ControllerState,
    Setpoint,
    VehicleState,
    YawMethod,
)
from safeyaw.reference.safety import CbfParams, cbf_h
from safeyaw.sim.camera import Detection, disc_in_fov, disc_in_range
from safeyaw.sim.obstacles import ObstacleSet
from safeyaw.sim.plant import (
    compiled_constants,
    list_stepper,
    make_state,
    quat_from_yaw,
    yaw_from_quat,
    yaw_from_quats,
)
from safeyaw.sim.scenario import Scenario, min_distance_no_avoidance

if TYPE_CHECKING:
    from safeyaw.core.tracks import Tracks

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
    "safety-aware-explore": YawMethod.SAFETY_EXPLORE,  # ours
}
BACKENDS = ("core", "reference")
PLANTS = (None, "compiled", "python")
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
        Roll/pitch attitude gains [1/s^2, 1/s] (the yaw axis keeps its defaults); None:
        the controller defaults.
    record : bool
        Keep the time series in :attr:`FlightResult.trace`.
    plant : {"compiled", "python"} or None
        ``"compiled"``: the C plant and loop of ``sim/_plant.c`` run the ticks between
        camera events (core backend only); ``"python"``: the reference loop, tick by tick
        on the Python plant (:func:`safeyaw.sim.plant.list_stepper`). Both give the same
        flight to the last bit (tests/test_sim_compiled.py). None: compiled with the core
        backend, python with the reference backend.
    """

    backend: str = "core"
    duration_s: float | None = None
    encounter_m: float | None = None
    attitude_gains: tuple[float, float] | None = None
    record: bool = False
    plant: str | None = None

    def __post_init__(self) -> None:
        if self.backend not in BACKENDS:
            raise ValueError(f"backend must be one of {list(BACKENDS)}, got {self.backend!r}")
        if self.plant not in PLANTS:
            raise ValueError(f"plant must be one of {list(PLANTS)}, got {self.plant!r}")
        if self.plant == "compiled" and self.backend != "core":
            raise ValueError("plant 'compiled' runs the core controller: use backend 'core'")
        if self.duration_s is not None and not (
            math.isfinite(self.duration_s) and self.duration_s > 0
        ):
            raise ValueError(f"duration_s must be > 0 s or None, got {self.duration_s!r}")
        if self.encounter_m is not None and not self.encounter_m > 0:
            raise ValueError(f"encounter_m must be > 0 m or None, got {self.encounter_m!r}")

    @property
    def compiled_plant(self) -> bool:
        """True if the flight runs on the compiled plant and loop."""
        return self.plant == "compiled" or (self.plant is None and self.backend == "core")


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

        def clean(v: object) -> object:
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
    the controller saw, flags (T,) the step's ``ControllerFlag`` bits, tracks: per tick the
    obstacles the controller saw (ids, positions (n, 3), velocities (n, 3), tau_k),
    detections: list of (t_capture, id); with the core backend also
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
        cbf_sigma_k=scenario.safety.uncertainty_k,
        cbf_reversal=scenario.safety.reversal,
        cbf_margin_max_m=scenario.safety.uncertainty_max_m,
        cbf_floor=scenario.safety.floor,
        cbf_floor_m=scenario.safety.floor_m,
        uav_radius_m=veh.uav_radius_m,
        perception=replace(base.perception, sensor=sensor),
        yaw_method=ym,
        fixed_yaw_rad=0.0,
        yaw_shaping=scenario.yaw.shaping,
        yaw_rate_max_rad_s=scenario.yaw.rate_max_rad_s,
        yaw_accel_max_rad_s2=scenario.yaw.accel_max_rad_s2,
        explore_speed_m_s=scenario.obstacles.speed_m_s,
        explore_radius_m=scenario.obstacles.radius_m,
        thrust=replace(
            base.thrust,
            mass_kg=veh.mass_kg,
            min_vertical_force_n=0.1 * veh.mass_kg * base.thrust.gravity_m_s2,
        ),
        attitude=replace(att, k_q_per_s2=k_q, k_w_per_s=k_w, inertia_kg_m2=veh.inertia_kg_m2),
        mixer=MixerParams(
            arm_m=veh.arm_m,
            thrust_to_torque_m=veh.thrust_to_torque_m,
            thrust_max_n=veh.thrust_max_n,
        ),
    )


# ------------------------------------------------------------------ controller steppers


class _StepOutput(NamedTuple):
    """One controller step's outputs, as the flight loop reads them."""

    motor_force_n: list[float]  # the four motor forces [N]
    mu_m_s2: list[float]  # the filtered virtual acceleration [m/s^2]
    psi_d_rad: float  # the yaw method's reference [rad]
    qp_status: int  # sy_status_t of the QP
    status: int  # sy_status_t of the step
    n_tracks: int  # obstacles the step used
    flags: int  # ControllerFlag bits


#: Tick times [s] (float64, typed as numpy infers ``arange(n) * dt``).
_Times = NDArray[np.floating[Any]]


class _CoreStepper:
    """sy_controller_step with every struct allocated once; tracks predicted in place."""

    def __init__(self, params: ControllerParams, tracks: Tracks) -> None:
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

    def step(
        self, t: float, s: Sequence[float], rd: Sequence[float], vd: Sequence[float],
        ad: Sequence[float],
    ) -> _StepOutput:  # fmt: skip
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
        return _StepOutput(
            list(out.motor_force_n),
            list(out.mu_m_s2),
            out.psi_d_rad,
            out.diag.qp_status,
            status,
            self._obs.count,
            out.diag.flags,
        )

    def tracks_input(self) -> tuple[np.ndarray, ...]:
        """The last step's obstacles as the controller saw them (the tracks predicted to
        the tick): ids, positions (n, 3) [m], velocities (n, 3) [m/s], tau_k [s]."""
        obs = self._obs
        n = obs.count
        return _obstacle_arrays(
            list(obs.id[0:n]),
            np.frombuffer(ffi.buffer(obs.position_m), dtype=np.float32)[: 3 * n],
            np.frombuffer(ffi.buffer(obs.velocity_m_s), dtype=np.float32)[: 3 * n],
            np.frombuffer(ffi.buffer(obs.tau_s), dtype=np.float32)[:n],
        )

    def perception_input(self) -> tuple[np.ndarray, ...]:
        """The last step's perception input: r_k [m], theta_k [rad], h_k [m/s^2], tau_k [s],
        and the exploration values e_j (safety-aware-explore; an empty array otherwise)."""
        pin = self._work.perception_in
        n = pin.count
        explore = np.array(list(pin.explore_h)) if pin.explore else np.zeros(0)
        arrays = (pin.r_m, pin.theta_rad, pin.h, pin.tau_s)
        return (*(np.array(list(a)[:n]) for a in arrays), explore)


def _obstacle_arrays(
    ids: Sequence[int] | NDArray[Any], pos: ArrayLike, vel: ArrayLike, tau: ArrayLike
) -> tuple[np.ndarray, ...]:
    n = len(ids)
    return (
        np.asarray(ids, dtype=int),
        np.asarray(pos, dtype=float).reshape(n, 3),
        np.asarray(vel, dtype=float).reshape(n, 3),
        np.asarray(tau, dtype=float).reshape(n),
    )


class _ReferenceStepper:
    """safeyaw.reference.controller_step on the same tracks (float64, slow)."""

    def __init__(self, params: ControllerParams, tracks: Tracks) -> None:
        from safeyaw.reference.controller import controller_step

        self._step = controller_step
        self._params = params
        self._tracks = tracks
        self._state = ControllerState()

    def step(
        self, t: float, s: Sequence[float], rd: Sequence[float], vd: Sequence[float],
        ad: Sequence[float],
    ) -> _StepOutput:  # fmt: skip
        obs = self._tracks.predict(t)
        self._obs = obs
        vehicle = VehicleState(r_m=s[0:3], v_m_s=s[3:6], q=s[6:10], w_rad_s=s[10:13])
        sp = Setpoint(r_d_m=rd, v_d_m_s=vd, a_d_m_s2=ad)
        out = self._step(vehicle, sp, obs, t, self._state, self._params)
        self._state = out.state
        return _StepOutput(
            out.motor_force_n.tolist(),
            out.mu_m_s2.tolist(),
            out.psi_d_rad,
            int(out.diag.qp_status),
            int(out.status),
            obs.count,
            int(out.diag.flags),
        )

    def tracks_input(self) -> tuple[np.ndarray, ...]:
        """As :meth:`_CoreStepper.tracks_input` (float32 values, from the C tracks)."""
        o = self._obs
        return _obstacle_arrays(o.id, o.position_m, o.velocity_m_s, o.tau_s)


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
    from safeyaw.core.tracks import Tracks

    options = FlightOptions() if options is None else options
    wall0 = time.perf_counter()
    params = controller_params(scenario, method, options)
    tim = scenario.timing
    dt_c = tim.control_dt_s
    duration = scenario.duration_s if options.duration_s is None else options.duration_s
    duration = min(duration, scenario.duration_s)
    n_ticks = math.floor(duration / dt_c + 1e-9) + 1
    t = np.arange(n_ticks) * dt_c
    rd_all, vd_all, ad_all = scenario.reference.evaluate(t)
    noisy = scenario.camera.noise_std_m > 0 or scenario.camera.noise_per_m > 0
    if noisy and noise_rng is None:
        raise ValueError("camera noise is on: pass noise_rng")
    tracks = Tracks(scenario.tracks.params())
    sensing = _Sensing(scenario, obstacles, t, tracks, noise_rng)
    veh = scenario.vehicle
    s0 = make_state(
        rd_all[0], quaternion=quat_from_yaw(0.0), motor_forces_n=[veh.hover_thrust_per_motor_n] * 4
    )
    run = _fly_compiled if options.compiled_plant else _fly_python
    log = run(scenario, params, options, tracks, sensing, s0, t, rd_all, vd_all, ad_all)

    # keep the ticks that have a control output (all of them unless the flight crashed)
    n_done = log.n_done
    t, pos_log, vel_log, q_log = t[:n_done], log.pos[:n_done], log.vel[:n_done], log.q[:n_done]
    rd_all = rd_all[:n_done]
    mu_arr = log.mu[:n_done]
    clock = time.perf_counter
    c3 = clock()
    metrics = _metrics(
        scenario, obstacles, options, t, pos_log, vel_log, q_log, mu_arr, rd_all,
        log.qp[:n_done], log.status[:n_done], sensing.detections, log.crash,
    )  # fmt: skip
    trace: dict[str, Any] | None = None
    if options.record:
        trace = {
            "t_s": t,
            "r_m": pos_log,
            "r_d_m": rd_all,
            "v_m_s": vel_log,
            "yaw_rad": yaw_from_quats(q_log),
            "psi_d_rad": log.psi[:n_done],
            "mu_m_s2": mu_arr,
            "qp_status": log.qp[:n_done],
            "obstacles_m": obstacles.positions(t) if obstacles.count else np.zeros((n_ticks, 0, 3)),
            "tracked": log.tracked[:n_done],
            "flags": log.flags[:n_done],
            "tracks": log.tracks,
            "detections": sensing.detections,
        }
        if log.perception is not None:
            trace["perception"] = log.perception
    wall = time.perf_counter() - wall0
    cost = {"camera_tracks": sensing.cost_s, "controller": log.cost_control_s,
            "plant": log.cost_plant_s, "metrics": clock() - c3}  # fmt: skip
    cost["other"] = wall - sum(cost.values())
    return FlightResult(metrics, wall, trace, cost)


class _Sensing:
    """Camera frames and the track updates of their detections (loop step 1), for both loops.

    ``ticks`` are the ticks at which :meth:`at_tick` has anything to do: capture ticks and
    delivery ticks (capture + latency); the compiled loop runs straight through the others.
    """

    def __init__(self, scenario: Scenario, obstacles: ObstacleSet, t: _Times,
                 tracks: Tracks, noise_rng: np.random.Generator | None) -> None:  # fmt: skip
        cam_cfg = scenario.camera
        self.camera = cam_cfg.camera()
        dt_c = scenario.timing.control_dt_s
        n_ticks = len(t)
        frames = self.camera.frame_times(-0.5 / self.camera.frame_rate_hz, float(t[-1]))
        capture_tick = np.ceil(frames / dt_c - 1e-6).astype(int)
        capture_tick = capture_tick[capture_tick < n_ticks]
        self.latency_ticks = math.ceil(cam_cfg.latency_s / dt_c - 1e-6)
        self.radius = obstacles.radius_m
        self.n_obs = obstacles.count
        self.t = t
        self.noise_rng = noise_rng
        self.update = tracks.update
        self.detections: list[tuple[float, int]] = []
        self.pending: list[tuple[int, list[Detection]]] = []  # (delivery tick, detections)
        self.cost_s = 0.0
        self.frame_index: dict[int, int] = {}
        self.truth_at_capture: NDArray[np.float64] | None = None
        self.velocity_at_capture: NDArray[np.float64] | None = None
        ticks: set[int] = set()
        if self.n_obs:
            self.truth_at_capture = obstacles.positions(t[capture_tick])  # (F, N, 3)
            if cam_cfg.velocity:
                self.velocity_at_capture = obstacles.velocities(t[capture_tick])
            self.frame_index = {int(k): i for i, k in enumerate(capture_tick)}
            ticks = {int(k) for k in capture_tick} | {
                int(k) + self.latency_ticks for k in capture_tick
            }
        self.ticks = sorted(k for k in ticks if k < n_ticks)

    def at_tick(self, k: int, s: Sequence[float]) -> None:
        """Tick k with plant state s (a sequence of 17 floats): capture, then deliveries."""
        c0 = time.perf_counter()
        tk = float(self.t[k])
        i = self.frame_index.get(k)
        if i is not None:
            vel = None if self.velocity_at_capture is None else self.velocity_at_capture[i]
            truth = cast("NDArray[np.float64]", self.truth_at_capture)  # set: a frame exists
            dets = self.camera.detect(
                tk, s[0:3], yaw_from_quat(s[6:10]), truth[i], self.radius, self.noise_rng, vel
            )
            if dets:
                self.pending.append((k + self.latency_ticks, dets))
                self.detections.extend((tk, d.obstacle_id) for d in dets)
        pending, upd, radius = self.pending, self.update, self.radius
        while pending and pending[0][0] <= k:
            _, dets = pending.pop(0)
            for d in dets:
                upd(d.obstacle_id, d.position_m, radius, d.time_s, d.velocity_m_s, now_s=tk)
        self.cost_s += time.perf_counter() - c0


@dataclass
class _FlightLog:
    """Per-tick logs of one flight (first ``n_done`` rows valid) and its loop costs [s]."""

    pos: np.ndarray
    vel: np.ndarray
    q: np.ndarray
    mu: np.ndarray
    psi: np.ndarray
    qp: np.ndarray
    status: np.ndarray
    tracked: np.ndarray
    flags: np.ndarray
    n_done: int = 0
    crash: str | None = None
    cost_control_s: float = 0.0
    cost_plant_s: float = 0.0
    perception: list[tuple[np.ndarray, ...]] | None = None
    tracks: list[tuple[np.ndarray, ...]] | None = None

    @classmethod
    def empty(cls, n: int) -> _FlightLog:
        return cls(
            pos=np.empty((n, 3)), vel=np.empty((n, 3)), q=np.empty((n, 4)),
            mu=np.empty((n, 3)), psi=np.empty(n), qp=np.zeros(n, dtype=np.int32),
            status=np.zeros(n, dtype=np.int32), tracked=np.zeros(n, dtype=np.int32),
            flags=np.zeros(n, dtype=np.int32),
        )  # fmt: skip


def _controller_error(status: int, where: str, t_s: float) -> str:
    return f"controller error: {SafeyawError(status, 'closed_loop', f'{where} at t = {t_s:.3f} s')}"


def _fly_python(
    scenario: Scenario, params: ControllerParams, options: FlightOptions, tracks: Tracks,
    sensing: _Sensing, s0: NDArray[np.float64], t: _Times,
    rd_all: NDArray[np.float64], vd_all: NDArray[np.float64], ad_all: NDArray[np.float64],
) -> _FlightLog:  # fmt: skip
    """The reference loop: the Python plant and the chosen controller, tick by tick."""
    n_ticks = len(t)
    log = _FlightLog.empty(n_ticks)
    stepper = (_CoreStepper if options.backend == "core" else _ReferenceStepper)(params, tracks)
    tim = scenario.timing
    advance = list_stepper(scenario.vehicle, tim.physics_dt_s, tim.physics_steps_per_control)
    rd_l: list[list[float]] = rd_all.tolist()
    vd_l: list[list[float]] = vd_all.tolist()
    ad_l: list[list[float]] = ad_all.tolist()
    s_l: list[float] = s0.tolist()
    record_perception = options.record and options.backend == "core"
    if record_perception:
        log.perception = []
    if options.record:
        log.tracks = []
    clock = time.perf_counter
    for k in range(n_ticks):
        tk = float(t[k])
        log.pos[k] = s_l[0:3]
        log.vel[k] = s_l[3:6]
        log.q[k] = s_l[6:10]
        if s_l[2] <= GROUND_Z_M or s_l[7] * s_l[7] + s_l[8] * s_l[8] > 0.5:
            log.crash = "ground" if s_l[2] <= GROUND_Z_M else "flipped"
            break
        sensing.at_tick(k, s_l)
        c1 = clock()
        try:
            motors, mu, psi_d, qp_status, status, n_tr, flags = stepper.step(
                tk, s_l, rd_l[k], vd_l[k], ad_l[k]
            )
        except SafeyawError as exc:
            log.crash = f"controller error: {exc}"
            break
        c2 = clock()
        log.cost_control_s += c2 - c1
        if record_perception:  # the core stepper; log.perception is a list
            perception = cast("list[tuple[np.ndarray, ...]]", log.perception)
            perception.append(cast(_CoreStepper, stepper).perception_input())
        if options.record:  # log.tracks is a list
            cast("list[tuple[np.ndarray, ...]]", log.tracks).append(stepper.tracks_input())
        log.mu[k] = mu
        log.psi[k] = psi_d
        log.qp[k] = qp_status
        log.status[k] = status
        log.tracked[k] = n_tr
        log.flags[k] = flags
        log.n_done = k + 1
        if k + 1 < n_ticks:
            s_l = advance(s_l, motors)
        log.cost_plant_s += clock() - c2
    return log


_EVENTS = {1: "ground", 2: "flipped"}  # sysim_event_t


def _fly_compiled(
    scenario: Scenario, params: ControllerParams, options: FlightOptions, tracks: Tracks,
    sensing: _Sensing, s0: NDArray[np.float64], t: _Times,
    rd_all: NDArray[np.float64], vd_all: NDArray[np.float64], ad_all: NDArray[np.float64],
) -> _FlightLog:  # fmt: skip
    """The same loop with the compiled plant (``_plant.c``): C runs the ticks between
    camera events in one call; Python does the camera and the track updates at them."""
    n_ticks = len(t)
    log = _FlightLog.empty(n_ticks)
    stepper = _CoreStepper(params, tracks)
    tim = scenario.timing
    loop = ffi.new("sysim_loop_t *")
    for name, value in compiled_constants(
        scenario.vehicle, tim.physics_dt_s, tim.physics_steps_per_control
    ).items():
        setattr(loop.plant, name, value)
    loop.params = stepper._c_params
    loop.state = stepper._state
    loop.work = stepper._work
    loop.input = stepper._inp
    loop.out = stepper._out
    loop.tracks = tracks.cdata
    loop.s = s0.tolist()
    loop.ground_z_m = GROUND_Z_M
    loop.n_ticks = n_ticks
    t_c = np.ascontiguousarray(t, dtype=float)
    ref = [np.ascontiguousarray(a, dtype=float) for a in (rd_all, vd_all, ad_all)]
    keep = [t_c, *ref]  # the C loop reads these; they live as long as this frame
    loop.t_s = ffi.from_buffer("double[]", t_c)
    loop.r_d_m = ffi.from_buffer("double[]", ref[0])
    loop.v_d_m_s = ffi.from_buffer("double[]", ref[1])
    loop.a_d_m_s2 = ffi.from_buffer("double[]", ref[2])
    loop.pos_m = ffi.from_buffer("double[]", log.pos)
    loop.vel_m_s = ffi.from_buffer("double[]", log.vel)
    loop.quat = ffi.from_buffer("double[]", log.q)
    loop.mu_m_s2 = ffi.from_buffer("double[]", log.mu)
    loop.psi_d_rad = ffi.from_buffer("double[]", log.psi)
    loop.qp_status = ffi.from_buffer("int[]", log.qp)
    loop.status = ffi.from_buffer("int[]", log.status)
    loop.tracked = ffi.from_buffer("int[]", log.tracked)
    loop.flags = ffi.from_buffer("int[]", log.flags)
    every_tick = options.record  # the trace records the perception input of every tick
    if every_tick:
        log.perception = []
        log.tracks = []
    k = 0  # the next tick to fly
    event = 0
    for e in range(n_ticks) if every_tick else sensing.ticks:
        if e > k:  # the ticks before the event: no camera, no update
            event = lib.sysim_run(loop, k, e)
            if event:
                break
        event = lib.sysim_observe(loop, e)
        if event:
            break
        sensing.at_tick(e, list(loop.s))
        event = lib.sysim_act(loop, e)
        if event:
            break
        if every_tick:  # log.perception and log.tracks are lists
            cast("list[tuple[np.ndarray, ...]]", log.perception).append(stepper.perception_input())
            cast("list[tuple[np.ndarray, ...]]", log.tracks).append(stepper.tracks_input())
        k = e + 1
    if event == 0 and k < n_ticks:
        event = lib.sysim_run(loop, k, n_ticks)
    del keep
    if event < 0:
        raise RuntimeError(f"compiled loop: bad input at tick {loop.n_done} (a bug)")
    log.n_done = loop.n_done
    if event == 3:
        where = "sy_tracks_predict" if loop.error_in_predict else "sy_controller_step"
        log.crash = _controller_error(loop.error_status, where, float(t[log.n_done]))
    elif event:
        log.crash = _EVENTS[event]
    log.cost_control_s = loop.cost_control_s
    log.cost_plant_s = loop.cost_plant_s
    return log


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


def _share(mask: np.ndarray, where: np.ndarray | None = None) -> float | None:
    if where is not None:
        mask = mask[where]
    return float(np.mean(mask)) if mask.size else None


#: Ticks per block of the (tick x obstacle) metrics: blocks that stay in the cache are
#: about 1.5x faster than whole-flight arrays, with the same doubles.
_METRIC_BLOCK_TICKS = 2048


def _distance_and_risk(
    obstacles: ObstacleSet, t: _Times, pos: NDArray[np.float64],
    vel: NDArray[np.float64], mu: NDArray[np.float64], cbf: CbfParams,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:  # fmt: skip
    """True centre distance (T, N) [m], h_k of eq. CBF at the controller's mu (T, N)
    [m/s^2] (the reference's :func:`~safeyaw.reference.safety.cbf_h`) and the horizontal
    relative centres (T, N, 2) [m], block by block."""
    n_t, n = len(t), obstacles.count
    dist, h, rel_xy = np.empty((n_t, n)), np.empty((n_t, n)), np.empty((n_t, n, 2))
    for a in range(0, n_t, _METRIC_BLOCK_TICKS):
        b = slice(a, min(n_t, a + _METRIC_BLOCK_TICKS))
        rc, vc = obstacles.positions_velocities(t[b])  # (B, N, 3) each
        d = rc - pos[b, None, :]
        h[b] = cbf_h(d, vc, vel[b, None, :], mu[b, None, :], cbf)
        dist[b] = np.linalg.norm(d, axis=-1)
        rel_xy[b] = d[..., :2]
    return dist, h, rel_xy


class _CommonMetrics(TypedDict):
    """The :class:`FlightMetrics` fields :func:`_metrics` fills the same way with or
    without obstacles."""

    qp_status_counts: dict[str, int]
    status_counts: dict[str, int]
    tracking_rms_m: float
    tracking_max_m: float
    detections: int
    duration_s: float
    crashed: bool
    crash: str | None
    min_altitude_m: float


def _common_metrics(
    t: _Times, pos: NDArray[np.float64], rd: NDArray[np.float64], qp_log: NDArray[np.int32],
    st_log: NDArray[np.int32], detections: list[tuple[float, int]], crash: str | None,
) -> _CommonMetrics:  # fmt: skip
    """The metrics that do not need the obstacles: status counts, tracking, crash."""
    err = np.linalg.norm(pos - rd, axis=1)

    def counts(log: NDArray[np.int32]) -> dict[str, int]:
        codes, cnts = np.unique(np.array(log), return_counts=True)
        return {Status(int(c)).name: int(k) for c, k in zip(codes, cnts, strict=True)}

    return {
        "qp_status_counts": counts(qp_log),
        "status_counts": counts(st_log),
        "tracking_rms_m": float(np.sqrt(np.mean(err**2))),
        "tracking_max_m": float(err.max()),
        "detections": len(detections),
        "duration_s": float(t[-1]),
        "crashed": crash is not None,
        "crash": crash,
        "min_altitude_m": float(pos[:, 2].min()),
    }


def _view_shares(
    scenario: Scenario, obstacles: ObstacleSet, q: NDArray[np.float64],
    dist: NDArray[np.float64], h: NDArray[np.float64], rel_xy: NDArray[np.float64],
) -> tuple[float | None, float | None, float | None]:  # fmt: skip
    """Shares of the flight's ticks in which the riskiest obstacle (least h_k) is visible
    (the camera's rule, on the truth), the same among ticks in which it is within range,
    and the share for the nearest obstacle."""
    cam = scenario.camera
    yaw = yaw_from_quats(q)
    rows = np.arange(len(dist))
    risky = np.argmin(h, axis=1)
    near = np.argmin(dist, axis=1)

    def visible(idx: np.ndarray) -> np.ndarray:
        rel = rel_xy[rows, idx]
        if cam.all_round:
            return disc_in_range(rel, obstacles.radius_m, cam.range_m)
        return disc_in_fov(rel, obstacles.radius_m, yaw, cam.half_fov_rad, cam.range_m)

    vis_risky = visible(risky)
    vis_near = vis_risky if np.array_equal(risky, near) else visible(near)
    in_range = dist[rows, risky] + obstacles.radius_m <= cam.range_m
    return _share(vis_risky), _share(vis_risky, in_range), _share(vis_near)


def _encounters(
    scenario: Scenario, options: FlightOptions, t: _Times, dist: NDArray[np.float64],
    detections: list[tuple[float, int]],
) -> tuple[list[float | None], int, int]:  # fmt: skip
    """Per encounter (an obstacle within R + 0.5 m, or ``options.encounter_m``) its lead
    time (onset minus the birth of the track live at onset, or minus the first detection
    during it; None if never detected), and the counts tracked at onset and never
    detected."""
    enc_m = scenario.barrier_radius_m + 0.5 if options.encounter_m is None else options.encounter_m
    timeout = scenario.tracks.timeout_s
    det_times: dict[int, list[float]] = {}
    for td, i in detections:
        det_times.setdefault(i, []).append(td)
    leads: list[float | None] = []
    tracked_at_onset = never = 0
    for i in range(dist.shape[1]):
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
    return leads, tracked_at_onset, never


def _metrics(
    scenario: Scenario, obstacles: ObstacleSet, options: FlightOptions, t: _Times,
    pos: NDArray[np.float64], vel: NDArray[np.float64], q: NDArray[np.float64],
    mu: NDArray[np.float64], rd: NDArray[np.float64], qp_log: NDArray[np.int32],
    st_log: NDArray[np.int32], detections: list[tuple[float, int]], crash: str | None,
) -> FlightMetrics:  # fmt: skip
    ok = crash is None
    dc, rb = scenario.collision_distance_m, scenario.barrier_radius_m
    common = _common_metrics(t, pos, rd, qp_log, st_log, detections, crash)
    if obstacles.count == 0:
        return FlightMetrics(
            collision_free=ok, safe=ok, min_distance_m=math.inf, min_clearance_m=math.inf,
            riskiest_in_view_share=None, riskiest_in_view_share_in_range=None,
            nearest_in_view_share=None, encounters=0, encounters_tracked_at_onset=0,
            encounters_never_detected=0, lead_time_min_s=None, lead_time_median_s=None,
            lead_times_s=[], threat=False, **common,
        )  # fmt: skip
    # true h_k at the controller's mu (the paper's eq. CBF, which ranks the risks), as the
    # controller would compute it with perfect tracks
    p = controller_params(scenario, YawMethod.FIXED, options)
    cbf = CbfParams(radius_m=rb, zeta=p.cbf_zeta, omega_n_rad_s=p.cbf_omega_n_rad_s)
    dist, h, rel_xy = _distance_and_risk(obstacles, t, pos, vel, mu, cbf)
    dmin = float(dist.min())
    risky_share, risky_share_in_range, near_share = _view_shares(
        scenario, obstacles, q, dist, h, rel_xy
    )
    leads, tracked_at_onset, never = _encounters(scenario, options, t, dist, detections)
    valid = [x for x in leads if x is not None]
    threat = min_distance_no_avoidance(scenario, obstacles) < rb
    return FlightMetrics(
        collision_free=ok and dmin > dc,
        safe=ok and dmin >= rb,
        min_distance_m=dmin,
        min_clearance_m=dmin - dc,
        riskiest_in_view_share=risky_share,
        riskiest_in_view_share_in_range=risky_share_in_range,
        nearest_in_view_share=near_share,
        encounters=len(leads),
        encounters_tracked_at_onset=tracked_at_onset,
        encounters_never_detected=never,
        lead_time_min_s=min(valid) if valid else None,
        lead_time_median_s=float(np.median(valid)) if valid else None,
        lead_times_s=leads,
        threat=bool(threat),
        **common,
    )
