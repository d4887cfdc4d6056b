"""Planar rotations as ROS messages carry them (quaternions about z), free of ROS."""

import math


def yaw_to_quaternion(yaw):
    """Return (x, y, z, w) of a rotation by ``yaw`` [rad] about z."""
    return 0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0)


def quaternion_to_yaw(x, y, z, w):
    """Return the rotation about z [rad] of a quaternion (its yaw, ZYX convention)."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def transmitted_yaw(yaw):
    """
    Return ``yaw`` [rad] as a receiver decodes it from a pose's quaternion.

    The round trip may change the last bits; the direct engine passes headings through
    it so that its cores see exactly what the nodes see.
    """
    return quaternion_to_yaw(*yaw_to_quaternion(yaw))
