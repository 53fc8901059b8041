"""One full controller step backed by the float32 C core (``firmware/core/src/controller.c``).

Same name and signature as :func:`safeyaw.reference.controller_step`, and the same
parameter and result classes. Inputs are rounded to float32; results come back as
float64. Python-side validation (the dataclasses) raises ``ValueError`` naming the
parameter; negative C statuses raise :class:`safeyaw.SafeyawError` (a ``ValueError``).
:class:`Controller` keeps the C state and workspace between steps for loops.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from safeyaw.core._ffi import check, ffi, lib
from safeyaw.core.control import (
    _arr,
    attitude_params_to_c,
    mixer_params_to_c,
    position_params_to_c,
    thrust_params_to_c,
)
from safeyaw.core.perception import search_to_c, sensor_to_c
from safeyaw.core.safety import clf_params_to_c
from safeyaw.errors import Status
from safeyaw.reference.control import MixFlag
from safeyaw.reference.controller import (
    ControllerDiag,
    ControllerFlag,
    ControllerOutput,
    ControllerParams,
    ControllerState,
    Obstacles,
    PerceptionParams,
    Setpoint,
    VehicleState,
    _check_type,
    _in,
)
from safeyaw.reference.explore import EXPLORE_BEARINGS

__all__ = [
    "Controller",
    "controller_params_to_c",
    "controller_step",
    "perception_params_to_c",
]

_WHERE = "controller_step"


def perception_params_to_c(params: PerceptionParams) -> Any:  # a cffi struct pointer
    """Fill an ``sy_perception_params_t``."""
    c = ffi.new("sy_perception_params_t *")
    c.alpha_obs = params.alpha_obs
    c.gamma = params.gamma
    c.beta_obs = params.beta_obs
    c.lambda_per_s = params.lambda_per_s
    c.sensor = sensor_to_c(params.sensor)[0]
    c.search = search_to_c(params.search)[0]
    return c


def controller_params_to_c(params: ControllerParams) -> Any:  # a cffi struct pointer
    """Fill an ``sy_controller_params_t``."""
    c = ffi.new("sy_controller_params_t *")
    c.position = position_params_to_c(params.position)[0]
    c.clf = clf_params_to_c(params.clf)[0]
    c.cbf_zeta = params.cbf_zeta
    c.cbf_omega_n_rad_s = params.cbf_omega_n_rad_s
    c.safety_factor = params.safety_factor
    c.uav_radius_m = params.uav_radius_m
    c.cbf_sigma_k = params.cbf_sigma_k
    c.cbf_reversal = 1 if params.cbf_reversal else 0
    c.cbf_margin_max_m = params.cbf_margin_max_m
    c.cbf_floor = 1 if params.cbf_floor else 0
    c.cbf_floor_m = params.cbf_floor_m
    for i in range(3):
        c.mu_min_m_s2[i] = float(params.mu_min_m_s2[i])
        c.mu_max_m_s2[i] = float(params.mu_max_m_s2[i])
        c.h_diag[i] = float(params.h_diag[i])
    c.xi = params.xi
    c.qp.max_iter = params.qp_max_iter
    c.safety_filter = 1 if params.safety_filter else 0
    c.perception = perception_params_to_c(params.perception)[0]
    c.yaw_method = int(params.yaw_method)
    c.fixed_yaw_rad = params.fixed_yaw_rad
    c.look_ahead_min_speed_m_s = params.look_ahead_min_speed_m_s
    c.yaw_shaping = 1 if params.yaw_shaping else 0
    c.yaw_rate_max_rad_s = params.yaw_rate_max_rad_s
    c.yaw_accel_max_rad_s2 = params.yaw_accel_max_rad_s2
    c.explore_speed_m_s = params.explore_speed_m_s
    c.explore_radius_m = params.explore_radius_m
    c.thrust = thrust_params_to_c(params.thrust)[0]
    c.attitude = attitude_params_to_c(params.attitude)[0]
    c.mixer = mixer_params_to_c(params.mixer)[0]
    return c


def _state_to_c(state: ControllerState) -> object:
    c = ffi.new("sy_controller_state_t *")
    c.mu_prev_m_s2 = [float(x) for x in state.mu_prev_m_s2]
    c.psi_prev_rad = state.psi_prev_rad
    c.psi_cmd_rad = state.psi_cmd_rad
    c.yaw_rate_rad_s = state.yaw_rate_rad_s
    c.explore_clear = [float(x) for x in state.explore_clear]
    c.t_prev_s = state.t_prev_s
    c.steps = state.steps
    return c


def _state_from_c(c: object) -> ControllerState:
    return ControllerState(
        mu_prev_m_s2=_arr(c.mu_prev_m_s2, 3),  # type: ignore[attr-defined]
        psi_prev_rad=float(c.psi_prev_rad),  # type: ignore[attr-defined]
        psi_cmd_rad=float(c.psi_cmd_rad),  # type: ignore[attr-defined]
        yaw_rate_rad_s=float(c.yaw_rate_rad_s),  # type: ignore[attr-defined]
        explore_clear=_arr(c.explore_clear, EXPLORE_BEARINGS),  # type: ignore[attr-defined]
        t_prev_s=float(c.t_prev_s),  # type: ignore[attr-defined]
        steps=int(c.steps),  # type: ignore[attr-defined]
    )


def _input_to_c(
    vehicle: VehicleState, setpoint: Setpoint, obstacles: Obstacles, t_s: float
) -> object:
    c = ffi.new("sy_controller_input_t *")
    with np.errstate(over="ignore"):  # beyond float32: inf, which the C core rejects
        c.t_s = t_s
        c.r_m = vehicle.r_m.tolist()
        c.v_m_s = vehicle.v_m_s.tolist()
        c.q = vehicle.q.tolist()
        c.w_rad_s = vehicle.w_rad_s.tolist()
        c.r_d_m = setpoint.r_d_m.tolist()
        c.v_d_m_s = setpoint.v_d_m_s.tolist()
        c.a_d_m_s2 = setpoint.a_d_m_s2.tolist()
        c.has_yaw_d = 0 if setpoint.yaw_d_rad is None else 1
        c.yaw_d_rad = 0.0 if setpoint.yaw_d_rad is None else setpoint.yaw_d_rad
        o = c.obstacles
        o.count = obstacles.count
        for k in range(obstacles.count):
            o.id[k] = k
            o.position_m[k] = obstacles.position_m[k].tolist()
            o.velocity_m_s[k] = obstacles.velocity_m_s[k].tolist()
            o.accel_m_s2[k] = obstacles.accel_m_s2[k].tolist()  # type: ignore[index]
            o.radius_m[k] = float(obstacles.radius_m[k])
            o.tau_s[k] = float(obstacles.tau_s[k])
            o.position_var_m2[k] = float(obstacles.position_var_m2[k])  # type: ignore[index]
    return c


def _output_from_c(out: object, state: object, work: object) -> ControllerOutput:
    d = out.diag  # type: ignore[attr-defined]
    diag = ControllerDiag(
        qp_status=Status(d.qp_status),
        qp_phase=int(d.qp_phase),
        qp_iterations=int(d.qp_iterations),
        n_active=int(d.n_active),
        n_obstacles=int(d.n_obstacles),
        delta=float(d.delta),
        cbf_relax=float(d.cbf_relax),
        clf_value=float(d.clf_value),
        min_h_m_s2=float(d.min_h_m_s2),
        min_h_prev_m_s2=float(d.min_h_prev_m_s2),
        min_barrier_m=float(d.min_barrier_m),
        gamma_max=float(d.gamma_max),
        perception_status=Status(d.perception_status),
        mix_flags=MixFlag(d.mix_flags),
        flags=ControllerFlag(d.flags),
        dt_s=float(d.dt_s),
    )
    o = out
    return ControllerOutput(
        thrust_n=float(o.thrust_n),  # type: ignore[attr-defined]
        tau_n_m=_arr(o.tau_n_m, 3),  # type: ignore[attr-defined]
        motor_force_n=_arr(o.motor_force_n, 4),  # type: ignore[attr-defined]
        thrust_cmd_n=float(o.thrust_cmd_n),  # type: ignore[attr-defined]
        tau_cmd_n_m=_arr(o.tau_cmd_n_m, 3),  # type: ignore[attr-defined]
        psi_d_rad=float(o.psi_d_rad),  # type: ignore[attr-defined]
        mu_m_s2=_arr(o.mu_m_s2, 3),  # type: ignore[attr-defined]
        mu_d_m_s2=_arr(o.mu_d_m_s2, 3),  # type: ignore[attr-defined]
        q_d=_arr(o.q_d, 4),  # type: ignore[attr-defined]
        status=Status(o.status),  # type: ignore[attr-defined]
        diag=diag,
        state=_state_from_c(state),
        psi_cmd_rad=float(o.psi_cmd_rad),  # type: ignore[attr-defined]
        yaw_rate_cmd_rad_s=float(o.yaw_rate_cmd_rad_s),  # type: ignore[attr-defined]
        explore_h=(
            _arr(work.perception_in.explore_h, EXPLORE_BEARINGS)  # type: ignore[attr-defined]
            if diag.flags & ControllerFlag.EXPLORED
            else None
        ),
    )


def _checked(
    vehicle: VehicleState,
    setpoint: Setpoint,
    obstacles: object | None,
    t_s: float,
    state: ControllerState,
    params: ControllerParams,
) -> tuple[Obstacles, float]:
    _check_type("vehicle", vehicle, VehicleState)
    _check_type("setpoint", setpoint, Setpoint)
    _check_type("state", state, ControllerState)
    _check_type("params", params, ControllerParams)
    return Obstacles.coerce(obstacles), _in("t_s", t_s, 0.0, 1.0e6, " s")


def controller_step(
    vehicle: VehicleState,
    setpoint: Setpoint,
    obstacles: object | None,
    t_s: float,
    state: ControllerState | None = None,
    params: ControllerParams | None = None,
) -> ControllerOutput:
    """One full controller step in C (``sy_controller_step``); see
    :func:`safeyaw.reference.controller_step`.

    Raises
    ------
    ValueError
        Invalid Python inputs (naming the parameter), or :class:`safeyaw.SafeyawError` for a
        negative C status.
    """
    params = ControllerParams() if params is None else params
    state = ControllerState() if state is None else state
    obs, t_s = _checked(vehicle, setpoint, obstacles, t_s, state, params)
    c_state = _state_to_c(state)
    work = ffi.new("sy_controller_work_t *")
    out = ffi.new("sy_controller_output_t *")
    status = lib.sy_controller_step(
        controller_params_to_c(params), c_state, work, _input_to_c(vehicle, setpoint, obs, t_s), out
    )
    check(status, _WHERE)
    return _output_from_c(out, c_state, work)


class Controller:
    """The C controller with its state and workspace kept between steps.

    Parameters
    ----------
    params : ControllerParams, optional
    psi0_rad : float, rad
        Initial psi_prev (``sy_controller_state_init``).
    """

    def __init__(self, params: ControllerParams | None = None, psi0_rad: float = 0.0) -> None:
        self.params = ControllerParams() if params is None else params
        _check_type("params", self.params, ControllerParams)
        self._c_params = controller_params_to_c(self.params)
        self._state = ffi.new("sy_controller_state_t *")
        self._work = ffi.new("sy_controller_work_t *")
        self._out = ffi.new("sy_controller_output_t *")
        check(lib.sy_controller_state_init(self._state, float(psi0_rad)), "Controller")

    @property
    def state(self) -> ControllerState:
        """The current controller state."""
        return _state_from_c(self._state)

    def step(
        self, vehicle: VehicleState, setpoint: Setpoint, obstacles: object | None, t_s: float
    ) -> ControllerOutput:
        """One step; the state advances only when the C status is not an error."""
        obs, t_s = _checked(vehicle, setpoint, obstacles, t_s, self.state, self.params)
        status = lib.sy_controller_step(
            self._c_params,
            self._state,
            self._work,
            _input_to_c(vehicle, setpoint, obs, t_s),
            self._out,
        )
        check(status, _WHERE)
        return _output_from_c(self._out, self._state, self._work)
