"""
Conversions between ROS message fields and the plain numbers the cores use.

What a node takes from the network is checked here, by the rules its core uses at
start: a message with a non-finite or out-of-range field raises ValueError (one line,
naming the topic and the field) and is dropped whole. `DroppedInputs` keeps the count
per topic for the node's /diagnostics; the node hands its core only what was decoded,
so the core keeps the last good value.
"""

import math

from cfc_core.formation import build_formation
from cfc_core.formation_change import check_timing
from cfc_core.geometry import quaternion_to_yaw, yaw_to_quaternion
from cfc_core.obstacles import obstacle
from cfc_core.pose_track import MAX_COORDINATE, plausible_coordinate
from cfc_core.timebase import seconds
import yaml

from .topics import OBSTACLES_TOPIC, TF_STATIC_TOPIC, TRANSITION_TOPIC, WORLD_FRAME

__all__ = ['change_of', 'checked_path', 'DroppedInputs', 'map_transforms_of', 'obstacles_of',
           'odometry_of', 'quaternion_to_yaw', 'stamp_to_ns', 'stamp_to_seconds',
           'yaw_to_quaternion']


def stamp_to_seconds(stamp):
    """Return a builtin_interfaces/Time as float seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


def stamp_to_ns(stamp):
    """Return a builtin_interfaces/Time as integer nanoseconds."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def odometry_of(odometry):
    """Return (t [ns], x [m], y [m], yaw [rad], forward speed [m/s]) of a nav_msgs/Odometry."""
    pose = odometry.pose.pose
    q = pose.orientation
    return (stamp_to_ns(odometry.header.stamp), pose.position.x, pose.position.y,
            quaternion_to_yaw(q.x, q.y, q.z, q.w), odometry.twist.twist.linear.x)


def map_transforms_of(message, source=TF_STATIC_TOPIC):
    """
    Return [(child frame, x [m], y [m], yaw [rad])] of a TFMessage's transforms from map.

    The transforms whose parent is ``map`` (a leading ``/`` aside, as tf2 reads a frame's
    name); the others are not the vehicles' odom frames and are left out. One with a
    translation that is not finite and within ``MAX_COORDINATE``, or a rotation that is
    not a finite, non-zero quaternion, refuses the whole message (ValueError, one line
    naming ``source`` and ``transforms[i]``).
    """
    frames = []
    for index, entry in enumerate(message.transforms, start=1):
        if entry.header.frame_id.lstrip('/') != WORLD_FRAME:
            continue
        t, q = entry.transform.translation, entry.transform.rotation
        norm = q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w
        if not (plausible_coordinate(t.x) and plausible_coordinate(t.y)
                and math.isfinite(norm) and norm > 0.0):
            raise ValueError(f'{source}: transforms[{index}] ({entry.child_frame_id}) is not '
                             f'a finite translation within +-{MAX_COORDINATE:g} m and a '
                             f'non-zero quaternion')
        frames.append((entry.child_frame_id.lstrip('/'), t.x, t.y,
                       quaternion_to_yaw(q.x, q.y, q.z, q.w)))
    return frames


def obstacles_of(message, source=OBSTACLES_TOPIC):
    """
    Return the `cfc_core.obstacles.Obstacle` discs of a cfc_msgs/ObstacleArray.

    Each is checked by the one rule of an obstacle (`cfc_core.obstacles.obstacle`, as at
    start). One bad obstacle refuses the whole message (ValueError, one line naming
    ``source`` and ``obstacles[i]``, counted from 1 as in a file): the obstacles held are
    kept, since a list without the bad one could hide a real obstacle.
    """
    return tuple(obstacle(o.center.x, o.center.y, o.radius, f'{source}: obstacles[{index}]')
                 for index, o in enumerate(message.obstacles, start=1))


def checked_path(points, source):
    """
    Return a path's [(x, y), ...] (`cfc_common.messages.path_points` of a nav_msgs/Path).

    Every point must be finite and within ``MAX_COORDINATE`` of the origin, as a
    vehicle's state (`cfc_core.pose_track.plausible_coordinate`); else ValueError (one
    line naming ``source`` and ``poses[i]``).
    """
    for index, point in enumerate(points, start=1):
        if not all(plausible_coordinate(value) for value in point):
            raise ValueError(f'{source}: poses[{index}] ({point[0]!r}, {point[1]!r}) is not '
                             f'a finite point within +-{MAX_COORDINATE:g} m')
    return points


def change_of(message, source=TRANSITION_TOPIC):
    """
    Return (target Formation, start [s], transition [s]) of a cfc_msgs/FormationChange.

    The start is the stamp's nanoseconds in seconds, as the cores count time. Raises
    ValueError (one line, starting with ``source``) when its document is not a formation
    or its timing is bad (`cfc_core.formation_change.check_timing`, the schedule's rule).
    """
    try:
        document = yaml.safe_load(message.document)
    except yaml.YAMLError as error:
        raise ValueError(f'{source}: not YAML ({error})'.replace('\n', ' ')) from None
    target = build_formation(document, source=source)
    try:
        start, duration = check_timing(seconds(stamp_to_ns(message.header.stamp)),
                                       message.transition_time)
    except ValueError as error:
        raise ValueError(f'{source}: {error}') from None
    return target, start, duration


class DroppedInputs:
    """
    The messages a node dropped for a bad field, counted per topic, for /diagnostics.

    ``take(topic, decode, message, ...)`` returns ``decode(message, ...)``, or None when
    it raises ValueError: then the message is dropped and counted on ``topic``, with its
    reason, and the caller keeps the value it had (none of the decoders returns None).
    """

    def __init__(self):
        self.counts = {}  # topic -> messages dropped
        self.reasons = {}  # topic -> why the last one was

    def take(self, topic, decode, *args):
        """Return the decoded message, or None after counting it dropped on ``topic``."""
        try:
            return decode(*args)
        except ValueError as error:
            self.drop(topic, str(error))
            return None

    def drop(self, topic, reason):
        """Count one message of ``topic`` dropped, for ``reason`` (one line)."""
        self.counts[topic] = self.counts.get(topic, 0) + 1
        self.reasons[topic] = reason

    @property
    def total(self):
        """Return the messages dropped on every topic."""
        return sum(self.counts.values())

    def line(self, topic):
        """Return the log line of a message just dropped on ``topic``."""
        return f'dropped a message: {self.reasons[topic]} ({self.counts[topic]} so far)'

    def values(self):
        """Return the key values of /diagnostics: the count per topic (empty: none)."""
        return {'dropped messages': ', '.join(
            f'{topic}: {count}' for topic, count in sorted(self.counts.items()))}

    def warning(self):
        """Return the WARN message naming every topic with drops (None: none dropped)."""
        if not self.counts:
            return None
        parts = [f'{count} on {topic} ({self.reasons[topic]})'
                 for topic, count in sorted(self.counts.items())]
        return f'dropped bad messages, keeping the last good values: {"; ".join(parts)}'
