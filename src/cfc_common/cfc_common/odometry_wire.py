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

import numpy as np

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
_POSE_TO_END = _POSE_TO_TWIST + _TWIST_TO_END  # the pose starts this far from the end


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
    order, sec, nanosec, at = _layout(data)
    _, _, pose, double = _READ[order]
    x, y, _, qx, qy, qz, qw = pose.unpack_from(data, at)
    speed = double.unpack_from(data, at + 7 * 8 + _COVARIANCE)[0]
    return sec * 1_000_000_000 + nanosec, x, y, quaternion_to_yaw(qx, qy, qz, qw), speed


def _layout(data):
    """Return (byte order, sec, nanosec, the pose's offset) of serialized odometry."""
    order = '<' if data[1] & 1 else '>'  # encapsulation CDR_LE = 0x0001, CDR_BE = 0x0000
    stamp, length, _, _ = _READ[order]
    sec, nanosec, frame_length, _ = stamp.unpack_from(data, 4)
    offset = 12 + frame_length  # past the stamp, frame_id's length and characters
    offset += -offset % 4
    offset += 4 + length.unpack_from(data, 4 + offset)[0]  # child_frame_id
    offset += -offset % 8
    return order, sec, nanosec, 4 + offset


def odometry_rows(messages):
    """
    Return the rows of serialized odometry ``messages`` (a sequence of bytes), at once.

    Returns (rows, frames): ``rows`` an (N, 5) array of t [s], x, y, yaw [rad] and
    forward speed [m/s], row k what `odometry_of_cdr` gives message k (its stamp as
    ``sec + nanosec * 1e-9``); ``frames`` a list of (frame, indices), the frame
    (`frame_of_cdr`'s bytes) of the rows at ``indices`` (ascending). The messages of one
    layout (the same byte order, frame names and length: one vehicle's, as a rule) are
    read together, their fixed-size tail (pose, twist and their covariances) at the same
    offset from the end; a bag's analysis reads its odometry so (`cfc_analysis`).
    """
    groups = {}
    for index, data in enumerate(messages):
        key = (len(data), bytes(data[:4]), bytes(data[12:len(data) - _POSE_TO_END]))
        groups.setdefault(key, []).append(index)
    rows = np.empty((len(messages), 5))
    frames = []
    for (length, _, _), indices in groups.items():
        first = messages[indices[0]]
        order, _, _, pose = _layout(first)  # a message too short raises struct.error
        at = np.array(indices)
        if pose != length - _POSE_TO_END:  # not the layout's size (bytes after its end)
            for k in indices:
                _, sec, nanosec, _ = _layout(messages[k])
                rows[k] = (sec + nanosec * 1e-9, *odometry_of_cdr(messages[k])[1:])
            frames.append((frame_of_cdr(first), at))
            continue
        block = np.frombuffer(b''.join(messages[k] for k in indices),
                              dtype=np.uint8).reshape(len(indices), length)
        stamps = np.ascontiguousarray(block[:, 4:12]).view(
            np.dtype([('sec', order + 'i4'), ('nanosec', order + 'u4')]))[:, 0]
        values = np.ascontiguousarray(block[:, pose:pose + 7 * 8]).view(order + 'f8')
        speed = np.ascontiguousarray(
            block[:, pose + 7 * 8 + _COVARIANCE:pose + 8 * 8 + _COVARIANCE]).view(order + 'f8')
        rows[at, 0] = stamps['sec'].astype(float) + stamps['nanosec'] * 1e-9
        rows[at, 1] = values[:, 0]
        rows[at, 2] = values[:, 1]
        rows[at, 3] = [quaternion_to_yaw(*q) for q in values[:, 3:7].tolist()]
        rows[at, 4] = speed[:, 0]
        frames.append((frame_of_cdr(first), at))
    return rows, frames
