/* One full controller step (Bena, Zhao, Nguyen), Sections II-IV: CBF rows
 * (eqs. SphericalSafeSet, CBF, LinearCBFConstraint), the yaw reference
 * (safety-aware perception, eqs. Peak ... DesiredYaw, or one of the Section IV
 * baselines), the LQR position law (eq. LQR), the CLF-CBF-QP (eq. QPFilter),
 * f_d = m (mu - g), the desired attitude, the quaternion attitude law (eqs.
 * QuaternionError, AttitudeController, AttitudeIO) and the Crazyflie 2.1 X
 * mixer. Frames, units and the rules of each stage are those of safety.h,
 * perception.h, qp.h and control.h; this header only documents how they are
 * put together.
 *
 * Order of one step (sy_controller_step), obstacle k = 0 .. N-1 of the set:
 *  1. Barrier radius R_k = safety_factor (radius_k + uav_radius_m), the CBF
 *     row (A_k, b_k) from the UAV state and the obstacle's predicted centre,
 *     velocity and acceleration (sy_cbf_row).
 *  2. h_k = b_k - A_k mu_prev (sy_cbf_eval), with mu_prev the PREVIOUS step's
 *     filtered acceleration, kept in sy_controller_state_t (zero after
 *     sy_controller_state_init: the hover acceleration). Why: eq. Peak needs
 *     h_k(mu) before the QP has produced this step's mu, and the yaw does not
 *     enter the QP, so the only causal choice without a second QP solve is
 *     the last applied mu (one 2 ms step old at 500 Hz). Using mu_d instead
 *     would rate an obstacle by the unfiltered command, which is exactly the
 *     command the filter is about to correct; using mu = 0 would ignore the
 *     vehicle's own manoeuvre.
 *  3. Perception input: horizontal range r_k = |(r_c - r)_xy| (clamped to
 *     SY_DISTANCE_MAX_M, far beyond any sensor range), bearing theta_k =
 *     atan2((r_c - r)_y, (r_c - r)_x) in the inertially aligned frame, h_k,
 *     tau_k.
 *  3b. SY_YAW_SAFETY_EXPLORE only (docs/perception.md "Exploration"): for
 *     each bearing theta_j = -pi + j 2 pi / J (J = SY_EXPLORE_BEARINGS), the
 *     confidence c_j that it is still clear decays as eq. Dissipation,
 *     c_j <- c_j exp(-dt (v_o + |v_xy|) / rho), 1 while the camera (body x, yaw of
 *     input q) has it within +-sigma; an obstacle not yet seen, of radius
 *     explore_radius_m, at the range edge rho on that bearing, closing at
 *     v_o = explore_speed_m_s, has the CBF value (eq. CBF, at mu_prev)
 *       h_j = w^2 (rho - R) - 2 zeta w (v_o + v.u_j) + (|v|^2 - (v.u_j)^2) / rho
 *             - mu_prev.u_j,   R = safety_factor (explore_radius_m + uav_radius_m),
 *     and e_j = (1 - c_j) alpha_obs exp(-gamma h_j) M / (2 sigma) with
 *     M = (pi / beta_obs) ln((1 + sqrt(1 + 4 beta_obs rho^2)) / 2), the mass in
 *     the range disc of a unit peak on its edge: at most one such obstacle per
 *     camera view, weighted by the chance that one is there.
 *  4. psi_d by params->yaw_method (sy_yaw_method_t):
 *     SY_YAW_SAFETY_AWARE  sy_perception_step with psi_prev (eq. DesiredYaw);
 *     SY_YAW_FIXED         the setpoint's yaw if input->has_yaw_d, else
 *                          params->fixed_yaw_rad;
 *     SY_YAW_LOOK_AHEAD    atan2(v_d,y, v_d,x) of the position reference
 *                          velocity; held at psi_prev while |v_d,xy| <
 *                          look_ahead_min_speed_m_s (flag YAW_HELD);
 *     SY_YAW_SAFETY_EXPLORE (ours) sy_perception_step with explore = 1: the
 *                          paper's objective plus the exploration term of 3b;
 *     SY_YAW_NEAREST       theta_k of the obstacle with the smallest barrier
 *                          B_k = |r_c - r| - R_k (first index on ties); held
 *                          at psi_prev when the set is empty or that
 *                          obstacle's r_k < SY_CONTROLLER_MIN_BEARING_M
 *                          (straight above or below: no bearing).
 *     psi_d is wrapped to (-pi, pi] and becomes the next psi_prev (the
 *     perception's eq. DesiredYaw penalty acts on psi_d, not on the shaped yaw).
 *  4b. Yaw shaping (ours, params->yaw_shaping = 1): psi_cmd follows psi_d with
 *     |rate| <= W = yaw_rate_max_rad_s and |rate change| <= A dt, A =
 *     yaw_accel_max_rad_s2, dt = min(t_s - t_prev_s, SY_YAW_SHAPING_DT_MAX_S)
 *     (no motion on the first step or when time did not advance):
 *       e = wrap(psi_d - psi_cmd) in (-pi, pi],
 *       w_stop = max(0, sqrt((A dt / 2)^2 + 2 A |e|) - A dt / 2) (the speed from which
 *                braking at A in steps of dt stops at the target),
 *       w_goal = sign(e) min(W, w_stop, |e| / dt),
 *       rate  += clamp(w_goal - rate, -A dt, A dt),  psi_cmd += rate dt.
 *     With yaw_shaping = 0, psi_cmd = psi_d and the rate is 0 (the paper).
 *     The defaults come from the Crazyflie 2.1's yaw authority (docs/controller.md):
 *     A = 23 rad/s^2 is half of 4 k (f_max - m g / 4) / J_zz = 46.7 rad/s^2,
 *     the yaw torque the mixer has around hover, the other half left to roll
 *     and pitch; W = 2.5 rad/s keeps the yaw loop's lag behind a ramp,
 *     2 k_w W / k_q (w_d = 0), at 0.25 rad, where n_e = sin(theta/2) is within
 *     0.3 % of theta/2.
 *  5. mu_d (eq. LQR), the CLF row, then mu from the QP (sy_qp_solve). With
 *     params->safety_filter == 0 the QP is skipped: mu = mu_d clipped to the
 *     box [mu_min, mu_max] (flag FILTER_OFF, and MU_CLIPPED with status
 *     SY_CLAMPED if the clip acted); delta = max(0, a_clf . mu - b_clf).
 *  6. f_d and q_d from mu and psi_cmd (sy_ctl_attitude_target), the attitude
 *     law with w_d = 0 and wdot_d = 0 (sy_ctl_attitude), the mixer
 *     (sy_ctl_mix).
 *
 * Checks: the inputs and the parameters of every stage (CBF, LQR, CLF,
 * thrust, attitude, mixer; the perception and QP parameters inside their
 * stages) are checked once, before any stage runs; the stages then run their
 * unchecked cores, which still reject non-finite results.
 * Status: a negative status from any stage or from the input checks is
 * returned at once, and *out and *state are left untouched (the work struct
 * is scratch). A non-finite psi_d or Gamma_max from the perception search is
 * turned into SY_ERR_NONFINITE (never flown). Otherwise the return value is the most severe
 * degraded status of the stages: SY_QP_INFEASIBLE (fallback used) before SY_QP_ITERATION_LIMIT
 * before SY_CLAMPED (any CBF row with degenerate geometry, perception clamps,
 * the attitude-target rule, the mixer's saturation or the filter-off clip)
 * before SY_OK. The diagnostics hold each stage's own status and flags.
 */
#ifndef SAFEYAW_CONTROLLER_H
#define SAFEYAW_CONTROLLER_H

#include "safeyaw/config.h"
#include "safeyaw/control.h"
#include "safeyaw/perception.h"
#include "safeyaw/qp.h"
#include "safeyaw/safety.h"
#include "safeyaw/status.h"
#include "safeyaw/tracks.h"

/* Below this horizontal range the nearest-obstacle bearing is undefined [m]. */
#define SY_CONTROLLER_MIN_BEARING_M 1.0e-3f
/* Longest step the yaw shaping integrates over; a longer gap counts as this [s]. */
#define SY_YAW_SHAPING_DT_MAX_S 0.1f
/* Bound of the shaping rate kept in the state [rad/s]. */
#define SY_YAW_RATE_STATE_MAX 1.0e3f
/* diag.min_h_* and diag.min_barrier_m when the obstacle set is empty. */
#define SY_CONTROLLER_NO_OBSTACLE FLT_MAX

/* SY_CDEF_BEGIN */
typedef enum {
    SY_YAW_SAFETY_AWARE = 0,  /* safety-aware perception (Section III) */
    SY_YAW_FIXED = 1,         /* constant yaw (Section IV baseline) */
    SY_YAW_LOOK_AHEAD = 2,    /* along the reference velocity (Section IV baseline) */
    SY_YAW_NEAREST = 3,       /* at the nearest obstacle (Section IV baseline) */
    SY_YAW_SAFETY_EXPLORE = 4 /* ours: safety-aware plus the exploration term */
} sy_yaw_method_t;

typedef enum {
    SY_CONTROLLER_FILTER_OFF = 1,          /* safety filter off: mu = mu_d clipped to the box */
    SY_CONTROLLER_MU_CLIPPED = 2,          /* filter off and the clip changed mu_d */
    SY_CONTROLLER_YAW_HELD = 4,            /* psi_d held at psi_prev (look-ahead, nearest) */
    SY_CONTROLLER_CBF_DEGENERATE = 8,      /* a CBF row used the degenerate-geometry rule */
    SY_CONTROLLER_ATTITUDE_CLAMPED = 16,   /* the desired-attitude rule changed f_d */
    SY_CONTROLLER_MIX_SATURATED = 32,      /* the mixer scaled or clamped (diag.mix_flags) */
    SY_CONTROLLER_PERCEPTION_CLAMPED = 64, /* perception clamped alpha/beta or r_k */
    SY_CONTROLLER_EXPLORED = 128           /* the exploration term was built (method 4) */
} sy_controller_flag_t;

typedef struct {
    sy_ctl_position_params_t position; /* K_lqr of eq. LQR */
    sy_clf_params_t clf;               /* P and c of the CLF row */
    float cbf_zeta;                    /* zeta of eq. CBF, >= 1 [-] */
    float cbf_omega_n_rad_s;           /* omega_n of eq. CBF, > 0 [rad/s] */
    float safety_factor;               /* R_k = safety_factor (radius_k + uav_radius_m), [1,
                                          100] [-] */
    float uav_radius_m;                /* radius of the sphere enclosing the UAV, [0, 10] [m] */
    float cbf_sigma_k;      /* ours, not the paper's (0: off): obstacle k's CBF radius grows
                               by k sigma_k, sigma_k the std of its predicted centre
                               (sqrt(position_var_m2)), [0, 10] [-] */
    int cbf_reversal;       /* ours, not the paper's (0: off, the paper's CBF; 1: on): each
                               obstacle may reverse unseen, so its radius grows by
                               2 |v_k| tau_k and B' takes no credit for it moving away
                               (sy_cbf_params_t.reversal; docs/tracks.md) */
    float cbf_margin_max_m; /* bound of the sum of those two margins, [0, 10] [m] */
    int cbf_floor;          /* ours, not the paper's (0: off; 1: on): the floor barrier,
                               eq. CBF on B = z - cbf_floor_m as a lower bound of mu_z that
                               never exceeds the nominal mu_d,z (docs/controller.md) */
    float cbf_floor_m;      /* its height, |.| <= SY_DISTANCE_MAX_M [m] */
    float mu_min_m_s2[3];   /* QP box lower bound, <= mu_max, |.| <= SY_QP_MAX_ABS
                               [m/s^2] */
    float mu_max_m_s2[3];   /* QP box upper bound [m/s^2] */
    float h_diag[3];        /* H_qp diagonal (qp.h ranges) [1/(m/s^2)^2] */
    float xi;               /* CLF slack weight (qp.h range) [1/(V/s)^2] */
    sy_qp_settings_t qp;    /* iteration bound */
    int safety_filter;      /* 1: CLF-CBF-QP on, 0: off (mu = clipped mu_d) */
    sy_perception_params_t perception; /* used by SY_YAW_SAFETY_AWARE */
    int yaw_method;                    /* sy_yaw_method_t */
    float fixed_yaw_rad;               /* SY_YAW_FIXED without a setpoint yaw, |.| <=
                                          SY_MAX_ABS_ANGLE_RAD [rad] */
    float look_ahead_min_speed_m_s;    /* SY_YAW_LOOK_AHEAD holds below this
                                          |v_d,xy|, > 0 [m/s] */
    int yaw_shaping;                   /* ours, not the paper's: 1: the attitude target
                                          follows psi_cmd, psi_d shaped by the rate and
                                          acceleration limits below; 0: psi_d itself */
    float yaw_rate_max_rad_s;          /* shaping rate limit, (0, 100] [rad/s] */
    float yaw_accel_max_rad_s2;        /* shaping acceleration limit, (0, 1e4] [rad/s^2] */
    float explore_speed_m_s;           /* SY_YAW_SAFETY_EXPLORE: v_o, the speed bound of
                                          obstacles not yet seen, [0, 100] [m/s] */
    float explore_radius_m;            /* radius of such an obstacle, [0, 10] [m] */
    sy_ctl_thrust_params_t thrust;     /* f_d = m (mu - g) and the attitude-target rule */
    sy_ctl_attitude_params_t attitude; /* k_q, k_w, J */
    sy_ctl_mixer_params_t mixer;       /* arm, thrust-to-torque, f_max */
} sy_controller_params_t;

typedef struct {
    float mu_prev_m_s2[3]; /* previous step's filtered mu, h_k is evaluated at it
                              [m/s^2] */
    float psi_prev_rad;    /* previous psi_d, (-pi, pi] [rad] */
    float psi_cmd_rad;     /* shaped yaw of the attitude target, (-pi, pi] [rad] */
    float yaw_rate_rad_s;  /* its rate, |.| <= SY_YAW_RATE_STATE_MAX [rad/s] */
    float explore_clear[SY_EXPLORE_BEARINGS]; /* c_j: confidence that bearing j is still
                                                 clear, [0, 1]; 0 after init; kept by
                                                 SY_YAW_SAFETY_EXPLORE only [-] */
    float t_prev_s; /* time of the previous step, -1 before the first [s] */
    int steps;      /* completed steps, saturates at 2^30 [-] */
} sy_controller_state_t;

typedef struct {
    float t_s;                   /* time of the step, [0, SY_TRACK_TIME_MAX_S] [s] */
    float r_m[3];                /* UAV position r, world [m] */
    float v_m_s[3];              /* UAV velocity [m/s] */
    float q[4];                  /* attitude [w, x, y, z], body to world, |q|^2 in (0.25, 4) [-] */
    float w_rad_s[3];            /* body angular velocity [rad/s] */
    float r_d_m[3];              /* position reference r_d [m] */
    float v_d_m_s[3];            /* reference velocity [m/s] */
    float a_d_m_s2[3];           /* reference acceleration [m/s^2] */
    float yaw_d_rad;             /* setpoint yaw for SY_YAW_FIXED, |.| <= SY_MAX_ABS_ANGLE_RAD
                                    [rad] */
    int has_yaw_d;               /* 1: yaw_d_rad is set, 0: use params->fixed_yaw_rad */
    sy_obstacle_set_t obstacles; /* tracks predicted to t_s (sy_tracks_predict) */
} sy_controller_input_t;

/* The work area's budget: 16 kB of the app's RAM (controller.c checks it). */
#define SY_CONTROLLER_WORK_BUDGET_BYTES 16384

/* Caller-owned scratch (mostly the yaw search; sizeof it); nothing in it
 * survives between steps. The scalars come first (small offsets keep the
 * dispatcher's frame, which sits under the perception chain, minimal). */
typedef struct {
    int status;                               /* status of the step so far */
    int flags;                                /* sy_controller_flag_t bits */
    int perception_status;                    /* sy_status_t of the yaw stage */
    float psi_d;                              /* yaw reference [rad] */
    float psi_cmd;                            /* shaped yaw [rad] */
    float yaw_rate;                           /* its rate [rad/s] */
    float delta;                              /* CLF slack [V/s] */
    float mu_d[3];                            /* eq. LQR [m/s^2] */
    float mu[3];                              /* filtered command [m/s^2] */
    sy_yaw_result_t yaw;                      /* perception result */
    sy_clf_row_t clf;                         /* CLF row */
    sy_ctl_attitude_target_t target;          /* f_d, T, q_d */
    sy_ctl_attitude_out_t attitude;           /* tau, nu, q_e */
    sy_ctl_mix_out_t mix;                     /* motor forces */
    sy_cbf_row_t rows[SY_MAX_OBSTACLES];      /* CBF row of each obstacle */
    float h_prev[SY_MAX_OBSTACLES];           /* h_k at mu_prev [m/s^2] */
    sy_perception_input_t perception_in;      /* r_k, theta_k, h_k, tau_k */
    float explore_clear[SY_EXPLORE_BEARINGS]; /* c_j after this step (e_j: perception_in) */
    sy_qp_problem_t qp_problem;               /* eq. QPFilter */
    sy_qp_work_t qp;                          /* QP workspace */
    sy_qp_result_t qp_result;                 /* QP result */
    sy_perception_work_t perception;          /* yaw search workspace */
} sy_controller_work_t;

typedef struct {
    int qp_status;              /* sy_status_t of the QP (SY_OK when the filter is off) */
    int qp_phase;               /* qp.h: 0 direct, 1 relaxed, 2 phase-1 point */
    int qp_iterations;          /* active-set iterations, all phases [-] */
    int n_active;               /* CBF rows in the QP's final working set [-] */
    int clf_active;             /* 1 if the CLF row is in the final working set */
    int n_obstacles;            /* N [-] */
    float delta;                /* CLF slack, >= 0 [V/s] */
    float cbf_relax;            /* qp.h t_relax, 0 unless infeasible [m/s^2] */
    float clf_value;            /* V = e^T P e [V] */
    float min_h_m_s2;           /* min_k h_k(mu) at the new mu [m/s^2] */
    float min_h_prev_m_s2;      /* min_k h_k(mu_prev), the perception's input [m/s^2] */
    float min_barrier_m;        /* min_k B_k [m] */
    float gamma_max;            /* largest Gamma on the search grid (safety-aware only) */
    int perception_status;      /* sy_status_t of the yaw stage */
    int perception_evaluations; /* Gamma evaluations (safety-aware only) [-] */
    int mix_flags;              /* sy_mix_flag_t bits */
    int flags;                  /* sy_controller_flag_t bits */
    float dt_s;                 /* t_s - t_prev_s, 0 on the first step [s] */
} sy_controller_diag_t;

typedef struct {
    float thrust_n;           /* collective thrust the motor forces achieve [N] */
    float tau_n_m[3];         /* body torques the motor forces achieve [N m] */
    float motor_force_n[4];   /* M1..M4 (control.h layout), in [0, f_max] [N] */
    float thrust_cmd_n;       /* collective thrust before the mixer, T = |f| [N] */
    float tau_cmd_n_m[3];     /* torques before the mixer (eq. AttitudeIO) [N m] */
    float psi_d_rad;          /* yaw reference of the method, (-pi, pi] [rad] */
    float psi_cmd_rad;        /* yaw the attitude target uses (shaped psi_d), (-pi, pi] [rad] */
    float yaw_rate_cmd_rad_s; /* rate of psi_cmd [rad/s] */
    float mu_m_s2[3];         /* filtered virtual acceleration [m/s^2] */
    float mu_d_m_s2[3];       /* nominal (LQR) acceleration [m/s^2] */
    float q_d[4];             /* desired attitude [w, x, y, z] [-] */
    sy_controller_diag_t diag;
    int status; /* the step's return value */
} sy_controller_output_t;

/* Defaults of every stage (their own *_default functions) plus: zeta 1,
 * omega_n 2 rad/s (sy_cbf_params_default); safety_factor 1.5 (paper Sec. IV);
 * uav_radius 0.0685 m (arm 0.046 m + 45 mm propeller radius, as
 * python/safeyaw/sim/crazyflie.py); safety filter on; yaw method safety-aware;
 * fixed yaw 0; look-ahead hold below 0.05 m/s; h_diag 1 (all chosen here) and:
 *  - box x, y in [-3, 3], z in [-3, 2] m/s^2 (chosen here): at the corner
 *    m |mu - g| = 0.364 N, 76 % of 4 x 0.12 N (THRUST_MAX, 2.1+ propellers;
 *    81 % of the firmware's 0.1125 N fallback), so the mixer keeps
 *    roll/pitch headroom without cutting the collective; tilt <= 20 deg;
 *  - xi = 0.01 1/(V/s)^2 (chosen here): a unit tracking error gives |a_clf|
 *    about 2 (p12 + p22) = 16, so xi |a_clf|^2 ~ 2.6 is of the order of h_diag
 *    and the CLF slack costs about as much as the correction itself. With
 *    xi = 1 the CLF row outweighs H_qp some 250 times and the QP pushed the
 *    lateral components to the box corners, flipping sign from step to step
 *    (bang-bang) and saturating the mixer in closed loop on the simulator. */
sy_controller_params_t sy_controller_params_default(void);
/* mu_prev = 0 (hover), psi_prev = psi_cmd = psi0_rad wrapped to (-pi, pi],
 * yaw rate 0, t_prev = -1, steps = 0. SY_ERR_NULL, SY_ERR_NONFINITE, SY_ERR_RANGE (|psi0| >
 * SY_MAX_ABS_ANGLE_RAD). */
sy_status_t sy_controller_state_init(sy_controller_state_t *state, float psi0_rad);
/* One step (order and status rules above). Errors: SY_ERR_NULL,
 * SY_ERR_NONFINITE (any input or state value NaN/inf), SY_ERR_COUNT
 * (obstacles.count outside [0, SY_MAX_OBSTACLES]), SY_ERR_RANGE (yaw method,
 * safety_filter not 0/1, safety_factor, uav_radius, look-ahead speed, box,
 * time, radius/tau/positions outside their bounds, |angles| >
 * SY_MAX_ABS_ANGLE_RAD) and whatever a stage returns. */
sy_status_t sy_controller_step(const sy_controller_params_t *params, sy_controller_state_t *state,
                               sy_controller_work_t *work, const sy_controller_input_t *in,
                               sy_controller_output_t *out);
/* SY_CDEF_END */

#endif /* SAFEYAW_CONTROLLER_H */
