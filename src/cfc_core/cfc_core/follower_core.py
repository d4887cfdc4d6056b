"""
The step law of one follower, free of ROS: neighbours' poses in, a command out.

`FollowerCore` keeps the latest pose of the follower itself, of its neighbours and of
the leader (`cfc_core.pose_track.PoseTrack`, which drops non-finite or implausible
poses and counts them) and, at each of its own states (`update`), computes the
formation forces (`cfc_core.forces`) and turns them into throttle and steering
(`cfc_core.controller.FollowerController`):

- *readiness*: `ready(t)` says whether every watched pose of instant ``t`` is in (the
  lockstep gate, and the direct engine's order);
- *staleness*: with ``now`` given (real time), a watched vehicle whose pose was last
  received more than ``stale_timeout`` before ``now`` (or never) makes the follower brake
  to rest; without ``now`` (lockstep, direct engine) inputs are gated and never stale;
- *velocities*: the own velocity is the measured speed along the heading; a neighbour's
  is its `PoseTrack` estimate;
- *non-finite fallback*: a non-finite control output resets the controller and brakes.
"""

import math
from typing import NamedTuple, Optional

from .controller import FollowerController
from .forces import follower_forces, FollowerForces
from .pose_track import PoseTrack
from .timebase import NS_PER_S, seconds

# A neighbour pose older than this [s] makes the follower brake. It is judged at each
# control step (10 ms), so the follower brakes before a pose is 0.5 s old: a dead
# neighbour is detected within 0.5 s.
STALE_TIMEOUT = 0.45


class FollowerStep(NamedTuple):
    """One control step of a follower: its command and, when it follows, its forces."""

    t_ns: int
    throttle_force: float
    steering_angle: float
    # None when braking (stale inputs or a non-finite output).
    forces: Optional[FollowerForces]
    desired_speed: float
    desired_heading: float
    dropped_poses: int
    stale: tuple  # names whose poses are stale (empty when following)
    stale_before: Optional[tuple]  # the same at the previous step; None before the first
    non_finite: bool  # the control output was not finite: braking


def staleness_message(before, stale, stale_timeout):
    """Return (level, text) to log when the stale set changes from ``before``, else None."""
    if before is not None and tuple(before) == tuple(stale):
        return None
    if stale and before is None:
        return 'info', f'waiting for poses of {", ".join(stale)}: holding at rest'
    if stale:
        return 'warning', (f'no pose from {", ".join(stale)} for over {stale_timeout:g} s: '
                           f'braking to rest')
    if before is None:
        return 'info', 'poses of every neighbour received: following'
    return 'info', f'poses from {", ".join(before)} again: following'


class FollowerCore:
    """
    One follower of a formation: its pose tracks, staleness, controller.

    Parameters
    ----------
    formation : cfc_core.formation.Formation
        The formation; ``name`` must be one of its followers.
    name : str
        The follower.
    vehicle : cfc_core.parameters.VehicleParameters
        Its vehicle.
    controller_gains, speed_gains
        As `FollowerController` takes them.
    damping : bool
        Whether the dampers act.
    stale_timeout : float
        [s], see the module docstring.

    """

    def __init__(self, formation, name, vehicle, controller_gains, speed_gains=None,
                 damping=True, stale_timeout=STALE_TIMEOUT):
        if name not in formation.followers:
            raise ValueError(f'{name or "(no namespace)"} is not a follower of formation '
                             f'{formation.name} (followers: {", ".join(formation.followers)})')
        self.formation = formation
        self.name = name
        self.vehicle = vehicle
        self.damping = bool(damping)
        self.stale_timeout = float(stale_timeout)
        self.controller = FollowerController(controller_gains, vehicle, speed_gains)
        self.leader = formation.leader
        self.watched = tuple(dict.fromkeys(formation.neighbours_of(name) + [self.leader]))
        self.tracks = {vehicle_name: PoseTrack() for vehicle_name in (name, *self.watched)}
        self.last_receipt = dict.fromkeys(self.watched)  # [ns]
        self.dropped_poses = 0
        self.stale = None  # the stale names at the last step; None before the first
        self.last_control_time = None  # [s]
        self.speed = 0.0

    def take_pose(self, name, stamp_ns, x, y, yaw, receipt_ns=None):
        """
        Take a watched vehicle's pose at ``stamp_ns``; return False if it was dropped.

        ``receipt_ns`` is when it arrived, for staleness (real time only).
        """
        if not self.tracks[name].update(seconds(stamp_ns), x, y, yaw):
            self.dropped_poses += 1
            return False
        if receipt_ns is not None and name in self.last_receipt:
            self.last_receipt[name] = int(receipt_ns)
        return True

    def take_own_state(self, stamp_ns, x, y, yaw, speed):
        """Take the follower's own pose and speed [m/s]; return False if dropped."""
        if not math.isfinite(speed) or not self.take_pose(self.name, stamp_ns, x, y, yaw):
            return False
        self.speed = float(speed)
        return True

    def ready(self, t_ns):
        """Return whether every pose (own and watched) of instant ``t_ns`` is in."""
        t = seconds(t_ns)
        return all(track.known and track.stamp >= t for track in self.tracks.values())

    def stale_neighbours(self, now_ns):
        """Return the watched names not received within ``stale_timeout`` of ``now_ns``."""
        limit = self.stale_timeout * NS_PER_S
        return tuple(name for name, receipt in self.last_receipt.items()
                     if receipt is None or now_ns - receipt > limit)

    def update(self, t_ns, now_ns=None):
        """
        Return the `FollowerStep` at the own state's instant ``t_ns``.

        ``now_ns`` is the time staleness is judged at (real time); None judges none.
        """
        t = seconds(t_ns)
        stale = () if now_ns is None else self.stale_neighbours(now_ns)
        before, self.stale = self.stale, stale
        dt = 0.0 if self.last_control_time is None else max(t - self.last_control_time, 0.0)
        self.last_control_time = t
        brake = -self.vehicle.max_throttle_force
        if stale:
            return FollowerStep(int(t_ns), brake, 0.0, None, 0.0, 0.0, self.dropped_poses,
                                stale, before, False)

        own = self.tracks[self.name]
        positions = {name: track.position_at(t) for name, track in self.tracks.items()}
        velocities = {name: track.velocity for name, track in self.tracks.items()}
        # The own velocity is known exactly: the speed along the heading.
        velocities[self.name] = (self.speed * math.cos(own.heading),
                                 self.speed * math.sin(own.heading))
        leader_heading = self.tracks[self.leader].heading
        forces = follower_forces(self.formation, self.name, positions, velocities,
                                 leader_heading, damping=self.damping)
        output = self.controller.update(forces.resultant, own.heading, self.speed, dt)
        values = (output.throttle_force, output.steering_angle, output.desired_speed,
                  output.desired_heading, *forces.resultant)
        if not all(math.isfinite(value) for value in values):
            self.controller.reset()
            return FollowerStep(int(t_ns), brake, 0.0, None, 0.0, 0.0, self.dropped_poses,
                                stale, before, True)
        return FollowerStep(int(t_ns), float(output.throttle_force),
                            float(output.steering_angle), forces,
                            float(output.desired_speed), float(output.desired_heading),
                            self.dropped_poses, stale, before, False)
