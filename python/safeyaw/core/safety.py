"""CBF and CLF rows backed by the float32 C core (``firmware/core/src/safety.c``).

Same names and signatures as :mod:`safeyaw.reference.safety`, and the same parameter and
result classes. Negative C statuses raise :class:`safeyaw.SafeyawError` (a ``ValueError``).
"""

from __future__ import annotations

from typing import Any

from safeyaw.core._ffi import check, ffi, lib
from safeyaw.core.control import _arr, _opt, _vec
from safeyaw.reference.safety import CbfParams, CbfRow, ClfParams, ClfRow

__all__ = ["cbf_params_to_c", "cbf_row", "clf_params_to_c", "clf_row"]


def cbf_params_to_c(params: CbfParams) -> Any:  # a cffi struct pointer
    """Fill an ``sy_cbf_params_t``."""
    c = ffi.new("sy_cbf_params_t *")
    c.radius_m = params.radius_m
    c.zeta = params.zeta
    c.omega_n_rad_s = params.omega_n_rad_s
    c.reversal = 1 if params.reversal else 0
    return c


def clf_params_to_c(params: ClfParams) -> Any:  # a cffi struct pointer
    """Fill an ``sy_clf_params_t``."""
    c = ffi.new("sy_clf_params_t *")
    for i in range(6):
        for j in range(6):
            c.p[i][j] = float(params.p[i, j])
    c.rate_per_s = params.rate_per_s
    return c


def cbf_row(
    r: object,
    v: object,
    r_c: object,
    v_c: object,
    params: CbfParams | None = None,
    a_c: object | None = None,
    mu: object | None = None,
) -> CbfRow:
    """CBF row in C (``sy_cbf_row``, h from ``sy_cbf_eval``); see
    :func:`safeyaw.reference.cbf_row`."""
    params = CbfParams() if params is None else params
    row = ffi.new("sy_cbf_row_t *")
    status = check(
        lib.sy_cbf_row(
            cbf_params_to_c(params), _vec(r), _vec(v), _vec(r_c), _vec(v_c), _opt(a_c), row
        ),
        "cbf_row",
    )
    h = None
    if mu is not None:
        out = ffi.new("float *")
        check(lib.sy_cbf_eval(row, _vec(mu), out), "cbf_row (h)")
        h = float(out[0])
    return CbfRow(
        a=_arr(row.a, 3),
        b=float(row.b),
        barrier_m=float(row.barrier_m),
        barrier_rate_m_s=float(row.barrier_rate_m_s),
        h=h,
        status=status,
    )


def clf_row(
    r: object,
    v: object,
    r_d: object,
    v_d: object,
    params: ClfParams | None = None,
    a_d: object | None = None,
) -> ClfRow:
    """CLF row in C (``sy_clf_row``); see :func:`safeyaw.reference.clf_row`."""
    params = ClfParams() if params is None else params
    row = ffi.new("sy_clf_row_t *")
    status = check(
        lib.sy_clf_row(
            clf_params_to_c(params), _vec(r), _vec(v), _vec(r_d), _vec(v_d), _opt(a_d), row
        ),
        "clf_row",
    )
    return ClfRow(a=_arr(row.a, 3), b=float(row.b), value=float(row.value), status=status)
