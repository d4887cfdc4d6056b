"""
The energy messages of a bag read from their CDR bytes, as `analysis.read_run` needs them.

After the odometry (`cfc_common.odometry_wire`), ``/formation/energy`` is most of what a
bag holds: one message per step with every edge. rosbags' deserializer builds an object
of each message and of each edge in it; `energy_of_cdr` reads the numbers the analysis
keeps straight from the bytes (XCDR1, either byte order: each primitive aligned to its
size from the payload's start, strings and sequences with a uint32 length). It knows one
layout, cfc_msgs/FormationEnergy as this tree defines it: `EnergyReader` uses it for a
bag whose stored definition is that one, and rosbags for any other (bags recorded before
the repulsion's energies). ``test/test_analysis_wire.py`` compares both on every message
of a run.
"""

import struct

from cfc_bag.msgdefs import full_definition

ENERGY_TYPE = 'cfc_msgs/msg/FormationEnergy'

_FORMATS = {order: (struct.Struct(order + 'iII'), struct.Struct(order + 'I'),
                    struct.Struct(order + '4d')) for order in '<>'}


def _string(data, offset, length):
    """Return (text, offset after it) of the CDR string at ``offset`` (aligned to 4)."""
    offset += -offset % 4
    size = length.unpack_from(data, 4 + offset)[0]
    start = 4 + offset + 4
    return data[start:start + size - 1].decode(), offset + 4 + size


def energy_of_cdr(data):
    """
    Return (t [s], potential, torsional, obstacle, vehicle [J], edges) of a FormationEnergy.

    ``edges`` maps ``'a-b'`` to (free-length error [m], potential energy [J], desired
    length [m]); t is the stamp as `cfc_common.conversions.stamp_to_seconds` gives it.
    """
    order = '<' if data[1] & 1 else '>'
    head, length, four = _FORMATS[order]
    sec, nanosec, frame_length = head.unpack_from(data, 4)
    offset = 12 + frame_length
    offset += -offset % 8
    potential, torsional, obstacle, vehicle = four.unpack_from(data, 4 + offset)
    offset += 32
    count = length.unpack_from(data, 4 + offset)[0]  # aligned to 4 after the doubles
    offset += 4
    edges = {}
    for _ in range(count):
        a, offset = _string(data, offset, length)
        b, offset = _string(data, offset, length)
        offset += -offset % 8
        _, desired, free_length_error, energy = four.unpack_from(data, 4 + offset)
        offset += 32
        edges[f'{a}-{b}'] = (free_length_error, energy, desired)
    return sec + nanosec * 1e-9, potential, torsional, obstacle, vehicle, edges


class EnergyReader:
    """Whether a bag's energy definition is the layout `energy_of_cdr` knows (per text)."""

    def __init__(self):
        try:
            self.known = full_definition(ENERGY_TYPE).encode()
        except LookupError:  # the definitions are not installed: rosbags decodes them all
            self.known = None

    def knows(self, definition):
        """Return whether ``definition`` (the schema's bytes) is this tree's."""
        return self.known is not None and bytes(definition) == self.known
