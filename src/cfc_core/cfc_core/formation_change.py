"""
Changing the formation while driving (SPEC section 9): a smooth morph from A to B.

From formation A to formation B over a transition time T from t_0, with
``s = smoothstep((t - t_0) / T) = 3u^2 - 2u^3`` (u clamped to [0, 1]):

- every desired position is ``p_i(s) = (1 - s) p_i^A + s p_i^B`` (leader's body frame);
- a torsional spring's desired direction is that of its edge in p(s), so it turns with
  the shape; its constant goes from A's to B's;
- an edge in both goes from A's k and c to B's, and its desired length is the length in
  p(s) plus the part of each file's desired length that is not geometric,
  ``|p_b(s) - p_a(s)| + (1 - s)(DL^A - |p^A_ab|) + s (DL^B - |p^B_ab|)`` (zero when the
  lengths come from the positions, as in every formation file here);
- an edge (or torsional spring) only in B is added with its constants ramped by s, one
  only in A removed with its constants ramped by 1 - s;
- the obstacle and vehicle repulsions' parameters go linearly from A's to B's.

No desired quantity jumps: at s = 0 it is A exactly, at s = 1 B exactly, and smoothstep
has no slope at either end. The vehicles (and the leader) must be the same.

`FormationSchedule` is what a follower's and the monitor's cores hold: the starting
formation and the accepted changes, none overlapping another; ``at(t)`` is the
formation in force at simulated time t. Both engines give each core the same changes
before the steps they act on, so a change gives the same result in both.
"""

from dataclasses import dataclass
import math

from .checks import checked_number
from .formation import Edge, Formation, TorsionalSpring

# Two vehicles' desired places closer than this [m] in a morph are refused: the edge
# between them would have no direction.
MIN_PLACE_DISTANCE = 1e-3


def smoothstep(u):
    """Return 3u^2 - 2u^3 of ``u`` clamped to [0, 1]."""
    u = min(max(u, 0.0), 1.0)
    return u * u * (3.0 - 2.0 * u)


def check_same_vehicles(current, target):
    """Raise ValueError (one line) unless ``target`` has the vehicles and leader of ``current``."""
    if set(target.vehicles) != set(current.vehicles):
        missing = sorted(set(current.vehicles) - set(target.vehicles))
        extra = sorted(set(target.vehicles) - set(current.vehicles))
        parts = ([f'without {", ".join(missing)}'] if missing else []) + \
            ([f'with {", ".join(extra)}'] if extra else [])
        raise ValueError(f'formation {target.name} has other vehicles than '
                         f'{current.name} ({"; ".join(parts)}): a change keeps the vehicles')
    if target.leader != current.leader:
        raise ValueError(f'formation {target.name} is led by {target.leader}, not '
                         f'{current.leader}: a change keeps the leader')


def _closest_approach(a, b):
    """Smallest |(1 - s) a + s b| over s in [0, 1] for 2-vectors a, b."""
    dx, dy = b[0] - a[0], b[1] - a[1]
    span = dx * dx + dy * dy
    s = 0.0 if span == 0.0 else min(max(-(a[0] * dx + a[1] * dy) / span, 0.0), 1.0)
    return math.hypot(a[0] + s * dx, a[1] + s * dy)


def check_morph(current, target):
    """Raise ValueError unless ``current`` can be morphed into ``target`` (module doc)."""
    check_same_vehicles(current, target)
    names = current.vehicles
    for i, first in enumerate(names):
        for second in names[i + 1:]:
            offset_a = _sub(current.positions[second], current.positions[first])
            offset_b = _sub(target.positions[second], target.positions[first])
            if _closest_approach(offset_a, offset_b) < MIN_PLACE_DISTANCE:
                raise ValueError(f'the desired places of {first} and {second} meet on the '
                                 f'way from {current.name} to {target.name}')


def _sub(p, q):
    return p[0] - q[0], p[1] - q[1]


def _edge_key(edge):
    return frozenset((edge.a, edge.b))


def blend(a, b, s):
    """Return the formation a fraction ``s`` (smoothstep's value) of the way from a to b."""
    if s <= 0.0:
        return a
    if s >= 1.0:
        return b
    positions = {name: ((1.0 - s) * a.positions[name][0] + s * b.positions[name][0],
                        (1.0 - s) * a.positions[name][1] + s * b.positions[name][1])
                 for name in a.positions}

    def length(places, first, second):
        return math.dist(places[first], places[second])

    edges_b = {_edge_key(edge): edge for edge in b.edges}
    edges = []
    for edge in a.edges:
        offset = edge.desired_length - length(a.positions, edge.a, edge.b)
        other = edges_b.get(_edge_key(edge))
        if other is None:
            k, c = (1.0 - s) * edge.spring_constant, (1.0 - s) * edge.damping
        else:
            k = (1.0 - s) * edge.spring_constant + s * other.spring_constant
            c = (1.0 - s) * edge.damping + s * other.damping
            offset = (1.0 - s) * offset + s * (
                other.desired_length - length(b.positions, other.a, other.b))
        edges.append(Edge(edge.a, edge.b, k, c,
                          length(positions, edge.a, edge.b) + offset))
    keys_a = {_edge_key(edge) for edge in a.edges}
    for edge in b.edges:
        if _edge_key(edge) not in keys_a:
            offset = edge.desired_length - length(b.positions, edge.a, edge.b)
            edges.append(Edge(edge.a, edge.b, s * edge.spring_constant, s * edge.damping,
                              length(positions, edge.a, edge.b) + offset))

    springs_b = {(spring.follower, spring.reference): spring for spring in b.torsional_springs}
    constants = {}
    for spring in a.torsional_springs:
        other = springs_b.get((spring.follower, spring.reference))
        constants[(spring.follower, spring.reference)] = (1.0 - s) * spring.constant + (
            0.0 if other is None else s * other.constant)
    for key, spring in springs_b.items():
        if key not in constants:
            constants[key] = s * spring.constant
    springs = []
    for (follower, reference), constant in constants.items():
        dx, dy = _sub(positions[reference], positions[follower])
        norm = math.hypot(dx, dy)
        springs.append(TorsionalSpring(follower, reference, constant, (dx / norm, dy / norm)))
    return Formation(name=f'{a.name}->{b.name}', leader=a.leader, positions=positions,
                     edges=tuple(edges), torsional_springs=tuple(springs),
                     description=f'{s:.3f} of the way from {a.name} to {b.name}',
                     repulsion=a.repulsion.blended(b.repulsion, s),
                     vehicle_repulsion=a.vehicle_repulsion.blended(b.vehicle_repulsion, s))


@dataclass(frozen=True)
class FormationChange:
    """A change to ``target`` over ``duration`` seconds from simulated time ``start``."""

    target: Formation
    start: float  # t_0 [s]
    duration: float  # T [s], > 0

    @property
    def end(self):
        return self.start + self.duration


def check_timing(start, duration):
    """Return (start, duration) as floats, or raise ValueError saying which is bad."""
    return (checked_number(start, 'start', 0.0, unit='s'),
            checked_number(duration, 'transition', 0.0, low_open=True, unit='s'))


def time_text(t):
    """Format a simulated time [s]: lockstep's from 0, or real time's clock stamps."""
    return f'{t:.2f}'.rstrip('0').rstrip('.')


class FormationSchedule:
    """
    A formation and its accepted changes: the formation in force at any instant.

    Parameters
    ----------
    formation : Formation
        The formation at the start.

    """

    def __init__(self, formation):
        self.base = formation
        self.changes = []  # FormationChange, in time order, none overlapping

    @property
    def final(self):
        """Return the formation once every accepted change is done."""
        return self.changes[-1].target if self.changes else self.base

    def set_base(self, formation):
        """Replace the starting formation (live constants); refused once a change is accepted."""
        if self.changes:
            raise ValueError(f'the formation is changing or has changed to '
                             f'{self.final.name}: its constants are those of its file')
        self.base = formation

    def add(self, target, start, duration):
        """
        Accept a change to ``target`` over ``duration`` s from ``start``; return it.

        Refused (ValueError, saying why; nothing changes) for bad times, a target the
        formation cannot be morphed into (`check_morph`), or a start before the end of
        the last accepted change.
        """
        start, duration = check_timing(start, duration)
        check_morph(self.final, target)
        if self.changes and start < self.changes[-1].end:
            last = self.changes[-1]
            raise ValueError(f'a change to {last.target.name} is under way or scheduled '
                             f'from {time_text(last.start)} s to {time_text(last.end)} s')
        change = FormationChange(target, start, duration)
        self.changes.append(change)
        return change

    def at(self, t):
        """Return the formation in force at simulated time ``t`` [s]."""
        formation = self.base
        for change in self.changes:
            if t <= change.start:
                break
            if t >= change.end:
                formation = change.target
                continue
            return blend(formation, change.target,
                         smoothstep((t - change.start) / change.duration))
        return formation
