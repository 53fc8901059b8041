"""CLF-CBF-QP (eq. ``QPFilter``) backed by the float32 C solver (``firmware/core/src/qp.c``).

Same name and signature as :func:`safeyaw.reference.qp.solve_safety_qp`. Inputs are
rounded to float32; results come back as float64. :func:`solve_batch` solves many
problems in one C loop (``sy_qp_solve_batch``) for sweeps and benchmarks.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from safeyaw.core._ffi import check, ffi, lib
from safeyaw.errors import SafeyawError, Status
from safeyaw.reference.qp import MAX_OBSTACLES, QPResult

__all__ = ["problem_dtype", "result_dtype", "solve_batch", "solve_safety_qp"]

_WHERE = "solve_safety_qp"


def _struct_dtype(ctype: str) -> np.dtype:
    """A NumPy structured dtype with the exact layout of a C struct (from cffi)."""
    t = ffi.typeof(ctype)
    names, formats, offsets = [], [], []
    for name, field in t.fields:
        ft = field.type
        shape: tuple[int, ...] = ()
        while ft.kind == "array":
            shape += (ft.length,)
            ft = ft.item
        base = {"float": np.float32, "int": np.int32}[ft.cname]
        names.append(name)
        formats.append((base, shape) if shape else base)
        offsets.append(field.offset)
    return np.dtype(
        {"names": names, "formats": formats, "offsets": offsets, "itemsize": ffi.sizeof(t)}
    )


problem_dtype = _struct_dtype("sy_qp_problem_t")
result_dtype = _struct_dtype("sy_qp_result_t")


def _settings() -> Any:  # a cffi sy_qp_settings_t *
    s = ffi.new("sy_qp_settings_t *")
    s[0] = lib.sy_qp_settings_default()
    return s


def _shape_error(detail: str) -> SafeyawError:
    return SafeyawError(Status.ERR_COUNT, _WHERE, detail)


def _as(name: str, value: object, shape: tuple[int, ...]) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != shape:
        raise _shape_error(f"{name} must have shape {shape}, got {arr.shape}")
    return arr


def _to_float32(arr: np.ndarray) -> np.ndarray:
    # Finite values beyond float32 stay finite (1e38), so the C core reports ERR_RANGE
    # for them, as the reference does; NaN and inf pass through (ERR_NONFINITE).
    big = np.isfinite(arr) & (np.abs(arr) > 1e38)
    return np.where(big, np.sign(arr) * 1e38, arr).astype(np.float32)


def _result(rec: np.ndarray) -> QPResult:
    n = int(rec["n_active_cbf"])
    return QPResult(
        mu=rec["mu"].astype(float),
        delta=float(rec["delta"]),
        status=Status(int(rec["status"])),
        iterations=int(rec["iterations"]),
        cbf_relax=float(rec["cbf_relax"]),
        cbf_violation=float(rec["cbf_violation"]),
        phase=int(rec["phase"]),
        active_cbf=tuple(int(i) for i in rec["active_cbf"][:n]),
    )


def solve_safety_qp(
    mu_d: ArrayLike,
    A_cbf: ArrayLike,
    b_cbf: ArrayLike,
    a_clf: ArrayLike,
    b_clf: float,
    mu_min: ArrayLike,
    mu_max: ArrayLike,
    h_diag: ArrayLike,
    xi: float,
) -> QPResult:
    """Solve eq. ``QPFilter`` with the C solver; see :func:`safeyaw.reference.solve_safety_qp`.

    Parameters
    ----------
    mu_d : (3,) array_like, m/s^2
    A_cbf : (N, 3) array_like, N <= 32
    b_cbf : (N,) array_like, m/s^2
    a_clf : (3,) array_like
    b_clf : float
    mu_min, mu_max : (3,) array_like, m/s^2
    h_diag : (3,) array_like
    xi : float

    Returns
    -------
    QPResult

    Raises
    ------
    SafeyawError
        (a ``ValueError``) for the negative statuses of ``sy_qp_solve``.
    """
    A = np.asarray(A_cbf, dtype=float)
    if A.size == 0:
        A = A.reshape(0, 3)
    if A.ndim != 2 or A.shape[1] != 3 or A.shape[0] > MAX_OBSTACLES:
        raise _shape_error(f"A_cbf must be (N, 3) with N <= {MAX_OBSTACLES}, got {A.shape}")
    n = A.shape[0]
    rec = np.zeros(1, dtype=problem_dtype)
    rec["n_cbf"] = n
    rec["a_cbf"][0, :n] = _to_float32(A)
    rec["b_cbf"][0, :n] = _to_float32(_as("b_cbf", np.reshape(b_cbf, -1), (n,)))
    for name, value, shape in (
        ("a_clf", a_clf, (3,)),
        ("b_clf", b_clf, ()),
        ("mu_d", mu_d, (3,)),
        ("mu_min", mu_min, (3,)),
        ("mu_max", mu_max, (3,)),
        ("h_diag", h_diag, (3,)),
        ("xi", xi, ()),
    ):
        rec[name][0] = _to_float32(_as(name, value, shape))
    out = np.zeros(1, dtype=result_dtype)
    work = ffi.new("sy_qp_work_t *")
    status = lib.sy_qp_solve(
        ffi.cast("sy_qp_problem_t *", ffi.from_buffer(rec)),
        _settings(),
        work,
        ffi.cast("sy_qp_result_t *", ffi.from_buffer(out)),
    )
    check(status, _WHERE)
    return _result(out[0])


def solve_batch(problems: np.ndarray, max_iter: int | None = None) -> np.ndarray:
    """Solve a ``problem_dtype`` array in one C loop; returns a ``result_dtype`` array.

    Rejected problems get a zeroed record whose ``status`` is the negative error
    (nothing is raised), so a sweep can count them.
    """
    problems = np.ascontiguousarray(problems, dtype=problem_dtype)
    out = np.zeros(len(problems), dtype=result_dtype)
    settings = _settings()
    if max_iter is not None:
        settings.max_iter = int(max_iter)
    work = ffi.new("sy_qp_work_t *")
    if len(problems):
        lib.sy_qp_solve_batch(
            ffi.cast("sy_qp_problem_t *", ffi.from_buffer(problems)),
            len(problems),
            settings,
            work,
            ffi.cast("sy_qp_result_t *", ffi.from_buffer(out)),
        )
    return out
