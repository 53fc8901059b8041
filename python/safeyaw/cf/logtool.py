"""``safeyaw log``: stream the app's log variables to CSV (optionally plotted live).

Variables (default: every app log, :data:`safeyaw.cf.names.APP_LOGS`) are packed into
cflib log blocks of at most 26 bytes at one period. Each received block is one CSV
row: ``time_ms`` (the Crazyflie's 24-bit millisecond clock), then one column per
variable, filled for the block's variables and empty for the others.
"""

from __future__ import annotations

import csv
import queue
import struct
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from safeyaw.cf.link import AppMissingError, CfError, connect
from safeyaw.cf.names import APP_LOGS, full_name

__all__ = ["DEFAULT_VARIABLES", "log_to_csv", "pack_blocks"]

DEFAULT_VARIABLES = tuple(full_name(e) for e in APP_LOGS)
BLOCK_BYTES = 26  # cflib LogConfig.MAX_LEN


def pack_blocks(names: Sequence[str], sizes: dict[str, int]) -> list[list[str]]:
    """Greedy, order-keeping split of ``names`` into blocks of <= 26 bytes."""
    blocks: list[list[str]] = [[]]
    used = 0
    for name in names:
        if used + sizes[name] > BLOCK_BYTES:
            blocks.append([])
            used = 0
        blocks[-1].append(name)
        used += sizes[name]
    return [b for b in blocks if b]


def _sizes(cf: Any, names: Sequence[str]) -> dict[str, int]:
    sizes, missing = {}, []
    for name in names:
        group, _, var = name.partition(".")
        el = cf.log.toc.get_element(group, var)
        if el is None:
            missing.append(name)
        else:
            sizes[name] = struct.calcsize(el.pytype)
    if missing:
        cls = AppMissingError if any(n.startswith("sy") for n in missing) else CfError
        hint = ": the safeyaw app is not flashed" if cls is AppMissingError else ""
        raise cls(f"not in the Crazyflie's log TOC: {', '.join(missing)}{hint}")
    return sizes


def log_to_csv(
    uri: str,
    out: str | Path,
    names: Sequence[str] = DEFAULT_VARIABLES,
    period_ms: int = 10,
    duration_s: float | None = None,
    plot: bool = False,
    timeout_s: float = 10.0,
) -> int:
    """Log ``names`` at ``period_ms`` (10..2550 ms) into ``out``; returns the rows written.

    Runs for ``duration_s`` (None: until Ctrl-C). ``plot`` opens a matplotlib window
    with the last 10 s of up to four numeric variables (needs a GUI backend).
    """
    if not 10 <= int(period_ms) <= 2550:
        raise ValueError(
            f"period_ms must be in [10, 2550] ms (cflib: 10 ms steps), got {period_ms}"
        )
    if duration_s is not None and not duration_s > 0:
        raise ValueError(f"duration_s must be > 0 s, got {duration_s!r}")
    if not names:
        raise ValueError("names must list at least one log variable")
    from cflib.crazyflie.log import LogConfig

    rows: queue.Queue[tuple[int, dict[str, Any]]] = queue.Queue()
    with connect(uri, timeout_s=timeout_s, require_app=False) as cf:
        sizes = _sizes(cf, names)
        configs = []
        for k, block in enumerate(pack_blocks(names, sizes)):
            conf = LogConfig(f"safeyaw{k}", int(period_ms))
            for name in block:
                conf.add_variable(name)
            conf.data_received_cb.add_callback(lambda ts, data, _c: rows.put((ts, data)))
            cf.log.add_config(conf)
            configs.append(conf)
        plotter = _LivePlot(names[:4]) if plot else None
        written = 0
        path = Path(out)
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open("w", newline="") as fh:
            writer = csv.writer(fh)
            writer.writerow(["time_ms", *names])
            for conf in configs:
                conf.start()
            end = None if duration_s is None else time.monotonic() + duration_s
            try:
                while end is None or time.monotonic() < end:
                    try:
                        ts, data = rows.get(timeout=0.1)
                    except queue.Empty:
                        continue
                    writer.writerow([ts, *(data.get(n, "") for n in names)])
                    written += 1
                    if plotter is not None:
                        plotter.add(ts, data)
            except KeyboardInterrupt:
                pass
            finally:
                for conf in configs:
                    conf.stop()
    return written


class _LivePlot:
    """Last 10 s of a few variables, redrawn at most 5 times a second."""

    def __init__(self, names: Sequence[str]) -> None:
        import matplotlib.pyplot as plt

        self._plt = plt
        self._names = list(names)
        self._data: dict[str, list[tuple[float, float]]] = {n: [] for n in self._names}
        self._fig, axes = plt.subplots(len(self._names), 1, sharex=True, squeeze=False)
        self._lines = {}
        for ax, name in zip(axes[:, 0], self._names, strict=True):
            (self._lines[name],) = ax.plot([], [])
            ax.set_ylabel(name)
        axes[-1, 0].set_xlabel("Crazyflie time [s]")
        plt.ion()
        plt.show()
        self._last = 0.0

    def add(self, ts_ms: int, data: dict[str, Any]) -> None:
        for name in self._names:
            if name in data:
                series = self._data[name]
                series.append((ts_ms / 1000.0, float(data[name])))
                while series and series[-1][0] - series[0][0] > 10.0:
                    series.pop(0)
        if time.monotonic() - self._last < 0.2:
            return
        self._last = time.monotonic()
        for name, line in self._lines.items():
            if self._data[name]:
                t, y = zip(*self._data[name], strict=True)
                line.set_data(t, y)
                line.axes.relim()
                line.axes.autoscale_view()
        self._plt.pause(0.001)
