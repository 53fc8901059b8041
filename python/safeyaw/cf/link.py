"""A cflib link to a Crazyflie running the safeyaw app, with errors that say what is wrong.

:func:`connect` opens a :class:`cflib.crazyflie.Crazyflie` (``radio://``, ``usb://`` or
``udp://`` URIs), waits until the log and param TOCs and every param value have
arrived, and checks the app's names are there. Failures raise a :class:`CfError`
subclass: :class:`UriError` (malformed URI or no driver for it), :class:`NoRadioError`
(no Crazyradio / USB device), :class:`LinkError` (nothing answers, link lost),
:class:`LinkTimeoutError`, :class:`AppMissingError` (a param or log of the app is
missing: the app is not flashed). :class:`AppChannel` sends protocol messages
(:mod:`safeyaw.cf.protocol`) with a sequence counter and collects the replies.
"""

from __future__ import annotations

import logging
import queue
import re
import threading
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import Any

from safeyaw.cf import protocol as P  # noqa: N812
from safeyaw.cf.names import APP_LOGS, APP_PARAMS, Entry, full_name

__all__ = [
    "AppChannel",
    "AppMissingError",
    "CfError",
    "LinkError",
    "LinkTimeoutError",
    "NoRadioError",
    "UriError",
    "check_names",
    "close",
    "connect",
    "validate_uri",
]

_URI = re.compile(r"^(radio|usb|udp|serial)://\S+$")


class CfError(RuntimeError):
    """A Crazyflie link or app problem (the message says which and what to do)."""


class UriError(CfError):
    """Malformed URI, or no cflib driver for it."""


class NoRadioError(CfError):
    """No Crazyradio (or USB Crazyflie) is plugged in."""


class LinkError(CfError):
    """The link failed or nothing answers at the URI."""


class LinkTimeoutError(CfError):
    """The Crazyflie did not answer in time."""


class AppMissingError(CfError):
    """The safeyaw app's params or logs are missing: the app is not flashed."""


def validate_uri(uri: str, schemes: Sequence[str] = ("radio", "usb", "udp", "serial")) -> str:
    """Return ``uri`` or raise :class:`UriError` naming the accepted forms."""
    if not isinstance(uri, str) or not _URI.match(uri) or uri.split("://")[0] not in schemes:
        forms = ", ".join(f"{s}://..." for s in schemes)
        raise UriError(f"uri must look like {forms} (e.g. radio://0/80/2M/E7E7E7E7E7), got {uri!r}")
    return uri


def _classify(uri: str, message: str) -> CfError:
    first = message.strip().splitlines()[0] if message.strip() else "unknown error"
    if "Crazyradio" in message or "Could not open usb" in message:
        return NoRadioError(f"{uri}: no Crazyradio or USB Crazyflie found ({first})")
    if "No driver found" in message or "malformed URI" in message.lower():
        return UriError(f"{uri}: no cflib driver for this URI ({first})")
    if "Connection refused" in message:
        return LinkError(f"{uri}: nothing answers there (connection refused)")
    return LinkError(f"{uri}: {first}")


def check_names(
    cf: Any, params: Sequence[Entry] = APP_PARAMS, logs: Sequence[Entry] = APP_LOGS
) -> None:
    """Raise :class:`AppMissingError` unless every app param and log is in the TOCs."""
    missing = [full_name(e) for e in logs if cf.log.toc.get_element(e.group, e.name) is None]
    missing += [full_name(e) for e in params if cf.param.toc.get_element(e.group, e.name) is None]
    if missing:
        shown = ", ".join(missing[:4]) + (" ..." if len(missing) > 4 else "")
        raise AppMissingError(
            f"the Crazyflie has no {shown} ({len(missing)} names missing): the safeyaw app "
            "is not flashed; build it (make -C firmware/app CRAZYFLIE_BASE=...) and run "
            "safeyaw flash firmware/app/build/cf2.bin --uri ..."
        )


@contextmanager
def connect(uri: str, timeout_s: float = 10.0, require_app: bool = True) -> Iterator[Any]:
    """A fully connected cflib ``Crazyflie`` (closed on exit); see the module docstring.

    Parameters
    ----------
    uri : str
        ``radio://0/80/2M/E7E7E7E7E7``, ``usb://0`` or ``udp://127.0.0.1:19850``.
    timeout_s : float, s
        Budget for the whole connection (TOCs and param values), > 0.
    require_app : bool
        Check the app's params and logs (:func:`check_names`).
    """
    validate_uri(uri)
    if not timeout_s > 0:
        raise ValueError(f"timeout_s must be > 0 s, got {timeout_s!r}")
    import cflib.crtp
    from cflib.crazyflie import Crazyflie

    logging.getLogger("cflib").setLevel(logging.CRITICAL)  # errors come back as CfError
    cflib.crtp.init_drivers()
    cf = Crazyflie(rw_cache=None)
    done = threading.Event()
    failure: list[str] = []

    def failed(_uri: str, message: str) -> None:
        failure.append(message)
        done.set()

    cf.fully_connected.add_callback(lambda _uri: done.set())
    cf.connection_failed.add_callback(failed)
    cf.connection_lost.add_callback(failed)
    cf.open_link(uri)
    try:
        if not done.wait(timeout_s):
            raise LinkTimeoutError(
                f"{uri}: no complete answer within {timeout_s:g} s (is the Crazyflie on, "
                "in range and on this channel/address?)"
            )
        if failure:
            raise _classify(uri, failure[0])
        if require_app:
            check_names(cf)
        yield cf
    finally:
        close(cf)


def close(cf: Any) -> None:
    """Close a cflib ``Crazyflie``'s link, stopping its link-statistics ping thread first.

    cflib's ping thread sends every 0.1 s; when one send meets the socket that
    ``close_link`` has just closed, the driver's error callback ends in a
    disconnected callback that joins the ping thread from itself (``RuntimeError:
    cannot join current thread``, an unhandled exception in cflib's thread). Stopping
    the statistics from this thread first leaves no sender behind."""
    stats = getattr(cf, "link_statistics", None)
    if stats is not None:
        stats.stop()
    cf.close_link()


class AppChannel:
    """Protocol messages over cflib's app channel.

    ``send`` stamps each host message with the next sequence number; replies (ACK,
    TELEMETRY, REPLAY_RESULT) are decoded into :attr:`replies` (a queue);
    undecodable ones are counted in :attr:`bad_replies`.
    """

    def __init__(self, cf: Any) -> None:
        self._cf = cf
        self.seq = P.SequenceCounter()
        self.replies: queue.Queue[P.Message] = queue.Queue()
        self.bad_replies = 0
        cf.appchannel.packet_received.add_callback(self._received)

    def _received(self, data: bytes) -> None:
        try:
            self.replies.put(P.decode(bytes(data)))
        except P.ProtocolError:
            self.bad_replies += 1

    def close(self) -> None:
        """Stop collecting replies."""
        self._cf.appchannel.packet_received.remove_callback(self._received)

    def send(self, make: Any, **fields: Any) -> int:
        """Encode ``make(seq=next, **fields)`` (a protocol message class) and send it;
        returns the seq used."""
        seq = self.seq.next()
        self._cf.appchannel.send_packet(P.encode(make(seq=seq, **fields)))
        return seq

    def wait_for(self, kind: type, timeout_s: float, match: Any = None) -> Any:
        """The next reply of type ``kind`` (and ``match(reply)``), other replies
        dropped; :class:`LinkTimeoutError` after ``timeout_s``."""
        end = time.monotonic() + timeout_s
        while True:
            left = end - time.monotonic()
            if left <= 0:
                raise LinkTimeoutError(f"no {kind.__name__} from the app within {timeout_s:g} s")
            try:
                msg = self.replies.get(timeout=left)
            except queue.Empty:
                continue
            if isinstance(msg, kind) and (match is None or match(msg)):
                return msg
