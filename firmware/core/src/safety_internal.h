/* Internal to the core: the parameter checks and the unchecked computations
 * behind sy_cbf_row and sy_clf_row, so that sy_controller_step can check its
 * parameters and inputs once per step and then run the stages. Each public
 * entry point is "check, then the same core", so there is one implementation
 * of every rule. The cores still turn a non-finite result (overflow from huge
 * but finite inputs) into SY_ERR_NONFINITE, but write *row before that check
 * (the step's rows are scratch; the public entry points copy on success). A
 * store after the check becomes an IT-predicated VSTR, which the emulated M4
 * bench (unicorn with a memory-write hook) can leave in a corrupt IT state. */
#ifndef SAFEYAW_SAFETY_INTERNAL_H
#define SAFEYAW_SAFETY_INTERNAL_H

#include "control_internal.h" /* sy_all_finite */
#include "safeyaw/safety.h"

/* SY_ERR_NONFINITE or SY_ERR_RANGE (R < 0, zeta < 1, omega_n <= 0), else SY_OK. */
sy_status_t sy_cbf_params_check(const sy_cbf_params_t *params);
/* sy_cbf_row on checked parameters and finite inputs (ac_m_s2 not NULL). */
sy_status_t sy_cbf_row_core(const sy_cbf_params_t *params, const float r_m[3], const float v_m_s[3],
                            const float rc_m[3], const float vc_m_s[3], const float ac_m_s2[3],
                            sy_cbf_row_t *row);
/* The P and rate checks of sy_clf_row. */
sy_status_t sy_clf_params_check(const sy_clf_params_t *params);
/* sy_clf_row on checked parameters and finite inputs (a_d_m_s2 not NULL). */
sy_status_t sy_clf_row_core(const sy_clf_params_t *params, const float r_m[3], const float v_m_s[3],
                            const float r_d_m[3], const float v_d_m_s[3], const float a_d_m_s2[3],
                            sy_clf_row_t *row);

#endif /* SAFEYAW_SAFETY_INTERNAL_H */
