"""Scenario-replay harness: one simulated flight replayed step by step on a target.

Replay
------
:func:`replay_from_flight` flies one closed-loop flight (:func:`safeyaw.sim.closed_loop.fly`,
``record=True``) and turns it into steps: per 500 Hz tick the replay vector (t, r, v,
q, body rates, r_d, v_d, a_d; protocol.h's layout) and the camera detections the
closed loop delivered at that tick (id, position, radius, age = delivery - capture).
The recorded trace keeps the yaw only, so q is the level attitude with the flown yaw
and the body rates are 0; psi_d and mu do not depend on q or the rates (the
perception uses positions and the tracks, the QP the translational state), which
:func:`compare_with_flight` checks against the flight itself. Noisy cameras are
refused (the trace does not keep the noisy positions).

Transports (same :meth:`step` interface)
----------------------------------------
- :class:`SilTransport`: the C core in-process through cffi: a track table fed the
  detections as the app's protocol handler stamps them (wire quantisation of radius
  and age, replay clock), the replay vector mapped by the core's
  ``sy_protocol_replay_input``, and ``sy_controller_step`` with a parameter struct.
- :class:`CflibTransport`: a Crazyflie over a cflib link (``radio://`` on hardware,
  the udp fake of :mod:`safeyaw.cf.fake` here): per step the four REPLAY_STATE
  parts, the detections and a REPLAY_STEP go over the app channel, the app runs the
  step in its stabilizer slot and answers with a REPLAY_RESULT (psi_d, mu, QP
  status, compute time in us and DWT cycles). The round trip is timed on the host,
  from the first packet out to the result in.

:func:`run` pushes the controller parameters to the target (every app PARAM, and
the scenario's track timeout as ``syCtl.trkTimeout``; the rest keep the app's
defaults, and the SIL reference uses exactly that struct and timeout),
replays every step on both, and compares them step by step. Float32 results are
expected bit-identical (same core, same inputs); the report gives the mismatches,
the largest differences, and p50/p99/max of round trip and on-board compute time.

Run: ``python -m hil.harness --fake`` (udp fake, no hardware) or
``--uri radio://0/80/2M/E7E7E7E7E7`` (a Crazyflie with the app, on the ground).
"""

from __future__ import annotations

import argparse
import json
import math
import queue
import sys
import time
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from safeyaw.cf import protocol as P  # noqa: N812
from safeyaw.cf.names import APP_PARAMS, CONTROLLER_OOT, full_name, read

__all__ = [
    "CflibTransport",
    "HilReport",
    "ReplayDetection",
    "ReplayStepInput",
    "SilTransport",
    "StepOutput",
    "compare_with_flight",
    "push_params",
    "replay_from_flight",
    "run",
]

_USER = "g_app.ctl.user."
TRACK_TIMEOUT_PARAM = "syCtl.trkTimeout"


@dataclass(frozen=True)
class ReplayDetection:
    """One detection delivered at a step: obstacle ``id``, ``position_m`` (3,) m,
    ``radius_m`` m, ``age_s`` s (delivery minus capture)."""

    id: int
    position_m: tuple[float, float, float]
    radius_m: float
    age_s: float


@dataclass(frozen=True)
class ReplayStepInput:
    """Step ``step``: the 24-entry replay vector and the detections delivered first."""

    step: int
    vector: tuple[float, ...]
    detections: tuple[ReplayDetection, ...]


@dataclass(frozen=True)
class StepOutput:
    """What a target returned for one step (``rtt_s`` None for SIL)."""

    step: int
    status: int
    qp_status: int
    psi_d_rad: float
    mu_m_s2: tuple[float, float, float]
    compute_us: int
    cycles: int
    rtt_s: float | None = None


def _f32(x: float) -> float:
    return float(np.float32(x))


def replay_from_flight(
    scenario: Any, method: str = "safety-aware", flight: int = 0, duration_s: float = 2.0
) -> tuple[list[ReplayStepInput], dict[str, Any]]:
    """The replay steps of one recorded flight and its trace (see the module notes)."""
    from safeyaw.sim.closed_loop import FlightOptions, fly

    cam = scenario.camera
    if cam.noise_std_m > 0 or cam.noise_per_m > 0:
        raise ValueError("camera noise must be off: the trace keeps no noisy positions")
    obstacles = scenario.obstacle_set(flight, scenario.study.seed)
    result = fly(scenario, obstacles, method, FlightOptions(duration_s=duration_s, record=True))
    trace = result.trace
    assert trace is not None
    t = trace["t_s"]
    dt = scenario.timing.control_dt_s
    latency_ticks = math.ceil(cam.latency_s / dt - 1e-6)
    _, vd, ad = scenario.reference.evaluate(t)
    delivered: dict[int, list[ReplayDetection]] = {}
    for t_capture, ident in trace["detections"]:
        k = round(t_capture / dt) + latency_ticks  # the tick the closed loop delivered it
        if k >= len(t):
            continue
        pos = tuple(float(v) for v in obstacles.positions(t_capture)[ident])
        age = float(t[k] - t_capture)
        delivered.setdefault(k, []).append(
            ReplayDetection(int(ident), pos, obstacles.radius_m, age)
        )
    steps = []
    for k in range(len(t)):
        yaw = float(trace["yaw_rad"][k])
        q = (math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw))
        vector = (
            float(t[k]), *trace["r_m"][k], *trace["v_m_s"][k], *q, 0.0, 0.0, 0.0,
            *trace["r_d_m"][k], *vd[k], *ad[k], 0.0,
        )  # fmt: skip
        steps.append(
            ReplayStepInput(k, tuple(_f32(v) for v in vector), tuple(delivered.get(k, [])))
        )
    return steps, trace


# ------------------------------------------------------------------ parameters


def target_params(scenario: Any, method: str) -> object:
    """The ``sy_controller_params_t`` a target with the app flies: the app's defaults
    with every app PARAM set from the scenario's controller parameters."""
    from safeyaw.core._ffi import ffi, lib
    from safeyaw.core.controller import controller_params_to_c
    from safeyaw.sim.closed_loop import controller_params

    wanted = controller_params_to_c(controller_params(scenario, method))
    params = ffi.new("sy_controller_params_t *", lib.sy_controller_params_default())
    for entry in APP_PARAMS:
        if entry.address.startswith(_USER):
            address = entry.address[len(_USER) :]
            _write(params[0], address, read({"p": wanted[0]}, "p." + address))
    return params


def _write(struct: object, address: str, value: object) -> None:
    from safeyaw.cf.names import resolve

    obj, key = resolve({"p": struct}, "p." + address)
    if isinstance(key, int):
        obj[key] = value  # type: ignore[index]
    else:
        setattr(obj, key, value)


def push_params(cf: Any, params: object, track_timeout_s: float, timeout_s: float = 10.0) -> None:
    """Write every app PARAM of ``params`` (a ``sy_controller_params_t *``) and the
    track timeout [s] to the target and read them back;
    :class:`safeyaw.cf.link.CfError` if one differs."""
    from safeyaw.cf.link import CfError

    cf.param.set_value(TRACK_TIMEOUT_PARAM, track_timeout_s)
    expected = {TRACK_TIMEOUT_PARAM: track_timeout_s}
    for entry in APP_PARAMS:
        if entry.address.startswith(_USER):
            value = read({"p": params[0]}, "p." + entry.address[len(_USER) :])  # type: ignore[index]
            cf.param.set_value(full_name(entry), value)
            expected[full_name(entry)] = value
    got: dict[str, str] = {}
    cf.param.add_update_callback(cb=lambda name, value: got.__setitem__(name, value))
    end = time.monotonic() + timeout_s
    for name in expected:
        cf.param.request_param_update(name)
    while len([n for n in expected if n in got]) < len(expected):
        if time.monotonic() > end:
            raise CfError("the target did not answer every param read")
        time.sleep(0.01)
    wrong = [
        n for n, v in expected.items() if not math.isclose(float(got[n]), _f32(v), rel_tol=1e-7)
    ]
    if wrong:
        raise CfError(f"the target holds other values for {wrong}")


# ------------------------------------------------------------------ transports


class SilTransport:
    """The core in-process (see the module notes)."""

    def __init__(self, params: object, track_timeout_s: float) -> None:
        from safeyaw.core._ffi import ffi, lib

        self._ffi, self._lib = ffi, lib
        self._params = params
        self._tracks = ffi.new("sy_tracks_t *")
        self._tracks_params = ffi.new("sy_tracks_params_t *", lib.sy_tracks_params_default())
        self._tracks_params.timeout_s = track_timeout_s
        self._state = ffi.new("sy_controller_state_t *")
        self._work = ffi.new("sy_controller_work_t *")
        self._input = ffi.new("sy_controller_input_t *")
        self._out = ffi.new("sy_controller_output_t *")
        self._proto = ffi.new("sy_protocol_state_t *")
        self._step = ffi.new("sy_msg_replay_step_t *")
        self._detection = ffi.new("sy_detection_t *")

    def step(self, s: ReplayStepInput) -> StepOutput:
        lib = self._lib
        if s.step == 0:  # a replay starts with a fresh table, as the app's
            lib.sy_tracks_init(self._tracks, self._tracks_params)
            lib.sy_controller_state_init(self._state, 0.0)
        clock = np.float32(s.vector[0])
        for d in s.detections:
            # the wire's quantisation, then the app's stamp: replay clock - age
            age = np.float32(P.quantise("age_s", d.age_s, 1e4, 0, 65535)) / np.float32(1e4)
            det = self._detection
            det.id = d.id
            det.position_m = list(d.position_m)
            radius = np.float32(P.quantise("radius_m", d.radius_m, 1e3, 0, 65535)) / np.float32(1e3)
            det.radius_m = float(radius)
            det.has_velocity = 0
            det.t_s = float(max(clock - age, np.float32(0.0)))
            if lib.sy_tracks_update(self._tracks, det, float(clock)) < 0:
                raise RuntimeError(f"SIL track update failed at step {s.step}")
        self._proto.replay = list(s.vector)
        self._proto.replay_pending.step = s.step
        self._proto.replay_pending.flags = 0
        self._proto.replay_ready = 1
        st = lib.sy_protocol_replay_input(self._proto, self._tracks, self._input, self._step)
        t0 = time.perf_counter_ns()
        if st >= 0:
            st = lib.sy_controller_step(
                self._params, self._state, self._work, self._input, self._out
            )
        us = (time.perf_counter_ns() - t0) // 1000
        out = self._out
        ok = st >= 0
        return StepOutput(
            s.step,
            max(int(st), -128),
            int(out.diag.qp_status) if ok else 0,
            _f32(out.psi_d_rad) if ok else 0.0,
            tuple(_f32(v) for v in out.mu_m_s2) if ok else (0.0, 0.0, 0.0),  # type: ignore[arg-type]
            int(min(us, 65535)),
            0,
        )


class CflibTransport:
    """A Crazyflie with the app over a connected cflib ``Crazyflie`` (see the notes)."""

    def __init__(self, cf: Any, timeout_s: float = 2.0) -> None:
        from safeyaw.cf.link import AppChannel

        self._cf = cf
        self._timeout_s = timeout_s
        self.channel = AppChannel(cf)
        self.ack_errors: dict[int, int] = {}
        self._send(P.Reset)
        self._collect(P.Ack, lambda m: True)

    def _send(self, make: Any, **fields: Any) -> None:
        self.channel.send(make, **fields)

    def _collect(self, kind: type, match: Any) -> Any:
        from safeyaw.cf.link import LinkTimeoutError

        end = time.monotonic() + self._timeout_s
        while True:
            left = end - time.monotonic()
            if left <= 0:
                raise LinkTimeoutError(f"no {kind.__name__} from the app in {self._timeout_s} s")
            try:
                msg = self.channel.replies.get(timeout=left)
            except queue.Empty:
                continue
            if isinstance(msg, P.Ack) and msg.status < 0:
                self.ack_errors[msg.status] = self.ack_errors.get(msg.status, 0) + 1
            if isinstance(msg, kind) and match(msg):
                return msg

    def step(self, s: ReplayStepInput) -> StepOutput:
        t0 = time.perf_counter()
        send = self._cf.appchannel.send_packet
        for part in P.replay_states(self.channel.seq, s.step, s.vector):
            send(P.encode(part))
        for d in s.detections:
            self._send(
                P.Detection, id=d.id, position_m=d.position_m, radius_m=d.radius_m, age_s=d.age_s
            )
        self._send(P.ReplayStep, step=s.step, fresh=s.step == 0)
        r = self._collect(P.ReplayResult, lambda m: m.step == s.step)
        rtt = time.perf_counter() - t0
        return StepOutput(
            s.step, r.status, r.qp_status, r.psi_d_rad, r.mu_m_s2, r.compute_us, r.cycles, rtt
        )

    def close(self) -> None:
        """Leave replay mode (RESET) and stop collecting replies."""
        self._send(P.Reset)
        self.channel.close()


# ------------------------------------------------------------------ comparison


def _pct(values: list[float]) -> dict[str, float] | None:
    if not values:
        return None
    a = np.asarray(values, dtype=float)
    return {
        "p50": float(np.percentile(a, 50)),
        "p99": float(np.percentile(a, 99)),
        "max": float(a.max()),
    }


@dataclass
class HilReport:
    """Step-by-step comparison of a target with SIL, and the timing figures."""

    transport: str
    steps: int
    mismatches: int
    first_mismatch: int | None
    max_psi_d_diff_rad: float
    max_mu_diff_m_s2: float
    status_mismatches: int
    qp_status_counts: dict[str, int]
    rtt_ms: dict[str, float] | None
    compute_us: dict[str, float] | None
    cycles: dict[str, float] | None
    sil_vs_flight: dict[str, float] = field(default_factory=dict)
    ack_errors: dict[int, int] = field(default_factory=dict)
    wall_s: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return asdict(self)


def compare_with_flight(outputs: list[StepOutput], trace: dict[str, Any]) -> dict[str, float]:
    """Largest |SIL - flight| of psi_d [rad] and mu [m/s^2] over the replayed ticks."""
    n = len(outputs)
    psi = np.array([o.psi_d_rad for o in outputs])
    mu = np.array([o.mu_m_s2 for o in outputs])
    d_psi = np.abs(np.angle(np.exp(1j * (psi - trace["psi_d_rad"][:n]))))
    return {
        "max_psi_d_diff_rad": float(d_psi.max()),
        "max_mu_diff_m_s2": float(np.abs(mu - trace["mu_m_s2"][:n]).max()),
    }


def run(
    steps: list[ReplayStepInput],
    reference: SilTransport,
    target: Any,
    name: str,
    trace: dict[str, Any] | None = None,
) -> HilReport:
    """Replay ``steps`` on ``reference`` and ``target``; compare step by step."""
    from safeyaw.errors import Status

    wall0 = time.perf_counter()
    sil, tgt = [], []
    for s in steps:
        sil.append(reference.step(s))
        tgt.append(target.step(s))
    bad = [
        i
        for i, (a, b) in enumerate(zip(sil, tgt, strict=True))
        if (a.status, a.qp_status, a.psi_d_rad, a.mu_m_s2)
        != (b.status, b.qp_status, b.psi_d_rad, b.mu_m_s2)
    ]
    qp_counts: dict[str, int] = {}
    for o in tgt:
        key = Status(o.qp_status).name
        qp_counts[key] = qp_counts.get(key, 0) + 1
    report = HilReport(
        transport=name,
        steps=len(steps),
        mismatches=len(bad),
        first_mismatch=bad[0] if bad else None,
        max_psi_d_diff_rad=max(
            (abs(a.psi_d_rad - b.psi_d_rad) for a, b in zip(sil, tgt, strict=True)), default=0.0
        ),
        max_mu_diff_m_s2=max(
            (
                max(abs(x - y) for x, y in zip(a.mu_m_s2, b.mu_m_s2, strict=True))
                for a, b in zip(sil, tgt, strict=True)
            ),
            default=0.0,
        ),
        status_mismatches=sum(a.status != b.status for a, b in zip(sil, tgt, strict=True)),
        qp_status_counts=qp_counts,
        rtt_ms=_pct([1e3 * o.rtt_s for o in tgt if o.rtt_s is not None]),
        compute_us=_pct([float(o.compute_us) for o in tgt]),
        cycles=_pct([float(o.cycles) for o in tgt if o.cycles]),
        ack_errors=dict(getattr(target, "ack_errors", {})),
    )
    if trace is not None:
        report.sil_vs_flight = compare_with_flight(sil, trace)
    report.wall_s = time.perf_counter() - wall0
    return report


# ------------------------------------------------------------------ command line


def main(argv: list[str] | None = None) -> int:
    """``python -m hil.harness``: replay a flight on SIL and a target, print the report."""
    p = argparse.ArgumentParser(prog="python -m hil.harness", description=__doc__.split("\n")[0])
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument("--uri", help="a Crazyflie with the app: radio://..., usb://..., udp://...")
    where.add_argument("--fake", action="store_true", help="start the udp fake in-process")
    where.add_argument("--sil", action="store_true", help="SIL against SIL (self-check)")
    p.add_argument("--scenario", default="infinity", help="profile name or TOML file")
    p.add_argument("--method", default="safety-aware")
    p.add_argument("--flight", type=int, default=0)
    p.add_argument("--duration", type=float, default=2.0, help="seconds of flight to replay")
    p.add_argument("--out", help="write the report as JSON")
    p.add_argument("--timeout", type=float, default=10.0, help="connection timeout [s]")
    args = p.parse_args(argv)

    from safeyaw.cf.link import CfError, connect
    from safeyaw.sim.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    steps, trace = replay_from_flight(scenario, args.method, args.flight, args.duration)
    params = target_params(scenario, args.method)
    timeout = scenario.tracks.timeout_s
    try:
        if args.sil:
            sil = SilTransport(params, timeout)
            report = run(steps, sil, SilTransport(params, timeout), "sil", trace)
        else:
            report = _run_cflib(args, steps, trace, params, timeout, connect)
    except CfError as exc:
        print(f"hil: error: {exc}", file=sys.stderr)
        return 1
    text = json.dumps(report.to_dict(), indent=2)
    print(text)
    if args.out:
        with open(args.out, "w") as fh:
            fh.write(text + "\n")
    return 0 if report.mismatches == 0 else 2


def _run_cflib(args: argparse.Namespace, steps, trace, params, timeout, connect) -> HilReport:
    from safeyaw.cf.fake import FakeCrazyflie, ScriptedFlight

    fake = FakeCrazyflie(flight=ScriptedFlight(flying=False)).start() if args.fake else None
    uri = fake.uri if fake is not None else args.uri
    try:
        with connect(uri, timeout_s=args.timeout) as cf:
            cf.param.set_value("stabilizer.controller", CONTROLLER_OOT)
            push_params(cf, params, timeout)
            target = CflibTransport(cf)
            try:
                sil = SilTransport(params, timeout)
                return run(steps, sil, target, "fake" if fake else uri, trace)
            finally:
                target.close()
    finally:
        if fake is not None:
            fake.stop()


if __name__ == "__main__":
    raise SystemExit(main())
