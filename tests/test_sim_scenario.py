"""Scenario files (safeyaw.sim.scenario): loader, validation, overrides, reference
trajectories (checked against finite differences of themselves and the paper's profile
descriptions) and the no-avoidance threat check."""

from __future__ import annotations

import math
import textwrap
from dataclasses import FrozenInstanceError

import numpy as np
import pytest

from safeyaw.sim.obstacles import ObstacleSet
from safeyaw.sim.scenario import (
    PROFILES,
    ScenarioError,
    apply_overrides,
    flight_outcome,
    load_scenario,
    min_distance_no_avoidance,
    scenario_from_dict,
    scenario_hash,
    scenario_to_dict,
    threat_share,
)


@pytest.fixture(params=PROFILES)
def scenario(request):
    return load_scenario(request.param)


def test_profiles_match_the_paper():
    inf, sine = load_scenario("infinity"), load_scenario("sine")
    assert inf.obstacles.count == 2 and sine.obstacles.count == 20
    assert inf.obstacles.radius_m == sine.obstacles.radius_m == 0.10
    assert inf.safety.safety_factor == sine.safety.safety_factor == 1.5
    assert inf.reference.laps >= 2
    assert sine.obstacles.arena_x_m[1] - sine.obstacles.arena_x_m[0] == 15.0
    assert sine.obstacles.arena_y_m[1] - sine.obstacles.arena_y_m[0] == 2.0
    assert inf.timing.physics_dt_s <= 1e-3 and inf.timing.control_dt_s == 2e-3


def test_barrier_radius_rule(scenario):
    """R = safety_factor * (r_obs + r_uav), D = r_obs + r_uav."""
    d = 0.10 + 0.0685
    assert scenario.collision_distance_m == pytest.approx(d)
    assert scenario.barrier_radius_m == pytest.approx(1.5 * d)


def test_reference_derivatives_are_consistent(scenario):
    ref = scenario.reference
    t = np.linspace(0.0, ref.duration_s, 2001)[1:-1]
    h = 1e-5
    fd_v = (ref.position(t + h) - ref.position(t - h)) / (2 * h)
    fd_a = (ref.velocity(t + h) - ref.velocity(t - h)) / (2 * h)
    np.testing.assert_allclose(ref.velocity(t), fd_v, atol=1e-7)
    np.testing.assert_allclose(ref.acceleration(t), fd_a, atol=1e-5)
    np.testing.assert_allclose(ref.position(t)[:, 2], ref.altitude_m)


def test_reference_starts_and_ends_at_rest(scenario):
    ref = scenario.reference
    for t in (0.0, ref.duration_s, ref.duration_s + 5.0):
        np.testing.assert_allclose(ref.velocity(t), 0.0, atol=1e-12)
        np.testing.assert_allclose(ref.acceleration(t), 0.0, atol=1e-12)
    np.testing.assert_allclose(ref.position(-1.0), ref.position(0.0))


def test_infinity_laps_and_shape():
    ref = load_scenario("infinity").reference
    # Returns to the centre after the laps; reaches +/- A in x and +/- B in y.
    np.testing.assert_allclose(ref.position(ref.duration_s), [0.0, 0.0, 1.0], atol=1e-12)
    p = ref.position(np.linspace(0, ref.duration_s, 40001))
    assert p[:, 0].max() == pytest.approx(ref.half_length_m, rel=1e-6)
    assert p[:, 1].min() == pytest.approx(-ref.half_width_m, rel=1e-6)
    # The centre is crossed twice per lap (x changes sign), i.e. 2 * laps crossings
    # plus the start and end at the centre.
    crossings = np.count_nonzero(np.diff(np.sign(p[1:-1, 0])) != 0)
    assert crossings == 2 * ref.laps - 1


def test_sine_stays_in_corridor_and_spans_it():
    s = load_scenario("sine")
    ref = s.reference
    p = ref.position(np.linspace(0, ref.duration_s, 20001))
    margin = s.vehicle.uav_radius_m
    assert p[:, 1].max() + margin < s.obstacles.arena_y_m[1]
    assert p[:, 1].min() - margin > s.obstacles.arena_y_m[0]
    assert p[0, 0] == pytest.approx(ref.x_start_m) and p[-1, 0] == pytest.approx(ref.x_end_m)
    assert np.all(np.diff(p[:, 0]) >= 0)
    # Look-ahead heading equals the direction of the velocity while moving.
    t = np.linspace(3, 25, 50)
    v = ref.velocity(t)
    np.testing.assert_allclose(ref.path_heading_rad(t), np.arctan2(v[:, 1], v[:, 0]), atol=1e-12)


def test_unknown_key_in_file_is_named(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(
        textwrap.dedent(
            """
            name = "bad"
            [reference]
            kind = "sine"
            [obstacles]
            count = 3
            sped_m_s = 0.4
            """
        )
    )
    with pytest.raises(ScenarioError, match=r"obstacles\.sped_m_s: unknown key.*speed_m_s") as err:
        load_scenario(path)
    assert err.value.key == "obstacles.sped_m_s"


@pytest.mark.parametrize(
    ("table", "key", "value", "pattern"),
    [
        ("obstacles", "count", 40, r"obstacles\.count: must be in \[0, 32\]"),
        ("obstacles", "count", 2.5, r"obstacles\.count: must be an integer"),
        ("obstacles", "speed_m_s", -1.0, r"obstacles\.speed_m_s: must be in \[0, 5\]"),
        ("obstacles", "motion", "teleport", r"obstacles\.motion: must be one of \['bounce'\]"),
        ("obstacles", "arena_x_m", [1.0, 0.0], r"obstacles\.arena_x_m: must have min < max"),
        ("camera", "half_fov_deg", 120.0, r"camera\.half_fov_deg: must be in \(0, 90\]"),
        ("camera", "range_m", "far", r"camera\.range_m: must be a number"),
        ("camera", "all_round", 1, r"camera\.all_round: must be true or false"),
        ("safety", "safety_factor", 0.5, r"safety\.safety_factor: must be in \[1, 10\]"),
        ("timing", "physics_dt_s", 0.01, r"timing\.physics_dt_s: must be in \(0, 0\.001\]"),
        ("reference", "laps", 0, r"reference\.laps: must be in \[1, 100\]"),
        ("vehicle", "mass_kg", 2.0, r"vehicle\.mass_kg: must be in \(0\.01, 0\.1\]"),
        ("vehicle", "colour", "red", r"vehicle\.colour: unknown key"),
        ("vehicle", "thrust_max_n", 0.05, r"vehicle\.thrust_max_n: must be > mass_kg g / 4"),
        ("obstacles", "keepout_m", 40.0, r"obstacles\.keepout_m: must be < 2\.91 m"),
        ("reference", "half_length_m", 3.0, r"reference: the path spans x \[-3, 3\] m.*arena"),
        ("obstacles", "arena_y_m", [-0.5, 0.5], r"reference: .*arena_y_m = \[-0\.5, 0\.5\]"),
    ],
)
def test_bad_values_name_key_and_range(table, key, value, pattern):
    data = scenario_to_dict(load_scenario("infinity"))
    data[table][key] = value
    with pytest.raises(ScenarioError, match=pattern):
        scenario_from_dict(data)


def test_missing_and_unknown_tables():
    with pytest.raises(ScenarioError, match="reference"):
        scenario_from_dict({"name": "x"})
    with pytest.raises(ScenarioError, match=r"reference\.kind: must be one of"):
        scenario_from_dict({"name": "x", "reference": {"kind": "circle"}})
    with pytest.raises(ScenarioError, match=r"^sensor: unknown table"):
        scenario_from_dict({"name": "x", "reference": {"kind": "sine"}, "sensor": {}})


def test_overrides_apply_and_revalidate():
    base = load_scenario("infinity")
    s = apply_overrides(
        base, ["obstacles.speed=0.4", "camera.range_m=2", "obstacles.arena_x_m=[-3, 3]"]
    )
    assert s.obstacles.speed_m_s == 0.4
    assert s.camera.range_m == 2.0
    assert s.obstacles.arena_x_m == (-3.0, 3.0)
    assert base.obstacles.speed_m_s == 0.5  # the original is untouched
    assert s.reference == base.reference and s.vehicle == base.vehicle
    assert scenario_hash(s) != scenario_hash(base)
    assert scenario_hash(apply_overrides(base, [])) == scenario_hash(base)
    s = apply_overrides(base, ["vehicle.rotor_drag_xy_kg_per_s=7.2e-3", "obstacles.motion=bounce"])
    assert s.vehicle.rotor_drag_xy_kg_per_s == 7.2e-3
    with pytest.raises(FrozenInstanceError):
        s.obstacles.count = 3  # type: ignore[misc]


@pytest.mark.parametrize(
    ("item", "pattern"),
    [
        ("obstacles.speed_m_s=9", r"obstacles\.speed_m_s: must be in \[0, 5\]"),
        ("obstacles.colour=red", r"obstacles\.colour: unknown key; valid keys are arena_x_m"),
        ("obstacle.count=3", r"obstacle\.count: unknown key"),
        ("obstacles.count", r"must look like table\.key=value"),
        ("timing.control_dt_s=0.0015", r"timing\.control_dt_s: must be an integer multiple"),
        ("reference.ramp_s=40", r"reference\.ramp_s: must be in \(0, laps \* lap_period_s = 30\]"),
    ],
)
def test_bad_overrides_name_the_key(item, pattern):
    with pytest.raises(ScenarioError, match=pattern):
        apply_overrides(load_scenario("infinity"), [item])


def test_round_trip_through_dict(scenario):
    assert scenario_from_dict(scenario_to_dict(scenario)) == scenario


def test_obstacle_sets_are_reproducible_and_independent_of_order(scenario):
    a = [scenario.obstacle_set(i).start_xy_m for i in (0, 1, 2)]
    b = [scenario.obstacle_set(i).start_xy_m for i in (2, 1, 0)][::-1]
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(a[0], a[1])
    assert not np.array_equal(scenario.obstacle_set(0, seed=1).start_xy_m, a[0])
    assert scenario.obstacle_set(0).count == scenario.obstacles.count


def test_min_distance_against_hand_placed_obstacles():
    s = load_scenario("infinity")
    ref = s.reference
    arena = (s.obstacles.arena_x_m, s.obstacles.arena_y_m)
    # A still obstacle at the figure's centre, which the path crosses: distance ~ 0.
    still = ObstacleSet([[0.0, 0.0]], [[0.0, 0.0]], ref.altitude_m, 0.1, *arena)
    assert min_distance_no_avoidance(s, still) < 0.005
    # A still obstacle beyond the tip at x = A + 0.8: the closest point is the tip.
    far = ObstacleSet([[ref.half_length_m + 0.8, 0.0]], [[0.0, 0.0]], ref.altitude_m, 0.1, *arena)
    assert min_distance_no_avoidance(s, far) == pytest.approx(0.8, abs=1e-4)
    none = apply_overrides(s, ["obstacles.count=0"])
    assert math.isinf(min_distance_no_avoidance(none, none.obstacle_set(0)))
    assert threat_share(none, flights=5) == 0.0


def test_threat_share_is_a_share(scenario):
    share = threat_share(scenario, flights=10)
    assert 0.0 <= share <= 1.0
    slow_far = apply_overrides(scenario, ["obstacles.speed_m_s=0", "obstacles.keepout_m=0"])
    assert 0.0 <= threat_share(slow_far, flights=10) <= 1.0


def test_flight_outcome_thresholds():
    """collision-free iff distance > D; safe iff distance >= R (R = 1.5 D)."""
    s = load_scenario("infinity")
    arena = (s.obstacles.arena_x_m, s.obstacles.arena_y_m)
    obs = ObstacleSet([[0.0, 0.0]], [[0.0, 0.0]], 1.0, 0.1, *arena)
    t = np.array([0.0, 1.0])
    d, r = s.collision_distance_m, s.barrier_radius_m
    for dist, free, safe in [(d - 1e-6, False, False), (d + 1e-6, True, False), (r, True, True)]:
        out = flight_outcome(s, obs, t, [[dist, 0.0, 1.0], [2.0, 0.0, 1.0]])
        assert (out.collision_free, out.safe) == (free, safe)
        assert out.min_distance_m == pytest.approx(dist)
        assert out.min_clearance_m == pytest.approx(dist - d)
