/* Private to qp.c: the layout of the QP workspace sy_qp_work_t (qp.h).
 *
 * In a header of its own so that qp.h shows only what callers set or read, and
 * complete so that callers can allocate the workspace (statically, inside
 * sy_controller_work_t). Nothing outside qp.c reads or writes these fields; the
 * Python bindings see the struct as opaque (its size only).
 */
#ifndef SAFEYAW_INTERNAL_QP_WORK_H
#define SAFEYAW_INTERNAL_QP_WORK_H

#include "safeyaw/config.h"

/* CBF row k of the current phase's LDP is m_k = ((A_k .* xs) inv_k, g4) rho_k,
 * d_k = rho_k (c_k + beta), formed only when needed; of the fixed rows only the
 * CLF row is stored (the box and delta rows are +-e_j). */
typedef struct {
    /* SY_CDEF_OPAQUE: cffi sees none of the fields below */
    float x0[4];                 /* unconstrained minimiser of the current phase */
    float xs[4];                 /* D^-1/2: x = x0 + xs .* u */
    float sh[4];                 /* D^1/2 = 1 / xs */
    float g4;                    /* 4th entry of every CBF row before scaling (0 or -1) */
    float beta;                  /* CBF shift of the phase: t_relax (main), -lift (phase 1) */
    float rho0;                  /* rho_k of every CBF row of the phase; 0: rho[k] */
    float inv[SY_MAX_OBSTACLES]; /* 1/|A_k|, 0 for null rows */
    /* (b_k - A_k . mu_d)/|A_k|; FLT_MAX for null rows; c[N] = -FLT_MAX ends the scan */
    float c[SY_MAX_OBSTACLES + 1];
    float rho[SY_MAX_OBSTACLES]; /* |A_k|/|A_k .* xs| of the main phases, unequal h_diag */
    float dfix[8];               /* LDP right-hand sides of the fixed rows */
    float mclf[4];               /* unit LDP row of the CLF (the box rows are +-e_j) */
    float clf_inv;               /* 1/|g .* xs| of the CLF row; 0: unused in this phase */
    float u[4];                  /* LDP primal iterate */
    unsigned long long in_set;   /* bit i: row i is in the working set */
    int c_min_row;               /* non-null row of least c_k (first of ties), -1 if none */
    int box_row;                 /* first row violated everywhere in the box, -1 if none */
    int n_act;                   /* working-set size, [0, 4] */
    int act[4];                  /* working-set row indices */
    int extra;                   /* row added by the next warm start, -1 if none */
    float lam[4];                /* dual iterate on the working set, >= 0 */
    float dw[4];                 /* right-hand sides of the working-set rows */
    float q[4][4];               /* Q: orthonormal columns q[k][.] of M_W^T (k < n_act) */
    float r[4][4];               /* R: upper triangular, M_W^T = Q R; finite beyond n_act */
    float rinv[4];               /* 1 / R[k][k], 0 from n_act on */
    float y[4];                  /* R^-T d_W, 0 from n_act on */
} sy_qp_work_t;

#endif /* SAFEYAW_INTERNAL_QP_WORK_H */
