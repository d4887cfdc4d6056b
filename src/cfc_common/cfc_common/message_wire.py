"""
The direct engine's most frequent messages written over their bytes: clock, commands, tf, energy.

At every step a direct run writes the clock, each vehicle's command, the transforms of
the vehicles whose /tf is due and the energy: about half of its messages. Built with
their builders (`cfc_common.messages`) and encoded (`cfc_common.cdr`), each took 1.2 to
4.2 us here, the energy 10.6 us. Their layouts do not change from one step to the next
(the frame names are the vehicle's, the energy's edges those of the formation in
force), so, as `odometry_wire.OdometryWriter` does for the odometry, each writer takes
the bytes of one message from its builder and the encoder once, then writes only the
stamp and the numbers over them (0.5 us; the energy's 3 us). The bytes are the
builder's, for every value (``test/test_message_wire.py``).
"""

from dataclasses import replace
import struct

from cfc_core.geometry import yaw_to_quaternion
from cfc_core.vehicle_core import VehicleSample

from .messages import (clock_message, command_message, energy_message, PLAIN, serialized,
                       transform_message)

_STAMP = struct.Struct('<iI')  # builtin_interfaces/Time, little endian (the encoder's)
_COMMAND = struct.Struct('<2d')
_TRANSFORM = struct.Struct('<7d')  # translation x, y, z and rotation x, y, z, w
_FOUR = struct.Struct('<4d')  # the energy's four terms; an edge's four numbers
_DOUBLE = struct.Struct('<d')
_COUNT = struct.Struct('<I')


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


class EnergyWriter:
    """
    The CDR bytes of cfc_msgs/FormationEnergy (`messages.energy_message`) of `MonitorStep`s.

    A layout per set of edges (their names shift what follows them): the builder's bytes
    of the first step with those edges, and where its numbers are in them, found there.
    """

    def __init__(self):
        self._layouts = {}  # ((a, b) of each edge) -> (bytes, head at, edges at, count at)

    def __call__(self, step):
        """Return the serialized energy of the `MonitorStep` ``step``."""
        energy = step.energy
        edges = energy.edges
        names = tuple([(edge.a, edge.b) for edge in edges])
        layout = self._layouts.get(names)
        if layout is None:
            layout = self._layout(step, names)
        data, head, places, count = layout
        sec, nanosec = divmod(int(step.t_ns), 1_000_000_000)
        _STAMP.pack_into(data, 4, sec, nanosec)
        _FOUR.pack_into(data, head, float(energy.potential_energy),
                        float(energy.torsional_energy), float(energy.obstacle_energy),
                        float(energy.vehicle_energy))
        pack = _FOUR.pack_into
        for edge, at in zip(edges, places):
            pack(data, at, float(edge.length), float(edge.desired_length),
                 float(edge.free_length_error), float(edge.potential_energy))
        _COUNT.pack_into(data, count, step.dropped_poses)
        return bytes(data)

    def _layout(self, step, names):
        """Find where a step with these edges has its numbers: mark each, then look."""
        marks = [_mark(k) for k in range(4 + 4 * len(names))]
        given = iter(marks)
        energy = replace(step.energy, potential_energy=next(given),
                         torsional_energy=next(given), obstacle_energy=next(given),
                         vehicle_energy=next(given), edges=tuple(
                             edge._replace(length=next(given), desired_length=next(given),
                                           free_length_error=next(given),
                                           potential_energy=next(given))
                             for edge in step.energy.edges))
        data = bytearray(serialized(energy_message(
            step._replace(energy=energy, dropped_poses=_COUNT_MARK), PLAIN)))

        def place(pattern):
            at = data.find(pattern)
            if at < 0 or data.find(pattern, at + 1) >= 0:
                raise ValueError('FormationEnergy: a marked number is not in its bytes once')
            return at

        # each four numbers side by side (the message's fields, in this order)
        starts = []
        for k in range(0, len(marks), 4):
            at = place(_DOUBLE.pack(marks[k]))
            if any(place(_DOUBLE.pack(marks[k + j])) != at + 8 * j for j in range(4)):
                raise ValueError('FormationEnergy: four numbers not side by side')
            starts.append(at)
        layout = (data, starts[0], tuple(starts[1:]), place(_COUNT.pack(_COUNT_MARK)))
        if len(self._layouts) >= 64:  # (formation changes: a few edge sets each)
            self._layouts.clear()
        self._layouts[names] = layout
        return layout


def _mark(k):
    """Return the ``k``-th mark: a value no energy takes, of bytes no other field has."""
    return float.fromhex(f'0x1.{k + 1:06x}f00d5eedp-1000')


_COUNT_MARK = 0xC0FFEE17
