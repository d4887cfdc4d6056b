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
import numpy as np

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


def _layout(data):
    """
    Return (edge names, offsets, skeleton) of a FormationEnergy's bytes.

    As `energy_of_cdr` walks them: ``offsets`` are the byte offsets of its doubles, in
    order: the four energies, then each edge's desired length, free-length error and
    energy; ``skeleton`` the (start, end) byte ranges of what is not a number: the frame,
    the count, the names.
    """
    order = '<' if data[1] & 1 else '>'
    head, length, _ = _FORMATS[order]
    frame_length = head.unpack_from(data, 4)[2]
    skeleton = [(12, 16 + frame_length)]
    offset = 12 + frame_length
    offset += -offset % 8
    offsets = [4 + offset + 8 * k for k in range(4)]
    offset += 32
    skeleton.append((4 + offset, 8 + offset))
    count = length.unpack_from(data, 4 + offset)[0]
    offset += 4
    names = []
    for _ in range(count):
        parts = []
        for _ in range(2):
            offset += -offset % 4
            size = length.unpack_from(data, 4 + offset)[0]
            skeleton.append((4 + offset, 8 + offset + size))
            parts.append(data[8 + offset:8 + offset + size - 1].decode())
            offset += 4 + size
        offset += -offset % 8
        offsets += [4 + offset + 8, 4 + offset + 16, 4 + offset + 24]
        offset += 32
        names.append('-'.join(parts))
    if 4 + offset > len(data):
        raise struct.error('a FormationEnergy shorter than its edges')
    return names, offsets, skeleton


def energy_rows(messages):
    """
    Return what `energy_of_cdr` gives of each of ``messages`` (bytes), read at once.

    Returns a list of groups (indices, t, energies, names, edges) that covers every
    message once: ``indices`` (n,) the messages' places in ``messages``, ``t`` (n,) [s],
    ``energies`` (n, 4) potential, torsional, obstacle and vehicle [J], ``names`` the
    'a-b' of the group's edges and ``edges`` (n, len(names), 3) each edge's free-length
    error [m], potential energy [J] and desired length [m]: row k equal to
    `energy_of_cdr` of message ``indices[k]``. Messages of one size whose frame and edge
    names are the same bytes (a run's, as a rule) are one group, read with numpy; any
    other message (an edge named twice) is a group of its own.
    """
    groups = {}
    for index, data in enumerate(messages):
        groups.setdefault((len(data), bytes(data[:4])), []).append(index)
    out = []
    for (size, _), indices in groups.items():
        first = messages[indices[0]]
        names, offsets, skeleton = _layout(first)
        if len(set(names)) != len(names):
            out += [_single(index, messages[index]) for index in indices]
            continue
        block = np.frombuffer(b''.join(messages[k] for k in indices),
                              dtype=np.uint8).reshape(len(indices), size)
        same = np.ones(len(indices), dtype=bool)
        for start, end in skeleton:
            same &= (block[:, start:end] == block[0, start:end]).all(axis=1)
        at = np.array(indices)
        for index in at[~same]:  # a layout of its own (other names of the same size)
            out.append(_single(int(index), messages[int(index)]))
        if not same.any():
            continue
        block = block[same]
        order = '<' if first[1] & 1 else '>'
        stamps = np.ascontiguousarray(block[:, 4:12]).view(
            np.dtype([('sec', order + 'i4'), ('nanosec', order + 'u4')]))[:, 0]
        t = stamps['sec'].astype(float) + stamps['nanosec'] * 1e-9
        columns = np.array(offsets)[:, None] + np.arange(8)
        numbers = np.ascontiguousarray(block[:, columns]).view(order + 'f8')[:, :, 0]
        # each edge's desired length, free-length error, energy -> the reader's order
        edges = numbers[:, 4:].reshape(len(block), len(names), 3)[:, :, [1, 2, 0]]
        out.append((at[same], t, numbers[:, :4], names, edges))
    return out


def _single(index, data):
    return energy_group(index, *energy_of_cdr(data))


def energy_group(index, t, potential, torsional, obstacle, vehicle, edges):
    """
    Return one message's group of `energy_rows` (its place ``index``).

    From what `energy_of_cdr` gives of it (``edges``: 'a-b' -> (free-length error,
    energy, desired length)), however the message was decoded.
    """
    return (np.array([index]), np.array([t]),
            np.array([[potential, torsional, obstacle, vehicle]]), list(edges),
            np.array([list(edges.values())], dtype=float).reshape(1, len(edges), 3))


class EnergyReader:
    """Whether a bag's energy definition is the layout `energy_of_cdr` knows (per text)."""

    def __init__(self):
        try:
            self.known = full_definition(ENERGY_TYPE).encode()
        except LookupError:  # the definitions are not installed: rosbags decodes them all
            self.known = None
        self._last, self._last_known = None, False

    def knows(self, definition):
        """Return whether ``definition`` (the schema's bytes) is this tree's."""
        if definition is not self._last:  # a bag's messages share their schema's bytes
            self._last = definition
            self._last_known = self.known is not None and bytes(definition) == self.known
        return self._last_known
