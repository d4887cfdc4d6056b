"""
The latest pose of one vehicle as seen by another, with its velocity estimated.

Poses of different vehicles arrive with slightly different stamps; `PoseTrack` estimates
each vehicle's velocity from its own consecutive poses (so stamps of one source are
always compared with each other) and moves its position a little way, forward or back,
to the instant a controller needs, so an edge is measured between positions of the same
time.
"""

import math

# Move a position at most this far in time [s], forward or back.
MAX_EXTRAPOLATION = 0.1
# A coordinate beyond this [m] is not a vehicle but a broken or hostile message.
MAX_COORDINATE = 1e6


class PoseTrack:
    """
    Position [m], heading [rad] and estimated velocity [m/s] of one vehicle, world frame.

    Positions and velocities are (x, y) pairs of floats.
    """

    def __init__(self):
        self.stamp = None  # [s] of the latest pose
        self.position = None
        self.heading = None
        self.velocity = (0.0, 0.0)

    @property
    def known(self):
        return self.stamp is not None

    def update(self, stamp, x, y, heading):
        """
        Take a new pose (stamp [s], x [m], y [m], heading [rad]).

        Returns False, and changes nothing, for a pose with a non-finite value or a
        coordinate beyond MAX_COORDINATE.
        """
        if not (math.isfinite(stamp) and math.isfinite(x) and math.isfinite(y)
                and math.isfinite(heading)) or abs(x) > MAX_COORDINATE \
                or abs(y) > MAX_COORDINATE:
            return False
        position = (float(x), float(y))
        if self.stamp is not None:
            dt = stamp - self.stamp
            if dt <= 0.0:
                # Same or older stamp (a repeat): take the pose, keep the velocity.
                self.position, self.heading = position, heading
                return True
            self.velocity = ((position[0] - self.position[0]) / dt,
                             (position[1] - self.position[1]) / dt)
        self.stamp, self.position, self.heading = stamp, position, heading
        return True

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
