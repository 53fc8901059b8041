"""App-channel protocol: the pure-Python codec (``safeyaw.cf.protocol``) against the C
one (``firmware/core/src/protocol.c``) in both directions, every malformed or replayed
packet rejected with the track table unchanged, and the encoders' refusals."""

from __future__ import annotations

import math
import re
import struct
from pathlib import Path

import numpy as np
import pytest

from safeyaw.cf import protocol as P  # noqa: N812
from safeyaw.core._ffi import ffi, lib
from safeyaw.core.tracks import Tracks
from safeyaw.errors import Status

ROOT = Path(__file__).resolve().parent.parent
NAN, INF = math.nan, math.inf
FLT_MAX = P.FLT_MAX
HOST_TYPES = (
    P.T_DETECTION, P.T_CLEAR, P.T_RESET, P.T_REMOVE, P.T_PING, P.T_REPLAY_STATE, P.T_REPLAY_STEP,
)  # fmt: skip
ALL_TYPES = (*HOST_TYPES, P.T_ACK, P.T_TELEMETRY, P.T_REPLAY_RESULT)


def f32(x: float) -> float:
    return float(np.float32(x))


# ---- conversions between the Python dataclasses and sy_message_t -------------------


def py_to_c(msg: P.Message) -> object:
    m = ffi.new("sy_message_t *")
    m.version = 1
    m.seq = msg.seq
    if isinstance(msg, P.Detection):
        m.type = P.T_DETECTION
        d = m.detection
        d.id = msg.id
        d.position_m = list(msg.position_m)
        d.has_velocity = msg.velocity_m_s is not None
        d.velocity_m_s = list(msg.velocity_m_s) if msg.velocity_m_s is not None else [0, 0, 0]
        d.radius_m = msg.radius_m
        d.age_s = msg.age_s
    elif isinstance(msg, P.Remove):
        m.type = P.T_REMOVE
        m.remove_id = msg.id
    elif isinstance(msg, P.Clear):
        m.type = P.T_CLEAR
    elif isinstance(msg, P.Reset):
        m.type = P.T_RESET
    elif isinstance(msg, P.Ping):
        m.type = P.T_PING
    elif isinstance(msg, P.Ack):
        m.type = P.T_ACK
        a = m.ack
        a.acked_seq, a.last_seq, a.status = msg.acked_seq, msg.last_seq, msg.status
        a.track_count, a.last_valid = msg.track_count, int(msg.last_valid)
    elif isinstance(msg, P.ReplayState):
        m.type = P.T_REPLAY_STATE
        r = m.replay_state
        r.step, r.part, r.value = msg.step & 0xFF, msg.part, list(msg.values)
    elif isinstance(msg, P.ReplayStep):
        m.type = P.T_REPLAY_STEP
        m.replay_step.step = msg.step
        m.replay_step.flags = (P.REPLAY_YAW_D if msg.has_yaw_d else 0) | (
            P.REPLAY_FRESH if msg.fresh else 0
        )
    elif isinstance(msg, P.ReplayResult):
        m.type = P.T_REPLAY_RESULT
        r = m.replay_result
        r.step, r.status, r.qp_status = msg.step, msg.status, msg.qp_status
        r.psi_d_rad, r.mu_m_s2 = msg.psi_d_rad, list(msg.mu_m_s2)
        r.compute_us, r.cycles = msg.compute_us, msg.cycles
    else:
        m.type = P.T_TELEMETRY
        t = m.telemetry
        t.time_us, t.psi_d_rad, t.gamma_max = msg.time_us, msg.psi_d_rad, msg.gamma_max
        t.delta, t.min_h_m_s2, t.qp_status = msg.delta, msg.min_h_m_s2, msg.qp_status
        t.track_count, t.compute_us = msg.track_count, msg.compute_us
    return m


def c_to_py(m: object) -> P.Message:
    kind, seq = m.type, m.seq
    if kind == P.T_DETECTION:
        d = m.detection
        return P.Detection(
            seq=seq,
            id=d.id,
            position_m=tuple(d.position_m),
            radius_m=d.radius_m,
            age_s=d.age_s,
            velocity_m_s=tuple(d.velocity_m_s) if d.has_velocity else None,
        )
    if kind == P.T_REMOVE:
        return P.Remove(seq, m.remove_id)
    if kind in (P.T_CLEAR, P.T_RESET, P.T_PING):
        return {P.T_CLEAR: P.Clear, P.T_RESET: P.Reset, P.T_PING: P.Ping}[kind](seq)
    if kind == P.T_ACK:
        a = m.ack
        return P.Ack(seq, a.acked_seq, a.last_seq, a.status, a.track_count, bool(a.last_valid))
    if kind == P.T_REPLAY_STATE:
        r = m.replay_state
        return P.ReplayState(seq, r.step, r.part, tuple(r.value))
    if kind == P.T_REPLAY_STEP:
        f = m.replay_step.flags
        return P.ReplayStep(seq, m.replay_step.step, bool(f & 1), bool(f & 2))
    if kind == P.T_REPLAY_RESULT:
        r = m.replay_result
        return P.ReplayResult(
            seq,
            r.step,
            r.status,
            r.qp_status,
            r.psi_d_rad,
            tuple(r.mu_m_s2),
            r.compute_us,
            r.cycles,
        )
    t = m.telemetry
    return P.Telemetry(
        seq,
        t.time_us,
        t.psi_d_rad,
        t.gamma_max,
        t.delta,
        t.min_h_m_s2,
        t.qp_status,
        t.track_count,
        t.compute_us,
    )


def c_encode(m: object, cap: int = 30) -> tuple[int, bytes]:
    buf = ffi.new("uint8_t[64]")
    n = ffi.new("int *", -7)
    st = lib.sy_protocol_encode(m, buf, cap, n)
    return st, (bytes(ffi.buffer(buf, n[0])) if st == 0 else b"")


def c_decode(packet: bytes) -> tuple[int, object]:
    out = ffi.new("sy_message_t *")
    out.seq = 4242  # sentinel: untouched on error
    buf = ffi.new("uint8_t[]", max(len(packet), 1))
    ffi.memmove(buf, packet, len(packet))
    st = lib.sy_protocol_decode(buf, len(packet), out)
    if st != 0:
        assert out.seq == 4242
    return st, out


# ---- random messages -----------------------------------------------------------------


def random_message(rng: np.random.Generator, kind: int | None = None, grid: bool = False):
    kind = int(rng.choice(ALL_TYPES)) if kind is None else kind
    seq = int(rng.integers(0, 65536))

    def q(lo: float, hi: float, step: float) -> float:
        x = float(rng.uniform(lo, hi))
        return f32(round(x / step) * step) if grid else x

    if kind == P.T_DETECTION:
        scale = float(rng.choice([1.0, 20.0, 1e3, 1e30]))
        vel = None
        if rng.random() < 0.6:
            vel = tuple(q(-32.7, 32.7, 1e-3) for _ in range(3))
        return P.Detection(
            seq=seq,
            id=int(rng.integers(0, 65536)),
            position_m=tuple(f32(v) for v in rng.uniform(-scale, scale, 3)),
            radius_m=q(0.0, 65.5, 1e-3),
            age_s=q(0.0, 6.55, 1e-4),
            velocity_m_s=vel,
        )
    if kind == P.T_REMOVE:
        return P.Remove(seq, int(rng.integers(0, 65536)))
    if kind in (P.T_CLEAR, P.T_RESET, P.T_PING):
        return {P.T_CLEAR: P.Clear, P.T_RESET: P.Reset, P.T_PING: P.Ping}[kind](seq)
    if kind == P.T_ACK:
        return P.Ack(
            seq,
            int(rng.integers(0, 65536)),
            int(rng.integers(0, 65536)),
            int(rng.integers(-128, 128)),
            int(rng.integers(0, 33)),
            bool(rng.random() < 0.8),
        )
    if kind == P.T_REPLAY_STATE:
        values = rng.normal(0, 10, 6) * 10.0 ** rng.integers(-3, 4, 6)
        return P.ReplayState(seq, int(rng.integers(0, 256)), int(rng.integers(0, 4)), tuple(values))
    if kind == P.T_REPLAY_STEP:
        return P.ReplayStep(
            seq, int(rng.integers(0, 65536)), bool(rng.random() < 0.5), bool(rng.random() < 0.5)
        )
    if kind == P.T_REPLAY_RESULT:
        f = [f32(v) for v in rng.normal(0, 3, 4)]
        return P.ReplayResult(
            seq,
            int(rng.integers(0, 65536)),
            int(rng.integers(-128, 128)),
            int(rng.integers(-128, 128)),
            f[0],
            (f[1], f[2], f[3]),
            int(rng.integers(0, 65536)),
            int(rng.integers(0, 2**32)),
        )
    floats = [f32(v) for v in rng.normal(0, 10, 4) * 10.0 ** rng.integers(-3, 4, 4)]
    if rng.random() < 0.2:
        floats[3] = FLT_MAX
    return P.Telemetry(
        seq,
        int(rng.integers(0, 2**32)),
        *floats,
        int(rng.integers(-128, 128)),
        int(rng.integers(0, 33)),
        int(rng.integers(0, 65536)),
    )


def assert_quantised(original: P.Message, decoded: P.Message) -> None:
    """decoded is original up to the documented quantisation."""
    assert type(decoded) is type(original)
    if isinstance(original, P.Detection):
        assert decoded.seq == original.seq and decoded.id == original.id
        assert decoded.position_m == tuple(f32(v) for v in original.position_m)
        assert decoded.radius_m == pytest.approx(original.radius_m, abs=0.5e-3 + 5e-6)
        assert decoded.age_s == pytest.approx(original.age_s, abs=0.5e-4 + 1e-6)
        if original.velocity_m_s is None:
            assert decoded.velocity_m_s is None
        else:
            for a, b in zip(decoded.velocity_m_s, original.velocity_m_s, strict=True):
                assert a == pytest.approx(b, abs=0.5e-3 + 5e-6)
    elif isinstance(original, P.Telemetry):
        assert decoded == P.Telemetry(
            original.seq,
            original.time_us,
            *(f32(getattr(original, k)) for k in ("psi_d_rad", "gamma_max", "delta", "min_h_m_s2")),
            original.qp_status,
            original.track_count,
            original.compute_us,
        )
    elif isinstance(original, P.ReplayState):
        assert decoded == P.ReplayState(
            original.seq,
            original.step & 0xFF,
            original.part,
            tuple(f32(v) for v in original.values),
        )
    else:
        assert decoded == original


# ---- round trips -----------------------------------------------------------------------


@pytest.mark.parametrize("grid", [False, True])
def test_python_encoder_to_c_decoder(grid: bool) -> None:
    rng = np.random.default_rng(10 + grid)
    for _ in range(3000):
        msg = random_message(rng, grid=grid)
        packet = P.encode(msg)
        assert len(packet) <= P.MTU
        st, out = c_decode(packet)
        assert st == Status.OK, msg
        decoded = c_to_py(out)
        assert decoded == P.decode(packet)  # both decoders agree exactly
        assert_quantised(msg, decoded)
        if grid:  # values on the quantisation grid survive exactly
            assert P.encode(decoded) == packet
        st, again = c_encode(out)  # C re-encodes the same bytes
        assert st == Status.OK and again == packet


@pytest.mark.parametrize("grid", [False, True])
def test_c_encoder_to_python_decoder(grid: bool) -> None:
    rng = np.random.default_rng(20 + grid)
    for _ in range(3000):
        msg = random_message(rng, grid=grid)
        st, packet = c_encode(py_to_c(msg))
        assert st == Status.OK, msg
        decoded = P.decode(packet)
        assert_quantised(msg, decoded)
        assert P.encode(msg) == packet  # the two encoders agree byte for byte
        assert c_to_py(c_decode(packet)[1]) == decoded


def test_rounding_ties_agree() -> None:
    """Half-step values: both encoders round the float32 product ties away from zero."""
    for k in range(-2000, 2000, 7):
        v = f32((k + 0.5) / 1000.0)
        msg = P.Detection(
            1, 2, (0.0, 0.0, 0.0), f32(abs(k + 0.5) / 1000), f32(abs(k) / 1e4 + 5e-5), (v, -v, 0.0)
        )
        st, packet = c_encode(py_to_c(msg))
        assert st == Status.OK
        assert P.encode(msg) == packet


def test_decoded_detection_layout() -> None:
    """The table's offsets, checked on hand-built bytes (independent of both encoders)."""
    packet = struct.pack(
        "<BBHHB3f3hHH", 1, 1, 0xBEEF, 513, 1, 1.5, -2.0, 0.25, 1000, -250, 1, 100, 20
    )
    assert len(packet) == 29
    st, out = c_decode(packet)
    assert st == Status.OK
    assert (out.seq, out.detection.id, out.detection.has_velocity) == (0xBEEF, 513, 1)
    assert list(out.detection.position_m) == [1.5, -2.0, 0.25]
    assert list(out.detection.velocity_m_s) == [1.0, -0.25, f32(0.001)]
    assert out.detection.radius_m == f32(0.1) and out.detection.age_s == f32(0.002)
    assert P.decode(packet) == c_to_py(out)
    tele = struct.pack("<BBHI4fbBH", 1, 0x82, 7, 123456789, 0.5, 2.0, 0.0, FLT_MAX, -5, 3, 480)
    assert len(tele) == 28
    st, out = c_decode(tele)
    assert st == Status.OK and out.telemetry.time_us == 123456789 and out.telemetry.qp_status == -5
    ack = struct.pack("<BBHHHbBB", 1, 0x81, 9, 65535, 12, -3, 32, 1)
    assert len(ack) == 11 and c_decode(ack)[0] == Status.OK


def test_every_packet_fits_the_mtu() -> None:
    text = (ROOT / "firmware/core/include/safeyaw/protocol.h").read_text()
    assert re.search(r"#define SY_APPCHANNEL_MTU\s+30\b", text)
    rng = np.random.default_rng(3)
    for kind in ALL_TYPES:
        st, packet = c_encode(py_to_c(random_message(rng, kind)))
        assert st == Status.OK and len(packet) <= 30
        assert len(P.encode(random_message(rng, kind))) <= 30


def test_encoders_refuse_oversize_and_small_buffers() -> None:
    msg = P.Detection(1, 2, (0.0, 0.0, 0.0), 0.1)
    m = py_to_c(msg)
    for cap in range(29):
        st, _ = c_encode(m, cap)
        assert st == Status.ERR_COUNT
    assert c_encode(m, 29)[0] == Status.OK
    with pytest.raises(ValueError, match="MTU"):
        P._check_mtu(bytes(31))
    P._check_mtu(bytes(30))


@pytest.mark.parametrize(
    ("msg", "name", "status"),
    [
        (P.Detection(1, 2, (NAN, 0, 0), 0.1), "position_m", Status.ERR_NONFINITE),
        (P.Detection(1, 2, (0, INF, 0), 0.1), "position_m", Status.ERR_NONFINITE),
        (P.Detection(1, 2, (0, 0, 0), NAN), "radius_m", Status.ERR_NONFINITE),
        (P.Detection(1, 2, (0, 0, 0), -0.001), "radius_m", Status.ERR_RANGE),
        (P.Detection(1, 2, (0, 0, 0), 65.6), "radius_m", Status.ERR_RANGE),
        (P.Detection(1, 2, (0, 0, 0), 0.1, 6.6), "age_s", Status.ERR_RANGE),
        (P.Detection(1, 2, (0, 0, 0), 0.1, -1e-3), "age_s", Status.ERR_RANGE),
        (P.Detection(1, 2, (0, 0, 0), 0.1, 0.0, (32.8, 0, 0)), "velocity_m_s", Status.ERR_RANGE),
        (P.Detection(1, 2, (0, 0, 0), 0.1, 0.0, (0, -1e9, 0)), "velocity_m_s", Status.ERR_RANGE),
        (P.Detection(1, 2, (0, 0, 0), 0.1, 0.0, (0, 0, NAN)), "velocity_m_s", Status.ERR_NONFINITE),
        (P.Detection(1, 70000, (0, 0, 0), 0.1), "id", Status.ERR_RANGE),
        (P.Detection(-1, 2, (0, 0, 0), 0.1), "seq", Status.ERR_RANGE),
        (P.Remove(65536, 1), "seq", Status.ERR_RANGE),
        (P.Remove(1, -1), "id", Status.ERR_RANGE),
        (P.Ack(1, 2, 3, 200, 1), "status", Status.ERR_RANGE),
        (P.Ack(1, 2, 3, 0, 33), "track_count", Status.ERR_RANGE),
        (P.Ack(1, 70000, 3, 0, 1), "acked_seq", Status.ERR_RANGE),
        (P.Telemetry(1, 0, NAN, 0, 0, 0, 0, 0, 0), "psi_d_rad", Status.ERR_NONFINITE),
        (P.Telemetry(1, 0, 0, 0, 0, INF, 0, 0, 0), "min_h_m_s2", Status.ERR_NONFINITE),
        (P.Telemetry(1, 0, 0, 0, 0, 0, 0, 0, 70000), "compute_us", Status.ERR_RANGE),
        (P.Telemetry(1, 0, 0, 0, 0, 0, -129, 0, 0), "qp_status", Status.ERR_RANGE),
    ],
)
def test_encoders_refuse_fields_outside_their_encoding(msg, name: str, status: Status) -> None:
    with pytest.raises(ValueError, match=rf"\b{name}\b"):
        P.encode(msg)
    st, _ = c_encode(py_to_c(msg))
    assert st == status


def test_c_encoder_rejects_unknown_type_and_nulls() -> None:
    m = ffi.new("sy_message_t *")
    m.type = 0x42
    assert c_encode(m)[0] == Status.ERR_PROTOCOL
    buf, n = ffi.new("uint8_t[30]"), ffi.new("int *")
    assert lib.sy_protocol_encode(ffi.NULL, buf, 30, n) == Status.ERR_NULL
    m.type = P.T_PING
    assert lib.sy_protocol_encode(m, ffi.NULL, 30, n) == Status.ERR_NULL
    assert lib.sy_protocol_encode(m, buf, 30, ffi.NULL) == Status.ERR_NULL
    out = ffi.new("sy_message_t *")
    assert lib.sy_protocol_decode(ffi.NULL, 4, out) == Status.ERR_NULL
    assert lib.sy_protocol_decode(buf, 4, ffi.NULL) == Status.ERR_NULL
    assert lib.sy_protocol_decode(ffi.NULL, 0, out) == Status.ERR_PROTOCOL
    assert lib.sy_protocol_decode(buf, -3, out) == Status.ERR_PROTOCOL
    with pytest.raises(ValueError, match=r"\bmsg\b"):
        P.encode("hello")  # type: ignore[arg-type]


# ---- malformed packets leave the table unchanged ------------------------------------


class Link:
    """A track table and a receiver state, with byte snapshots."""

    def __init__(self) -> None:
        self.tracks = Tracks()
        self.state = ffi.new("sy_protocol_state_t *")
        assert lib.sy_protocol_state_init(self.state) == 0
        self.t = 1.0
        self.seq = 100
        for i in range(5):
            self.send(P.Detection(self.next_seq(), 10 + i, (i, 1.0, 0.5), 0.1, 0.001))

    def next_seq(self) -> int:
        self.seq = (self.seq + 1) % 65536
        return self.seq

    def send(self, msg_or_bytes, t: float | None = None) -> tuple[int, object]:
        packet = msg_or_bytes if isinstance(msg_or_bytes, bytes) else P.encode(msg_or_bytes)
        self.t = self.t + 0.01 if t is None else t
        buf = ffi.new("uint8_t[]", max(len(packet), 1))
        ffi.memmove(buf, packet, len(packet))
        ack = ffi.new("sy_message_t *")
        st = lib.sy_protocol_handle(self.state, buf, len(packet), self.tracks.cdata, self.t, 7, ack)
        return st, ack

    def snapshot(self) -> tuple[bytes, int, int]:
        return self.tracks.snapshot(), self.state.synced, self.state.last_seq


def malformed_packets() -> list[tuple[str, bytes]]:
    rng = np.random.default_rng(5)
    cases: list[tuple[str, bytes]] = [("empty", b"")]
    for kind in ALL_TYPES:
        good = P.encode(random_message(rng, kind))
        for n in range(len(good)):
            cases.append((f"0x{kind:02x} truncated to {n}", good[:n]))
        for extra in (1, 2, 30 - len(good) + 1, 40):
            if extra > 0:
                cases.append(
                    (
                        f"0x{kind:02x} + {extra} bytes",
                        good + bytes(rng.integers(0, 256, extra, dtype=np.uint8)),
                    )
                )
        for version in (0, 2, 255):
            cases.append((f"0x{kind:02x} version {version}", bytes([version]) + good[1:]))
    for kind in range(256):
        if kind not in ALL_TYPES:
            for n in (4, 6, 11, 28, 29):
                cases.append((f"type 0x{kind:02x} len {n}", bytes([1, kind]) + bytes(n - 2)))
    det = bytearray(P.encode(P.Detection(5, 1, (0.0, 0.0, 0.0), 0.1, 0.0, (1.0, 0.0, 0.0))))
    for off, bad in ((7, NAN), (11, INF), (15, -INF)):
        b = bytearray(det)
        b[off : off + 4] = struct.pack("<f", bad)
        cases.append((f"detection float at {off} = {bad}", bytes(b)))
    b = bytearray(det)
    b[7:11] = b"\x01\x00\xc0\x7f"  # a signalling-style NaN payload
    cases.append(("detection NaN payload bits", bytes(b)))
    for flags in (2, 0x80, 0xFF):
        b = bytearray(det)
        b[6] = flags
        cases.append((f"detection flags 0x{flags:02x}", bytes(b)))
    b = bytearray(det)
    b[6] = 0  # velocity present but not flagged
    cases.append(("velocity without flag", bytes(b)))
    b = bytearray(det)
    b[19:21] = struct.pack("<h", -32768)
    cases.append(("velocity -32768", bytes(b)))
    tele = bytearray(P.encode(P.Telemetry(1, 0, 0.0, 0.0, 0.0, 0.0, 0, 0, 0)))
    for off in (8, 12, 16, 20):
        b = bytearray(tele)
        b[off : off + 4] = struct.pack("<f", NAN)
        cases.append((f"telemetry NaN at {off}", bytes(b)))
    b = bytearray(tele)
    b[25] = 33
    cases.append(("telemetry track count 33", bytes(b)))
    ack = bytearray(P.encode(P.Ack(1, 2, 3, 0, 4)))
    b = bytearray(ack)
    b[10] = 3
    cases.append(("ack flags 3", bytes(b)))
    state = bytearray(P.encode(P.ReplayState(1, 2, 3, (0.0,) * 6)))
    for part in (4, 255):
        b = bytearray(state)
        b[5] = part
        cases.append((f"replay part {part}", bytes(b)))
    for off in (6, 26):
        b = bytearray(state)
        b[off : off + 4] = struct.pack("<f", INF if off == 6 else NAN)
        cases.append((f"replay value at {off} not finite", bytes(b)))
    step = bytearray(P.encode(P.ReplayStep(1, 2)))
    for flags in (4, 0x80):
        b = bytearray(step)
        b[6] = flags
        cases.append((f"replay step flags 0x{flags:02x}", bytes(b)))
    result = bytearray(P.encode(P.ReplayResult(1, 2, 0, 0, 0.0, (0.0, 0.0, 0.0), 1, 2)))
    for off in (8, 20):
        b = bytearray(result)
        b[off : off + 4] = struct.pack("<f", NAN)
        cases.append((f"replay result NaN at {off}", bytes(b)))
    return cases


MALFORMED = malformed_packets()


def test_malformed_packets_are_rejected_by_both_decoders() -> None:
    assert len(MALFORMED) > 1000
    for name, packet in MALFORMED:
        st, _ = c_decode(packet)
        assert st == Status.ERR_PROTOCOL, name
        with pytest.raises(P.ProtocolError):
            P.decode(packet)


def test_malformed_packets_leave_table_and_state_unchanged() -> None:
    link = Link()
    before = link.snapshot()
    rejected = link.state.rejected
    for name, packet in MALFORMED:
        st, ack = link.send(packet)
        assert st == Status.ERR_PROTOCOL, name
        assert link.snapshot() == before, name
        assert ack.type == P.T_ACK and ack.ack.status == Status.ERR_PROTOCOL
        assert ack.ack.last_seq == link.seq and ack.ack.track_count == 5
        assert ack.ack.acked_seq == (
            struct.unpack_from("<H", packet, 2)[0] if len(packet) >= 4 else 0
        )
    assert link.state.rejected == rejected + len(MALFORMED)
    assert link.tracks.is_consistent()


def test_app_to_host_types_are_rejected_by_the_app() -> None:
    link = Link()
    before = link.snapshot()
    for msg in (
        P.Ack(link.seq + 1, 1, 2, 0, 3),
        P.Telemetry(link.seq + 1, 1, 0.0, 0.0, 0.0, 0.0, 0, 0, 0),
    ):
        st, _ = link.send(msg)
        assert st == Status.ERR_PROTOCOL
        assert link.snapshot() == before


def test_replays_are_rejected() -> None:
    link = Link()
    last = link.seq
    before = link.snapshot()
    replays = [
        P.Detection(last, 99, (0.0, 0.0, 0.0), 0.1),  # duplicate
        P.Detection(last - 1, 99, (0.0, 0.0, 0.0), 0.1),  # older
        P.Clear(last),
        P.Remove((last - 32767) % 65536, 10),
        P.Ping((last + 32768) % 65536),  # exactly half the circle: ambiguous, rejected
        P.Reset(last),  # a duplicated RESET must not clear
    ]
    for msg in replays:
        st, ack = link.send(msg)
        assert st == Status.ERR_PROTOCOL, msg
        assert link.snapshot() == before, msg
        assert ack.ack.acked_seq == msg.seq and ack.ack.last_seq == last
    st, _ = link.send(P.Ping((last + 32767) % 65536))  # the far edge of the window
    assert st == Status.OK and link.state.last_seq == (last + 32767) % 65536


def test_replay_rule_matches_python_model() -> None:
    rng = np.random.default_rng(6)
    for _ in range(20):
        link = Link()
        last: int | None = link.seq
        for _ in range(300):
            r = rng.random()
            if r < 0.5:
                seq = (last + int(rng.integers(1, 4))) % 65536
            elif r < 0.7:
                seq = (last - int(rng.integers(0, 3))) % 65536
            else:
                seq = int(rng.integers(0, 65536))
            msg = P.Reset(seq) if rng.random() < 0.05 else P.Ping(seq)
            before = link.snapshot()
            st, _ = link.send(msg)
            fresh = P.is_fresh(last, seq, reset=isinstance(msg, P.Reset))
            assert (st == Status.OK) == fresh
            if fresh:
                last = seq
            else:
                assert link.snapshot() == before
            assert link.state.last_seq == last


def test_wraparound_and_first_packet() -> None:
    link = Link()
    st, _ = link.send(P.Reset(65534))
    assert st == Status.OK and link.tracks.count == 0
    for seq in (65535, 0, 1):
        assert link.send(P.Detection(seq, seq, (0.0, 0.0, 0.0), 0.1))[0] == Status.OK
    assert link.tracks.count == 3
    fresh = ffi.new("sy_protocol_state_t *")
    lib.sy_protocol_state_init(fresh)
    m = py_to_c(P.Ping(31337))
    assert lib.sy_protocol_apply(fresh, m, link.tracks.cdata, 5.0) == Status.OK  # any first seq
    assert fresh.synced == 1 and fresh.last_seq == 31337


# ---- what apply does ------------------------------------------------------------------


def test_apply_detection_clear_remove_ping() -> None:
    link = Link()
    seq = link.next_seq()
    st, ack = link.send(P.Detection(seq, 77, (1.0, 2.0, 0.5), 0.2, 0.05, (0.5, 0.0, -0.1)), t=1.5)
    assert st == Status.OK
    assert (ack.ack.acked_seq, ack.ack.last_seq, ack.ack.status, ack.ack.track_count) == (
        seq,
        seq,
        0,
        6,
    )
    assert ack.ack.last_valid == 1 and ack.seq == 7
    track = next(t for t in link.tracks.tracks() if t.id == 77)
    assert track.last_seen_s == pytest.approx(1.45, abs=1e-6)  # receive time - age
    np.testing.assert_allclose(track.velocity_m_s, [0.5, 0.0, -0.1], atol=1e-6)
    np.testing.assert_allclose(track.position_m, [1.0, 2.0, 0.5])
    assert track.radius_m == pytest.approx(0.2)
    # the ACK encodes and the host decodes it
    st_enc, packet = c_encode(ack)
    assert st_enc == 0 and P.decode(packet) == P.Ack(7, seq, seq, 0, 6, True)
    assert link.send(P.Remove(link.next_seq(), 77))[0] == Status.OK
    assert 77 not in [t.id for t in link.tracks.tracks()]
    assert link.send(P.Remove(link.next_seq(), 77))[0] == Status.OK  # idempotent
    before = link.tracks.snapshot()
    assert link.send(P.Ping(link.next_seq()))[0] == Status.OK
    assert link.tracks.snapshot() == before
    assert link.send(P.Clear(link.next_seq()))[0] == Status.OK
    assert link.tracks.count == 0
    # an age beyond the app clock is stamped at 0
    assert link.send(P.Detection(link.next_seq(), 5, (0.0, 0.0, 0.0), 0.1, 6.0))[0] == Status.OK
    assert link.tracks.tracks()[0].last_seen_s == 0.0


def test_table_errors_consume_the_seq_and_keep_the_table() -> None:
    link = Link()
    for i in range(27):
        assert link.send(P.Detection(link.next_seq(), 1000 + i, (0.0, 0.0, 0.0), 0.1))[0] == 0
    assert link.tracks.count == 32
    before = link.tracks.snapshot()
    seq = link.next_seq()
    st, ack = link.send(P.Detection(seq, 5000, (0.0, 0.0, 0.0), 0.1))
    assert st == Status.ERR_COUNT and ack.ack.status == Status.ERR_COUNT
    assert link.tracks.snapshot() == before
    assert link.state.last_seq == seq  # consumed: a retransmission is a replay
    assert link.send(P.Detection(seq, 5000, (0.0, 0.0, 0.0), 0.1))[0] == Status.ERR_PROTOCOL
    st, _ = link.send(P.Detection(link.next_seq(), 1, (2000.0, 0.0, 0.0), 0.1))
    assert st == Status.ERR_RANGE  # outside SY_DISTANCE_MAX_M: the table refuses it
    assert link.tracks.snapshot() == before


def test_apply_rejects_bad_structs() -> None:
    link = Link()
    before = link.snapshot()
    for field, value in (
        ("version", 2),
        ("type", P.T_ACK),
        ("type", 0),
        ("seq", -1),
        ("seq", 65536),
    ):
        m = py_to_c(P.Ping(link.seq + 1))
        setattr(m, field, value)
        assert lib.sy_protocol_apply(link.state, m, link.tracks.cdata, 5.0) == Status.ERR_PROTOCOL
    m = py_to_c(P.Detection(link.seq + 1, 3, (0.0, 0.0, 0.0), 0.1))
    m.detection.position_m[0] = NAN
    assert lib.sy_protocol_apply(link.state, m, link.tracks.cdata, 5.0) == Status.ERR_PROTOCOL
    m.detection.position_m[0] = 0.0
    m.detection.radius_m = -1.0
    assert lib.sy_protocol_apply(link.state, m, link.tracks.cdata, 5.0) == Status.ERR_PROTOCOL
    m.detection.radius_m = 0.1
    assert lib.sy_protocol_apply(link.state, m, link.tracks.cdata, NAN) == Status.ERR_NONFINITE
    assert lib.sy_protocol_apply(ffi.NULL, m, link.tracks.cdata, 5.0) == Status.ERR_NULL
    assert lib.sy_protocol_apply(link.state, ffi.NULL, link.tracks.cdata, 5.0) == Status.ERR_NULL
    assert lib.sy_protocol_apply(link.state, m, ffi.NULL, 5.0) == Status.ERR_NULL
    assert link.snapshot() == before


def test_random_mutations_decoders_agree() -> None:
    """Bit flips and byte changes of valid packets: the C and Python decoders take the
    same accept/reject decision and, when they accept, decode the same message."""
    rng = np.random.default_rng(8)
    accepted = rejected = 0
    for _ in range(20000):
        packet = bytearray(P.encode(random_message(rng)))
        for _ in range(int(rng.integers(1, 4))):
            i = int(rng.integers(0, len(packet)))
            packet[i] ^= 1 << int(rng.integers(0, 8))
        if rng.random() < 0.1:
            packet = packet[: int(rng.integers(0, len(packet) + 1))]
        st, out = c_decode(bytes(packet))
        try:
            py = P.decode(bytes(packet))
        except P.ProtocolError:
            assert st == Status.ERR_PROTOCOL, bytes(packet).hex()
            rejected += 1
            continue
        assert st == Status.OK, bytes(packet).hex()
        assert c_to_py(out) == py
        accepted += 1
    assert accepted > 1000 and rejected > 1000


def test_sequence_counter_wraps() -> None:
    c = P.SequenceCounter(65534)
    assert [c.next() for _ in range(4)] == [65534, 65535, 0, 1]


# ---- replay mode (hardware in the loop) ---------------------------------------------------


def _vector(t: float) -> list[float]:
    """A replay vector with distinct, exactly representable entries."""
    v = [t] + [0.25 * k for k in range(1, 24)]
    v[7:11] = [1.0, 0.0, 0.0, 0.0]  # q
    return v


def test_replay_mode_clock_parts_and_input() -> None:
    link = Link()
    assert link.tracks.count == 5 and link.tracks.now_s > 1.0
    counter = P.SequenceCounter(link.seq + 1)
    v = _vector(0.5)

    def part(k: int) -> P.ReplayState:
        return P.ReplayState(counter.next(), 3, k, tuple(v[6 * k : 6 * k + 6]))

    st, ack = link.send(part(0))
    assert st == Status.OK and link.state.replay_mode == 1
    # entering replay restarts the table: the replay clock (0.5 s) is behind the app's
    assert link.tracks.count == 0 and link.tracks.now_s == -1.0
    st, ack = link.send(P.Detection(counter.next(), 4, (1.5, 0.0, 0.5), 0.1, 0.125))
    assert st == Status.OK
    (track,) = link.tracks.tracks()
    assert track.last_seen_s == 0.5 - 0.125  # the replay clock minus the age, not link.t
    st, ack = link.send(P.ReplayStep(counter.next(), 3))  # parts 1-3 missing
    assert st == Status.ERR_COUNT and ack.ack.status == Status.ERR_COUNT
    assert link.state.replay_ready == 0
    for k in (1, 2, 3):
        assert link.send(part(k))[0] == Status.OK
    st, _ = link.send(P.ReplayStep(counter.next(), 260))  # 260 & 0xFF != 3
    assert st == Status.ERR_COUNT
    st, _ = link.send(P.ReplayStep(counter.next(), 3, has_yaw_d=True, fresh=True))
    assert st == Status.OK and link.state.replay_ready == 1
    inp = ffi.new("sy_controller_input_t *")
    step = ffi.new("sy_msg_replay_step_t *")
    st = lib.sy_protocol_replay_input(link.state, link.tracks.cdata, inp, step)
    assert st == Status.OK and (step.step, step.flags) == (3, 3)
    got = [inp.t_s, *inp.r_m, *inp.v_m_s, *inp.q, *inp.w_rad_s, *inp.r_d_m, *inp.v_d_m_s]
    assert got + list(inp.a_d_m_s2) + [inp.yaw_d_rad] == v and inp.has_yaw_d == 1
    assert inp.obstacles.count == 1 and inp.obstacles.tau_s[0] == pytest.approx(0.125)
    # taken: a second call finds nothing and touches nothing
    inp.t_s = -7.0
    assert (
        lib.sy_protocol_replay_input(link.state, link.tracks.cdata, inp, step) == Status.ERR_COUNT
    )
    assert inp.t_s == -7.0
    # RESET leaves replay mode with a restarted table (the app clock works again)
    assert link.send(P.Reset(counter.next()))[0] == Status.OK
    assert link.state.replay_mode == 0 and link.tracks.count == 0 and link.tracks.now_s == -1.0
    assert link.send(P.Detection(counter.next(), 4, (0.0, 0.0, 0.5), 0.1), t=2.0)[0] == Status.OK
    assert link.tracks.tracks()[0].last_seen_s == 2.0


def test_replay_rejections() -> None:
    link = Link()
    counter = P.SequenceCounter(link.seq + 1)
    # a negative replay time is a range error: seq consumed, nothing stored
    st, ack = link.send(P.ReplayState(counter.next(), 1, 0, (-1.0, 0, 0, 0, 0, 0)))
    assert st == Status.ERR_RANGE and link.state.replay_mode == 0 and link.tracks.count == 5
    assert ack.ack.last_seq == link.state.last_seq
    # a step outside replay mode: nothing to run
    assert link.send(P.ReplayStep(counter.next(), 1))[0] == Status.ERR_COUNT
    # a replayed (duplicate) part is refused like any replay
    part = P.ReplayState(counter.next(), 1, 2, (0.0,) * 6)
    assert link.send(part)[0] == Status.OK
    mask = link.state.replay_parts
    assert link.send(part)[0] == Status.ERR_PROTOCOL and link.state.replay_parts == mask
    # a new step number discards the parts of the old one
    assert link.send(P.ReplayState(counter.next(), 2, 1, (0.0,) * 6))[0] == Status.OK
    assert link.state.replay_parts == 0b10
    null = ffi.NULL
    inp = ffi.new("sy_controller_input_t *")
    step = ffi.new("sy_msg_replay_step_t *")
    assert lib.sy_protocol_replay_input(null, link.tracks.cdata, inp, step) == Status.ERR_NULL
    assert (
        lib.sy_protocol_replay_input(link.state, link.tracks.cdata, null, step) == Status.ERR_NULL
    )


def test_replay_states_split() -> None:
    counter = P.SequenceCounter(65534)
    parts = P.replay_states(counter, 300, range(24))
    assert [(p.seq, p.step, p.part) for p in parts] == [
        (65534, 300, 0), (65535, 300, 1), (0, 300, 2), (1, 300, 3),
    ]  # fmt: skip
    assert [v for p in parts for v in p.values] == list(range(24))
    assert P.decode(P.encode(parts[0])).step == 300 & 0xFF
    with pytest.raises(ValueError, match="24 entries"):
        P.replay_states(counter, 1, range(23))
