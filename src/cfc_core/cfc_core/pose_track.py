"""
The latest state of one vehicle as seen by another: pose and measured velocity.

Every vehicle publishes its pose and its speed (odometry) in one message. In this
front-steered model the rear axle, the pose's point, moves along the heading, so its
velocity is the speed along the heading: measured, not estimated by differencing poses.
States of different vehicles arrive with slightly different stamps in real time;
`PoseTrack` moves a position a little way, forward or back along that velocity, to the
instant a controller needs, so an edge is measured between positions of the same time.

In lockstep a neighbour may already have sent its state of the next step while a
follower still computes the current one (the clock waits for the monitor, not for the
followers); so a track also keeps the state before its latest, and `at` gives the one
of an exact instant.
"""

import math

# Move a position at most this far in time [s], forward or back.
MAX_EXTRAPOLATION = 0.1
# A coordinate beyond this [m] is not a vehicle but a broken or hostile message.
MAX_COORDINATE = 1e6


def plausible_coordinate(value):
    """Return whether ``value`` [m] is finite and within MAX_COORDINATE of the origin."""
    return math.isfinite(value) and abs(value) <= MAX_COORDINATE


class PoseTrack:
    """
    Position [m], heading [rad] and velocity [m/s] of one vehicle, world frame.

    Positions and velocities are (x, y) pairs of floats.
    """

    def __init__(self):
        self.stamp = None  # [s] of the latest pose
        self.position = None
        self.heading = None
        self.velocity = (0.0, 0.0)
        self.earlier = None  # (stamp, position, heading, velocity) before the latest

    @property
    def known(self) -> bool:
        return self.stamp is not None

    def update(self, stamp, x, y, heading, speed):
        """
        Take a new state (stamp [s], x [m], y [m], heading [rad], speed [m/s]).

        Returns False, and changes nothing, for a state with a non-finite value or a
        coordinate beyond MAX_COORDINATE. An older stamp than the latest (a repeat)
        replaces the state but not the stamp.
        """
        if not (math.isfinite(stamp) and plausible_coordinate(x) and plausible_coordinate(y)
                and math.isfinite(heading) and math.isfinite(speed)):
            return False
        if self.stamp is not None and stamp > self.stamp:
            self.earlier = (self.stamp, self.position, self.heading, self.velocity)
        self.position = (float(x), float(y))
        self.heading = heading
        self.velocity = (speed * math.cos(heading), speed * math.sin(heading))
        if self.stamp is None or stamp > self.stamp:
            self.stamp = stamp
        return True

    def at(self, stamp):
        """Return (position, heading, velocity) of the state of instant ``stamp``, or None."""
        if stamp == self.stamp:
            return self.position, self.heading, self.velocity
        earlier = self.earlier
        if earlier is not None and earlier[0] == stamp:
            return earlier[1:]
        return None

    def position_at(self, stamp):
        """
        Return the position moved along the velocity to ``stamp`` [s].

        Forward for an older pose, back for a newer one, by at most MAX_EXTRAPOLATION,
        so positions of different sources are compared at one instant.
        """
        shift = min(max(stamp - self.stamp, -MAX_EXTRAPOLATION), MAX_EXTRAPOLATION)
        if shift == 0.0:
            return self.position
        return (self.position[0] + self.velocity[0] * shift,
                self.position[1] + self.velocity[1] * shift)
