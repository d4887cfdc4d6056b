"""
The formation constants a run had at each instant: its start's, and those set live.

A constant set while a run goes (``scripts/cfc-param set``, ``ros2 param set``, any
parameter client) is published by each node that took it on ``/parameter_events``
(rcl_interfaces/ParameterEvent: the node, the parameter's new value, the stamp of the
set on that node's clock), which the recorder records with the rest. The monitor's
energy uses its constants from its next step on, so the constants of the energy at an
instant are the start's (the run folder's formation) with every set the monitor took
before that instant applied: `formation_at`.

`edge_energy_record_error` holds a recorded run to that law, eq. 4-29: before the run's
first formation change (after it the constants are blended, then the new formation's)
and outside `AMBIGUITY` about a set, each edge's recorded energy is k (DL - |L|)^2 / 2,
with k the constant in effect and DL - |L| the recorded free-length error.

The sets' instants are the nodes' clocks. In real time those are the stamps' clock; in
lockstep the stamps are simulated time and the nodes' clocks wall time, so a set is
placed on the run's time by the recorder's log times: it applies from the first energy
logged after it.
"""

import bisect
from dataclasses import dataclass

from cfc_core.formation import CONSTANT_PREFIX
import numpy as np

MONITOR = '/formation_monitor'
PARAMETER_EVENTS_TOPIC = '/parameter_events'
_DOUBLE = 3  # rcl_interfaces/ParameterType PARAMETER_DOUBLE
_DAY = 86400.0  # [s]: two clocks further apart than this are not the same clock
# [s] about a set in which an energy may have either constant: in real time the monitor
# answers a state stamped before the set after it (its processing order, not the stamps,
# decides the next step), and its energy has the state's stamp.
AMBIGUITY = 0.25


@dataclass(frozen=True)
class ConstantSet:
    """One formation constant set live on one node."""

    stamp: float  # [s] on the node's clock
    log_time: float  # [s] when the recorder received it (wall time)
    node: str  # fully qualified, e.g. /formation_monitor
    name: str  # formation.<a>-<b>.k, .c or formation.<f>-<r>.k_t
    value: float


def constant_sets(event, log_time):
    """Return the `ConstantSet` of each formation constant a decoded ParameterEvent changed."""
    node = event.node if event.node.startswith('/') else '/' + event.node
    stamp = event.stamp.sec + event.stamp.nanosec * 1e-9
    return [ConstantSet(stamp, log_time, node, p.name, float(p.value.double_value))
            for p in event.changed_parameters
            if p.name.startswith(CONSTANT_PREFIX) and p.value.type == _DOUBLE]


def set_times(data, sets):
    """
    Return each set's instant on the run's time [s] (the energy stamps' clock).

    Its stamp when the nodes' clock is the stamps' (real time); else the stamp of the
    first energy the recorder logged after the set (lockstep), or +inf if none was.
    """
    if data.energy_t is None or not data.energy_t.size or data.energy_log_t is None:
        return [s.stamp for s in sets]  # no log times: the stamps' clock, as in real time
    same_clock = abs(data.energy_log_t[0] - data.energy_t[0]) < _DAY
    times = []
    for item in sets:
        if same_clock:
            times.append(item.stamp)
            continue
        index = bisect.bisect_right(data.energy_log_t, item.log_time)
        times.append(float(data.energy_t[index]) if index < data.energy_t.size
                     else float('inf'))
    return times


def formation_at(data, formation, t, node=MONITOR):
    """Return ``formation`` with every constant ``node`` took before instant ``t`` applied."""
    mine = [s for s in data.constant_sets if s.node == node]
    applied = {s.name: s.value for s, when in zip(mine, set_times(data, mine)) if when < t}
    return formation.with_constants(applied) if applied else formation


def edge_constants(data, formation, node=MONITOR):
    """
    Return the (N, edges) spring constants in effect at each energy instant [N/m].

    Columns as ``data.edge_names``; NaN for an edge the formation does not have. A set
    counts from the first instant after it (the node's next step: `formation_at`).
    """
    mine = [s for s in data.constant_sets if s.node == node]
    constants = np.full((data.energy_t.size, len(data.edge_names)), np.nan)
    # The instants at which the constants change: the start, then the first after each set.
    starts = sorted({0} | {int(np.searchsorted(data.energy_t, when, side='right'))
                           for when in set_times(data, mine)})
    for first, last in zip(starts, starts[1:] + [data.energy_t.size]):
        if first >= last:
            continue
        current = formation_at(data, formation, data.energy_t[first], node)
        by_pair = {frozenset((e.a, e.b)): e.spring_constant for e in current.edges}
        for j, name in enumerate(data.edge_names):
            a, _, b = name.partition('-')
            constants[first:last, j] = by_pair.get(frozenset((a, b)), np.nan)
    return constants


def edge_energy_record_error(data, formation, node=MONITOR):
    """
    Return the largest |recorded - k e^2 / 2| of an edge's energy [J], or None.

    Over the instants before the first formation change (the constants are the
    starting formation's, with the monitor's live sets: `edge_constants`), less
    `AMBIGUITY` about each set, for the edges in force. None when the bag has no energy
    or no such instant.
    """
    if data.energy_t is None or not data.energy_t.size or not data.edge_names:
        return None
    constants = edge_constants(data, formation, node)
    quiet = np.ones(data.energy_t.size, dtype=bool)
    if data.changes:  # from then on another formation's constants, blended, then its own
        quiet &= data.energy_t < min(start for start, _, _ in data.changes)
    for when in set_times(data, [s for s in data.constant_sets if s.node == node]):
        quiet &= np.abs(data.energy_t - when) > AMBIGUITY
    errors = data.free_length_errors[quiet]
    expected = 0.5 * constants[quiet] * errors ** 2
    gap = np.abs(data.edge_energies[quiet] - expected)
    gap = gap[~np.isnan(gap)]
    return float(np.max(gap)) if gap.size else None
