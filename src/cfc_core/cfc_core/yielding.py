"""
The leader yields to obstacles on its path: it slows to stop short of them, waits, goes on.

The leader is not repelled (`cfc_core.obstacles`): its waypoints are the user's route.
An obstacle that appears on that route while it drives (published live on
``/obstacles``) is met by stopping instead. The law, on the leader's path (SPEC-style):

- The path is *blocked* at arc length ``s_b``, the first sample (every ``spacing``
  metres, from the leader's own arc length on) where the leader's body, placed on the
  path there (rear-axle centre on it, heading along it), comes nearer than ``margin`` to
  an obstacle (`cfc_core.obstacles.body_clearance`). The leader stops at
  ``s_stop = s_b - spacing``, the last sample known clear.
- Its desired speed is capped by the speed from which it stops at ``s_stop`` at the
  yield deceleration ``a_y``: ``V_y = sqrt(2 a_y max(s_stop - s, 0))``, with the feed-
  forward acceleration ``-a_y`` while the cap binds.
- It brakes at full force while the distance it needs at full force (with its
  friction, one control period of latency included: `braking_distance`) is not short
  of ``s_stop - s``, and holds at rest once the cap is 0: it *waits*.
- Once the obstacle is gone or moved, the cap rises from the last desired speed at the
  profile's acceleration ``a_max`` (the vehicle starts again as from rest), until the
  speed profile's own speed is below it again: then the leader drives as it did.

Without an obstacle near its path nothing changes: the leader's commands are those of
the profile alone (bit for bit). An obstacle that appears within the full-force braking
distance cannot be avoided by stopping; the leader then brakes at full force.
"""

import bisect
from dataclasses import dataclass, field
import math
from typing import NamedTuple

from .body import reach as body_reach
from .obstacles import body_clearance
from .parameters import check_ranges, described


@dataclass(frozen=True)
class YieldParameters:
    """Margin, deceleration and sampling of the yield law (module docstring)."""

    margin: float = field(default=0.5, metadata=described(
        'Body clearance the leader keeps from an obstacle on its path [m].', 0.0, 100.0))
    deceleration: float = field(default=0.3, metadata=described(
        'a_y: deceleration of the slow-down toward the stop [m/s^2].', 1e-3, 100.0))
    spacing: float = field(default=0.1, metadata=described(
        'Arc-length step of the path samples the blocks are found on [m].', 1e-3, 10.0))

    def __post_init__(self):
        check_ranges(self)


def braking_distance(speed, vehicle, latency=0.0):
    """
    Return the distance [m] ``vehicle`` needs to stop from ``speed`` at full braking force.

    m dV/dt = -f_max - k_d m V (`cfc_core.model`): with a = f_max / m and k = k_d,
    s = (V - (a / k) ln(1 + k V / a)) / k, and V^2 / (2 a) without friction. ``latency``
    [s]: the time before the brake acts, driven at ``speed``.
    """
    if speed <= 0.0:
        return 0.0
    a = vehicle.max_throttle_force / vehicle.mass
    k = vehicle.friction_coefficient
    if k * speed < 1e-6 * a:
        distance = speed * speed / (2.0 * a)
    else:
        distance = (speed - (a / k) * math.log1p(k * speed / a)) / k
    return distance + speed * latency


class YieldCommand(NamedTuple):
    """What the yield law makes of the profile's speed at one step."""

    desired_speed: float  # [m/s]
    desired_acceleration: float  # [m/s^2]
    brake: bool  # brake at full force (or hold at rest)
    blocked_by: int  # the obstacle the leader slows or waits for (its index), else -1
    stop_distance: float  # s_stop - s [m] of the first block ahead; inf for none


class PathYield:
    """
    The yield law's state on one path: the blocks of the current obstacles, the ramp.

    Parameters
    ----------
    path : cfc_core.path.Path
        The leader's path.
    vehicle : cfc_core.parameters.VehicleParameters
        The leader's vehicle (its body, its braking).
    parameters : YieldParameters

    """

    def __init__(self, path, vehicle, parameters=None):
        self.parameters = parameters or YieldParameters()
        self.vehicle = vehicle
        s, x, y, heading, _ = path.sample_uniform(self.parameters.spacing)
        self._samples = (s.tolist(), x.tolist(), y.tolist(), heading.tolist())
        self.blocks = []  # sorted (arc length, obstacle index) of the blocked samples
        self._arcs = []
        self.ramp = None  # [m/s] the released cap while it is still below the profile

    def set_obstacles(self, obstacles):
        """Find the samples of the path ``obstacles`` block, from the next update on."""
        s, xs, ys, headings = self._samples
        margin = self.parameters.margin
        reach = body_reach(self.vehicle) + margin
        blocks = {}
        for index, obstacle in enumerate(obstacles):
            for i, (x, y) in enumerate(zip(xs, ys)):
                if math.hypot(obstacle.x - x, obstacle.y - y) - obstacle.radius >= reach:
                    continue  # too far for any body point
                if i not in blocks and body_clearance(
                        x, y, headings[i], self.vehicle, obstacle)[0] < margin:
                    blocks[i] = index
        self.blocks = sorted((s[i], index) for i, index in blocks.items())
        self._arcs = [arc for arc, _ in self.blocks]

    def first_block(self, arc_length):
        """Return (s_b, obstacle index) of the first block at or after ``arc_length``."""
        spacing = self.parameters.spacing
        i = bisect.bisect_left(self._arcs, arc_length - spacing)
        return self.blocks[i] if i < len(self.blocks) else (math.inf, -1)

    def limit(self, arc_length, speed, desired_speed, desired_acceleration, dt, max_acceleration):
        """
        Return the `YieldCommand` for the leader at ``arc_length`` driving at ``speed``.

        ``desired_speed`` and ``desired_acceleration`` are the profile's; ``dt`` [s] the
        control period; ``max_acceleration`` [m/s^2] the profile's, the ramp's rate.
        """
        if not self.blocks and self.ramp is None:  # nothing to yield to: the profile's
            return YieldCommand(desired_speed, desired_acceleration, False, -1, math.inf)
        blocked_at, index = self.first_block(arc_length)
        stop_distance = blocked_at - self.parameters.spacing - arc_length
        cap, cap_acceleration = math.inf, 0.0
        if index >= 0:
            cap = math.sqrt(2.0 * self.parameters.deceleration * max(stop_distance, 0.0))
            cap_acceleration = -self.parameters.deceleration
        if self.ramp is not None:
            ramp = self.ramp + max_acceleration * dt
            if ramp < cap:
                cap, cap_acceleration = ramp, max_acceleration
        if cap >= desired_speed:
            self.ramp = None
            return YieldCommand(desired_speed, desired_acceleration, False, -1, stop_distance)
        self.ramp = cap
        yielding = index >= 0 and cap_acceleration < 0.0  # the stop's cap binds
        brake = cap == 0.0 or (yielding and braking_distance(
            speed, self.vehicle, dt) >= stop_distance)
        return YieldCommand(cap, cap_acceleration, brake, index if yielding else -1,
                            stop_distance)
