/* CLF-CBF-QP safety filter (Bena, Zhao, Nguyen), Section II, eq. QPFilter.
 *
 *   minimise   1/2 mu_qp^T diag(h) mu_qp + 1/2 xi delta^2,   mu = mu_d + mu_qp
 *   subject to A_cbf mu <= b_cbf                (N rows, N <= SY_MAX_OBSTACLES)
 *              a_clf . mu <= b_clf + delta      (CLF row with slack)
 *              mu_min <= mu <= mu_max, delta >= 0
 *
 * Fast path: if mu_d (delta = 0) satisfies every row it is the optimum and is
 * returned at once (status SY_OK, 0 iterations). Infeasible on its face: a
 * constant row 0 <= b_k < 0, or a CBF row violated everywhere in the box (its
 * minimum over the box, taken per coordinate, above b_k by more than
 * SY_QP_TOL_BOX of its terms): the direct solve is skipped and the fallback
 * starts at once, phase 1 from that row and the box corner that certifies it.
 * Method: an exact dual active-set method on the least-distance form of the
 * problem. With u = diag(h, xi)^(1/2) (x - x0), x = (mu, delta), x0 = (mu_d, 0),
 * the QP is min 1/2 |u|^2 s.t. M u <= d, rows of M scaled to unit length. The
 * working set (at most 4 linearly independent rows) is kept as a QR
 * factorisation M_W^T = Q R (Gram-Schmidt, a second pass when the first
 * cancelled more than half the squared norm), refactorised from a leaving row
 * on, so the conditioning is that of M_W, not of its Gram matrix.
 * Linearly dependent additions take the dual step that keeps u fixed (the
 * added row's multiplier pending until it is independent of what is left); a
 * dependent row with no positive coefficient is a Farkas certificate, and the
 * problem is infeasible, unless the violation is within the certificate's
 * rounding (SY_QP_TOL_NOISE), or the problem is feasible by construction (the
 * fallback phases): then the row is set aside until the working set changes.
 * Anti-cycling: once u has not moved for SY_QP_MAX_STALL iterations
 * (degenerate vertex), rows violated only at the rounding level are set aside
 * the same way. Violations are measured componentwise (|m_i . u| terms and
 * |d_i|), so tiny-weight coordinates are not drowned by heavy ones.
 * Accuracy: about 1e-5 relative on well-posed problems; float32 input
 * rounding limits it on nearly parallel active rows. The h_diag ratio is
 * capped (SY_QP_H_RATIO_MAX) because the scaled rows of very unequal weights
 * are numerically parallel in float32. float32 only, no allocation, no
 * recursion; all tolerances are the SY_QP_TOL_* macros below, derived from
 * FLT_EPSILON. The stack is in `make m4`'s report (docs/reliability.md); the
 * workspace's size is held to its budget by a _Static_assert in qp.c.
 *
 * Infeasible problems (status SY_QP_INFEASIBLE). Only the CBF rows and the box
 * can conflict (delta absorbs the CLF row). The fallback, in two phases:
 *  Phase 1 (least uniform CBF violation). With unit rows n_k = A_k/|A_k|,
 *    c_k = b_k/|A_k| and the lift T = SY_QP_LIFT (1 + R), R = the largest
 *    distance from mu_d to a corner of the box, solve the strictly convex QP
 *      minimise  1/2 |mu - mu_d|^2 + 1/2 (t + T)^2
 *      s.t.      n_k . mu - t <= c_k (all k),  mu_min <= mu <= mu_max.
 *    Because T is large, t1 is the smallest uniform violation max_k (n_k mu -
 *    c_k) reachable inside the box whenever that minimum is not degenerate
 *    (in general t1 >= that minimum), and mu1 is the phase-1 point. t1 is
 *    recomputed at mu1 (clamped to the box) as max_k (n_k . mu1 - c_k). (An
 *    iteration limit here just ends phase 1 at the current iterate.)
 *  Phase 2 (original cost, relaxed rows). With t_relax = max(t1, 0) + margin,
 *    margin = SY_QP_RELAX_REL (1 + max(t1, 0) + S), S = max (|c_k| + |n_k| . |mu1|)
 *    over the rows violated at mu1 (0 if none),
 *    solve eq. QPFilter with every CBF row relaxed to
 *      A_k mu <= b_k + |A_k| t_relax.
 *    mu1 is feasible for it, so it is feasible; its solution is returned
 *    (phase 1 in the result). If phase 2 fails numerically, mu1 is returned
 *    with delta = max(0, a_clf . mu1 - b_clf) (phase 2 in the result).
 * Rows with max_j |A_kj| < SY_QP_NULL_ROW are read as the constant condition
 * 0 <= b_k: ignored if b_k >= 0, otherwise the problem is infeasible and the
 * row, which no mu can change, is left out of both phases.
 * At the iteration limit of the direct solve (SY_QP_ITERATION_LIMIT) the
 * current dual iterate's mu is clamped into the box and returned. Every
 * returned mu is finite and inside the box, and the status (with phase) says
 * which rule produced it: mu_d is never passed through silently. Errors (< 0)
 * leave the result untouched.
 */
#ifndef SAFEYAW_QP_H
#define SAFEYAW_QP_H

#include "safeyaw/config.h"
#include "safeyaw/status.h"

#define SY_QP_NV           4                      /* variables: mu (3) and delta (or t) */
#define SY_QP_MAX_ROWS     (SY_MAX_OBSTACLES + 8) /* CBF + CLF + 6 box + delta >= 0 */
#define SY_QP_MAX_ITER_CAP 1000                   /* largest accepted settings.max_iter */

/* Input limits: anything larger is SY_ERR_RANGE. */
#define SY_QP_MAX_ABS     1.0e6f  /* |A|, |b|, |mu_d|, box, |a_clf|, |b_clf| */
#define SY_QP_WEIGHT_MIN  1.0e-6f /* smallest h_diag[k] and xi */
#define SY_QP_WEIGHT_MAX  1.0e6f  /* largest h_diag[k] and xi */
#define SY_QP_H_RATIO_MAX 1.0e4f  /* largest max(h_diag)/min(h_diag): float32 conditioning */
#define SY_QP_NULL_ROW    1.0e-9f /* CBF row treated as constant when max |A_kj| is below */

/* Tolerances, all from FLT_EPSILON (relative to the unit-row LDP form). */
#define SY_QP_TOL_REL   (8.0f * FLT_EPSILON)   /* primal violation and dual sign */
#define SY_QP_TOL_DEP   (256.0f * FLT_EPSILON) /* residual of a dependent unit row */
#define SY_QP_TOL_NOISE (8.0f * FLT_EPSILON)   /* rounding level of a Farkas certificate */
#define SY_QP_TOL_BOX   (64.0f * FLT_EPSILON)  /* a row violated in all the box, relative */
#define SY_QP_UNIT_TOL  (8.0f * FLT_EPSILON)   /* |A_k|^2 - 1 of a row taken as unit */
#define SY_QP_MAX_STALL 8                      /* iterations with u fixed before anti-cycling */
#define SY_QP_TOL_ABS   (1024.0f * FLT_MIN)    /* absolute floor of every test */
#define SY_QP_RELAX_REL                                                                            \
    (8192.0f * FLT_EPSILON) /* fallback margin on t1 (~1e-3): keeps phase 2 well posed */
#define SY_QP_LIFT 100.0f   /* phase-1 lift T / (1 + R) */

/* SY_CDEF_BEGIN */
typedef struct {
    int n_cbf;                        /* N: CBF rows, [0, SY_MAX_OBSTACLES] */
    float a_cbf[SY_MAX_OBSTACLES][3]; /* A_cbf: row k, A_k . mu <= b_k [b units per m/s^2] */
    float b_cbf[SY_MAX_OBSTACLES];    /* b_cbf [m/s^2 when rows are unit] */
    float a_clf[3];                   /* A_clf: a_clf . mu <= b_clf + delta [V/s per m/s^2] */
    float b_clf;                      /* b_clf [V/s] */
    float mu_d[3];                    /* nominal (LQR) command [m/s^2] */
    float mu_min[3];                  /* box lower bound, <= mu_max [m/s^2] */
    float mu_max[3];                  /* box upper bound [m/s^2] */
    float h_diag[3]; /* H_qp diagonal, [SY_QP_WEIGHT_MIN, _MAX], ratio <= SY_QP_H_RATIO_MAX */
    float xi;        /* slack weight, [SY_QP_WEIGHT_MIN, _MAX] [1/(V/s)^2] */
} sy_qp_problem_t;

/* The workspace's budget: one 1 kB block of the app's RAM (qp.c checks it). */
#define SY_QP_WORK_BUDGET_BYTES 1024

typedef struct {
    int max_iter; /* active-set iterations per phase, [1, SY_QP_MAX_ITER_CAP] */
} sy_qp_settings_t;

/* Caller-owned workspace (sizeof at most SY_QP_WORK_BUDGET_BYTES, checked in qp.c):
 * scratch between calls. Its fields are the solver's own, in a private header;
 * nothing outside qp.c reads or writes them. */
#include "safeyaw/internal/qp_work.h"

typedef struct {
    float mu[3];         /* filtered command mu_d + mu_qp, in the box [m/s^2] */
    float mu_qp[3];      /* correction mu - mu_d [m/s^2] */
    float delta;         /* CLF slack, >= 0 [V/s] */
    float cbf_relax;     /* t_relax: row k was relaxed by |A_k| t_relax; 0 if feasible [m/s^2] */
    float cbf_violation; /* max_k (A_k mu - b_k)/|A_k| at mu, original rows [m/s^2] */
    float lambda_cbf[SY_MAX_OBSTACLES]; /* multipliers of the (relaxed) CBF rows, >= 0; first N used
                                         */
    float lambda_clf;                   /* multiplier of the CLF row, >= 0 */
    float lambda_box[6]; /* multipliers of mu <= mu_max (0..2), mu >= mu_min (3..5) */
    int status;          /* sy_status_t: SY_OK, SY_QP_INFEASIBLE, SY_QP_ITERATION_LIMIT */
    int phase;           /* 0 direct, 1 relaxed QP (fallback), 2 phase-1 point */
    int iterations;      /* active-set iterations, all phases */
    int n_active_cbf;    /* CBF rows in the final working set */
    int active_cbf[SY_MAX_OBSTACLES]; /* their indices, first n_active_cbf entries */
    int clf_active;                   /* 1 if the CLF row is in the final working set */
} sy_qp_result_t;

/* max_iter = 100. */
sy_qp_settings_t sy_qp_settings_default(void);
/* Solve eq. QPFilter (fallback above when infeasible). Returns result->status,
 * or a negative error (result untouched). */
sy_status_t sy_qp_solve(const sy_qp_problem_t *problem, const sy_qp_settings_t *settings,
                        sy_qp_work_t *work, sy_qp_result_t *result);
/* Solve count problems in a loop (host tests and benchmarks). Returns the
 * first negative status, else SY_OK; each result holds its own status.
 * results[i] of a rejected problem is zeroed with status set to the error. */
sy_status_t sy_qp_solve_batch(const sy_qp_problem_t *problems, int count,
                              const sy_qp_settings_t *settings, sy_qp_work_t *work,
                              sy_qp_result_t *results);
/* SY_CDEF_END */

#endif /* SAFEYAW_QP_H */
