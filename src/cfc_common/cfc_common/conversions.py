"""Conversions between ROS message fields and the plain numbers the cores use."""

from cfc_core.formation import build_formation
from cfc_core.geometry import quaternion_to_yaw, yaw_to_quaternion
from cfc_core.obstacles import Obstacle
from cfc_core.timebase import seconds
import yaml

__all__ = ['change_of', 'obstacles_of', 'odometry_of', 'quaternion_to_yaw', 'stamp_to_ns',
           'stamp_to_seconds', 'yaw_to_quaternion']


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


def obstacles_of(message):
    """Return the `cfc_core.obstacles.Obstacle` discs of a cfc_msgs/ObstacleArray."""
    return tuple(Obstacle(float(o.center.x), float(o.center.y), float(o.radius))
                 for o in message.obstacles)


def change_of(message, source):
    """
    Return (target Formation, start [s], transition [s]) of a cfc_msgs/FormationChange.

    The start is the stamp's nanoseconds in seconds, as the cores count time. Raises
    ValueError (one line, starting with ``source``) when its document is not a formation.
    """
    try:
        document = yaml.safe_load(message.document)
    except yaml.YAMLError as error:
        raise ValueError(f'{source}: not YAML ({error})'.replace('\n', ' ')) from None
    return (build_formation(document, source=source),
            seconds(stamp_to_ns(message.header.stamp)), float(message.transition_time))
