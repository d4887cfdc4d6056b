"""The clock, commands, /tf and energy written over their bytes: the builders', every value."""

import math
import random

from cfc_common.message_wire import ClockWriter, CommandWriter, EnergyWriter, TransformWriter
from cfc_common.messages import (clock_message, command_message, energy_message, PLAIN,
                                 serialized, transform_message)
from cfc_core.energy import EdgeState, FormationEnergy
from cfc_core.frames import IDENTITY, start_frame
from cfc_core.monitor_core import MonitorStep
from cfc_msgs.msg import FormationEnergy as FormationEnergyMessage
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from test_odometry_wire import samples
from tf2_msgs.msg import TFMessage

# every last stamp of a second, the sign's edge and the largest a Time holds
STAMPS = [0, 1, 999_999_999, 1_000_000_000, 12_345_678_901, (2**31 - 1) * 10**9 + 999_999_999]


def test_the_clock_is_its_builders_bytes():
    write = ClockWriter()
    for t_ns in STAMPS + [random.Random(1).randrange(0, 2**31 * 10**9) for _ in range(50)]:
        assert write(t_ns) == serialized(clock_message(t_ns, PLAIN))


def test_a_command_is_its_builders_bytes_for_any_value():
    write = CommandWriter()
    generator = random.Random(2)
    values = [(0.0, -0.0), (math.inf, -math.inf), (-50, 3)]  # ints given: floats written
    values += [(generator.uniform(-1e3, 1e3), generator.uniform(-1.0, 1.0)) for _ in range(50)]
    for t_ns, (throttle, steering) in zip(STAMPS * 10, values):
        assert write(t_ns, throttle, steering) == serialized(
            command_message(t_ns, throttle, steering, PLAIN))
    nan = write(5, math.nan, 1.0)
    assert len(nan) == len(serialized(command_message(5, 0.0, 1.0, PLAIN)))
    assert nan == serialized(command_message(5, math.nan, 1.0, PLAIN))


# Names of every length modulo 8: the strings shift the alignment of what follows.
@pytest.mark.parametrize('vehicle', ['f', 'f1', 'f12', 'lead', 'f1234', 'leader', 'f123456',
                                     'follower', 'follower_12'])
def test_a_transform_is_its_builders_bytes_and_rclpys_message(vehicle):
    for origin in (start_frame(25.0, -7.5, 2.0), IDENTITY):
        write = TransformWriter(vehicle, origin)
        for sample in samples(30, vehicle):
            data = write(sample)
            assert data == serialized(transform_message(sample, vehicle, origin, PLAIN))
            message = transform_message(sample, vehicle, origin)
            assert len(data) == len(serialize_message(message))
            assert deserialize_message(data, TFMessage) == message


def energy_steps(names, count, seed, dropped=0):
    """Return ``count`` `MonitorStep`s whose energy has edges ``names``, random numbers."""
    generator = random.Random(seed)
    for k in range(count):
        edges = tuple(EdgeState(a, b, *(generator.uniform(-10.0, 10.0) for _ in range(4)))
                      for a, b in names)
        energy = FormationEnergy(generator.uniform(0, 5), generator.uniform(0, 5), edges,
                                 obstacle_energy=generator.uniform(0, 5),
                                 vehicle_energy=generator.choice([0.0, math.nan, 1e300]))
        yield MonitorStep(t_ns=STAMPS[k % len(STAMPS)], energy=energy,
                          dropped_poses=dropped + k, markers=None)


def test_the_energy_is_its_builders_bytes_for_every_set_of_edges():
    write = EnergyWriter()
    # names of every length (they shift what follows), no edge, one, many; and again
    sets = [(), (('leader', 'f1'),), (('f', 'leader'), ('f1', 'f12'), ('f123', 'f1234'),
                                      ('follower_12', 'f1'), ('f12345', 'f123456'))]
    sets += [tuple((f'v{i}', f'v{i + 1}') for i in range(40)), sets[1]]
    for number, names in enumerate(sets):
        for step in energy_steps(names, 20, number, dropped=2**32 - 21):
            assert write(step) == serialized(energy_message(step, PLAIN))
    assert len(write._layouts) == 4  # one per set of edges
    # rclpy's message back, decoded
    step = next(energy_steps(sets[2], 1, 'r'))
    message = energy_message(step)
    assert deserialize_message(write(step), FormationEnergyMessage) == message
