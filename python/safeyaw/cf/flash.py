"""``safeyaw flash``: write ``cf2.bin`` (or a release ``.zip``) to a Crazyflie.

Through cflib's bootloader (:meth:`cflib.bootloader.Bootloader.flash_full`): warm boot
by default (the running firmware is asked to reboot into the bootloader over the
same link), ``--cold`` for a Crazyflie already in the bootloader (power on with the
button held). A text progress bar goes to stderr. Needs a Crazyradio (``radio://``)
or a USB cable (``usb://``); the bootloader does not run over ``udp://``.
"""

from __future__ import annotations

import sys
from pathlib import Path

from safeyaw.cf.link import CfError, NoRadioError, validate_uri

__all__ = ["flash", "progress_bar"]

_BAR = 30


def progress_bar(message: str, percent: int) -> None:
    """cflib progress callback: one redrawn line on stderr."""
    done = max(0, min(_BAR, percent * _BAR // 100))
    sys.stderr.write(f"\r[{'#' * done}{'.' * (_BAR - done)}] {percent:3d} % {message[:40]:<40}")
    if percent >= 100:
        sys.stderr.write("\n")
    sys.stderr.flush()


def _check_binary(path: Path) -> Path:
    if path.suffix not in (".bin", ".zip"):
        raise ValueError(f"binary must be a .bin (cf2.bin) or a release .zip, got {path.name!r}")
    if not path.is_file():
        raise FileNotFoundError(f"binary {path} does not exist (build it: make -C firmware/app)")
    if path.stat().st_size == 0:
        raise ValueError(f"binary {path} is empty")
    return path


def flash(binary: str | Path, uri: str, warm: bool = True, show_progress: bool = True) -> None:
    """Flash ``binary`` to the STM32 of the Crazyflie at ``uri`` and restart it.

    Raises
    ------
    ValueError, FileNotFoundError
        A wrong file name or type.
    UriError
        A URI that is not ``radio://`` or ``usb://``.
    NoRadioError
        No Crazyradio / USB Crazyflie.
    CfError
        The bootloader did not answer or the flashing failed.
    """
    path = _check_binary(Path(binary))
    validate_uri(uri, schemes=("radio", "usb"))
    import cflib.crtp
    from cflib.bootloader import Bootloader, Target

    cflib.crtp.init_drivers()
    # a plain .bin carries no target: it is the STM32 application firmware
    targets = [Target("cf2", "stm32", "fw", [], [])] if path.suffix == ".bin" else None
    try:
        loader = Bootloader(clink=uri)
        loader.flash_full(
            filename=str(path),
            warm=warm,
            targets=targets,
            progress_cb=progress_bar if show_progress else None,
        )
    except Exception as exc:  # cflib raises bare Exception for every failure
        text = str(exc)
        if "Crazyradio" in text or "Could not open usb" in text:
            raise NoRadioError(f"{uri}: no Crazyradio or USB Crazyflie found ({text})") from exc
        raise CfError(
            f"flashing {path.name} over {uri} failed: {text or type(exc).__name__}"
        ) from exc
