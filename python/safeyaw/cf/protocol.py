"""App-channel protocol, version 1: pure-Python encoder and decoder (``struct``).

Independent of the C implementation (``firmware/core/src/protocol.c``); the tests
check that both agree byte for byte. Binary, little-endian, one message per packet,
every packet at most 30 bytes (the Crazyflie app channel truncates longer packets
silently, so :func:`encode` refuses them). Every packet starts with
``u8 version = 1, u8 type, u16 seq``.

| type | message (direction, length) | offset | field | encoding [unit] |
|------|-----------------------------|--------|-------|-----------------|
| any  | header of every packet | 0 | version | u8, = 1 |
|      | | 1 | type | u8 |
|      | | 2 | seq | u16, sender's counter, wraps at 65536 |
| 0x01 | DETECTION (host → app, 29 B) | 4 | id | u16 |
|      | | 6 | flags | u8: bit 0 velocity valid, bits 1-7 zero |
|      | | 7 | position x, y, z | 3 × f32 [m], world frame |
|      | | 19 | velocity x, y, z | 3 × i16 [mm/s], ±32767; 0 if not valid |
|      | | 25 | radius | u16 [mm] |
|      | | 27 | age | u16 [0.1 ms], observation to sending |
| 0x02 | CLEAR (host → app, 4 B) | | | remove every track (new batch) |
| 0x03 | RESET (host → app, 4 B) | | | remove every track, resync seq |
| 0x04 | REMOVE (host → app, 6 B) | 4 | id | u16 |
| 0x05 | PING (host → app, 4 B) | | | no effect, answered by an ACK |
| 0x06 | REPLAY_STATE (host → app, 30 B) | 4 | step | u8, low 8 bits of the replay step |
|      | | 5 | part | u8, 0-3 |
|      | | 6 | values | 6 × f32: replay vector entries 6·part … 6·part + 5, finite |
| 0x07 | REPLAY_STEP (host → app, 7 B) | 4 | step | u16 |
|      | | 6 | flags | u8: bit 0 entry 23 is the setpoint yaw, bit 1 fresh controller state |
| 0x81 | ACK (app → host, 11 B) | 4 | acked seq | u16, 0 if the packet had none |
|      | | 6 | last seq | u16, last accepted host seq |
|      | | 8 | status | i8, ``sy_status_t`` of the packet |
|      | | 9 | track count | u8, ≤ 32 |
|      | | 10 | flags | u8: bit 0 last seq valid, bits 1-7 zero |
| 0x82 | TELEMETRY (app → host, 28 B) | 4 | time | u32 [µs], app clock, wraps |
|      | | 8 | ψ_d | f32 [rad] |
|      | | 12 | Γ_max | f32 |
|      | | 16 | δ | f32, CLF slack |
|      | | 20 | min h | f32 [m/s²], FLT_MAX without obstacles |
|      | | 24 | QP status | i8, ``sy_status_t`` |
|      | | 25 | track count | u8, ≤ 32 |
|      | | 26 | compute time | u16 [µs], last controller step |
| 0x83 | REPLAY_RESULT (app → host, 30 B) | 4 | step | u16, the step answered |
|      | | 6 | status | i8, ``sy_status_t`` of the controller step |
|      | | 7 | QP status | i8, ``sy_status_t`` |
|      | | 8 | ψ_d | f32 [rad] |
|      | | 12 | μ x, y, z | 3 × f32 [m/s²] |
|      | | 24 | compute time | u16 [µs] |
|      | | 26 | compute cycles | u32 [DWT cycles], 0 without a cycle counter |

Replay vector (24 × f32, world frame, SI): 0 t [s] (≥ 0), 1-3 r [m], 4-6 v [m/s],
7-10 q [w, x, y, z], 11-13 body rates [rad/s], 14-16 r_d [m], 17-19 v_d [m/s],
20-22 a_d [m/s²], 23 setpoint yaw [rad]. The first REPLAY_STATE after boot or RESET
enters replay mode and restarts the track table; in replay mode detections are
stamped on the replay clock (t of the latest part 0) instead of the app's clock; a
RESET leaves it. A REPLAY_STEP runs one controller step (answered with a
REPLAY_RESULT) on the four parts of its step; with a part missing it is refused
with ``ERR_COUNT`` in the ACK.

Rules:

- **Decoding** rejects (:class:`ProtocolError`, status ``ERR_PROTOCOL`` in C) a packet
  shorter than 4 or longer than 30 bytes, a version other than 1, an unknown type, a
  length other than the type's, non-zero reserved flag bits, NaN or infinite floats,
  a velocity of −32768 or a non-zero velocity without the valid bit, a track count
  above 32.
- **Quantisation**: velocity, radius and age are rounded to the nearest step, ties
  away from zero, after rounding the scaled value to float32 (as the C encoder does).
  Values outside a field (\\|v\\| > 32.767 m/s, radius > 65.535 m, age > 6.5535 s,
  negative radius or age) are refused. Decoded values are the integer divided by 1000
  (10000 for the age), rounded to float32.
- **Age**: the app stamps a detection at *receive time − age* (clamped at 0). The
  radio latency is not included, so ``age`` should be measured just before sending.
- **Replay rule** (receiver, :func:`is_fresh`): after boot or a reset of the
  receiver any seq is accepted. Afterwards a packet other than RESET is accepted only
  if ``(seq − last) mod 65536`` is in ``[1, 32767]`` (RFC 1982 serial-number
  arithmetic): duplicates and older packets are replays, gaps are fine. A RESET is
  accepted with any seq except ``last`` (a duplicated RESET must not clear tracks sent
  after it). Rejected packets change neither the sequence state nor the track table.
  A fresh, well-formed packet that the track table refuses (``ERR_RANGE``,
  ``ERR_COUNT``) still consumes its seq; its status comes back in the ACK.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field
from typing import cast

__all__ = [
    "MTU",
    "VERSION",
    "Ack",
    "Clear",
    "Detection",
    "Message",
    "Ping",
    "ProtocolError",
    "Remove",
    "ReplayResult",
    "ReplayState",
    "ReplayStep",
    "Reset",
    "SequenceCounter",
    "Telemetry",
    "decode",
    "encode",
    "is_fresh",
    "replay_states",
]

MTU = 30  #: SY_APPCHANNEL_MTU [bytes]
VERSION = 1  #: SY_PROTOCOL_VERSION
HEADER_LEN = 4
SEQ_WINDOW = 32767  #: largest accepted (seq - last) mod 65536
MAX_TRACKS = 32  #: SY_MAX_OBSTACLES
FLT_MAX = 3.4028234663852886e38

T_DETECTION, T_CLEAR, T_RESET, T_REMOVE, T_PING = 0x01, 0x02, 0x03, 0x04, 0x05
T_REPLAY_STATE, T_REPLAY_STEP = 0x06, 0x07
T_ACK, T_TELEMETRY, T_REPLAY_RESULT = 0x81, 0x82, 0x83
REPLAY_PARTS, REPLAY_PART_VALUES = 4, 6
REPLAY_VALUES = REPLAY_PARTS * REPLAY_PART_VALUES  #: SY_REPLAY_VALUES
REPLAY_YAW_D, REPLAY_FRESH = 1, 2  #: REPLAY_STEP flags

_HEADER = struct.Struct("<BBH")
_DETECTION = struct.Struct("<BBHHB3f3hHH")
_REMOVE = struct.Struct("<BBHH")
_ACK = struct.Struct("<BBHHHbBB")
_TELEMETRY = struct.Struct("<BBHI4fbBH")
_REPLAY_STATE = struct.Struct("<BBHBB6f")
_REPLAY_STEP = struct.Struct("<BBHHB")
_REPLAY_RESULT = struct.Struct("<BBHHbb4fHI")


class ProtocolError(ValueError):
    """A packet that is malformed, truncated, oversized or of another version."""


def _f32(x: float, name: str = "value") -> float:
    """Round to float32 (IEEE round to nearest even); ValueError naming ``name`` if it
    overflows."""
    try:
        return cast(float, struct.unpack("<f", struct.pack("<f", x))[0])
    except OverflowError:
        raise ValueError(f"{name} = {x} overflows float32") from None


def _finite(name: str, value: object) -> float:
    try:
        x = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(x):
        raise ValueError(f"{name} must be finite, got {x!r}")
    return x


def _int(name: str, value: object, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not hasattr(value, "__index__"):
        raise ValueError(f"{name} must be an int in [{lo}, {hi}], got {value!r}")
    v: int = value.__index__()
    if not lo <= v <= hi:
        raise ValueError(f"{name} must be in [{lo}, {hi}], got {v}")
    return v


def quantise(name: str, value: float, scale: float, lo: int, hi: int) -> int:
    """``value * scale`` (rounded to float32) to the nearest integer, ties away from
    zero, refused (ValueError naming ``name``) outside ``[lo, hi]``."""
    y = _f32(_f32(_finite(name, value), name) * scale, name)  # float32 product, as in C
    a = abs(y)
    if not a < 65536.0:
        raise ValueError(f"{name} = {value} is outside its field")
    n = int(a)
    if a - n >= 0.5:
        n += 1
    if y < 0:
        n = -n
    if not lo <= n <= hi:
        raise ValueError(f"{name} = {value} is outside its field [{lo / scale}, {hi / scale}]")
    return n


@dataclass(frozen=True)
class Detection:
    """Host → app: one obstacle detection.

    Parameters
    ----------
    seq : int
        Sender's sequence number, [0, 65535].
    id : int
        Obstacle id, [0, 65535].
    position_m : (3,) tuple of float, m
        Centre in the world frame (float32 on the wire).
    radius_m : float, m
        [0, 65.535], 1 mm steps.
    age_s : float, s
        Observation to sending, [0, 6.5535], 0.1 ms steps.
    velocity_m_s : (3,) tuple of float, m/s, optional
        Measured velocity, each in [-32.767, 32.767], 1 mm/s steps; None: the app
        estimates it.
    """

    seq: int
    id: int
    position_m: tuple[float, float, float]
    radius_m: float
    age_s: float = 0.0
    velocity_m_s: tuple[float, float, float] | None = None


@dataclass(frozen=True)
class Clear:
    """Host → app: remove every track."""

    seq: int


@dataclass(frozen=True)
class Reset:
    """Host → app: remove every track and resynchronise the sequence number."""

    seq: int


@dataclass(frozen=True)
class Remove:
    """Host → app: remove the track ``id``."""

    seq: int
    id: int


@dataclass(frozen=True)
class Ping:
    """Host → app: no effect; the app answers with an :class:`Ack`."""

    seq: int


@dataclass(frozen=True)
class Ack:
    """App → host: the result of one packet.

    ``acked_seq`` is the answered packet's seq, ``last_seq`` the last accepted one
    (meaningful when ``last_valid``), ``status`` the ``sy_status_t`` of handling it,
    ``track_count`` the tracks in the table afterwards.
    """

    seq: int
    acked_seq: int
    last_seq: int
    status: int
    track_count: int
    last_valid: bool = True


@dataclass(frozen=True)
class Telemetry:
    """App → host: fast controller telemetry of one step.

    ``time_us`` app clock [µs] (u32, wraps); ``psi_d_rad`` [rad]; ``gamma_max``;
    ``delta`` CLF slack; ``min_h_m_s2`` smallest CBF value [m/s²] (FLT_MAX without
    obstacles); ``qp_status`` (``sy_status_t``); ``track_count``; ``compute_us`` [µs].
    """

    seq: int
    time_us: int
    psi_d_rad: float
    gamma_max: float
    delta: float
    min_h_m_s2: float
    qp_status: int
    track_count: int
    compute_us: int


@dataclass(frozen=True)
class ReplayState:
    """Host → app: entries ``6 part .. 6 part + 5`` of the replay vector of step
    ``step`` (low 8 bits are sent); ``values`` are 6 finite numbers (float32)."""

    seq: int
    step: int
    part: int
    values: tuple[float, ...]


@dataclass(frozen=True)
class ReplayStep:
    """Host → app: run the replayed step ``step`` (u16); ``has_yaw_d``: entry 23 is the
    setpoint yaw; ``fresh``: start from a fresh controller state (the first step)."""

    seq: int
    step: int
    has_yaw_d: bool = False
    fresh: bool = False


@dataclass(frozen=True)
class ReplayResult:
    """App → host: the result of a replayed step: ``status`` and ``qp_status``
    (``sy_status_t``), ``psi_d_rad`` [rad], ``mu_m_s2`` (3,) [m/s²], ``compute_us``
    [µs], ``cycles`` [DWT cycles, 0 without a counter]."""

    seq: int
    step: int
    status: int
    qp_status: int
    psi_d_rad: float
    mu_m_s2: tuple[float, float, float]
    compute_us: int
    cycles: int


Message = (
    Detection
    | Clear
    | Reset
    | Remove
    | Ping
    | Ack
    | Telemetry
    | ReplayState
    | ReplayStep
    | ReplayResult
)
_TYPES = (
    Detection,
    Clear,
    Reset,
    Remove,
    Ping,
    Ack,
    Telemetry,
    ReplayState,
    ReplayStep,
    ReplayResult,
)

_EMPTY = {Clear: T_CLEAR, Reset: T_RESET, Ping: T_PING}


def _vec3(name: str, values: object) -> tuple[float, float, float]:
    try:
        items = [float(v) for v in values]  # type: ignore[attr-defined]
    except TypeError:
        raise ValueError(f"{name} must be 3 numbers, got {values!r}") from None
    if len(items) != 3:
        raise ValueError(f"{name} must have 3 entries, got {len(items)}")
    for v in items:
        _finite(name, v)
    return items[0], items[1], items[2]


def encode(msg: Message) -> bytes:
    """Serialise one message (any type); ValueError naming the field outside its
    encoding, and a refusal of anything longer than :data:`MTU`."""
    if not isinstance(msg, _TYPES):
        raise ValueError(f"msg must be a protocol message, got {type(msg).__name__}")
    seq = _int("seq", msg.seq, 0, 65535)
    if isinstance(msg, Detection):
        pos = tuple(_f32(v, "position_m") for v in _vec3("position_m", msg.position_m))
        ident = _int("id", msg.id, 0, 65535)
        vel: tuple[int, ...]
        if msg.velocity_m_s is None:
            vel, flags = (0, 0, 0), 0
        else:
            v3 = _vec3("velocity_m_s", msg.velocity_m_s)
            vel = tuple(quantise("velocity_m_s", v, 1000.0, -32767, 32767) for v in v3)
            flags = 1
        radius = quantise("radius_m", msg.radius_m, 1000.0, 0, 65535)
        age = quantise("age_s", msg.age_s, 10000.0, 0, 65535)
        out = _DETECTION.pack(VERSION, T_DETECTION, seq, ident, flags, *pos, *vel, radius, age)
    elif isinstance(msg, Remove):
        out = _REMOVE.pack(VERSION, T_REMOVE, seq, _int("id", msg.id, 0, 65535))
    elif type(msg) in _EMPTY:
        out = _HEADER.pack(VERSION, _EMPTY[type(msg)], seq)
    elif isinstance(msg, Ack):
        out = _ACK.pack(
            VERSION,
            T_ACK,
            seq,
            _int("acked_seq", msg.acked_seq, 0, 65535),
            _int("last_seq", msg.last_seq, 0, 65535),
            _int("status", msg.status, -128, 127),
            _int("track_count", msg.track_count, 0, MAX_TRACKS),
            1 if msg.last_valid else 0,
        )
    elif isinstance(msg, Telemetry):
        floats = []
        for name in ("psi_d_rad", "gamma_max", "delta", "min_h_m_s2"):
            floats.append(_f32(_finite(name, getattr(msg, name)), name))
        out = _TELEMETRY.pack(
            VERSION,
            T_TELEMETRY,
            seq,
            _int("time_us", msg.time_us, 0, 2**32 - 1),
            *floats,
            _int("qp_status", msg.qp_status, -128, 127),
            _int("track_count", msg.track_count, 0, MAX_TRACKS),
            _int("compute_us", msg.compute_us, 0, 65535),
        )
    elif isinstance(msg, ReplayState):
        values = [_f32(_finite("values", v), "values") for v in msg.values]
        if len(values) != REPLAY_PART_VALUES:
            raise ValueError(f"values must have {REPLAY_PART_VALUES} entries, got {len(values)}")
        out = _REPLAY_STATE.pack(
            VERSION,
            T_REPLAY_STATE,
            seq,
            _int("step", msg.step, 0, 65535) & 0xFF,
            _int("part", msg.part, 0, REPLAY_PARTS - 1),
            *values,
        )
    elif isinstance(msg, ReplayStep):
        flags = (REPLAY_YAW_D if msg.has_yaw_d else 0) | (REPLAY_FRESH if msg.fresh else 0)
        out = _REPLAY_STEP.pack(
            VERSION, T_REPLAY_STEP, seq, _int("step", msg.step, 0, 65535), flags
        )
    else:  # ReplayResult
        msg = cast(ReplayResult, msg)
        floats = [_f32(_finite("psi_d_rad", msg.psi_d_rad), "psi_d_rad")]
        floats += [_f32(v, "mu_m_s2") for v in _vec3("mu_m_s2", msg.mu_m_s2)]
        out = _REPLAY_RESULT.pack(
            VERSION,
            T_REPLAY_RESULT,
            seq,
            _int("step", msg.step, 0, 65535),
            _int("status", msg.status, -128, 127),
            _int("qp_status", msg.qp_status, -128, 127),
            *floats,
            _int("compute_us", msg.compute_us, 0, 65535),
            _int("cycles", msg.cycles, 0, 2**32 - 1),
        )
    return _check_mtu(out)


def _check_mtu(packet: bytes) -> bytes:
    """Refuse a packet the app channel would truncate (no version-1 message is that
    long; the check guards future message types)."""
    if len(packet) > MTU:
        raise ValueError(f"packet of {len(packet)} bytes exceeds the {MTU}-byte MTU")
    return packet


_LENGTHS = {
    T_DETECTION: _DETECTION.size,
    T_CLEAR: HEADER_LEN,
    T_RESET: HEADER_LEN,
    T_REMOVE: _REMOVE.size,
    T_PING: HEADER_LEN,
    T_ACK: _ACK.size,
    T_TELEMETRY: _TELEMETRY.size,
    T_REPLAY_STATE: _REPLAY_STATE.size,
    T_REPLAY_STEP: _REPLAY_STEP.size,
    T_REPLAY_RESULT: _REPLAY_RESULT.size,
}


def decode(packet: bytes) -> Message:
    """Parse one packet; :class:`ProtocolError` for anything the C decoder rejects."""
    data = bytes(packet)
    if not HEADER_LEN <= len(data) <= MTU:
        raise ProtocolError(f"packet length {len(data)} outside [{HEADER_LEN}, {MTU}]")
    version, kind, seq = _HEADER.unpack_from(data)
    if version != VERSION:
        raise ProtocolError(f"version {version}, expected {VERSION}")
    if kind not in _LENGTHS:
        raise ProtocolError(f"unknown type 0x{kind:02x}")
    if len(data) != _LENGTHS[kind]:
        raise ProtocolError(f"type 0x{kind:02x} needs {_LENGTHS[kind]} bytes, got {len(data)}")
    if kind == T_DETECTION:
        _, _, _, ident, flags, x, y, z, vx, vy, vz, radius, age = _DETECTION.unpack(data)
        if flags & ~1:
            raise ProtocolError(f"reserved detection flag bits 0x{flags:02x}")
        if not all(math.isfinite(c) for c in (x, y, z)):
            raise ProtocolError("non-finite position")
        vel = (vx, vy, vz)
        if -32768 in vel or (not flags and any(vel)):
            raise ProtocolError("velocity outside its encoding")
        velocity = tuple(_f32(v / 1000.0) for v in vel) if flags else None
        return Detection(
            seq=seq,
            id=ident,
            position_m=(x, y, z),
            radius_m=_f32(radius / 1000.0),
            age_s=_f32(age / 10000.0),
            velocity_m_s=velocity,  # type: ignore[arg-type]
        )
    if kind == T_REMOVE:
        return Remove(seq=seq, id=_REMOVE.unpack(data)[3])
    if kind == T_CLEAR:
        return Clear(seq=seq)
    if kind == T_RESET:
        return Reset(seq=seq)
    if kind == T_PING:
        return Ping(seq=seq)
    if kind == T_ACK:
        _, _, _, acked, last, status, count, flags = _ACK.unpack(data)
        if flags & ~1 or count > MAX_TRACKS:
            raise ProtocolError("ack flags or track count outside the format")
        return Ack(seq, acked, last, status, count, bool(flags))
    if kind == T_REPLAY_STATE:
        _, _, _, step, part, *values = _REPLAY_STATE.unpack(data)
        if part >= REPLAY_PARTS or not all(math.isfinite(v) for v in values):
            raise ProtocolError("replay part outside [0, 3] or a non-finite value")
        return ReplayState(seq, step, part, tuple(values))
    if kind == T_REPLAY_STEP:
        _, _, _, step, flags = _REPLAY_STEP.unpack(data)
        if flags & ~(REPLAY_YAW_D | REPLAY_FRESH):
            raise ProtocolError(f"reserved replay step flag bits 0x{flags:02x}")
        return ReplayStep(seq, step, bool(flags & REPLAY_YAW_D), bool(flags & REPLAY_FRESH))
    if kind == T_REPLAY_RESULT:
        _, _, _, step, status, qp, psi, mx, my, mz, compute, cycles = _REPLAY_RESULT.unpack(data)
        if not all(math.isfinite(v) for v in (psi, mx, my, mz)):
            raise ProtocolError("non-finite replay result")
        return ReplayResult(seq, step, status, qp, psi, (mx, my, mz), compute, cycles)
    _, _, _, time_us, psi, gmax, delta, min_h, qp, count, compute = _TELEMETRY.unpack(data)
    if not all(math.isfinite(v) for v in (psi, gmax, delta, min_h)):
        raise ProtocolError("non-finite telemetry value")
    if count > MAX_TRACKS:
        raise ProtocolError(f"track count {count} above {MAX_TRACKS}")
    return Telemetry(seq, time_us, psi, gmax, delta, min_h, qp, count, compute)


def replay_states(seq: SequenceCounter, step: int, vector: object) -> list[ReplayState]:
    """The four REPLAY_STATE messages of one replay vector (24 numbers), with
    consecutive sequence numbers from ``seq``."""
    values = [float(v) for v in vector]  # type: ignore[attr-defined]
    if len(values) != REPLAY_VALUES:
        raise ValueError(f"vector must have {REPLAY_VALUES} entries, got {len(values)}")
    n = REPLAY_PART_VALUES
    return [
        ReplayState(seq.next(), step, part, tuple(values[n * part : n * part + n]))
        for part in range(REPLAY_PARTS)
    ]


def is_fresh(last_seq: int | None, seq: int, reset: bool = False) -> bool:
    """The replay rule: may a packet with ``seq`` be accepted after ``last_seq``
    (None: nothing accepted yet)? ``reset`` for a RESET packet."""
    if last_seq is None:
        return True
    d = (seq - last_seq) % 65536
    return d != 0 if reset else 1 <= d <= SEQ_WINDOW


@dataclass
class SequenceCounter:
    """Host-side sequence numbers: ``next()`` returns 0, 1, ..., 65535, 0, ..."""

    value: int = field(default=0)

    def next(self) -> int:
        """The next sequence number."""
        seq = self.value % 65536
        self.value = (seq + 1) % 65536
        return seq
