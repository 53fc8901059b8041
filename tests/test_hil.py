"""The scenario-replay harness (``hil/harness.py``).

References: the recorded closed-loop flight itself (``safeyaw.sim.closed_loop.fly``,
its own C stepper and track feeding) for the SIL replay, and the SIL transport for
the cflib transport, which runs over a real cflib link against the udp fake
(``safeyaw.cf.fake``, the app logic on the host core): the same bytes a Crazyflie
would get. This is the CI test of issue 5's HIL path; with hardware the same
``run`` takes a ``radio://`` URI (``python -m hil.harness --uri ...``).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from hil.harness import (
    CflibTransport,
    ReplayStepInput,
    SilTransport,
    main,
    push_params,
    replay_from_flight,
    run,
    target_params,
)

from safeyaw.sim.scenario import load_scenario

DURATION_S = 1.6  # flight 0 of "infinity": first detection at 0.626 s, tracked after


@pytest.fixture(scope="module")
def replay():
    scenario = load_scenario("infinity")
    steps, trace = replay_from_flight(scenario, "safety-aware", 0, DURATION_S)
    return scenario, steps, trace, target_params(scenario, "safety-aware")


def _sil(replay, params=None) -> SilTransport:
    scenario, _, _, default = replay
    return SilTransport(default if params is None else params, scenario.tracks.timeout_s)


def test_replay_is_not_trivial(replay) -> None:
    _, steps, trace, _ = replay
    assert len(steps) == round(DURATION_S / 0.002) + 1
    assert sum(len(s.detections) for s in steps) >= 3
    assert trace["tracked"].max() >= 1
    assert np.ptp(trace["psi_d_rad"]) > 0.5  # the yaw turns towards the obstacle


def test_sil_reproduces_the_recorded_flight(replay) -> None:
    _, steps, trace, _ = replay
    report = run(steps, _sil(replay), _sil(replay), "sil", trace)
    assert report.mismatches == 0
    assert report.sil_vs_flight == {"max_psi_d_diff_rad": 0.0, "max_mu_diff_m_s2": 0.0}


def test_comparison_detects_a_different_target(replay) -> None:
    _, steps, _, params = replay
    from safeyaw.core._ffi import ffi

    other = ffi.new("sy_controller_params_t *", params[0])
    other.perception.sensor.range_m = params.perception.sensor.range_m * 0.5
    report = run(steps, _sil(replay), _sil(replay, other), "mutant")
    assert report.mismatches > 0 and report.max_psi_d_diff_rad > 0.0
    # identical until the first detection (only the range differs): step 313 at 0.626 s
    assert report.first_mismatch == min(s.step for s in steps if s.detections)


def test_hil_over_cflib_and_the_udp_fake(replay) -> None:
    pytest.importorskip("cflib")  # in the test extra
    from safeyaw.cf.fake import FakeCrazyflie, ScriptedFlight
    from safeyaw.cf.link import connect

    scenario, steps, trace, params = replay
    with FakeCrazyflie(flight=ScriptedFlight(flying=False)) as fake:
        with connect(fake.uri, timeout_s=15) as cf:
            cf.param.set_value("stabilizer.controller", 6)
            push_params(cf, params, scenario.tracks.timeout_s)
            target = CflibTransport(cf)
            try:
                report = run(steps, _sil(replay), target, "fake", trace)
            finally:
                target.close()
        assert fake.app.diag.param_rej == 0
        assert fake.app.tracks.params.timeout_s == scenario.tracks.timeout_s
    assert report.steps == len(steps) and report.mismatches == 0
    assert report.status_mismatches == 0 and report.ack_errors == {}
    assert report.sil_vs_flight["max_psi_d_diff_rad"] == 0.0
    assert report.rtt_ms is not None and 0 < report.rtt_ms["p50"] <= report.rtt_ms["max"]
    assert report.compute_us is not None and report.compute_us["max"] > 0
    print(f"\nHIL over cflib + udp fake, {report.steps} steps: rtt {report.rtt_ms} ms, "
          f"compute {report.compute_us} us (host), wall {report.wall_s:.2f} s")  # fmt: skip


def test_no_replay_while_flying(replay) -> None:
    pytest.importorskip("cflib")
    from safeyaw.cf.fake import FakeCrazyflie, ScriptedFlight
    from safeyaw.cf.link import LinkTimeoutError, connect

    _, steps, _, _ = replay
    with FakeCrazyflie(flight=ScriptedFlight(flying=True)) as fake:
        with connect(fake.uri, timeout_s=15) as cf:
            cf.param.set_value("stabilizer.controller", 6)
            target = CflibTransport(cf, timeout_s=0.5)
            with pytest.raises(LinkTimeoutError, match="ReplayResult"):
                target.step(ReplayStepInput(0, steps[0].vector, ()))
            target.close()


def test_cli_self_check(capsys) -> None:
    assert main(["--sil", "--duration", "0.2"]) == 0
    assert '"mismatches": 0' in capsys.readouterr().out
