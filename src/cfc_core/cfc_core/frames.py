"""
The vehicles' frames as REP-105 names them, free of ROS: map -> <v>/odom -> <v>/base_link.

Each vehicle's odometry is expressed in its own odom frame ``<v>/odom``: continuous, with
its origin at the vehicle's start. The transform map -> ``<v>/odom`` goes out once on
``/tf_static`` (its owner: the vehicle's simulator, or a localiser that takes it over),
and whoever needs a map pose composes the two (`Frame.to_parent`). Odometry in ``map``
itself (bags recorded before the odom frames, a driver that localises on its own) needs
no transform.

`Frame` is one planar transform, parent -> child: the child's origin and heading in the
parent. Its two directions work on floats and on numpy arrays alike, with the same
operations in the same order, so the nodes (one pose at a time) and the bag analysis
(whole series) compute the same map poses. `FrameChain` is what a node knows of the
transforms from ``map``, and holds the poses that arrive before their transform does
(a lockstep step waits for them; nothing is lost).
"""

from collections import deque
import math

import numpy as np

from .geometry import transmitted_yaw

MAP_FRAME = 'map'
TAU = 2.0 * math.pi
HOLD = 1000  # poses held per frame while its transform is unknown; beyond, the oldest go


def wrap_angle(angle):
    """Return ``angle`` [rad] wrapped to [-pi, pi] (floats or numpy arrays, same bits)."""
    turns = angle / TAU
    # Both round half to even: the same whole turns, so the same bits.
    return angle - TAU * (round(turns) if isinstance(turns, float) else np.round(turns))


class Frame:
    """
    A planar transform parent -> child: the child's origin (x, y) [m] and heading [rad].

    A vehicle's odom frame is `start_frame` of its start pose: the one a reader of
    ``/tf_static`` decodes from the transform's quaternion.
    """

    __slots__ = ('x', 'y', 'yaw', '_c', '_s')

    def __init__(self, x, y, yaw):
        self.x, self.y = float(x), float(y)
        self.yaw = float(yaw)
        self._c, self._s = math.cos(self.yaw), math.sin(self.yaw)

    def __repr__(self):
        return f'Frame({self.x!r}, {self.y!r}, {self.yaw!r})'

    def __eq__(self, other):
        return isinstance(other, Frame) and (self.x, self.y, self.yaw) == (
            other.x, other.y, other.yaw)

    def __hash__(self):
        return hash((self.x, self.y, self.yaw))

    def to_parent(self, x, y, yaw):
        """Return the pose (x, y, yaw) given in the child frame in the parent frame."""
        c, s = self._c, self._s
        return self.x + (c * x - s * y), self.y + (s * x + c * y), wrap_angle(self.yaw + yaw)

    def from_parent(self, x, y, yaw):
        """Return the pose (x, y, yaw) given in the parent frame in the child frame."""
        c, s = self._c, self._s
        dx, dy = x - self.x, y - self.y
        return c * dx + s * dy, c * dy - s * dx, wrap_angle(yaw - self.yaw)

    def transmitted(self, x, y, yaw):
        """
        Return the parent-frame pose a reader composes from its child-frame odometry.

        The round trip of a vehicle's map pose through its odometry (in this frame, the
        heading as a quaternion) and a reader's composition: the direct engine hands
        its cores exactly what the nodes compute.
        """
        cx, cy, cyaw = self.from_parent(x, y, yaw)
        return self.to_parent(cx, cy, transmitted_yaw(cyaw))


IDENTITY = Frame(0.0, 0.0, 0.0)


def start_frame(x, y, yaw):
    """
    Return the odom frame of a vehicle that starts at (x, y, yaw): map -> ``<v>/odom``.

    Its heading is ``yaw`` as the quaternion of the static transform carries it, so the
    vehicle and every reader of ``/tf_static`` hold the same frame, to the bit.
    """
    return Frame(x, y, transmitted_yaw(float(yaw)))


class FrameChain:
    """
    The transforms from ``map`` a node knows, and the poses waiting for theirs.

    ``map`` itself is known (the identity). `take` takes map -> frame (from
    ``/tf_static``; a later one replaces it) and returns what was held for that frame,
    in the order it came; `hold` keeps an item (whatever the node needs to take the
    pose later) until then, at most ``limit`` per frame (the oldest go first, counted
    in ``dropped``).
    """

    def __init__(self, limit=HOLD):
        self.frames = {MAP_FRAME: IDENTITY}
        self.held = {}
        self.limit = limit
        self.dropped = 0

    def get(self, frame):
        """Return the `Frame` map -> ``frame``, None while it is not known."""
        return self.frames.get(frame)

    def take(self, frame, x, y, yaw):
        """Take map -> ``frame``; return the items held for it, oldest first."""
        self.frames[frame] = Frame(x, y, yaw)
        return list(self.held.pop(frame, ()))

    def hold(self, frame, item):
        """Keep ``item`` until map -> ``frame`` is known; return True for a frame's first."""
        queue = self.held.get(frame)
        first = queue is None
        if first:
            queue = self.held[frame] = deque()
        if len(queue) >= self.limit:
            queue.popleft()
            self.dropped += 1
        queue.append(item)
        return first
