/* Compiled closed loop of the simulator: the plant of safeyaw.sim.plant in C, and the
 * control-period loop of safeyaw.sim.closed_loop around the core's tracks and
 * controller. Simulation code (float64, libm), never flown: it is built into the
 * safeyaw._core extension beside the core but lives with safeyaw.sim.
 *
 * The plant (sysim_plant_advance) is the arithmetic of plant.py's float stepper,
 * operation for operation, so that, compiled without FMA contraction, it gives the
 * same doubles (tests/test_sim_compiled.py). The loop (sysim_observe, sysim_act,
 * sysim_run) is the per-tick sequence of closed_loop.py's Python loop, which stays as
 * its reference. */
#ifndef SAFEYAW_SIM_PLANT_H
#define SAFEYAW_SIM_PLANT_H

#include "safeyaw/controller.h"
#include "safeyaw/tracks.h"

/* SY_CDEF_BEGIN */
#define SYSIM_STATE_SIZE 17

typedef enum {
    SYSIM_MOTOR_THRUST = 0,     /* first-order lag on each motor's thrust */
    SYSIM_MOTOR_ROTOR_SPEED = 1 /* first-order lag on rotor speed, thrust = k w^2 */
} sysim_motor_model_t;

typedef enum {
    SYSIM_RUNNING = 0,       /* the tick was flown */
    SYSIM_GROUND = 1,        /* z <= ground_z_m at the tick: crashed */
    SYSIM_FLIPPED = 2,       /* body z pointing down (qx^2 + qy^2 > 1/2): crashed */
    SYSIM_CONTROL_ERROR = 3, /* a core call returned an error status (error_status) */
    SYSIM_BAD_INPUT = -1     /* a NULL pointer, a tick out of range, a non-finite command */
} sysim_event_t;

/* Integrator constants, computed once per (vehicle, dt) by plant.py (_Constants). */
typedef struct {
    double inv_m;         /* 1 / m [1/kg] */
    double g;             /* gravity [m/s^2] */
    double ax, ay, az;    /* (Jz - Jy)/Jx, (Jx - Jz)/Jy, (Jy - Jx)/Jz [-] */
    double ijx, ijy, ijz; /* 1 / J [1/(kg m^2)] */
    double a;             /* arm / sqrt(2) [m] */
    double k;             /* thrust-to-torque ratio [m] */
    double e_half;        /* exp(-dt / (2 tau_m)) [-] */
    double e_full;        /* exp(-dt / tau_m) [-] */
    double h, hh, h6;     /* dt, dt/2, dt/6 [s] */
    double drag;          /* rotor drag / m [1/s], 0: off */
    double tmax;          /* largest motor thrust [N] */
    int n_steps;          /* RK4 steps per call, >= 1 */
    int motor_model;      /* sysim_motor_model_t */
} sysim_plant_t;

/* One closed loop. The caller (closed_loop.py) owns every array and struct. */
typedef struct {
    const sy_controller_params_t *params;
    sy_controller_state_t *state;
    sy_controller_work_t *work;
    sy_controller_input_t *input;
    sy_controller_output_t *out;
    sy_tracks_t *tracks;
    sysim_plant_t plant;
    double s[17];           /* plant state (plant.py layout, SYSIM_STATE_SIZE) */
    double ground_z_m;      /* floor of the arena [m] */
    int n_ticks;            /* ticks of the flight */
    const double *t_s;      /* [n_ticks] tick times [s] */
    const double *r_d_m;    /* [n_ticks x 3] reference */
    const double *v_d_m_s;  /* [n_ticks x 3] */
    const double *a_d_m_s2; /* [n_ticks x 3] */
    double *pos_m;          /* [n_ticks x 3] logs: state at each tick */
    double *vel_m_s;        /* [n_ticks x 3] */
    double *quat;           /* [n_ticks x 4] */
    double *mu_m_s2;        /* [n_ticks x 3] controller outputs */
    double *psi_d_rad;      /* [n_ticks] */
    int *qp_status;         /* [n_ticks] */
    int *status;            /* [n_ticks] controller step status */
    int *tracked;           /* [n_ticks] tracks the controller saw */
    int *flags;             /* [n_ticks] the step's sy_controller_flag_t bits */
    int n_done;             /* ticks with a control output */
    int error_status;       /* the error status (SYSIM_CONTROL_ERROR) */
    int error_in_predict;   /* 1: sy_tracks_predict failed, 0: the controller step */
    double cost_control_s;  /* wall time in prediction and the controller step [s] */
    double cost_plant_s;    /* wall time in the plant [s] */
} sysim_loop_t;

/* Advance the state by n_steps RK4 steps holding motor_cmd_n (clipped to
 * [0, tmax]). Returns SYSIM_RUNNING, or SYSIM_BAD_INPUT for NULL or a non-finite
 * command (the state is then unchanged). */
int sysim_plant_advance(const sysim_plant_t *plant, double state[17], const double motor_cmd_n[4]);
/* Tick k, before the camera: log the state, test for a crash. */
int sysim_observe(sysim_loop_t *loop, int k);
/* Tick k, after the camera: predict the tracks into the controller input, step the
 * controller, log its outputs, advance the plant (unless k is the last tick). */
int sysim_act(sysim_loop_t *loop, int k);
/* Ticks k0 .. k1 - 1, observe then act each; stops at the first event. Returns the
 * event; loop->n_done tells how far it got. */
int sysim_run(sysim_loop_t *loop, int k0, int k1);
/* SY_CDEF_END */

#endif /* SAFEYAW_SIM_PLANT_H */
