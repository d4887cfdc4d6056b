"""The energy read from its CDR bytes: the numbers a decoder of the stored schema gives."""

import random

from cfc_analysis.wire import energy_of_cdr, energy_rows, ENERGY_TYPE, EnergyReader
from cfc_bag.bag import Decoder
from cfc_bag.msgdefs import full_definition
from cfc_common import messages
from cfc_core.energy import EdgeState, FormationEnergy
from cfc_core.monitor_core import MonitorStep
import numpy as np
import pytest
from rclpy.serialization import serialize_message


def _energy(generator, names, t_ns):
    edges = tuple(EdgeState(a, b, generator.uniform(0, 10), generator.uniform(0, 10),
                            generator.uniform(-1, 1), generator.uniform(0, 5))
                  for a, b in names)
    return MonitorStep(t_ns=t_ns, energy=FormationEnergy(
        potential_energy=generator.uniform(0, 50), torsional_energy=generator.uniform(0, 5),
        edges=edges, obstacle_energy=generator.uniform(0, 1),
        vehicle_energy=generator.uniform(0, 1)), dropped_poses=3, markers=None)


# Names of every length modulo 8: each shifts the alignment of what follows.
NAMES = [('leader', 'f1'), ('f1', 'f2'), ('f12', 'leader'), ('a', 'bcdefgh'),
         ('follower_1', 'f1234'), ('x' * 9, 'y' * 10)]


@pytest.mark.parametrize('count', [0, 1, 3, 6])
def test_energy_of_cdr_gives_what_rosbags_decodes(count):
    generator = random.Random(count)
    decode, definition = Decoder(), full_definition(ENERGY_TYPE).encode()
    for t_ns in (0, 1_999_999_999, 123_456_789_012):
        step = _energy(generator, NAMES[:count], t_ns)
        data = serialize_message(messages.energy_message(step))
        message = decode(ENERGY_TYPE, definition, data)
        stamp = message.header.stamp
        assert energy_of_cdr(data) == (
            stamp.sec + stamp.nanosec * 1e-9, message.potential_energy,
            message.torsional_energy, message.obstacle_energy, message.vehicle_energy,
            {f'{e.vehicle_a}-{e.vehicle_b}': (e.free_length_error, e.potential_energy,
                                              e.desired_length) for e in message.edges})
        assert list(energy_of_cdr(data)[5]) == [f'{a}-{b}' for a, b in NAMES[:count]]


def test_only_this_trees_definition_is_read_from_bytes():
    reader = EnergyReader()
    assert reader.knows(full_definition(ENERGY_TYPE).encode())
    older = full_definition(ENERGY_TYPE).replace('float64 vehicle_energy\n', '')
    assert older != full_definition(ENERGY_TYPE) and not reader.knows(older.encode())


def test_energy_rows_read_every_message_as_energy_of_cdr_does():
    # One run's messages (the same names: one group), others of the same size with other
    # names (their own), other sizes, no edge, an edge named twice (the last one counts,
    # as in energy_of_cdr's dict), each stamp in its own place.
    generator = random.Random(7)
    others = [[('f12', 'f1'), ('f1', 'f2'), ('f12', 'leader')],
              [('leader', 'f1'), ('f1', 'f3'), ('f12', 'leader')],
              [], NAMES, [('a', 'b'), ('a', 'b')]]
    layouts = [NAMES[:3]] * 6 + others + [NAMES[:3]] * 3
    data = [serialize_message(messages.energy_message(
        _energy(generator, names, generator.randrange(0, 10**12))))
        for names in generator.sample(layouts, len(layouts))]
    groups = energy_rows(data)
    places = np.concatenate([group[0] for group in groups])
    assert sorted(places.tolist()) == list(range(len(data)))
    assert len(groups) < len(data)  # the run's messages were read together
    for indices, t, energies, names, edges in groups:
        for k, index in enumerate(indices):
            expected = energy_of_cdr(data[index])
            assert (t[k], *energies[k]) == expected[:5]
            assert names == list(expected[5])
            assert [tuple(row) for row in edges[k]] == list(expected[5].values())
