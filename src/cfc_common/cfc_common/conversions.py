"""Conversions between ROS message fields and the plain numbers the cores use."""

from cfc_core.geometry import quaternion_to_yaw, yaw_to_quaternion

__all__ = ['odometry_of', 'quaternion_to_yaw', 'stamp_to_ns', 'stamp_to_seconds',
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
