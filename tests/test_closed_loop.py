"""Closed-loop flights (``safeyaw.sim.closed_loop``) and the Monte Carlo runner
(``safeyaw.montecarlo``): tracking without obstacles, C core against the float64 reference
in the loop, the controller's blindness to the truth, scenario errors, and determinism
across job counts."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from safeyaw.sim.closed_loop import FlightOptions, controller_params, fly, run_flight
from safeyaw.sim.obstacles import ObstacleSet
from safeyaw.sim.scenario import ScenarioError, apply_overrides, load_scenario

#: No-obstacle tracking bounds [m] (measured with the default attitude gains and the
#: rotor-speed motor lag: infinity RMS 0.030 / max 0.107, sine RMS 0.004 / max 0.011). The
#: infinity maximum is the altitude dip after the look-ahead yaw reference steps by about
#: 45 deg at t = 0.23 s: the yaw torque drives two motors toward zero, and a rotor spun
#: down comes back slowly (rotorpy's plant dips 0.103 m in the same flight).
TRACK_RMS_M = 0.05
TRACK_MAX_M = 0.15
#: C core vs reference closed loop over the first 1.5 s of a sine flight with tracked
#: obstacles: position within 1e-5 m and psi_d within 0.05 deg (measured 1e-7 m, 0 deg):
#: float32 vs float64 arithmetic only, the same tracks and the same plant.
POS_TOL_M = 1e-5
PSI_TOL_RAD = math.radians(0.05)


def wrap(a):
    return np.remainder(np.asarray(a) + math.pi, 2 * math.pi) - math.pi


@pytest.mark.parametrize("profile", ["infinity", "sine"])
def test_no_obstacles_tracks_the_reference(profile):
    sc = apply_overrides(load_scenario(profile), ["obstacles.count=0"])
    res = run_flight(sc, 0, "look-ahead", options=FlightOptions(record=True))
    m = res.metrics
    print(f"\n{profile}: tracking RMS {m.tracking_rms_m:.4f} m, max {m.tracking_max_m:.4f} m")
    assert m.tracking_rms_m < TRACK_RMS_M
    assert m.tracking_max_m < TRACK_MAX_M
    assert m.collision_free and m.safe and m.encounters == 0 and m.detections == 0
    assert m.qp_status_counts == {"OK": len(res.trace["t_s"])}
    assert m.duration_s == pytest.approx(sc.duration_s)
    # it ends at rest at the reference's end point
    assert np.linalg.norm(res.trace["r_m"][-1] - sc.reference.position(sc.duration_s)) < 0.02


@pytest.mark.parametrize("method", ["safety-aware", "nearest"])
def test_core_matches_reference_closed_loop(method):
    sc = load_scenario("sine")
    runs = {
        b: run_flight(sc, 1, method, options=FlightOptions(backend=b, duration_s=1.5, record=True))
        for b in ("core", "reference")
    }
    c, r = runs["core"].trace, runs["reference"].trace
    assert c["tracked"].max() > 0  # obstacles were seen and flown against
    np.testing.assert_array_equal(c["tracked"], r["tracked"])
    dpos = float(np.abs(c["r_m"] - r["r_m"]).max())
    dpsi = float(np.abs(wrap(c["psi_d_rad"] - r["psi_d_rad"])).max())
    print(
        f"\n{method}: |r_C - r_ref| <= {dpos:.2e} m, |psi_d| diff <= {math.degrees(dpsi):.2e} deg"
    )
    assert dpos <= POS_TOL_M
    assert dpsi <= PSI_TOL_RAD


def test_controller_sees_only_tracks():
    """A static obstacle behind the camera (fixed yaw +x, the UAV stays at x >= 0 for the
    first 6 s of the infinity track) is never detected, never tracked, and the flight is
    bit-identical to the flight without it; a flight that does see obstacles tracks them."""
    sc = load_scenario("infinity")
    opts = FlightOptions(duration_s=6.0, record=True)
    z = sc.reference.altitude_m
    arena = (sc.obstacles.arena_x_m, sc.obstacles.arena_y_m)
    hidden = ObstacleSet([[-2.3, 0.0]], [[0.0, 0.0]], z, 0.1, *arena)
    nothing = ObstacleSet(np.zeros((0, 2)), np.zeros((0, 2)), z, 0.1, *arena)
    a = fly(sc, hidden, "fixed", opts)
    b = fly(sc, nothing, "fixed", opts)
    assert a.trace["r_m"][:, 0].min() > -0.1
    assert a.metrics.detections == 0 and a.trace["tracked"].max() == 0
    np.testing.assert_array_equal(a.trace["r_m"], b.trace["r_m"])
    np.testing.assert_array_equal(a.trace["psi_d_rad"], b.trace["psi_d_rad"])
    # the same obstacle in front of the camera is seen and tracked
    front = ObstacleSet([[1.2, 0.0]], [[0.0, 0.0]], z, 0.1, *arena)
    c = fly(sc, front, "fixed", FlightOptions(duration_s=2.0, record=True))
    assert c.metrics.detections > 0 and c.trace["tracked"].max() == 1


def test_controller_params_follow_the_scenario():
    sc = apply_overrides(
        load_scenario("infinity"), ["camera.half_fov_deg=30", "vehicle.mass_kg=0.035"]
    )
    p = controller_params(sc, "nearest")
    assert p.perception.sensor.half_fov == pytest.approx(math.radians(30))
    assert p.perception.sensor.range == sc.camera.range_m
    assert p.thrust.mass_kg == 0.035
    assert p.safety_factor * (0.1 + p.uav_radius_m) == pytest.approx(sc.barrier_radius_m)


@pytest.mark.parametrize(
    ("overrides", "key"),
    [
        (["obstacles.speed=99"], "obstacles.speed_m_s"),
        (["camera.half_fov_deg=-1"], "camera.half_fov_deg"),
        (["timing.control_dt_s=0.0015"], "timing.control_dt_s"),
        (["obstacles.colour=1"], "obstacles.colour"),
        (["tracks.timeout_s=0"], "tracks.timeout_s"),
    ],
)
def test_scenario_errors_name_the_key(overrides, key):
    with pytest.raises(ScenarioError, match=key.replace(".", r"\.")):
        apply_overrides(load_scenario("sine"), overrides)


@pytest.mark.parametrize(
    ("make", "name"),
    [
        (lambda: FlightOptions(backend="gpu"), "backend"),
        (lambda: FlightOptions(duration_s=0.0), "duration_s"),
        (lambda: controller_params(load_scenario("sine"), "random"), "method"),
    ],
)
def test_bad_options_name_the_parameter(make, name):
    with pytest.raises(ValueError, match=name):
        make()


# ------------------------------------------------------------------ Monte Carlo runner


def test_study_is_deterministic_across_job_counts():
    """jobs=1 and jobs=2 give identical per-flight metrics (3 short sine flights, with
    obstacles seen and avoided); methods fly the same obstacle sets."""
    from safeyaw.montecarlo import run_study

    sc = load_scenario("sine")
    opts = FlightOptions(duration_s=3.0)
    one = run_study(sc, ["safety-aware", "nearest"], 3, seed=5, jobs=1, options=opts)
    two = run_study(sc, ["safety-aware", "nearest"], 3, seed=5, jobs=2, options=opts)
    assert [(r["method"], r["flight"]) for r in one] == [(r["method"], r["flight"]) for r in two]
    assert json.dumps([r["metrics"] for r in one]) == json.dumps([r["metrics"] for r in two])
    assert sum(r["metrics"]["detections"] for r in one) > 0
    for r in one:  # the cost split covers the whole flight time
        assert set(r["cost_s"]) == {"camera_tracks", "controller", "plant", "metrics", "other"}
        assert sum(r["cost_s"].values()) == pytest.approx(r["wall_s"], rel=1e-9)
        assert min(r["cost_s"][k] for k in ("camera_tracks", "controller", "plant")) > 0
    # paired: the no-avoidance threat depends only on the obstacle set
    threat = {(r["flight"], r["metrics"]["threat"]) for r in one}
    assert len(threat) == 3


def test_wilson_interval():
    from safeyaw.montecarlo import wilson_interval

    lo, hi = wilson_interval(96, 100)
    assert lo == pytest.approx(0.9016, abs=1e-4) and hi == pytest.approx(0.9843, abs=1e-4)
    assert wilson_interval(0, 10)[0] == 0.0
    assert wilson_interval(10, 10)[1] == pytest.approx(1.0)
    assert wilson_interval(0, 0) == (0.0, 1.0)


def test_cli_writes_results_and_names_bad_keys(tmp_path, capsys):
    from safeyaw import __version__
    from safeyaw.cli import main
    from safeyaw.sim.scenario import scenario_hash

    argv = ["montecarlo", "--profile", "infinity", "--method", "look-ahead", "--flights", "2"]
    argv += ["--jobs", "1", "--duration", "1.0", "--out", str(tmp_path), "--no-progress"]
    assert main([*argv, "--set", "obstacles.speed=0.4"]) == 0
    text = capsys.readouterr().out
    assert "look-ahead" in text and "collision-free" in text
    (path,) = tmp_path.glob("montecarlo-infinity-look-ahead-s0-n2.json")
    doc = json.loads(path.read_text())
    assert doc["safeyaw_version"] == __version__
    assert doc["scenario"]["obstacles"]["speed_m_s"] == 0.4
    sc = apply_overrides(load_scenario("infinity"), ["obstacles.speed=0.4"])
    assert doc["scenario_hash"] == scenario_hash(sc)
    assert [f["flight"] for f in doc["flights"]] == [0, 1]
    assert doc["summary"]["look-ahead"]["collision_free"]["count"] == 2
    assert main([*argv, "--set", "obstacles.speed=99"]) == 2
    assert "obstacles.speed_m_s" in capsys.readouterr().err
    assert main([*argv, "--set", "camera.colour=1"]) == 2
    assert "camera.colour" in capsys.readouterr().err


def test_a_crash_ends_the_flight_and_fails_it(monkeypatch):
    """Motors off: the UAV falls from 1 m, reaches the floor in about 0.45 s, and the flight
    stops there, counted as neither collision-free nor safe. (The reference loop, whose
    controller stepper this replaces; tests/test_sim_compiled.py crashes both loops.)"""
    import safeyaw.sim.closed_loop as cl

    real = cl._CoreStepper.step

    def motors_off(self, *args):
        out = real(self, *args)
        return ([0.0] * 4, *out[1:])

    monkeypatch.setattr(cl._CoreStepper, "step", motors_off)
    sc = apply_overrides(load_scenario("infinity"), ["obstacles.count=0"])
    m = run_flight(sc, 0, "fixed", options=FlightOptions(duration_s=3.0, plant="python")).metrics
    assert m.crashed and m.crash == "ground"
    assert not m.collision_free and not m.safe
    assert 0.3 < m.duration_s < 0.6


def test_dask_scheduler_gives_the_local_records():
    """The same 2 x 2 short flights on a Dask LocalCluster (2 worker processes) and in
    this process: identical metrics, in the same order."""
    import distributed  # the test extra installs safeyaw[dask]

    from safeyaw.montecarlo import run_study

    sc = load_scenario("sine")
    opts = FlightOptions(duration_s=2.0)
    local = run_study(sc, ["safety-aware", "look-ahead"], 2, seed=3, jobs=1, options=opts)
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        remote = run_study(
            sc, ["safety-aware", "look-ahead"], 2, seed=3, options=opts,
            scheduler=cluster.scheduler_address,
        )  # fmt: skip
    assert [(r["method"], r["flight"]) for r in remote] == [
        (r["method"], r["flight"]) for r in local
    ]
    assert json.dumps([r["metrics"] for r in remote]) == json.dumps([r["metrics"] for r in local])
    assert sum(r["metrics"]["detections"] for r in local) > 0
