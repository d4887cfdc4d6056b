"""
The vehicles' state message, nav_msgs/Odometry, written and read as CDR bytes.

Each vehicle publishes its odometry at every step, and four or five nodes take each one
(its controller, its neighbours' followers, the monitor, the recorder). rclpy builds and
serializes every field of it, the two covariance arrays of 36 doubles included, and
builds them all again for every subscriber: about 70 us of CPU per message and
subscriber here (`scripts/benchmark-messages`). The vehicles publish the bytes of the
message (`OdometryWriter`, a raw publish) and the nodes take them raw and read the five
numbers they need (`odometry_of_cdr`), about 13 us in all. The bytes are those of
rclpy's serialization (XCDR1, little endian; `test/test_odometry_wire.py` compares them
for every field), so any ROS 2 subscriber, ``ros2 topic echo`` or a bag reader sees an
ordinary nav_msgs/Odometry: pose in ``<v>/odom`` (REP-105; map -> ``<v>/odom`` is on
``/tf_static``: `cfc_common.map_odometry`), twist in ``<v>/base_link``, covariances 0.
"""

import struct

from cfc_core.geometry import quaternion_to_yaw, yaw_to_quaternion
from cfc_core.vehicle_core import VehicleSample

from .messages import odometry_message, PLAIN, serialized

_STAMP_LE = struct.Struct('<iI')
_POSE_LE = struct.Struct('<7d')
_TWIST_LE = struct.Struct('<6d')
_READ = {order: (struct.Struct(order + 'iIII'), struct.Struct(order + 'I'),
                 struct.Struct(order + '7d'), struct.Struct(order + 'd'))
         for order in '<>'}
_COVARIANCE = 36 * 8
# From the twist (linear, angular: 6 doubles) and its covariance to the end of the
# message, and from the pose (position, orientation: 7 doubles) and its covariance to
# the twist: fixed sizes, after the two strings of variable length.
_TWIST_TO_END = 6 * 8 + _COVARIANCE
_POSE_TO_TWIST = 7 * 8 + _COVARIANCE


class OdometryWriter:
    """
    The CDR bytes of one vehicle's nav_msgs/Odometry, from its `VehicleSample`.

    The message's bytes come once from its builder and the generated encoder
    (`messages.odometry_message`, `cdr`); each sample then only writes its stamp, pose
    and twist over them, where the fixed-size tail after the frame names puts them.
    """

    def __init__(self, vehicle, origin):
        at_rest = VehicleSample(0, origin.x, origin.y, origin.yaw, 0.0, 0.0, 0.0, 0.0, 0.0,
                                0.0, 0.0, 0.0, False, 0)
        self.origin = origin  # map -> <vehicle>/odom: the `cfc_core.frames.Frame` of its start
        self._template = bytearray(serialized(odometry_message(at_rest, vehicle, origin,
                                                               PLAIN)))
        self._twist = len(self._template) - _TWIST_TO_END
        self._pose = self._twist - _POSE_TO_TWIST

    def __call__(self, sample):
        """Return the serialized odometry of ``sample`` (see `messages.odometry_message`)."""
        data = self._template
        sec, nanosec = divmod(int(sample.t_ns), 1_000_000_000)
        _STAMP_LE.pack_into(data, 4, sec, nanosec)
        x, y, yaw = self.origin.from_parent(sample.x, sample.y, sample.yaw)
        qx, qy, qz, qw = yaw_to_quaternion(yaw)
        _POSE_LE.pack_into(data, self._pose, x, y, 0.0, qx, qy, qz, qw)
        _TWIST_LE.pack_into(data, self._twist, sample.speed, 0.0, 0.0, 0.0, 0.0,
                            sample.yaw_rate)
        return bytes(data)


def frame_of_cdr(data):
    """Return the frame (``header.frame_id``) of serialized odometry, as its bytes."""
    order = '<' if data[1] & 1 else '>'
    length = _READ[order][1].unpack_from(data, 12)[0]
    return bytes(data[16:15 + length])  # without the terminating NUL


def odometry_of_cdr(data):
    """
    Return (t [ns], x [m], y [m], yaw [rad], forward speed [m/s]) of serialized odometry.

    The pose in the message's own frame (`frame_of_cdr`).

    What `cfc_common.conversions.odometry_of` returns for the decoded message. Offsets
    follow XCDR1: after the 4-byte encapsulation header, each primitive aligned to its
    size from there; either byte order.
    """
    order = '<' if data[1] & 1 else '>'  # encapsulation CDR_LE = 0x0001, CDR_BE = 0x0000
    stamp, length, pose, double = _READ[order]
    sec, nanosec, frame_length, _ = stamp.unpack_from(data, 4)
    offset = 12 + frame_length  # past the stamp, frame_id's length and characters
    offset += -offset % 4
    offset += 4 + length.unpack_from(data, 4 + offset)[0]  # child_frame_id
    offset += -offset % 8
    x, y, _, qx, qy, qz, qw = pose.unpack_from(data, 4 + offset)
    speed = double.unpack_from(data, 4 + offset + 7 * 8 + _COVARIANCE)[0]
    return sec * 1_000_000_000 + nanosec, x, y, quaternion_to_yaw(qx, qy, qz, qw), speed
