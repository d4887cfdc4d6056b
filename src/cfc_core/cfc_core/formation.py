"""
The formation model: vehicles, their desired places, and the springs and dampers between them.

This module is the one owner of the formation (SPEC section 4): the followers compute
their forces from it, the monitor its energy, the orchestrator the initial poses.

A formation file (YAML) has these keys; units are SI, positions are in the leader's body
frame (x forward, y left, origin at the leader's rear-axle centre)::

    name: wedge3                      # optional; defaults to the file's stem
    description: ...                  # optional
    leader: leader                    # the vehicle that follows the path
    positions:                        # desired position of every vehicle [m]
      leader: [0.0, 0.0]              #   the leader's must be [0, 0] (or left out)
      f1: [-4.330127, 2.5]
      f2: [-4.330127, -2.5]
    edges:                            # linear springs (seed 4-29) with dampers (4-41)
      - {vehicles: [f1, leader], k: 1.0, c: 0.2}
      - {vehicles: [f1, f2], k: 1.0, c: 0.2, desired_length: 5.0}  # else from positions
    torsional_springs:                # seed 4-30/4-31; each sits on an edge
      - {follower: f1, reference: leader, k_t: 3.0}
    obstacle_repulsion:               # optional: k_o, d_0, d_min, tau of the followers'
      gain: 1.0                       #   repulsion from obstacles (cfc_core.obstacles,
      sensing_range: 3.0              #   SPEC section 9); these are the defaults
      min_clearance: 0.1
      lookahead: 1.0
    vehicle_repulsion:                # optional: k_v, d_0, d_min, tau of the followers'
      gain: 5.0                       #   repulsion from the other vehicles' bodies
      sensing_range: 2.0              #   (cfc_core.vehicle_repulsion); the defaults;
      min_clearance: 0.1              #   gain 0 turns it off
      lookahead: 1.0

Every follower needs at least one edge, and the graph must connect every follower to the
leader. A torsional spring's desired direction is that of its edge in the desired
formation (follower to reference), turned by the leader's current heading.
"""

from dataclasses import asdict, dataclass, field, fields, replace
from functools import cached_property
import math
import os

from cfc_core.checks import checked_number
from cfc_core.obstacles import RepulsionParameters
from cfc_core.parameters import dataclass_from
from cfc_core.vehicle_repulsion import DEFAULT_VEHICLE_REPULSION
from cfc_core.yaml_io import check_keys, load_yaml
import yaml

_TOP_KEYS = {'name', 'description', 'leader', 'positions', 'edges', 'torsional_springs',
             'obstacle_repulsion', 'vehicle_repulsion'}
_EDGE_KEYS = {'vehicles', 'k', 'c', 'desired_length'}
_TORSION_KEYS = {'follower', 'reference', 'k_t'}


# The range of every formation constant (k [N/m], c [N s/m], k_t [N m/rad]).
CONSTANT_RANGE = (0.0, 1e4)
# The nodes' parameters of the constants: formation.<a>-<b>.k, .c, formation.<f>-<r>.k_t.
CONSTANT_PREFIX = 'formation.'
# ... and formation.vehicle_repulsion.<gain|sensing_range|min_clearance|lookahead>.
VEHICLE_REPULSION_PREFIX = f'{CONSTANT_PREFIX}vehicle_repulsion.'


@dataclass(frozen=True)
class Edge:
    """
    A linear spring and a damper between two vehicles.

    Attributes
    ----------
    a, b : str
        The two vehicles; the edge vector L_ab points from ``a`` to ``b``.
    spring_constant : float
        k [N/m], >= 0.
    damping : float
        c [N s/m], >= 0.
    desired_length : float
        DL, the spring's free length [m], > 0.

    """

    a: str
    b: str
    spring_constant: float
    damping: float
    desired_length: float

    def other(self, name):
        """Return the vehicle at the other end of the edge from ``name``."""
        return self.b if name == self.a else self.a


@dataclass(frozen=True)
class TorsionalSpring:
    """
    A torsional spring holding the direction of the edge from ``follower`` to ``reference``.

    Attributes
    ----------
    follower : str
        The vehicle the spring pushes.
    reference : str
        The vehicle at the other end of its edge.
    constant : float
        k_t [N m/rad], >= 0.
    desired_direction : tuple of float
        Unit vector from the follower's desired position to the reference's, in the
        leader's body frame.

    """

    follower: str
    reference: str
    constant: float
    desired_direction: tuple


@dataclass(frozen=True)
class Formation:
    """
    A formation: desired positions, the leader, and a graph of springs and dampers.

    Attributes
    ----------
    name : str
        Name of the formation.
    leader : str
        The vehicle that follows the path.
    positions : dict
        Vehicle name -> (x, y) desired position in the leader's body frame [m], in the
        file's order; the leader first.
    edges : tuple of Edge
        In the file's order.
    torsional_springs : tuple of TorsionalSpring
        In the file's order.
    repulsion : RepulsionParameters
        The followers' repulsion from obstacles (`cfc_core.obstacles`).
    vehicle_repulsion : RepulsionParameters
        The followers' repulsion from the other vehicles (`cfc_core.vehicle_repulsion`).

    """

    name: str
    leader: str
    positions: dict
    edges: tuple
    torsional_springs: tuple = ()
    description: str = ''
    repulsion: RepulsionParameters = field(default_factory=RepulsionParameters)
    vehicle_repulsion: RepulsionParameters = DEFAULT_VEHICLE_REPULSION

    @property
    def vehicles(self):
        """Names of all vehicles, the leader first."""
        return list(self.positions)

    @property
    def followers(self):
        """Names of the followers, in the file's order."""
        return [name for name in self.positions if name != self.leader]

    @cached_property
    def _edges_by_vehicle(self):
        edges = {name: [] for name in self.positions}
        for edge in self.edges:
            for name in (edge.a, edge.b):
                edges.setdefault(name, []).append(edge)
        return {name: tuple(found) for name, found in edges.items()}

    @cached_property
    def _springs_by_follower(self):
        springs = {}
        for spring in self.torsional_springs:
            springs.setdefault(spring.follower, {})[spring.reference] = spring
        return springs

    # The graph is looked up once per vehicle (the formation is frozen): a controller
    # asks at every step, and a scan of every edge would cost O(N) per vehicle.

    def edges_of(self, name):
        """Return the edges that touch vehicle ``name``, in edge order (a tuple)."""
        return self._edges_by_vehicle.get(name, ())

    def neighbours_of(self, name):
        """Return the vehicles joined to ``name`` by an edge, in edge order."""
        return [edge.other(name) for edge in self.edges_of(name)]

    def torsional_springs_of(self, name):
        """Return the torsional springs that push vehicle ``name``."""
        return list(self._springs_by_follower.get(name, {}).values())

    def springs_by_reference(self, name):
        """Return reference vehicle -> torsional spring, of the springs that push ``name``."""
        return self._springs_by_follower.get(name, {})

    def constants(self):
        """
        Return parameter name -> (value, description, range) of every live constant.

        ``formation.<a>-<b>.k`` and ``.c`` of each edge, ``formation.<f>-<r>.k_t`` of each
        torsional spring (range `CONSTANT_RANGE`), and ``formation.vehicle_repulsion.``
        ``gain``, ``sensing_range``, ``min_clearance``, ``lookahead`` (the ranges of
        `RepulsionParameters`): the names the nodes declare them under, to be set live.
        """
        values = {}
        for edge in self.edges:
            values[f'{CONSTANT_PREFIX}{edge.a}-{edge.b}.k'] = (
                edge.spring_constant, f'Spring constant k of edge {edge.a}-{edge.b} [N/m].',
                CONSTANT_RANGE)
            values[f'{CONSTANT_PREFIX}{edge.a}-{edge.b}.c'] = (
                edge.damping, f'Damper constant c of edge {edge.a}-{edge.b} [N s/m].',
                CONSTANT_RANGE)
        for spring in self.torsional_springs:
            values[f'{CONSTANT_PREFIX}{spring.follower}-{spring.reference}.k_t'] = (
                spring.constant, f'Torsional spring constant k_t of {spring.follower} about '
                f'its edge to {spring.reference} [N m/rad].', CONSTANT_RANGE)
        for item in fields(RepulsionParameters):
            low, high = item.metadata['range']
            values[VEHICLE_REPULSION_PREFIX + item.name] = (
                getattr(self.vehicle_repulsion, item.name),
                "The followers' repulsion from the other vehicles: "
                + item.metadata['description'].replace('obstacles', 'vehicles'), (low, high))
        return values

    def with_constants(self, changes):
        """
        Return this formation with constants changed: ``changes`` maps `constants` names to values.

        Each value is checked as a formation file's (`check_constant`); raises ValueError
        naming the first one refused, or a name that is not a constant.
        """
        edges, springs = list(self.edges), list(self.torsional_springs)
        repulsion = {}
        for name, value in changes.items():
            if name.startswith(VEHICLE_REPULSION_PREFIX):
                key = name[len(VEHICLE_REPULSION_PREFIX):]
                if key not in {item.name for item in fields(RepulsionParameters)}:
                    raise ValueError(f'{name}: not a constant of formation {self.name}')
                repulsion[key] = value
                continue
            body = name[len(CONSTANT_PREFIX):] if name.startswith(CONSTANT_PREFIX) else ''
            pair, _, kind = body.rpartition('.')
            value = check_constant(value, name)
            for index, edge in enumerate(edges):
                # an edge's constants either way round: f1-leader or leader-f1
                if pair in (f'{edge.a}-{edge.b}', f'{edge.b}-{edge.a}') and kind in ('k', 'c'):
                    edges[index] = replace(edge, **{
                        'spring_constant' if kind == 'k' else 'damping': value})
                    break
            else:
                for index, spring in enumerate(springs):
                    if pair == f'{spring.follower}-{spring.reference}' and kind == 'k_t':
                        springs[index] = replace(spring, constant=value)
                        break
                else:
                    raise ValueError(f'{name}: not a constant of formation {self.name}')
        vehicle_repulsion = self.vehicle_repulsion
        if repulsion:  # checked together: min_clearance must stay below sensing_range
            vehicle_repulsion = dataclass_from(
                RepulsionParameters, {**asdict(self.vehicle_repulsion), **repulsion},
                VEHICLE_REPULSION_PREFIX[:-1])
        return replace(self, edges=tuple(edges), torsional_springs=tuple(springs),
                       vehicle_repulsion=vehicle_repulsion)

    def without_damping(self):
        """Return the same formation with every damper constant set to zero."""
        return replace(self, edges=tuple(replace(edge, damping=0.0) for edge in self.edges))

    def world_positions(self, leader_x, leader_y, leader_yaw):
        """Return name -> world (x, y) of every vehicle's desired place [m]."""
        cos_yaw, sin_yaw = math.cos(leader_yaw), math.sin(leader_yaw)
        return {name: (leader_x + cos_yaw * x - sin_yaw * y, leader_y + sin_yaw * x + cos_yaw * y)
                for name, (x, y) in self.positions.items()}


def other_order(name):
    """
    Return an edge constant's name with the edge's two vehicles the other way round.

    ``formation.leader-f1.k`` for ``formation.f1-leader.k``; None for a name that is not
    an edge's ``k`` or ``c`` (a torsional spring's ``k_t`` has a direction: follower,
    then reference). A node declares each constant in the order of its formation file;
    the tools take either.
    """
    if not name.startswith(CONSTANT_PREFIX):
        return None
    pair, dot, kind = name[len(CONSTANT_PREFIX):].rpartition('.')
    a, dash, b = pair.partition('-')
    if not (dot and dash and a and b) or '-' in b or kind not in ('k', 'c'):
        return None
    return f'{CONSTANT_PREFIX}{b}-{a}.{kind}'


def check_constant(value, where):
    """
    Return a formation constant (k, c or k_t) as a float, or raise ValueError saying why.

    The one range of every constant (`CONSTANT_RANGE`): a formation file is checked
    against it, the nodes' parameter descriptors carry it, and a live set is checked
    against it again (`Formation.with_constants`).
    """
    return checked_number(value, where, *CONSTANT_RANGE)


def _require_keys(mapping, keys, where):
    for key in keys:
        if key not in mapping:
            raise ValueError(f'{where}: missing key {key!r}')


def _check_vehicles(names, positions, where):
    for name in names:
        if name not in positions:
            raise ValueError(f'{where}: unknown vehicle {name!r} '
                             f'(known: {", ".join(positions)})')


def build_formation(document, source='formation'):
    """
    Build and validate a Formation from a parsed formation document (see module doc).

    Parameters
    ----------
    document : dict
        The parsed YAML.
    source : str
        Names the document in error messages (a file path).

    Raises
    ------
    ValueError
        One line starting with ``source`` that names the offending key, vehicle or edge.

    """
    check_keys(document, _TOP_KEYS, source)
    _require_keys(document, ('leader', 'positions', 'edges'), source)
    leader = document['leader']
    if not isinstance(leader, str) or not leader:
        raise ValueError(f'{source}: leader must be a vehicle name')

    raw_positions = document['positions']
    if not isinstance(raw_positions, dict) or not raw_positions:
        raise ValueError(f'{source}: positions must map vehicle names to [x, y]')
    positions = {leader: (0.0, 0.0)}
    for name, position in raw_positions.items():
        where = f'{source}: positions.{name}'
        if not isinstance(name, str) or not name.replace('_', '').isalnum() \
                or not name[0].isalpha():
            raise ValueError(f'{where}: a vehicle name must be letters, digits and _ '
                             f'starting with a letter (it names a ROS namespace)')
        if not isinstance(position, (list, tuple)) or len(position) != 2:
            raise ValueError(f'{where} must be [x, y]')
        x, y = (checked_number(value, where) for value in position)
        if name == leader:
            if (x, y) != (0.0, 0.0):
                raise ValueError(f'{where} must be [0, 0]: positions are in the leader frame')
            continue
        positions[name] = (x, y)
    if len(positions) < 2:
        raise ValueError(f'{source}: a formation needs at least one follower')
    by_place = {}
    for name, place in positions.items():
        if place in by_place:
            raise ValueError(f'{source}: positions.{name} is the same place as '
                             f'{by_place[place]}')
        by_place[place] = name

    edges = []
    seen = {}
    raw_edges = document['edges']
    if not isinstance(raw_edges, list):
        raise ValueError(f'{source}: edges must be a list')
    for index, raw in enumerate(raw_edges, start=1):
        where = f'{source}: edges[{index}]'
        check_keys(raw, _EDGE_KEYS, where)
        _require_keys(raw, ('vehicles', 'k'), where)
        pair = raw['vehicles']
        if not isinstance(pair, list) or len(pair) != 2:
            raise ValueError(f'{where}: vehicles must be a list of two vehicle names')
        a, b = pair
        _check_vehicles(pair, positions, where)
        if a == b:
            raise ValueError(f'{where}: an edge needs two different vehicles, not {a!r} twice')
        key = frozenset((a, b))
        if key in seen:
            raise ValueError(f'{where}: duplicate edge {a}-{b} (also edges[{seen[key]}])')
        seen[key] = index
        spring = check_constant(raw['k'], f'{where}.k')
        damping = check_constant(raw.get('c', 0.0), f'{where}.c')
        derived = math.dist(positions[a], positions[b])
        desired = checked_number(raw.get('desired_length', derived),
                                 f'{where}.desired_length', 0.0, low_open=True)
        edges.append(Edge(a, b, spring, damping, desired))

    for name in positions:
        if name != leader and not any(name in (edge.a, edge.b) for edge in edges):
            raise ValueError(f'{source}: follower {name!r} has no edge')
    reached, frontier = {leader}, [leader]
    while frontier:
        current = frontier.pop()
        for edge in edges:
            if current in (edge.a, edge.b) and edge.other(current) not in reached:
                reached.add(edge.other(current))
                frontier.append(edge.other(current))
    unreached = [name for name in positions if name not in reached]
    if unreached:
        raise ValueError(f'{source}: follower {unreached[0]!r} is not connected to the leader '
                         f'by any chain of edges')

    springs = []
    raw_springs = document.get('torsional_springs') or []
    if not isinstance(raw_springs, list):
        raise ValueError(f'{source}: torsional_springs must be a list')
    seen_springs = set()
    for index, raw in enumerate(raw_springs, start=1):
        where = f'{source}: torsional_springs[{index}]'
        check_keys(raw, _TORSION_KEYS, where)
        _require_keys(raw, ('follower', 'reference', 'k_t'), where)
        follower, reference = raw['follower'], raw['reference']
        _check_vehicles((follower, reference), positions, where)
        if follower == leader:
            raise ValueError(f'{where}: the leader {leader!r} follows the path, not a spring')
        if frozenset((follower, reference)) not in seen:
            raise ValueError(f'{where}: no edge {follower}-{reference} for the spring to sit on')
        if (follower, reference) in seen_springs:
            raise ValueError(f'{where}: duplicate torsional spring {follower}->{reference}')
        seen_springs.add((follower, reference))
        constant = check_constant(raw['k_t'], f'{where}.k_t')
        dx = positions[reference][0] - positions[follower][0]
        dy = positions[reference][1] - positions[follower][1]
        norm = math.hypot(dx, dy)
        springs.append(TorsionalSpring(follower, reference, constant, (dx / norm, dy / norm)))

    repulsion = dataclass_from(RepulsionParameters, document.get('obstacle_repulsion'),
                               f'{source}: obstacle_repulsion')
    raw = document.get('vehicle_repulsion')
    if isinstance(raw, dict):  # the keys left out keep the defaults of vehicles, not obstacles
        raw = {**asdict(DEFAULT_VEHICLE_REPULSION), **raw}
    vehicle_repulsion = DEFAULT_VEHICLE_REPULSION if raw is None else dataclass_from(
        RepulsionParameters, raw, f'{source}: vehicle_repulsion')

    name = document.get('name', os.path.splitext(os.path.basename(source))[0])
    return Formation(name=str(name), leader=leader, positions=positions, edges=tuple(edges),
                     torsional_springs=tuple(springs),
                     description=str(document.get('description', '')), repulsion=repulsion,
                     vehicle_repulsion=vehicle_repulsion)


def formation_file(name, folder):
    """
    Return the file of a formation named by ``name``: a name of ``folder`` or a path.

    A plain name (no ``/``, no ``.yaml``) is ``<folder>/<name>.yaml``, as ``vee3`` is
    ``config/formations/vee3.yaml``; anything else is a file path, returned as given.
    """
    if not isinstance(name, str) or not name:
        raise ValueError(f'a formation must be a name or a file path, not {name!r}')
    if '/' in name or name.endswith(('.yaml', '.yml')):
        return name
    return os.path.join(folder, f'{name}.yaml')


def load_formation_text(path):
    """
    Return (Formation, YAML text) of the formation file at ``path``, read once.

    The text is the file's document with its name set: ``build_formation`` of it builds
    the same formation, and a formation change hands it to every follower. Raises
    ValueError of one line on bad input, as `load_formation`.
    """
    document = load_yaml(path)
    formation = build_formation(document, source=str(path))
    return formation, yaml.safe_dump({**document, 'name': formation.name}, sort_keys=False)


def load_formation(path):
    """Read and validate a formation file; raise ValueError of one line on bad input."""
    return build_formation(load_yaml(path), source=str(path))


def generate_formation(shape, count, follow_distance=5.0, follow_angle=math.radians(30.0),
                       spring_constant=None, torsional_constant=None, damping=0.2,
                       name=None):
    """
    Return the seed's wedge or vee for any number of vehicles, as a formation document.

    Followers stand in ranks on two rays from the leader at ``follow_angle`` to its rear
    axis (wedge) or front axis (vee): rank r holds f(2r-1) on the left ray and f(2r) on
    the right one, at r times the follow distance (SPEC section 4: 3 robots use rank 1,
    5 robots ranks 1 and 2). Edges: f1-L, f2-L, f1-f2 in rank 1 and, for every later
    rank, each follower to the one ahead of it on its ray and the pair across the rank
    (for 5 robots exactly the seed's 1-L, 2-L, 1-2, 1-3, 2-4, 3-4). Every follower has a
    torsional spring on its edge toward the leader's side.

    Parameters
    ----------
    shape : {'wedge', 'vee'}
        Followers behind (wedge) or ahead of (vee) the leader.
    count : int
        Number of vehicles, the leader included (>= 2).
    follow_distance : float
        Distance between neighbours along a ray [m].
    follow_angle : float
        Angle of the rays from the leader's axis [rad].
    spring_constant, torsional_constant, damping : float, optional
        k [N/m], k_t [N m/rad], c [N s/m]; k and k_t default to the seed's Table 5-2
        (wedge: 1, 3) or 5-3 (vee: 2, 6).
    name : str, optional
        Defaults to ``<shape><count>``.

    Returns
    -------
    dict
        A formation document; `build_formation` turns it into a Formation.

    """
    if shape not in ('wedge', 'vee'):
        raise ValueError(f"shape must be 'wedge' or 'vee', not {shape!r}")
    if isinstance(count, bool) or not isinstance(count, int) or count < 2:
        raise ValueError(f'count must be an integer >= 2, not {count!r}')
    stiff = shape == 'vee'
    spring_constant = (2.0 if stiff else 1.0) if spring_constant is None else spring_constant
    torsional_constant = (6.0 if stiff else 3.0) if torsional_constant is None \
        else torsional_constant
    along = math.cos(follow_angle) * (1.0 if shape == 'vee' else -1.0)
    across = math.sin(follow_angle)
    positions = {'leader': [0.0, 0.0]}
    edges, springs = [], []

    def add_edge(a, b):
        edges.append({'vehicles': [a, b], 'k': spring_constant, 'c': damping})

    for index in range(1, count):
        rank = (index + 1) // 2
        side = 1.0 if index % 2 == 1 else -1.0
        name_i = f'f{index}'
        positions[name_i] = [round(rank * follow_distance * along, 9),
                             round(side * rank * follow_distance * across, 9)]
        ahead = 'leader' if rank == 1 else f'f{index - 2}'
        add_edge(name_i, ahead)
        springs.append({'follower': name_i, 'reference': ahead, 'k_t': torsional_constant})
        if index % 2 == 0:
            add_edge(f'f{index - 1}', name_i)
    # This order is the seed's for 5 robots: 1-L, 2-L, 1-2, 1-3, 2-4, 3-4.
    return {'name': name or f'{shape}{count}', 'leader': 'leader', 'positions': positions,
            'edges': edges, 'torsional_springs': springs}
