"""Camera detection rule (safeyaw.sim.camera): the whole disc must lie in the FOV wedge and
within range (paper, Section IV). Geometry reference: a disc of radius r whose centre is at
distance d subtends a half-angle asin(r / d) seen from the apex."""

from __future__ import annotations

import math

import numpy as np
import pytest

from safeyaw.angles import wrap_pi
from safeyaw.sim.camera import Camera, disc_in_fov

SIGMA = math.radians(43.5)
RHO = 1.5
R = 0.10
EPS = 1e-7


def cam(**kw) -> Camera:
    args = {"half_fov_rad": SIGMA, "range_m": RHO, "frame_rate_hz": 8.0} | kw
    return Camera(**args)


def at(d: float, bearing: float, uav=(0.0, 0.0, 1.0)) -> np.ndarray:
    return np.array([[uav[0] + d * math.cos(bearing), uav[1] + d * math.sin(bearing), uav[2]]])


@pytest.mark.parametrize("yaw", [0.0, 1.0, -2.5, math.pi - 0.05])
@pytest.mark.parametrize("side", [1.0, -1.0])
@pytest.mark.parametrize("d", [0.3, 0.8, 1.3])
def test_wedge_edge_just_inside_and_just_outside(yaw, side, d):
    """The disc touches the wedge edge when |bearing - yaw| = sigma - asin(r / d)."""
    c = cam()
    edge = SIGMA - math.asin(R / d)
    uav = (0.4, -0.3, 1.0)
    inside = at(d, yaw + side * (edge - EPS), uav)
    outside = at(d, yaw + side * (edge + EPS), uav)
    assert c.visible(uav, yaw, inside, R)[0]
    assert not c.visible(uav, yaw, outside, R)[0]


def test_centre_inside_but_disc_crossing_the_edge_is_not_detected():
    """A point rule would see it; the paper's whole-boundary rule must not."""
    c = cam()
    d = 0.5
    bearing = SIGMA - 0.5 * math.asin(R / d)  # centre 1/2 half-angle inside the edge
    assert not c.visible((0, 0, 1), 0.0, at(d, bearing), R)[0]
    assert c.visible((0, 0, 1), 0.0, at(d, bearing), 0.0)[0]  # a point there would be seen


@pytest.mark.parametrize("bearing", [0.0, 0.3, -0.5])
def test_range_edge_just_inside_and_just_outside(bearing):
    """The farthest point of the disc, at d + r, must be within rho."""
    c = cam()
    d_max = RHO - R
    assert c.visible((0, 0, 1), 0.0, at(d_max - EPS, bearing), R)[0]
    assert not c.visible((0, 0, 1), 0.0, at(d_max + EPS, bearing), R)[0]


def test_camera_inside_or_touching_the_disc_sees_nothing():
    c = cam()
    assert not c.visible((0, 0, 1), 0.0, at(R, 0.0), R)[0]
    assert not c.visible((0, 0, 1), 0.0, at(0.5 * R, 0.0), R)[0]
    assert c.visible((0, 0, 1), 0.0, at(R / math.sin(SIGMA) + 1e-6, 0.0), R)[0]
    assert not c.visible((0, 0, 1), 0.0, at(R / math.sin(SIGMA) - 1e-6, 0.0), R)[0]


def test_behind_and_wrapped_bearings():
    c = cam()
    assert not c.visible((0, 0, 1), 0.0, at(1.0, math.pi), R)[0]
    # yaw just below +pi, obstacle just above -pi: the same direction after wrapping.
    assert c.visible((0, 0, 1), math.pi - 0.01, at(1.0, -math.pi + 0.01), R)[0]
    np.testing.assert_allclose(
        wrap_pi([3 * math.pi, -3 * math.pi + 0.1]), [math.pi, -math.pi + 0.1]
    )


def test_vectorised_rule_matches_scalar_formula():
    rng = np.random.default_rng(7)
    rel = rng.uniform(-2, 2, size=(4000, 2))
    yaw = 0.8
    got = disc_in_fov(rel, R, yaw, SIGMA, RHO)
    d = np.hypot(rel[:, 0], rel[:, 1])
    expected = []
    for (x, y), di in zip(rel, d, strict=True):
        if di <= R or di + R > RHO:
            expected.append(False)
            continue
        phi = abs((math.atan2(y, x) - yaw + math.pi) % (2 * math.pi) - math.pi)
        expected.append(phi + math.asin(R / di) <= SIGMA)
    np.testing.assert_array_equal(got, expected)
    assert 50 < got.sum() < 3950


def test_detections_carry_id_truth_and_timestamp():
    c = cam()
    obs = np.vstack([at(1.0, 0.0), at(1.0, math.pi), at(0.7, 0.2)])
    dets = c.detect(2.5, (0, 0, 1), 0.0, obs, R)
    assert [d.obstacle_id for d in dets] == [0, 2]
    assert all(d.time_s == 2.5 for d in dets)
    np.testing.assert_allclose(dets[1].position_m, obs[2])
    assert dets[1].range_m == pytest.approx(0.7)
    assert dets[1].bearing_rad == pytest.approx(0.2)


def test_noise_statistics():
    """Isotropic horizontal noise with std = noise_std_m + noise_per_m * d."""
    c = cam(noise_std_m=0.02, noise_per_m=0.01)
    rng = np.random.default_rng(11)
    obs = at(1.0, 0.1)
    errs = np.array(
        [c.detect(0.0, (0, 0, 1), 0.0, obs, R, rng)[0].position_m - obs[0] for _ in range(4000)]
    )
    assert np.all(errs[:, 2] == 0.0)
    np.testing.assert_allclose(errs[:, :2].std(axis=0), 0.03, rtol=0.06)
    np.testing.assert_allclose(errs[:, :2].mean(axis=0), 0.0, atol=0.003)
    with pytest.raises(ValueError, match="rng"):
        c.detect(0.0, (0, 0, 1), 0.0, obs, R)


def test_frame_times_partition_time():
    c = cam(frame_rate_hz=8.0)
    ts = np.concatenate([c.frame_times(k * 0.002, (k + 1) * 0.002) for k in range(1000)])
    np.testing.assert_allclose(ts, np.arange(1, 17) / 8.0)
    assert c.frame_period_s == 0.125


def test_camera_rejects_bad_settings():
    with pytest.raises(ValueError, match="half_fov_rad"):
        Camera(2.0, 1.0, 8.0)
    with pytest.raises(ValueError, match="range_m"):
        Camera(0.5, -1.0, 8.0)


def test_all_round_camera_ignores_the_bearing_not_the_range():
    """The diagnostic 360 deg sensor: an obstacle behind is seen, one beyond the range not."""
    obs = np.array([[-1.0, 0.0, 1.0], [0.0, 1.2, 1.0], [2.0, 0.0, 1.0]])
    fov = Camera(math.radians(43.5), 1.5, 8.0)
    ring = Camera(math.radians(43.5), 1.5, 8.0, all_round=True)
    np.testing.assert_array_equal(fov.visible([0, 0, 1], 0.0, obs, 0.1), [False, False, False])
    np.testing.assert_array_equal(ring.visible([0, 0, 1], 0.0, obs, 0.1), [True, True, False])
    assert [d.obstacle_id for d in ring.detect(0.0, [0, 0, 1], 0.0, obs, 0.1)] == [0, 1]
