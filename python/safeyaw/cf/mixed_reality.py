"""``safeyaw obstacles``: virtual obstacles for a real Crazyflie (mixed reality).

The host moves the obstacles of a scenario (:mod:`safeyaw.sim.obstacles`, flight
``--flight`` of its seeded study), reads the Crazyflie's pose from its estimator logs
(``stateEstimate.x/y/z/yaw``, 10 ms), decides at the scenario camera's frame rate
which obstacles the body-fixed camera would see with the simulator's own rule
(:class:`safeyaw.sim.camera.Camera`: whole disc inside the FOV wedge and the range),
and streams those detections over the app channel (:mod:`safeyaw.cf.protocol`). The
app tracks them like AprilTag detections, so the Crazyflie dodges obstacles that
cannot hurt it. Scenario and Crazyflie share one world frame (the positioning
system's); obstacle time starts when streaming starts.

The stream starts with RESET (fresh tracks and sequence numbers) and ends with CLEAR.
Detections carry the position only (the app's alpha-beta filter estimates the
velocity, as in the simulator) unless ``send_velocity``; their age is the time from
the frame to the sending.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field
from typing import Any

from safeyaw.cf import protocol as P  # noqa: N812
from safeyaw.cf.link import AppChannel, CfError
from safeyaw.cf.names import POSE_LOGS, full_name

__all__ = ["StreamStats", "stream_obstacles"]


@dataclass
class StreamStats:
    """What one stream did: frames taken, frames skipped for want of a pose,
    detections sent per obstacle id, ACK statuses (status -> count) and the ACKs'
    last track count."""

    frames: int = 0
    frames_without_pose: int = 0
    sent: dict[int, int] = field(default_factory=dict)
    ack_status: dict[int, int] = field(default_factory=dict)
    track_count: int = 0
    pose_samples: int = 0

    @property
    def detections(self) -> int:
        """Detections sent."""
        return sum(self.sent.values())


class _Pose:
    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.value: tuple[list[float], float] | None = None  # (x, y, z) m, yaw rad
        self.samples = 0

    def update(self, _ts: int, data: dict[str, Any], _conf: Any) -> None:
        x, y, z, yaw = (data[full_name(e)] for e in POSE_LOGS)
        with self.lock:
            self.value = ([x, y, z], math.radians(yaw))
            self.samples += 1

    def get(self) -> tuple[list[float], float] | None:
        with self.lock:
            return self.value


def stream_obstacles(
    cf: Any,
    scenario: Any,
    obstacles: Any,
    duration_s: float,
    send_velocity: bool = False,
) -> StreamStats:
    """Stream the detections of ``obstacles`` (an :class:`~safeyaw.sim.obstacles.ObstacleSet`)
    as ``scenario``'s camera on the Crazyflie ``cf`` (connected, app checked) would see
    them, for ``duration_s`` seconds."""
    if not (math.isfinite(duration_s) and duration_s > 0):
        raise ValueError(f"duration_s must be > 0 s, got {duration_s!r}")
    from cflib.crazyflie.log import LogConfig

    for e in POSE_LOGS:
        if cf.log.toc.get_element(e.group, e.name) is None:
            raise CfError(f"{full_name(e)} is not in the log TOC: no pose to decide visibility")
    camera = scenario.camera.camera()
    pose = _Pose()
    conf = LogConfig("safeyawPose", 10)
    for e in POSE_LOGS:
        conf.add_variable(full_name(e))
    conf.data_received_cb.add_callback(pose.update)
    cf.log.add_config(conf)
    conf.start()
    channel = AppChannel(cf)
    stats = StreamStats()
    try:
        channel.send(P.Reset)
        t0 = time.monotonic()
        frame = 0
        while True:
            t_frame = frame / camera.frame_rate_hz
            if t_frame > duration_s:
                break
            time.sleep(max(0.0, t0 + t_frame - time.monotonic()))
            frame += 1
            stats.frames += 1
            current = pose.get()
            if current is None:
                stats.frames_without_pose += 1
                continue
            position, yaw = current
            truth = obstacles.positions(t_frame)
            for det in camera.detect(t_frame, position, yaw, truth, obstacles.radius_m):
                i = det.obstacle_id
                velocity = None
                if send_velocity:
                    velocity = tuple(float(v) for v in obstacles.velocities(t_frame)[i])
                age = min(max(time.monotonic() - t0 - t_frame, 0.0), 6.5)
                channel.send(
                    P.Detection,
                    id=i,
                    position_m=tuple(float(v) for v in det.position_m),
                    radius_m=float(obstacles.radius_m),
                    age_s=age,
                    velocity_m_s=velocity,
                )
                stats.sent[i] = stats.sent.get(i, 0) + 1
            _drain(channel, stats)
        time.sleep(0.05)
        _drain(channel, stats)
    finally:
        channel.send(P.Clear)
        conf.stop()
        channel.close()
        stats.pose_samples = pose.samples
    return stats


def _drain(channel: AppChannel, stats: StreamStats) -> None:
    while not channel.replies.empty():
        msg = channel.replies.get_nowait()
        if isinstance(msg, P.Ack):
            stats.ack_status[msg.status] = stats.ack_status.get(msg.status, 0) + 1
            stats.track_count = msg.track_count
