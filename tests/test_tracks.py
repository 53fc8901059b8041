"""The C obstacle-track table against an independent NumPy model of the filter documented
in ``firmware/core/include/safeyaw/tracks.h`` with the alpha-beta filter (the Kalman
filter, the default, is tests/test_tracks_kalman.py): prediction, tau, timeout, capacity, id
reuse, and bad inputs (C statuses with the table unchanged, ValueError naming the
parameter in the wrapper)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from safeyaw.core._ffi import ffi, lib
from safeyaw.core.tracks import MAX_TRACKS, Tracks, TracksParams
from safeyaw.errors import SafeyawError, Status

F32 = np.float32
AB = TracksParams(filter="alpha-beta")
EPS32 = float(np.finfo(np.float32).eps)


def f32(x: object) -> np.ndarray:
    return np.asarray(x, dtype=F32).astype(float)


class Model:
    """Float64 model of the documented rules (slots, expiry, filter, prediction)."""

    def __init__(self, p: TracksParams) -> None:
        self.p = p
        self.slots: list[dict | None] = [None] * MAX_TRACKS
        self.now = -1.0

    def _expired(self, s: dict, t: float) -> bool:
        return t - s["seen"] > self.p.timeout_s

    def update(self, id_, z, r, t, v=None, now=None) -> Status:
        p = self.p
        z = f32(z)
        r, t = float(F32(r)), float(F32(t))
        now = t if now is None else float(F32(now))
        if now < self.now or t > now:
            return Status.ERR_RANGE
        idx = next((i for i, s in enumerate(self.slots) if s and s["id"] == id_), None)
        new = True
        if idx is not None:
            s = self.slots[idx]
            if not self._expired(s, now):
                if t < s["seen"]:
                    return Status.ERR_RANGE
                new = False
        else:
            idx = next(
                (i for i, s in enumerate(self.slots) if s is None or self._expired(s, now)), None
            )
            if idx is None:
                return Status.ERR_COUNT
        self.now = now
        for i, s in enumerate(self.slots):
            if i != idx and s is not None and self._expired(s, now):
                self.slots[i] = None
        if new:
            s = {"x": z.copy(), "v": np.zeros(3) if v is None else f32(v), "hv": v is not None}
        else:
            s = self.slots[idx]
            dt = t - s["seen"]
            if v is not None:
                s["x"], s["v"], s["hv"] = z.copy(), f32(v), True
            elif dt < p.min_dt_s or dt == 0.0:
                s["x"] = s["x"] + p.gain_pos * (z - s["x"])
            elif not s["hv"]:
                s["v"] = (z - s["x"]) / dt
                s["x"] = z.copy()
                s["hv"] = True
            else:
                xp = s["x"] + s["v"] * dt
                e = z - xp
                s["x"] = xp + p.gain_pos * e
                s["v"] = s["v"] + p.gain_vel / dt * e
        status = Status.OK
        speed = float(np.linalg.norm(s["v"]))
        if speed > p.max_speed_m_s:
            s["v"] = s["v"] * (p.max_speed_m_s / speed)
            if speed > p.max_speed_m_s * (1 + 8 * EPS32):  # documented report threshold
                status = Status.CLAMPED
        s["x"] = np.clip(s["x"], -1e3, 1e3)
        s.update(id=id_, r=r, seen=t)
        self.slots[idx] = s
        return status

    def predict(self, t: float):
        t = float(F32(t))
        rows = []
        clamped = False
        for s in self.slots:
            if s is None:
                continue
            tau = t - s["seen"]
            if tau > self.p.timeout_s:
                continue
            if tau < 0:
                tau, clamped = 0.0, True
            rows.append((s["id"], s["x"] + s["v"] * tau, s["v"], s["r"], tau))
        return rows, (Status.CLAMPED if clamped else Status.OK)

    def remove(self, id_) -> None:
        self.slots = [None if s and s["id"] == id_ else s for s in self.slots]

    def count(self) -> int:
        return sum(s is not None for s in self.slots)


def assert_same(tracks: Tracks, model: Model, t: float, tol: float = 2e-4) -> None:
    got = tracks.predict(t)
    rows, status = model.predict(t)
    assert got.status == status
    assert list(got.id) == [row[0] for row in rows]
    assert tracks.count == model.count()
    for k, (_, x, v, r, tau) in enumerate(rows):
        scale = 1.0 + float(np.max(np.abs(x)))
        np.testing.assert_allclose(got.position_m[k], x, rtol=0, atol=tol * scale)
        np.testing.assert_allclose(got.velocity_m_s[k], v, rtol=0, atol=tol * (1 + np.abs(v).max()))
        np.testing.assert_allclose(got.accel_m_s2[k], 0.0, atol=0)
        assert got.radius_m[k] == pytest.approx(r, rel=1e-6)
        assert got.tau_s[k] == pytest.approx(tau, abs=1e-5 * (1 + t))
        assert got.tau_s[k] >= 0.0
    assert tracks.is_consistent()


def test_constant_velocity_target_is_tracked_exactly() -> None:
    """Noise-free straight-line motion: the two-point start gives the true velocity and
    the alpha-beta residual stays ~0, so predictions are the truth (independent of the
    model)."""
    rng = np.random.default_rng(1)
    for _ in range(20):
        tr = Tracks(AB)
        x0 = rng.uniform(-5, 5, 3)
        v = rng.uniform(-2, 2, 3)
        t = 0.0
        for _ in range(30):
            tr.update(7, x0 + v * t, 0.1, t)
            t += float(rng.uniform(0.01, 0.1))
        got = tr.predict(t)
        assert got.count == 1
        truth_t = t - 0.0
        np.testing.assert_allclose(got.velocity_m_s[0], v, atol=2e-3)
        np.testing.assert_allclose(got.position_m[0], x0 + v * truth_t, atol=2e-3)


def test_random_sequences_match_model() -> None:
    """Many ids, noisy positions, mixed measured/estimated velocity, irregular and
    repeated times (rules 1-5, the speed cap and the expiry), compared step by step."""
    rng = np.random.default_rng(2)
    seen: set[Status] = set()
    for trial in range(25):
        p = TracksParams(
            filter="alpha-beta",
            timeout_s=float(rng.uniform(0.2, 2.0)),
            gain_pos=float(rng.uniform(0.1, 1.0)),
            gain_vel=float(rng.uniform(0.0, 0.8)),
            min_dt_s=float(rng.choice([0.0, 1e-3, 0.02])),
            max_speed_m_s=float(rng.uniform(1.0, 20.0)),
        )
        tr, model = Tracks(p), Model(p)
        t = float(F32(rng.uniform(0, 100)))
        statuses = set()
        x0 = rng.uniform(-10, 10, (6, 3)) - 0.1 * t
        v0 = rng.uniform(-0.1, 0.1, (6, 3))
        for _ in range(120):
            t = float(
                F32(
                    t
                    + rng.choice(
                        [0.0, 1e-4, 0.01, 0.05, 0.3, 1.5], p=[0.1, 0.1, 0.4, 0.2, 0.15, 0.05]
                    )
                )
            )
            k = int(rng.integers(0, 6))
            id_ = k * 1000 + trial
            z = x0[k] + v0[k] * t + rng.normal(0, 0.05, 3)
            if rng.random() < 0.05:
                z = rng.uniform(-20, 20, 3)  # a jump: speed cap
            v = v0[k] + rng.normal(0, 0.1, 3) if rng.random() < 0.3 else None
            r = float(rng.uniform(0.05, 0.5))
            age = float(rng.choice([0.0, 0.0, 0.005]))
            d_t = float(F32(max(t - age, 0.0)))
            expected = model.update(id_, z, r, d_t, v, now=t)
            if expected < 0:
                with pytest.raises(SafeyawError) as err:
                    tr.update(id_, z, r, d_t, v, now_s=t)
                assert err.value.status == expected
            else:
                assert tr.update(id_, z, r, d_t, v, now_s=t) == expected
            statuses.add(expected)
            assert_same(tr, model, t + float(rng.uniform(0, 0.5)))
        assert Status.OK in statuses
        seen |= statuses
    assert {Status.OK, Status.CLAMPED, Status.ERR_RANGE, Status.ERR_COUNT} - seen <= {
        Status.ERR_COUNT
    }


def test_prediction_and_tau() -> None:
    tr = Tracks(TracksParams(filter="alpha-beta", timeout_s=1.0))
    tr.update(1, [0, 0, 1], 0.1, 10.0, velocity_m_s=[1.0, -2.0, 0.5])
    out = tr.predict(10.5)
    np.testing.assert_allclose(out.position_m[0], [0.5, -1.0, 1.25], atol=1e-5)
    np.testing.assert_allclose(out.velocity_m_s[0], [1.0, -2.0, 0.5], atol=1e-6)
    assert out.tau_s[0] == pytest.approx(0.5, abs=1e-5)
    assert out.status == Status.OK
    # a controller clock read just before the sighting: tau clamped to 0
    early = tr.predict(9.99)
    assert early.status == Status.CLAMPED
    assert early.tau_s[0] == 0.0
    np.testing.assert_allclose(early.position_m[0], [0, 0, 1], atol=0)


def test_timeout_drops_and_frees() -> None:
    tr = Tracks(TracksParams(filter="alpha-beta", timeout_s=0.5))
    tr.update(1, [0, 0, 0], 0.1, 0.0)
    tr.update(2, [1, 0, 0], 0.1, 0.4)
    assert list(tr.predict(0.45).id) == [1, 2]
    assert list(tr.predict(0.55).id) == [2]  # tau_1 > timeout: left out
    assert tr.count == 2  # still in its slot: predict is const
    assert list(tr.predict(0.95).id) == []
    tr.update(3, [2, 0, 0], 0.1, 0.6)  # frees the expired track 1
    assert tr.count == 2
    assert [t.id for t in tr.tracks()] == [3, 2]  # id 3 took slot 0
    assert tr.is_consistent()


def test_expired_id_restarts_as_new_track() -> None:
    tr = Tracks(TracksParams(filter="alpha-beta", timeout_s=0.5))
    tr.update(4, [0, 0, 0], 0.1, 0.0)
    tr.update(4, [0.1, 0, 0], 0.1, 0.1)
    assert tr.tracks()[0].velocity_m_s[0] == pytest.approx(1.0, rel=1e-5)
    tr.update(4, [5, 0, 0], 0.2, 2.0)  # far beyond the timeout: rule 1, not a 2-point start
    (track,) = tr.tracks()
    assert track.sightings == 1
    np.testing.assert_allclose(track.velocity_m_s, 0.0)
    np.testing.assert_allclose(track.position_m, [5, 0, 0])
    assert track.radius_m == pytest.approx(0.2)


def test_capacity_and_id_reuse() -> None:
    tr = Tracks(AB)
    for i in range(MAX_TRACKS):
        tr.update(100 + i, [i, 0, 0], 0.1, 0.01 * i)
    assert tr.count == MAX_TRACKS
    before = tr.snapshot()
    with pytest.raises(SafeyawError) as err:
        tr.update(999, [0, 0, 0], 0.1, 0.5)
    assert err.value.status == Status.ERR_COUNT
    assert tr.snapshot() == before
    # existing ids still update when full
    assert tr.update(100, [0.5, 0, 0], 0.1, 0.5) == Status.OK
    tr.remove(110)
    assert tr.count == MAX_TRACKS - 1
    tr.update(999, [9, 9, 0], 0.1, 0.5)
    assert tr.tracks()[10].id == 999  # the freed slot
    # reuse of a removed id is a fresh track
    tr.remove(999)
    tr.update(999, [1, 1, 0], 0.1, 0.6)
    track = next(t for t in tr.tracks() if t.id == 999)
    assert track.sightings == 1 and not track.has_velocity
    assert tr.is_consistent()
    assert tr.remove(12345) == Status.OK  # absent id: idempotent
    tr.clear()
    assert tr.count == 0 and tr.predict(1.0).count == 0
    assert tr.now_s == pytest.approx(0.6)
    with pytest.raises(SafeyawError):
        tr.update(1, [0, 0, 0], 0.1, 0.3)  # clear keeps the clock: time can't go back


def test_speed_cap() -> None:
    tr = Tracks(TracksParams(filter="alpha-beta", max_speed_m_s=10.0))
    tr.update(1, [0, 0, 0], 0.1, 0.0)
    assert tr.update(1, [1, 0, 0], 0.1, 0.01) == Status.CLAMPED  # 100 m/s two-point start
    (track,) = tr.tracks()
    assert np.linalg.norm(track.velocity_m_s) == pytest.approx(10.0, rel=1e-5)
    assert tr.is_consistent()


def _detection(**kw: object) -> object:
    d = ffi.new("sy_detection_t *")
    d.id = kw.get("id", 3)
    d.position_m = kw.get("position_m", [1.0, 2.0, 0.5])
    d.velocity_m_s = kw.get("velocity_m_s", [0.0, 0.0, 0.0])
    d.has_velocity = kw.get("has_velocity", 0)
    d.radius_m = kw.get("radius_m", 0.1)
    d.t_s = kw.get("t_s", 1.0)
    return d


NAN, INF = math.nan, math.inf


@pytest.mark.parametrize(
    ("fields", "now", "status"),
    [
        ({"position_m": [NAN, 0, 0]}, 1.0, Status.ERR_NONFINITE),
        ({"position_m": [0, INF, 0]}, 1.0, Status.ERR_NONFINITE),
        ({"radius_m": NAN}, 1.0, Status.ERR_NONFINITE),
        ({"t_s": NAN}, 1.0, Status.ERR_NONFINITE),
        ({"velocity_m_s": [0, 0, NAN], "has_velocity": 1}, 1.0, Status.ERR_NONFINITE),
        ({}, NAN, Status.ERR_NONFINITE),
        ({}, INF, Status.ERR_NONFINITE),
        ({"id": -1}, 1.0, Status.ERR_RANGE),
        ({"id": 65536}, 1.0, Status.ERR_RANGE),
        ({"position_m": [1000.5, 0, 0]}, 1.0, Status.ERR_RANGE),
        ({"radius_m": -0.1}, 1.0, Status.ERR_RANGE),
        ({"radius_m": 2e3}, 1.0, Status.ERR_RANGE),
        ({"t_s": 1.5}, 1.0, Status.ERR_RANGE),  # detection after the update time
        ({"t_s": -1.0}, 1.0, Status.ERR_RANGE),
        ({"t_s": 0.5}, 0.8, Status.ERR_RANGE),  # update time before the latest (0.9)
        ({"t_s": 0.7}, 1.0, Status.ERR_RANGE),  # older than id 3's last sighting (0.9)
        ({"velocity_m_s": [2e3, 0, 0], "has_velocity": 1}, 1.0, Status.ERR_RANGE),
        ({}, 2e6, Status.ERR_RANGE),
    ],
)
def test_bad_detections_leave_table_unchanged(fields: dict, now: float, status: Status) -> None:
    tr = Tracks(AB)
    tr.update(3, [0, 0, 0], 0.1, 0.8)
    tr.update(3, [0.1, 0, 0], 0.1, 0.9)
    before = tr.snapshot()
    assert lib.sy_tracks_update(tr.cdata, _detection(**fields), now) == status
    assert tr.snapshot() == before


def test_nan_velocity_without_flag_is_ignored() -> None:
    tr = Tracks(AB)
    d = _detection(velocity_m_s=[NAN, NAN, NAN], has_velocity=0)
    assert lib.sy_tracks_update(tr.cdata, d, 1.0) == Status.OK
    assert np.all(np.isfinite(tr.tracks()[0].velocity_m_s))


def test_null_and_bad_calls() -> None:
    tr = Tracks(AB)
    out = ffi.new("sy_obstacle_set_t *")
    p = ffi.new("sy_tracks_params_t *", lib.sy_tracks_params_default())
    assert lib.sy_tracks_init(ffi.NULL, p) == Status.ERR_NULL
    assert lib.sy_tracks_init(tr.cdata, ffi.NULL) == Status.ERR_NULL
    assert lib.sy_tracks_update(ffi.NULL, _detection(), 1.0) == Status.ERR_NULL
    assert lib.sy_tracks_update(tr.cdata, ffi.NULL, 1.0) == Status.ERR_NULL
    assert lib.sy_tracks_predict(ffi.NULL, 1.0, out) == Status.ERR_NULL
    assert lib.sy_tracks_predict(tr.cdata, 1.0, ffi.NULL) == Status.ERR_NULL
    assert lib.sy_tracks_remove(ffi.NULL, 1) == Status.ERR_NULL
    assert lib.sy_tracks_clear(ffi.NULL) == Status.ERR_NULL
    assert lib.sy_tracks_check(ffi.NULL) == 0
    assert lib.sy_tracks_remove(tr.cdata, -1) == Status.ERR_RANGE
    assert lib.sy_tracks_remove(tr.cdata, 70000) == Status.ERR_RANGE
    out.count = 17
    assert lib.sy_tracks_predict(tr.cdata, NAN, out) == Status.ERR_NONFINITE
    assert lib.sy_tracks_predict(tr.cdata, -1.0, out) == Status.ERR_RANGE
    assert out.count == 17  # untouched on error


@pytest.mark.parametrize(
    ("field", "value", "status"),
    [
        ("timeout_s", 0.0, Status.ERR_RANGE),
        ("timeout_s", NAN, Status.ERR_NONFINITE),
        ("timeout_s", 2e4, Status.ERR_RANGE),
        ("gain_pos", 0.0, Status.ERR_RANGE),
        ("gain_pos", 1.5, Status.ERR_RANGE),
        ("gain_vel", -0.1, Status.ERR_RANGE),
        ("gain_vel", 2.6, Status.ERR_RANGE),  # 4 - 2 * 0.7 = 2.6: unstable
        ("gain_vel", INF, Status.ERR_NONFINITE),
        ("min_dt_s", -1e-3, Status.ERR_RANGE),
        ("min_dt_s", 2.0, Status.ERR_RANGE),
        ("max_speed_m_s", 0.0, Status.ERR_RANGE),
        ("max_speed_m_s", 1e4, Status.ERR_RANGE),
    ],
)
def test_bad_params(field: str, value: float, status: Status) -> None:
    p = ffi.new("sy_tracks_params_t *", lib.sy_tracks_params_default())
    setattr(p, field, value)
    t = ffi.new("sy_tracks_t *")
    t.count = 5
    assert lib.sy_tracks_init(t, p) == status
    assert t.count == 5  # untouched
    with pytest.raises(ValueError, match=rf"\b{field}\b"):
        TracksParams(**{field: value})


def test_defaults_agree() -> None:
    c = lib.sy_tracks_params_default()
    py = AB
    for name in ("timeout_s", "gain_pos", "gain_vel", "min_dt_s", "max_speed_m_s"):
        assert getattr(c, name) == pytest.approx(getattr(py, name), rel=1e-7)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"id": -1}, "id"),
        ({"id": 1.5}, "id"),
        ({"id": True}, "id"),
        ({"position_m": [0, 0]}, "position_m"),
        ({"position_m": [0, NAN, 0]}, "position_m"),
        ({"radius_m": NAN}, "radius_m"),
        ({"radius_m": "x"}, "radius_m"),
        ({"t_s": INF}, "t_s"),
        ({"velocity_m_s": [0, 0, INF]}, "velocity_m_s"),
        ({"velocity_m_s": np.zeros(4)}, "velocity_m_s"),
        ({"now_s": NAN}, "now_s"),
    ],
)
def test_wrapper_names_the_parameter(kwargs: dict, name: str) -> None:
    tr = Tracks(AB)
    args = {"id": 1, "position_m": [0, 0, 0], "radius_m": 0.1, "t_s": 0.0} | kwargs
    with pytest.raises(ValueError, match=rf"\b{name}\b"):
        tr.update(**args)
    assert tr.count == 0
    with pytest.raises(ValueError, match=r"\bt_s\b"):
        tr.predict(NAN)
    with pytest.raises(ValueError, match=r"\bid\b"):
        tr.remove(-5)


def test_check_detects_corruption() -> None:
    tr = Tracks(AB)
    tr.update(1, [0, 0, 0], 0.1, 0.0)
    tr.update(2, [1, 0, 0], 0.1, 0.0)
    assert tr.is_consistent()
    tr.cdata.count = 3
    assert not tr.is_consistent()
    tr.cdata.count = 2
    tr.cdata.track[1].id = 1  # duplicate id
    assert not tr.is_consistent()
    tr.cdata.track[1].id = 2
    tr.cdata.track[1].velocity_m_s[0] = NAN
    assert not tr.is_consistent()
    out = ffi.new("sy_obstacle_set_t *")
    assert lib.sy_tracks_predict(tr.cdata, 0.1, out) == Status.ERR_RANGE  # no NaN leaves predict
