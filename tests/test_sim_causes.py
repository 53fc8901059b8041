"""The collision-cause diagnosis (``safeyaw.sim.causes``): each rule on a hand-made
record whose answer is known, and the study command on real flights (the flights it
diagnoses are exactly the study's failures)."""

from __future__ import annotations

import numpy as np
import pytest

from safeyaw.cli import main
from safeyaw.montecarlo import run_study
from safeyaw.sim.causes import classify, study_causes
from safeyaw.sim.obstacles import ObstacleSet
from safeyaw.sim.scenario import apply_overrides, load_scenario

SC = apply_overrides(load_scenario("sine"), ["obstacles.count=1"])
DT = 0.002


def head_on(tracked_from_s: float | None, track_velocity_m_s: float):
    """A UAV at rest at (0, 0, 1); one obstacle from x = 1.2 m flying at it at 0.5 m/s
    (contact at D after about (1.2 - D) / 0.5 s). The track, if any, is born at
    ``tracked_from_s`` with an x velocity of ``track_velocity_m_s``."""
    arena = (-3.0, 3.0)
    obs = ObstacleSet(
        start_xy_m=[[1.2, 0.0]], velocity_xy_m_s=[[-0.5, 0.0]], radius_m=SC.obstacles.radius_m,
        altitude_m=1.0, arena_x_m=arena, arena_y_m=arena,
    )  # fmt: skip
    t = np.arange(0.0, 2.4, DT)
    n = len(t)
    tracks = []
    for tk in t:
        if tracked_from_s is not None and tk >= tracked_from_s:
            pos = obs.positions(tk)
            tracks.append(
                (np.array([0]), pos, np.array([[track_velocity_m_s, 0.0, 0.0]]), np.zeros(1))
            )
        else:
            tracks.append((np.zeros(0, int), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0)))
    trace = {
        "t_s": t,
        "r_m": np.tile([0.0, 0.0, 1.0], (n, 1)),
        "v_m_s": np.zeros((n, 3)),
        "mu_m_s2": np.zeros((n, 3)),
        "qp_status": np.zeros(n, dtype=int),
        "flags": np.zeros(n, dtype=int),
        "obstacles_m": obs.positions(t),
        "tracks": tracks,
    }
    return obs, trace


def test_never_tracked_is_late():
    obs, trace = head_on(None, 0.0)
    c = classify(SC, obs, trace, 0, "fixed")
    assert c is not None and c.primary == "late" and c.lead_s is None
    assert c.obstacle == 0
    contact = (1.2 - SC.collision_distance_m) / 0.5
    assert c.t_contact_s == pytest.approx(contact, abs=2 * DT)


def test_tracked_early_with_true_velocity_is_not_late_nor_velocity():
    """Tracked from t = 0 with the true velocity: the margin d - R = 1.2 - R is far above
    the stopping distance 0.5^2 / (2 * 3) = 0.042 m, and the velocity is right."""
    obs, trace = head_on(0.0, -0.5)
    c = classify(SC, obs, trace, 0, "fixed")
    assert c is not None and c.causes == () and c.primary == "other"
    assert c.stop_m == pytest.approx(0.5**2 / 6.0)
    assert c.velocity_error_m_s == pytest.approx(0.0)


def test_tracked_late_is_late_and_wrong_velocity_is_velocity():
    """Born 0.1 s before the contact: inside the stopping distance. Tracked early but
    believed at rest: a velocity error of 0.5 m/s > half the obstacle speed."""
    contact = (1.2 - SC.collision_distance_m) / 0.5
    obs, trace = head_on(contact - 1.0, -0.5)
    c = classify(SC, obs, trace, 0, "fixed")
    assert "late" not in c.causes  # 1 s ahead: margin 0.5 m > 0.042 m
    obs, trace = head_on(contact - 0.02, -0.5)
    c = classify(SC, obs, trace, 0, "fixed")
    assert c.primary == "late"
    obs, trace = head_on(0.0, 0.0)
    c = classify(SC, obs, trace, 0, "fixed")
    assert c.primary == "velocity" and c.velocity_error_m_s == pytest.approx(0.5)


def test_a_miss_is_not_diagnosed():
    obs, trace = head_on(0.0, -0.5)
    trace["r_m"] = trace["r_m"] + [0.0, 1.0, 0.0]  # 1 m to the side: no contact
    assert classify(SC, obs, trace, 0, "fixed") is None


def test_study_causes_diagnose_exactly_the_studys_failures(capsys):
    """Eight all-round sine flights (alpha-beta tracks and the paper's barrier, which
    collide in some of them): the diagnosed flights are the study's flights that were not
    collision-free, and the command prints the table."""
    sc = apply_overrides(
        load_scenario("sine"),
        ["camera.all_round=true", "tracks.filter=alpha-beta", "safety.reversal=false"],
    )
    res = study_causes(sc, ["fixed"], 8, seed=0, jobs=1)["fixed"]
    rec = run_study(sc, ["fixed"], 8, seed=0)
    failed = [r["flight"] for r in rec if not r["metrics"]["collision_free"]]
    assert [i for i, c in enumerate(res) if c is not None] == failed
    assert failed, "seed 0 has collisions in its first 8 all-round sine flights"
    assert all(c.primary in (*c.causes, "other", "crash") for c in res if c is not None)
    argv = ["causes", "--profile", "sine", "--flights", "3", "--jobs", "1"]
    assert main([*argv, "--set", "camera.all_round=true"]) == 0
    out = capsys.readouterr().out
    assert "collided" in out and "velocity" in out
    assert main([*argv, "--set", "camera.colour=1"]) == 2
    assert "camera.colour" in capsys.readouterr().err


def test_camera_velocity_gives_the_tracks_the_true_velocity():
    """With ``camera.velocity = true`` every detection carries its obstacle's true
    velocity, which the tracks take (tracks.h rule 2): right after a frame's delivery the
    controller sees each detected obstacle's true velocity to float32 rounding."""
    sc = apply_overrides(load_scenario("sine"), ["camera.all_round=true", "camera.velocity=true"])
    from safeyaw.sim.closed_loop import FlightOptions, run_flight

    res = run_flight(sc, 0, "fixed", 0, FlightOptions(duration_s=2.0, record=True))
    obs = sc.obstacle_set(0, 0)
    t = res.trace["t_s"]
    checked = 0
    for t_cap, i in res.trace["detections"]:
        k = round(t_cap / DT)
        ids, _, vel, tau = res.trace["tracks"][k]
        j = int(np.flatnonzero(ids == i)[0])
        assert tau[j] == pytest.approx(t[k] - t_cap, abs=1e-6)
        np.testing.assert_allclose(vel[j], obs.velocities(t_cap)[i], atol=1e-6)
        checked += 1
    assert checked > 20
