"""Loads the cffi extension ``safeyaw._core`` and checks it against this package."""

from __future__ import annotations

from safeyaw import params
from safeyaw._core import ffi, lib
from safeyaw.errors import SafeyawError, Status

__all__ = ["build_info", "check", "ffi", "lib"]


def check(status: int, where: str, detail: str = "") -> Status:
    """Raise :class:`SafeyawError` for a negative C status; return the status otherwise."""
    if status < 0:
        raise SafeyawError(status, where, detail)
    return Status(status)


def build_info() -> dict[str, int]:
    """Version, float size and capacities compiled into the C core (``sy_build_info``)."""
    info = lib.sy_build_info()
    return {name: getattr(info, name) for name in dir(info)}


def _verify() -> None:
    info = build_info()
    expected = {"sizeof_float": 4, "max_pois": params.MAX_POIS}
    for key, value in expected.items():
        if info[key] != value:
            raise ImportError(f"safeyaw._core was built with {key}={info[key]}, expected {value}")


_verify()
