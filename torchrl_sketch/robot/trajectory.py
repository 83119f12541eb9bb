"""The joint path of a sketch timed within the arm's speed and acceleration limits, as a controller takes it.

Each path segment (IK solution ``k`` to ``k + 1``) is a straight line in joint space, travelled
rest to rest with a trapezoidal (or, when short, triangular) speed profile on the path parameter
``s`` in ``[0, 1]``: every joint moves ``q_k + s(t) (q_{k+1} - q_k)``, so all joints start and stop
together and the tip follows the segment the IK planned. The profile's peak speed and acceleration
are the largest that keep every joint within its speed and acceleration limit, and the tip within
the segment's Cartesian speed cap (``draw_speed`` on the board, ``travel_speed`` in the air).
Stopping at every path point costs little here: a point is one agent move (a few millimetres) and
the drawing speed caps are far below what the joints could do, while it keeps corners sharp, which
a spline through the points (``toppra``'s) would round off.

Between two knots of a profile the acceleration is constant, so the positions are quadratic in time:
:meth:`JointTrajectory.to_ros` lists the knots with positions and velocities, which a controller's
cubic interpolation (ROS 2 ``joint_trajectory_controller`` with positions and velocities) reproduces
exactly, and :meth:`JointTrajectory.sample` evaluates the same curve at any time (the SAPIEN scene
drives its PD targets with it).
"""

from __future__ import annotations

import itertools
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass(frozen=True)
class JointTrajectory:
    """Piecewise-quadratic joint trajectory through knots.

    ``times`` ``[K]`` s (from 0), ``positions`` ``[K, dof]`` rad, ``velocities`` ``[K, dof]`` rad/s,
    ``accelerations`` ``[K - 1, dof]`` rad/s^2 (constant between knot ``i`` and ``i + 1``);
    ``segments`` ``[K - 1]`` the path segment each interval belongs to (segment ``k`` runs from path
    point ``k`` to ``k + 1`` of ``path_points``); ``joint_names``.
    """

    joint_names: tuple[str, ...]
    path_points: int
    times: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray
    segments: np.ndarray

    @property
    def duration(self) -> float:
        return float(self.times[-1])

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions, velocities ``[T, dof]`` and path segment ``[T]`` at times ``t`` (held after the end)."""
        t = np.clip(np.asarray(t, np.float64), 0.0, self.duration)
        interval = np.clip(np.searchsorted(self.times, t, side="right") - 1, 0, len(self.times) - 2)
        dt = (t - self.times[interval])[:, None]
        acceleration = self.accelerations[interval]
        velocity = self.velocities[interval] + acceleration * dt
        position = self.positions[interval] + self.velocities[interval] * dt + 0.5 * acceleration * dt**2
        return position, velocity, self.segments[interval]

    def to_ros(self) -> dict:
        """The layout of ROS 2 ``trajectory_msgs/JointTrajectory`` (``joint_names``, ``points``)."""
        points = []
        for time, position, velocity in zip(self.times, self.positions, self.velocities):
            sec = int(math.floor(time))
            points.append({
                "positions": position.tolist(),
                "velocities": velocity.tolist(),
                "accelerations": [],
                "effort": [],
                "time_from_start": {"sec": sec, "nanosec": int(round((time - sec) * 1e9)) % 1_000_000_000},
            })
        return {"header": {"frame_id": ""}, "joint_names": list(self.joint_names), "points": points}

    def write_json(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_ros()))

    @classmethod
    def from_ros(cls, message: dict) -> JointTrajectory:
        """The trajectory of a :meth:`to_ros` message (a ``trajectory.json``), to sample or replay.

        Between two points the acceleration is the change of velocity over the interval, which
        makes the curve the same piecewise-quadratic one; path segments are not recorded there
        (every interval is numbered as its own).
        """
        points = message["points"]
        times = np.asarray([time_from_start(point) for point in points])
        positions = np.asarray([point["positions"] for point in points], np.float64)
        velocities = np.asarray([point["velocities"] for point in points], np.float64)
        steps = np.diff(times)[:, None]
        accelerations = np.where(steps > 0, np.diff(velocities, axis=0) / np.where(steps > 0, steps, 1.0), 0.0)
        return cls(tuple(message["joint_names"]), len(points), times, positions, velocities, accelerations,
                   np.arange(len(points) - 1))


def time_from_start(point: dict) -> float:
    """Seconds of a ROS ``time_from_start`` ``{sec, nanosec}``."""
    stamp = point["time_from_start"]
    return stamp["sec"] + stamp["nanosec"] * 1e-9


def rest_to_rest(
    q: np.ndarray, max_speed: np.ndarray, max_acceleration: np.ndarray, min_durations: np.ndarray | None = None,
    joint_names: tuple[str, ...] = (),
) -> JointTrajectory:
    """Time every segment of the joint path ``q`` ``[N, dof]`` with the fastest synchronised trapezoid.

    ``max_speed`` / ``max_acceleration`` ``[dof]`` are the joint limits (rad/s, rad/s^2);
    ``min_durations[k]`` the least time segment ``k`` may take at constant speed (a Cartesian cap:
    its length over the allowed tip speed), which bounds the profile's peak speed to
    ``1 / min_durations[k]``. Segments with no joint motion take no time.
    """
    q = np.asarray(q, np.float64)
    max_speed, max_acceleration = np.asarray(max_speed, np.float64), np.asarray(max_acceleration, np.float64)
    if min_durations is None:
        min_durations = np.zeros(len(q) - 1)
    times, positions, velocities, accelerations, segments = [0.0], [q[0]], [np.zeros(q.shape[1])], [], []
    for k, (start, end) in enumerate(itertools.pairwise(q)):
        delta = end - start
        moving = np.abs(delta) > 1e-12
        if not moving.any():
            continue
        # limits on the path parameter s: joint speed and the Cartesian cap; joint acceleration
        peak = float(np.min(max_speed[moving] / np.abs(delta[moving])))
        if min_durations[k] > 0:
            peak = min(peak, 1.0 / float(min_durations[k]))
        accel = float(np.min(max_acceleration[moving] / np.abs(delta[moving])))
        ramp = peak / accel
        if peak * ramp >= 1.0:  # too short to reach the peak: triangle
            ramp = math.sqrt(1.0 / accel)
            peak, cruise = accel * ramp, 0.0
        else:
            cruise = (1.0 - peak * ramp) / peak
        t0 = times[-1]
        knots = [(ramp, peak * ramp / 2, peak, accel)]
        if cruise > 0:
            knots.append((ramp + cruise, peak * ramp / 2 + peak * cruise, peak, 0.0))
        knots.append((2 * ramp + cruise, 1.0, 0.0, -accel))
        for t, s, speed, _ in knots:
            times.append(t0 + t)
            positions.append(end if s == 1.0 else start + s * delta)
            velocities.append(speed * delta)
        for *_, s_acceleration in knots:
            accelerations.append(s_acceleration * delta)
            segments.append(k)
    if len(times) == 1:  # nothing moves: one interval of zero length holding the start
        times.append(0.0)
        positions.append(q[0])
        velocities.append(np.zeros(q.shape[1]))
        accelerations.append(np.zeros(q.shape[1]))
        segments.append(0)
    return JointTrajectory(tuple(joint_names), len(q), np.asarray(times), np.asarray(positions), np.asarray(velocities),
                           np.asarray(accelerations), np.asarray(segments, np.int64))
