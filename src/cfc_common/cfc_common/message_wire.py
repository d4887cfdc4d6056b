"""
The direct engine's most frequent messages written over their bytes: clock, commands, /tf.

At every step a direct run writes the clock, each vehicle's command and the transforms
of the vehicles whose /tf is due: about half of its messages. Built with their builders
(`cfc_common.messages`) and encoded (`cfc_common.cdr`), each took 1.2 to 4.2 us here. Their
layouts do not change from one step to the next (the frame names are the vehicle's),
so, as `odometry_wire.OdometryWriter` does for the odometry, each writer takes the bytes
of one message from its builder and the encoder once, then writes only the stamp and
the numbers over them (about 0.5 us). The bytes are the builder's, for every value
(``test/test_message_wire.py``).
"""

import struct

from cfc_core.geometry import yaw_to_quaternion
from cfc_core.vehicle_core import VehicleSample

from .messages import clock_message, command_message, PLAIN, serialized, transform_message

_STAMP = struct.Struct('<iI')  # builtin_interfaces/Time, little endian (the encoder's)
_COMMAND = struct.Struct('<2d')
_TRANSFORM = struct.Struct('<7d')  # translation x, y, z and rotation x, y, z, w


class _Written:
    """A message's bytes, from its builder once, and the stamp's place in them."""

    def __init__(self, message, stamp_at):
        self._data = bytearray(serialized(message))
        self._stamp_at = stamp_at

    def _stamped(self, t_ns):
        sec, nanosec = divmod(int(t_ns), 1_000_000_000)
        _STAMP.pack_into(self._data, self._stamp_at, sec, nanosec)
        return self._data


class ClockWriter(_Written):
    """The CDR bytes of rosgraph_msgs/Clock (`messages.clock_message`)."""

    def __init__(self):
        super().__init__(clock_message(0, PLAIN), 4)

    def __call__(self, t_ns):
        """Return the serialized clock of ``t_ns`` [ns]."""
        return bytes(self._stamped(t_ns))


class CommandWriter(_Written):
    """The CDR bytes of cfc_msgs/VehicleCommand (`messages.command_message`)."""

    def __init__(self):
        super().__init__(command_message(0, 0.0, 0.0, PLAIN), 4)
        self._values = len(self._data) - _COMMAND.size  # the two doubles end it

    def __call__(self, t_ns, throttle_force, steering_angle):
        """Return the serialized command of ``t_ns`` [ns]: throttle [N], steering [rad]."""
        data = self._stamped(t_ns)
        _COMMAND.pack_into(data, self._values, float(throttle_force), float(steering_angle))
        return bytes(data)


class TransformWriter(_Written):
    """
    The CDR bytes of one vehicle's /tf, ``<v>/odom`` -> ``<v>/base_link``.

    `messages.transform_message` of its `VehicleSample`s, ``origin`` (map -> ``<v>/odom``,
    a `cfc_core.frames.Frame`) as there.
    """

    def __init__(self, vehicle, origin):
        at_rest = VehicleSample(0, origin.x, origin.y, origin.yaw, 0.0, 0.0, 0.0, 0.0, 0.0,
                                0.0, 0.0, 0.0, False, 0)
        # the one transform's stamp follows the encapsulation and the sequence's length
        super().__init__(transform_message(at_rest, vehicle, origin, PLAIN), 8)
        self.origin = origin
        self._values = len(self._data) - _TRANSFORM.size  # its transform ends it

    def __call__(self, sample):
        """Return the serialized /tf of ``sample`` (see `messages.transform_message`)."""
        data = self._stamped(sample.t_ns)
        x, y, yaw = self.origin.from_parent(sample.x, sample.y, sample.yaw)
        qx, qy, qz, qw = yaw_to_quaternion(yaw)
        _TRANSFORM.pack_into(data, self._values, x, y, 0.0, qx, qy, qz, qw)
        return bytes(data)
