"""The app's adapter (``firmware/app/src/sy_adapter.c``) run on the host.

The same C runs in the Crazyflie app (behind the FreeRTOS shim of ``safeyaw_app.c``)
and in the udp fake (behind ``firmware/app/host/sy_shim_host.c``). These tests drive it
directly through :mod:`safeyaw._core`. References: the app-channel packets are built
and read with the Python protocol module (``safeyaw.cf.protocol``, written from
``docs/protocol.md``), the controller step with ``safeyaw.core.controller_step``'s C
entry point on copies of the same structs, and the percentiles with Python's sort.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest

from safeyaw.cf import fake
from safeyaw.cf import protocol as proto
from safeyaw.core._ffi import ffi, lib

ROOT = Path(__file__).resolve().parent.parent
HEADER = ROOT / "firmware" / "app" / "src" / "sy_adapter.h"


def _adapter(yaw_rad: float = 0.0):
    shim = ffi.new("sy_shim_t *")
    lib.sy_shim_host_set_time_us(shim, 0)
    a = ffi.new("sy_adapter_t *")
    lib.sy_adapter_init(a, shim)
    lib.sy_adapter_controller_init(a)
    lib.sy_adapter_reset(a, yaw_rad)
    return a, shim


def _hover_input(a, z_m: float = 1.0) -> None:
    inp = a.ctl.input
    inp.r_m = [0.0, 0.0, z_m]
    inp.v_m_s = [0.0, 0.0, 0.0]
    inp.q = [1.0, 0.0, 0.0, 0.0]
    inp.w_rad_s = [0.0, 0.0, 0.0]
    inp.r_d_m = [0.0, 0.0, z_m]
    inp.v_d_m_s = [0.0, 0.0, 0.0]
    inp.a_d_m_s2 = [0.0, 0.0, 0.0]
    inp.has_yaw_d = 0


def _receive(a, msg: proto.Message, now_s: float = 0.0) -> bytes:
    packet = proto.encode(msg)
    tx = ffi.new("uint8_t[]", proto.MTU)
    n = lib.sy_adapter_receive(a, packet, len(packet), now_s, tx, len(tx))
    return bytes(ffi.buffer(tx, n))


def _buffer():
    return ffi.new("uint8_t[]", proto.MTU)


def test_the_fakes_constants_are_the_adapters():
    text = HEADER.read_text()

    def define(name: str) -> float:
        m = re.search(rf"#define {name}\s+([\d.]+)f?\b", text)
        assert m, name
        return float(m.group(1))

    assert fake.STEP_HZ == define("SY_ADAPTER_RATE_HZ")
    assert fake.STATS_PERIOD_S * 1000 == define("SY_ADAPTER_STATS_MS")
    assert fake.G_M_S2 == define("SY_ADAPTER_G_M_S2")


def test_a_flown_step_is_the_cores_step():
    """The command equals sy_controller_step on the same params, state and input."""
    a, _ = _adapter()
    _hover_input(a)
    params = ffi.new("sy_controller_params_t *", a.ctl.active)
    state = ffi.new("sy_controller_state_t *", a.ctl.state)
    work = ffi.new("sy_controller_work_t *")
    out = ffi.new("sy_controller_output_t *")
    lib.sy_adapter_fly(a, 0.002)
    inp = ffi.new("sy_controller_input_t *", a.ctl.input)  # t_s and obstacles as flown
    status = lib.sy_controller_step(params, state, work, inp, out)
    assert status >= 0 and a.diag.status == status
    assert a.ctl.running == 1 and a.diag.step_err == 0
    assert a.ctl.thrust_n == out.thrust_n
    assert list(a.ctl.torque_n_m) == list(out.tau_n_m)
    assert a.diag.psi_d_rad == out.psi_d_rad and a.diag.n_tracks == 0
    assert a.timing_count == 1 and a.diag.cycles == 0  # no cycle counter on the host


def test_a_rejected_param_set_is_reverted_and_counted():
    a, _ = _adapter()
    _hover_input(a)
    lib.sy_adapter_fly(a, 0.002)
    good = bytes(ffi.buffer(ffi.addressof(a.ctl, "active"), ffi.sizeof("sy_controller_params_t")))
    a.ctl.user.yaw_method = 99  # no such method: the core refuses the set
    lib.sy_adapter_fly(a, 0.004)
    assert a.diag.param_rej == 1 and a.diag.status >= 0 and a.ctl.user.yaw_method == 0
    after = bytes(ffi.buffer(ffi.addressof(a.ctl, "user"), ffi.sizeof("sy_controller_params_t")))
    assert after == good
    a.ctl.user.uav_radius_m = 0.08  # a valid change is taken
    lib.sy_adapter_fly(a, 0.006)
    assert a.diag.param_rej == 1 and abs(a.ctl.active.uav_radius_m - 0.08) < 1e-7


def test_a_failed_step_holds_the_command_then_stops_the_motors():
    a, _ = _adapter()
    _hover_input(a)
    lib.sy_adapter_fly(a, 0.002)
    held = a.ctl.thrust_n
    assert held > 0
    a.ctl.input.r_m = [math.nan, 0.0, 1.0]  # the core rejects a NaN position
    for k in range(fake_hold_steps()):
        lib.sy_adapter_fly(a, 0.004 + 0.002 * k)
        assert a.diag.status < 0 and a.ctl.thrust_n == held and a.ctl.running == 1
    lib.sy_adapter_fly(a, 1.0)
    assert a.ctl.thrust_n == 0.0 and a.ctl.running == 0
    assert a.diag.step_err == fake_hold_steps() + 1


def fake_hold_steps() -> int:
    m = re.search(r"#define SY_ADAPTER_HOLD_STEPS\s+(\d+)", HEADER.read_text())
    assert m
    return int(m.group(1))


def test_a_busy_lock_reuses_the_previous_prediction():
    a, shim = _adapter()
    _hover_input(a)
    det = proto.Detection(seq=1, id=7, position_m=(1.0, 0.0, 1.0), radius_m=0.1)
    ack = proto.decode(_receive(a, det))
    assert isinstance(ack, proto.Ack) and ack.status == 0 and ack.track_count == 1
    lib.sy_adapter_fly(a, 0.002)
    assert a.ctl.input.obstacles.count == 1 and a.diag.lock_miss == 0
    shim.busy = 1  # the app task holds the lock at this instant
    _receive(a, proto.Clear(seq=2))  # the app task cannot take it either: rejected
    lib.sy_adapter_fly(a, 0.004)
    assert a.diag.lock_miss == 1 and a.ctl.input.obstacles.count == 1
    shim.busy = 0
    assert a.diag.rx_bad == 1 and a.diag.rx_ok == 1


def test_bad_packets_are_counted_and_answered_with_their_error():
    a, _ = _adapter()
    tx = _buffer()
    for k, junk in enumerate([b"", b"\xff", b"\x01\x00\x00"]):
        n = lib.sy_adapter_receive(a, junk, len(junk), 0.0, tx, len(tx))
        ack = proto.decode(bytes(ffi.buffer(tx, n)))
        assert isinstance(ack, proto.Ack) and ack.status == lib.SY_ERR_PROTOCOL
        assert ack.seq == k and not ack.last_valid
    assert a.diag.rx_bad == 3 and a.diag.rx_ok == 0 and a.tracks.count == 0


def test_the_timing_window_percentiles():
    a, _ = _adapter()
    _hover_input(a)
    for k in range(300):
        lib.sy_adapter_fly(a, 0.002 * (k + 1))
    lib.sy_adapter_update_stats(a)
    assert a.timing_count == 300
    window = sorted(a.timing_us[i] for i in range(256))  # the latest 256 samples
    assert (a.diag.us_p50, a.diag.us_p99, a.diag.us_max) == (
        window[255 // 2],
        window[(255 * 99) // 100],
        window[-1],
    )
    assert a.diag.us_max > 0  # real host microseconds


def test_telemetry_carries_the_previous_steps_snapshot():
    a, shim = _adapter()
    _hover_input(a)
    lib.sy_shim_host_set_time_us(shim, 5_000_000)
    lib.sy_adapter_fly(a, 5.0)
    psi, n_tracks = a.diag.psi_d_rad, a.diag.n_tracks
    lib.sy_shim_host_set_time_us(shim, 5_002_000)
    lib.sy_adapter_fly(a, 5.002)
    tx = _buffer()
    msg = proto.decode(bytes(ffi.buffer(tx, lib.sy_adapter_telemetry_packet(a, tx, len(tx)))))
    assert isinstance(msg, proto.Telemetry)
    assert 5_002_000 <= msg.time_us < 5_002_000 + 100_000
    assert msg.psi_d_rad == pytest.approx(psi, abs=1e-6) and msg.track_count == n_tracks
    assert msg.seq == 0 and a.reply_seq == 1


def test_the_track_timeout_param():
    a, _ = _adapter()
    a.cfg.track_timeout_s = 3.0
    lib.sy_adapter_apply_track_timeout(a)
    assert a.tracks.params.timeout_s == 3.0 and a.diag.param_rej == 0
    for bad in [0.0, -1.0, math.inf, math.nan, 2e4]:
        a.cfg.track_timeout_s = bad
        lib.sy_adapter_apply_track_timeout(a)
        assert a.cfg.track_timeout_s == 3.0 and a.tracks.params.timeout_s == 3.0
    assert a.diag.param_rej == 5


def test_a_replayed_step_runs_only_on_the_ground_and_equals_the_core():
    a, _ = _adapter()
    seq = proto.SequenceCounter()
    # the replay vector (protocol.h): t, r, v, q [w, x, y, z], w, r_d, v_d, a_d, yaw_d
    vector = [0.5, 0, 0, 1.0, 0, 0, 0, 1.0, 0, 0, 0, 0, 0, 0, 0, 0, 1.0, 0, 0, 0, 0, 0, 0, 0.0]
    states = proto.replay_states(seq, 1, vector)
    for msg in states:
        _receive(a, msg)
    _receive(a, proto.ReplayStep(seq=seq.next(), step=1, fresh=True))
    tx = _buffer()
    assert lib.sy_adapter_replay_packet(a, tx, len(tx)) == 0  # not run yet
    lib.sy_adapter_idle(a, 0.0)  # motors stopped: the replayed step runs
    n = lib.sy_adapter_replay_packet(a, tx, len(tx))
    result = proto.decode(bytes(ffi.buffer(tx, n)))
    assert isinstance(result, proto.ReplayResult) and result.step == 1 and result.status >= 0
    # The same step on the core: a fresh state and the replayed input.
    state = ffi.new("sy_controller_state_t *")
    lib.sy_controller_state_init(state, 0.0)
    out = ffi.new("sy_controller_output_t *")
    params = ffi.new("sy_controller_params_t *", a.ctl.active)
    inp = ffi.new("sy_controller_input_t *", a.ctl.input)
    lib.sy_controller_step(params, state, ffi.new("sy_controller_work_t *"), inp, out)
    assert result.psi_d_rad == out.psi_d_rad
    assert result.mu_m_s2 == pytest.approx(tuple(out.mu_m_s2), abs=0.0)
    assert a.ctl.thrust_n == 0.0 and a.ctl.running == 0  # a replay never moves the motors
