"""The cflib host tools (``safeyaw flash``, ``safeyaw log``, ``safeyaw obstacles``).

``log`` and ``obstacles`` run end to end over a real cflib link against the udp fake
(``safeyaw.cf.fake``); ``flash`` is tested where no radio is needed: argument checks,
a missing file, and the error when no Crazyradio is plugged in (cflib's real
bootloader path is taken up to the missing dongle). References: the simulator's camera
rule (which obstacles the camera may see) and geometry (psi_d of one obstacle).
"""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

pytest.importorskip("cflib")  # in the test extra; skipped only without it

from safeyaw.cf.fake import FakeCrazyflie, ScriptedFlight
from safeyaw.cf.link import AppMissingError, NoRadioError, UriError, close, connect
from safeyaw.cf.logtool import DEFAULT_VARIABLES, log_to_csv, pack_blocks
from safeyaw.cf.mixed_reality import stream_obstacles
from safeyaw.cli import main
from safeyaw.sim.obstacles import ObstacleSet
from safeyaw.sim.scenario import load_scenario


def test_close_stops_the_ping_thread_before_the_link() -> None:
    """cflib's link-statistics ping thread must be stopped from the caller's thread before
    close_link closes the socket it sends on (else its send error joins itself)."""
    calls: list[str] = []

    class Stats:
        def stop(self) -> None:
            calls.append("stats.stop")

    class Cf:
        link_statistics = Stats()

        def close_link(self) -> None:
            calls.append("close_link")

    close(Cf())
    assert calls == ["stats.stop", "close_link"]


def test_pack_blocks_respects_26_bytes() -> None:
    sizes = {f"g.v{i}": s for i, s in enumerate([4, 4, 4, 4, 4, 4, 4, 2, 1, 4])}
    blocks = pack_blocks(list(sizes), sizes)
    assert [n for b in blocks for n in b] == list(sizes)
    assert all(sum(sizes[n] for n in b) <= 26 for b in blocks)
    assert len(blocks) == 2


def test_log_cli_writes_every_app_variable(tmp_path) -> None:
    out = tmp_path / "log.csv"
    with FakeCrazyflie() as fake:
        assert main(["log", "--uri", fake.uri, "--out", str(out), "--duration", "0.6"]) == 0
    with out.open() as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["time_ms", *DEFAULT_VARIABLES]
    assert len(rows) > 20
    filled = {name for row in rows[1:] for name, v in zip(rows[0], row, strict=True) if v}
    assert filled == set(rows[0])  # every variable came in some block
    assert all(r[0].isdigit() for r in rows[1:])


def test_log_errors(tmp_path, capsys) -> None:
    with FakeCrazyflie(with_app=False) as fake:
        with pytest.raises(AppMissingError, match="not flashed"):
            log_to_csv(fake.uri, tmp_path / "x.csv", duration_s=0.1)
        # firmware logs still work without the app
        assert log_to_csv(fake.uri, tmp_path / "p.csv", ["stateEstimate.z"], duration_s=0.3) > 0
        assert main(["log", "--uri", fake.uri, "--out", str(tmp_path / "y.csv")]) == 1
        assert "not flashed" in capsys.readouterr().err
    with pytest.raises(ValueError, match="period_ms"):
        log_to_csv("udp://127.0.0.1:1", tmp_path / "z.csv", period_ms=5)


def _two_obstacles() -> ObstacleSet:
    # hover at (0, 0, 1), yaw 0: obstacle 0 straight ahead at 1 m (inside the 43.5 deg
    # half-FOV and the 1.5 m range), obstacle 1 at 90 deg (outside the wedge)
    return ObstacleSet(
        start_xy_m=np.array([[1.0, 0.0], [0.0, 1.0]]),
        velocity_xy_m_s=np.zeros((2, 2)),
        altitude_m=1.0,
        radius_m=0.1,
        arena_x_m=(-2.5, 2.5),
        arena_y_m=(-1.75, 1.75),
    )


def test_obstacles_streams_what_the_camera_sees() -> None:
    from cflib.crazyflie.log import LogConfig

    scenario = load_scenario("infinity")
    seen: list[dict] = []
    with FakeCrazyflie(flight=ScriptedFlight((0.0, 0.0, 1.0), 0.0)) as fake:
        with connect(fake.uri, timeout_s=15) as cf:
            cf.param.set_value("stabilizer.controller", 6)
            conf = LogConfig("check", 10)
            conf.add_variable("syYaw.psiD")
            conf.add_variable("syQp.nTracks")
            conf.data_received_cb.add_callback(lambda _ts, data, _c: seen.append(data))
            cf.log.add_config(conf)
            conf.start()
            stats = stream_obstacles(cf, scenario, _two_obstacles(), duration_s=1.0)
            conf.stop()
        assert fake.app.tracks.count == 0  # the stream ends with CLEAR
    assert stats.frames == 9  # 8 Hz frames at 0, 0.125, ..., 1.0 s
    assert set(stats.sent) == {0}  # the camera rule: obstacle 1 is outside the wedge
    assert stats.sent[0] >= stats.frames - stats.frames_without_pose - 1
    assert stats.ack_status.get(0, 0) >= stats.detections and stats.track_count == 1
    tracked = [row for row in seen if row["syQp.nTracks"] == 1]
    assert tracked, "the app never tracked the streamed obstacle"
    assert max(row["syQp.nTracks"] for row in seen) == 1
    assert abs(math.degrees(tracked[-1]["syYaw.psiD"])) < 0.5  # straight ahead


def test_obstacles_cli_and_missing_app(capsys) -> None:
    with FakeCrazyflie() as fake:
        argv = ["obstacles", "--uri", fake.uri, "--scenario", "infinity", "--duration", "0.5"]
        assert main([*argv, "--select-controller"]) == 0
        assert "frames" in capsys.readouterr().out
    with FakeCrazyflie() as fake:  # the method by its study name, set before streaming
        argv = ["obstacles", "--uri", fake.uri, "--scenario", "sine", "--duration", "0.3"]
        assert (
            main([*argv, "--method", "safety-aware-explore", "--set", "obstacles.speed_m_s=0.7"])
            == 0
        )
        out = capsys.readouterr().out
        assert "syYaw.method = 4" in out and "syYaw.exploreV = 0.7" in out
        with connect(fake.uri, timeout_s=15) as cf:
            assert int(cf.param.get_value("syYaw.method")) == 4
            assert float(cf.param.get_value("syYaw.exploreV")) == pytest.approx(0.7)
            assert float(cf.param.get_value("syYaw.exploreR")) == pytest.approx(0.1)
    with FakeCrazyflie(with_app=False) as fake:
        argv = ["obstacles", "--uri", fake.uri, "--scenario", "infinity", "--duration", "0.5"]
        assert main(argv) == 1
        assert "not flashed" in capsys.readouterr().err
    assert main(["obstacles", "--uri", "bogus", "--scenario", "infinity"]) == 1
    assert "uri must look like" in capsys.readouterr().err


def test_flash_argument_errors(tmp_path, capsys) -> None:
    assert main(["flash", str(tmp_path / "cf2.bin"), "--uri", "radio://0/80/2M"]) == 1
    assert "does not exist" in capsys.readouterr().err
    wrong = tmp_path / "cf2.elf"
    wrong.write_bytes(b"\x7fELF")
    assert main(["flash", str(wrong), "--uri", "radio://0/80/2M"]) == 1
    assert ".bin" in capsys.readouterr().err
    binary = tmp_path / "cf2.bin"
    binary.write_bytes(b"\0" * 1024)
    assert main(["flash", str(binary), "--uri", "udp://127.0.0.1:19850"]) == 1
    assert "radio://" in capsys.readouterr().err


def test_flash_without_a_radio(tmp_path) -> None:
    from cflib.drivers.crazyradio import get_serials

    from safeyaw.cf.flash import flash

    if get_serials():  # pragma: no cover - a real radio is attached
        pytest.skip("a Crazyradio is attached")
    binary = tmp_path / "cf2.bin"
    binary.write_bytes(b"\0" * 1024)
    with pytest.raises(NoRadioError, match="no Crazyradio"):
        flash(binary, "radio://0/80/2M/E7E7E7E7E7", show_progress=False)
    with pytest.raises(UriError):
        flash(binary, "tcp://1.2.3.4")


@pytest.mark.filterwarnings("ignore:.*non-interactive.*:UserWarning")
def test_log_live_plot_runs_headless(tmp_path) -> None:
    """The --plot path with matplotlib's Agg backend (no window here): the figure gets
    the logged samples."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with FakeCrazyflie() as fake:
        rows = log_to_csv(fake.uri, tmp_path / "p.csv", ["syYaw.psiD", "syTime.us"], 10, 0.6, True)
    fig = plt.gcf()
    lines = [ax.lines[0] for ax in fig.axes]
    assert rows > 20 and len(lines) == 2
    assert all(len(line.get_xdata()) > 5 for line in lines)
    plt.close(fig)
