"""Status codes shared with the C core (``sy_status_t``) and the exception for errors."""

from __future__ import annotations

from enum import IntEnum


class Status(IntEnum):
    """Mirror of ``sy_status_t``: 0 OK, >0 usable but degraded, <0 error."""

    OK = 0
    QP_INFEASIBLE = 1
    QP_ITERATION_LIMIT = 2
    CLAMPED = 3
    ERR_NULL = -1
    ERR_NONFINITE = -2
    ERR_COUNT = -3
    ERR_RANGE = -4
    ERR_PROTOCOL = -5


class SafeyawError(ValueError):
    """An error status from the C core; ``status`` holds the :class:`Status`."""

    def __init__(self, status: int, where: str, detail: str = "") -> None:
        self.status = Status(status)
        self.where = where
        self.detail = detail
        text = f"{where}: {self.status.name}"
        if detail:
            text += f" ({detail})"
        super().__init__(text)

    def __reduce__(self) -> tuple[type[SafeyawError], tuple[int, str, str]]:
        # Rebuild from the constructor's arguments, so the error survives a process pool.
        return (type(self), (int(self.status), self.where, self.detail))
