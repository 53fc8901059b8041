"""Study statistics and figures (``safeyaw.montecarlo`` statistics, ``safeyaw plot``).

References: scipy.stats.binomtest (its exact two-sided p-value and its Wilson interval)
and the worked values of Newcombe (1998), "Two-sided confidence intervals for the single
proportion", Statistics in Medicine 17, Table I (method 3, the Wilson score interval).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.stats import binomtest

from safeyaw.montecarlo import mcnemar_exact, paired_counts, wilson_interval

# Newcombe (1998) Table I, Wilson score interval without continuity correction
NEWCOMBE_WILSON = [
    (81, 263, 0.2553, 0.3662),
    (15, 148, 0.0624, 0.1605),
    (0, 20, 0.0000, 0.1611),
    (1, 29, 0.0061, 0.1718),
]


@pytest.mark.parametrize(("k", "n", "lo", "hi"), NEWCOMBE_WILSON)
def test_wilson_matches_newcombe(k, n, lo, hi):
    a, b = wilson_interval(k, n)
    assert a == pytest.approx(lo, abs=6e-5) and b == pytest.approx(hi, abs=6e-5)


def test_wilson_matches_scipy():
    rng = np.random.default_rng(3)
    for _ in range(300):
        n = int(rng.integers(1, 400))
        k = int(rng.integers(0, n + 1))
        ci = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
        a, b = wilson_interval(k, n)
        assert a == pytest.approx(ci.low, abs=1e-9) and b == pytest.approx(ci.high, abs=1e-9)


def test_mcnemar_matches_scipy_binomtest():
    for b in range(0, 40):
        for c in range(0, 40, 3):
            if b + c == 0:
                assert mcnemar_exact(0, 0) == 1.0
                continue
            ref = binomtest(b, b + c, 0.5, alternative="two-sided").pvalue
            assert mcnemar_exact(b, c) == pytest.approx(ref, rel=1e-12)


def test_mcnemar_hand_values():
    # b = 1, c = 9: 2 (C(10,0) + C(10,1)) / 2^10 = 22 / 1024
    assert mcnemar_exact(1, 9) == pytest.approx(22 / 1024, rel=1e-15)
    assert mcnemar_exact(9, 1) == mcnemar_exact(1, 9)
    assert mcnemar_exact(5, 5) == 1.0
    # large discordant counts stay exact: b = 0, c = 200 gives 2^-199
    assert mcnemar_exact(0, 200) == pytest.approx(2.0**-199, rel=1e-12)


@pytest.mark.parametrize(("b", "c"), [(-1, 2), (1.5, 2), (True, 1), (2, "3")])
def test_mcnemar_rejects_bad_counts(b, c):
    with pytest.raises(ValueError, match="must be an int >= 0"):
        mcnemar_exact(b, c)


def _rec(method, flight, ok):
    return {"method": method, "flight": flight, "metrics": {"collision_free": ok, "safe": ok}}


def test_paired_counts_pairs_by_flight():
    recs = [_rec("a", i, ok) for i, ok in enumerate([1, 1, 0, 0, 1])]
    recs += [_rec("b", i, ok) for i, ok in enumerate([1, 0, 1, 0])]
    recs.append({"method": "b", "flight": 4, "metrics": None})  # an errored flight: unpaired
    t = paired_counts(recs, "a", "b", "collision_free")
    assert t == {"both": 1, "a_only": 1, "b_only": 1, "neither": 1, "pairs": 4}
    with pytest.raises(ValueError, match="outcome"):
        paired_counts(recs, "a", "b", "lucky")


def test_plot_command_writes_the_figures(tmp_path, capsys):
    """A tiny study (2 short sine flights x 2 methods) -> PNGs and the McNemar files; the
    re-flown example flights reproduce the stored metrics."""
    from PIL import Image

    from safeyaw.cli import main

    argv = ["montecarlo", "--profile", "sine", "--flights", "2", "--jobs", "1"]
    argv += ["--duration", "2.0", "--out", str(tmp_path), "--no-progress"]
    for method in ("safety-aware", "look-ahead", "safety-aware-explore"):
        assert main([*argv, "--method", method]) == 0
    capsys.readouterr()
    assert main(["plot", str(tmp_path)]) == 0
    out, err = capsys.readouterr()
    assert "McNemar" in out and "look-ahead" in out
    assert "does not reproduce" not in err
    for name in ("success_rates.png", "trajectories-sine.png", "yaw_barrier-sine.png"):
        with Image.open(tmp_path / name) as im:
            assert im.format == "PNG" and im.size[0] > 300 and im.size[1] > 200
    rows = json.loads((tmp_path / "mcnemar.json").read_text())
    assert {r["outcome"] for r in rows} == {"collision_free", "safe"}
    # the paper's method and ours against the best heuristic, ours against the paper's
    assert {(r["method"], r["heuristic"]) for r in rows} == {
        ("safety-aware", "look-ahead"),
        ("safety-aware-explore", "look-ahead"),
        ("safety-aware-explore", "safety-aware"),
    }
    for r in rows:
        assert r["profile"] == "sine" and r["pairs"] == 2
        assert r["both"] + r["ours_only"] + r["heuristic_only"] + r["neither"] == 2
        assert r["p_value"] == mcnemar_exact(r["ours_only"], r["heuristic_only"])
        assert math.isclose(r["difference"], r["rate_ours"] - r["rate_heuristic"])
    assert (tmp_path / "mcnemar.txt").read_text().startswith("McNemar")
    # a folder without results is an error, not an empty figure
    assert main(["plot", str(tmp_path / "empty")]) == 2
    assert "no montecarlo" in capsys.readouterr().err


def test_load_results_refuses_mixed_runs(tmp_path):
    from safeyaw.montecarlo import load_results

    doc = {
        "profile": "sine",
        "scenario_hash": "x",
        "seed": 0,
        "options": {},
        "methods": ["fixed"],
        "flights": [],
        "timing": {"wall_s": 1.0},
    }
    (tmp_path / "montecarlo-a.json").write_text(json.dumps(doc))
    (tmp_path / "montecarlo-b.json").write_text(json.dumps({**doc, "seed": 1}))
    with pytest.raises(ValueError, match="different seed"):
        load_results(tmp_path)
    (tmp_path / "montecarlo-b.json").write_text(json.dumps(doc))
    with pytest.raises(ValueError, match="appear in"):
        load_results(tmp_path)


def test_animate_writes_a_gif_with_the_expected_frames(tmp_path, capsys):
    """1.0 s of flight at 5 frames/s: frames at 0, 0.2, ..., 1.0 s -> 6 frames."""
    from PIL import Image

    from safeyaw.cli import main

    out = tmp_path / "flight.gif"
    argv = ["animate", "--profile", "sine", "--flight", "1", "--duration", "1.0", "--fps", "5"]
    assert main([*argv, "--out", str(out)]) == 0
    assert "6 frames" in capsys.readouterr().out
    with Image.open(out) as im:
        assert im.format == "GIF" and im.n_frames == 6
    assert main([*argv, "--out", str(tmp_path / "flight.avi")]) == 2
    assert ".gif or .mp4" in capsys.readouterr().err
    assert main([*argv, "--fps", "0", "--out", str(out)]) == 2
    assert "fps must be in (0, 60]" in capsys.readouterr().err


def test_animate_draws_the_exploration_term(tmp_path):
    """safety-aware-explore's frames carry E(theta): the recorded perception input has its
    20 values, and the drawn line spans the ring."""
    from safeyaw.animate import render
    from safeyaw.sim.closed_loop import FlightOptions, run_flight
    from safeyaw.sim.scenario import load_scenario

    sc = load_scenario("infinity")
    res = run_flight(
        sc, 0, "safety-aware-explore", options=FlightOptions(record=True, duration_s=0.4)
    )
    explore = [p[4] for p in res.trace["perception"]]
    assert all(len(e) == 20 for e in explore) and max(e.max() for e in explore) > 0
    plain = run_flight(sc, 0, "safety-aware", options=FlightOptions(record=True, duration_s=0.1))
    assert all(len(p[4]) == 0 for p in plain.trace["perception"])
    assert render(sc, res, "safety-aware-explore", tmp_path / "e.gif", fps=5.0) == 3


def test_frame_ticks_sample_every_period():
    from safeyaw.animate import frame_ticks

    t = np.arange(501) * 0.002  # 1 s at 500 Hz
    np.testing.assert_array_equal(frame_ticks(t, 10.0, 1.0), np.arange(11) * 50)
    np.testing.assert_array_equal(frame_ticks(t, 10.0, 2.0), np.arange(6) * 100)
    with pytest.raises(ValueError, match="speed must be in"):
        frame_ticks(t, 10.0, 0.0)


def test_demo_runs_the_quick_study(tmp_path, capsys):
    """``safeyaw demo`` (what ``make demo`` runs), cut to 1 flight of 1 s per method and
    profile: the perception figures, both tables, the McNemar table and the study figures."""
    from safeyaw.cli import main

    argv = ["demo", "--out", str(tmp_path), "--flights", "1", "--jobs", "1"]
    assert main([*argv, "--duration", "1.0", "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "psi_d: C core" in out and "McNemar" in out
    assert "infinity: 1 flights per method" in out and "sine: 1 flights per method" in out
    for name in (
        "density.png",
        "objective.png",
        "density_behaviour.png",
        "success_rates.png",
        "trajectories-infinity.png",
        "yaw_barrier-sine.png",
        "mcnemar.txt",
    ):
        assert (tmp_path / name).stat().st_size > 0
    assert len(list((tmp_path / "study").glob("montecarlo-*.json"))) == 2
