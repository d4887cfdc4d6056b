"""Conversions between ROS message fields and the plain numbers the math modules use."""

import math


def yaw_to_quaternion(yaw):
    """Return (x, y, z, w) of a rotation by ``yaw`` [rad] about z."""
    return 0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0)


def quaternion_to_yaw(x, y, z, w):
    """Return the rotation about z [rad] of a quaternion (its yaw, ZYX convention)."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def stamp_to_seconds(stamp):
    """Return a builtin_interfaces/Time as float seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


def _planar(stamp, pose):
    q = pose.orientation
    return (stamp_to_seconds(stamp), pose.position.x, pose.position.y,
            quaternion_to_yaw(q.x, q.y, q.z, q.w))


def planar_pose(pose_stamped):
    """Return (t [s], x [m], y [m], yaw [rad]) of a geometry_msgs/PoseStamped."""
    return _planar(pose_stamped.header.stamp, pose_stamped.pose)


def planar_odometry(odometry):
    """Return (t [s], x [m], y [m], yaw [rad], forward speed [m/s]) of a nav_msgs/Odometry."""
    return (*_planar(odometry.header.stamp, odometry.pose.pose),
            odometry.twist.twist.linear.x)
