/* Bench entry points of the bare-metal Cortex-M4 build.
 *
 * The emulator (python/safeyaw/bench/m4.py) writes inputs into the global
 * buffers below by symbol name, calls one bench_* function with LR set to a
 * magic return address, and reads the outputs back. The *_setup functions
 * build core structs from the flat buffers (not timed); the timed functions
 * do one core call and one store of its status. The buffer layouts are
 * mirrored in python/safeyaw/bench/m4.py and checked through bench_abi. */
#ifndef SAFEYAW_M4_BENCH_H
#define SAFEYAW_M4_BENCH_H

#include <stdint.h>

#include "safeyaw/controller.h"
#include "safeyaw/perception.h"
#include "safeyaw/qp.h"
#include "safeyaw/tracks.h"

#define BENCH_ABI_MAGIC   0x53594231u /* "SYB1" */
#define BENCH_ABI_VERSION 3u

/* Flat input of one perception step. Fields <= 0 keep the default param. */
typedef struct {
    int32_t count;          /* obstacles, [0, SY_MAX_POIS] */
    float increment_rad;    /* yaw search increment; <= 0: default */
    float h_step_rad;       /* H sampling step; <= 0: default */
    float psi_prev_rad;     /* previous desired yaw [rad] */
    float r_m[SY_MAX_POIS]; /* as in sy_perception_input_t */
    float theta_rad[SY_MAX_POIS];
    float h[SY_MAX_POIS];
    float tau_s[SY_MAX_POIS];
} bench_perception_in_t;

typedef struct {
    int32_t status;  /* sy_status_t of sy_perception_step */
    float psi_d_rad; /* sy_yaw_result_t */
    float gamma_bar;
    float gamma_max;
    int32_t evaluations;
    int32_t grid_nodes;  /* H samples M used by the step */
    float increment_rad; /* effective search increment */
    float h_step_rad;    /* effective H sampling step */
} bench_perception_out_t;

/* Scalar math micro-benchmarks (newlib) on bench_scalar_in[0..1]. */
typedef struct {
    float x;
    float y;
} bench_scalar_in_t;

/* Flat input of one controller step (sy_controller_step) with
 * sy_controller_params_default() except the yaw method. The state starts from
 * sy_controller_state_init(psi_prev_rad), then takes mu_prev and t_prev. */
typedef struct {
    int32_t yaw_method; /* sy_yaw_method_t */
    int32_t count;      /* obstacles, [0, SY_MAX_OBSTACLES] */
    int32_t has_yaw_d;  /* as in sy_controller_input_t */
    float t_s;          /* time of the step [s] */
    float t_prev_s;     /* previous step's time, -1: first step [s] */
    float psi_prev_rad; /* previous psi_d [rad] */
    float mu_prev_m_s2[3];
    float r_m[3]; /* UAV state and setpoint, as in sy_controller_input_t */
    float v_m_s[3];
    float q[4];
    float w_rad_s[3];
    float r_d_m[3];
    float v_d_m_s[3];
    float a_d_m_s2[3];
    float yaw_d_rad;
    float position_m[SY_MAX_OBSTACLES][3]; /* obstacle set, accel 0 */
    float velocity_m_s[SY_MAX_OBSTACLES][3];
    float radius_m[SY_MAX_OBSTACLES];
    float tau_s[SY_MAX_OBSTACLES];
} bench_controller_in_t;

typedef struct {
    int32_t status; /* sy_status_t of sy_controller_step */
    float psi_d_rad;
    float mu_m_s2[3];
    float thrust_n;   /* achieved by the motor forces */
    float tau_n_m[3]; /* achieved by the motor forces */
    int32_t qp_status;
    int32_t qp_iterations;
} bench_controller_out_t;

/* magic, version, SY_MAX_POIS, then the sizes of bench_perception_in_t,
 * bench_perception_out_t, sy_qp_problem_t, sy_qp_result_t, then
 * SY_MAX_OBSTACLES and the sizes of bench_controller_in_t,
 * bench_controller_out_t and sy_controller_output_t. */
extern const uint32_t bench_abi[11];
extern bench_perception_in_t bench_perception_in;
extern bench_perception_out_t bench_perception_out;
extern bench_scalar_in_t bench_scalar_in;
extern float bench_scalar_out;
/* One QP (eq. QPFilter), written and read as raw sy_qp_problem_t / sy_qp_result_t. */
extern sy_qp_problem_t bench_qp_problem;
extern sy_qp_result_t bench_qp_result;
extern int32_t bench_qp_status;
/* One controller step: flat in/out, plus the core's whole output record. */
extern bench_controller_in_t bench_controller_in;
extern bench_controller_out_t bench_controller_out;
extern sy_controller_output_t bench_controller_output;

void bench_nop(void);
void bench_perception_setup(void);
void bench_perception_step(void);
void bench_perception_collect(void);
void bench_qp_setup(void);
void bench_qp_solve(void);
void bench_controller_setup(void);
void bench_controller_step(void);
void bench_logf(void);
void bench_expf(void);
void bench_atan2f(void);
void bench_sinf(void);
void bench_sqrtf(void);
void bench_fdiv(void);

/* Flat input of the tracks benchmark: a table of count tracks with the default
 * parameters but the filter, each built from two detections 1/8 s apart (t = 0.875 s,
 * 1 s) so it has a velocity; then one position-only detection of the last track at
 * t = 1.125 s (bench_tracks_update: the slot search through the whole table, the
 * expiry pass and the filter) or a prediction of every track to t = 1.2 s
 * (bench_tracks_predict). */
typedef struct {
    int32_t count;                         /* tracks, [1, SY_MAX_OBSTACLES] */
    int32_t filter;                        /* sy_track_filter_t */
    float position_m[SY_MAX_OBSTACLES][3]; /* each track's position at t = 1 s */
    float velocity_m_s[SY_MAX_OBSTACLES][3];
    float next_m[3]; /* the last track's detection at t = 1.125 s */
} bench_tracks_in_t;

#endif /* SAFEYAW_M4_BENCH_H */
