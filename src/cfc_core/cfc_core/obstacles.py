"""
Circular obstacles and the followers' repulsion from them (SPEC section 9, seed ch. 7).

An obstacle is a disc in the map frame. A follower is repelled by every obstacle whose
*body clearance* ``d`` is within the sensing range ``d_0``: ``d`` is the distance from
the vehicle's body (the rectangle of `cfc_core.body`) to the disc, negative when they
overlap. Khatib's potential field (1986) on that clearance::

    F = k_o (1/d - 1/d_0) / d^2 n_hat           for d_min <= d < d_0
    F = F(d_min)                                for d < d_min (capped: always finite)
    F = 0                                       for d >= d_0
    U = 1/2 k_o (1/d - 1/d_0)^2                 for d_min <= d < d_0, 0 beyond d_0

Below ``d_min`` the potential goes on linearly, ``U(d_min) + |F(d_min)| (d_min - d)``,
so that the force is minus its gradient everywhere. ``n_hat`` is the unit vector from
the disc's nearest point to the body's nearest point (the direction in which a
translation of the body raises the clearance fastest); with the centre inside the body
it points so that the body moves off the disc through its nearest side.

The field is taken at the *anticipated* clearance ``d_a = d - tau max(c, 0)``, with
``c = -v . n_hat`` the speed at which the body's translation closes on the disc (``v``
its velocity, along its heading) and ``tau`` the lookahead [s]; ``U`` stays that of
``d`` itself (the pose's potential, what the monitor publishes)::

    F = F_Khatib(d - tau max(c, 0)) n_hat       (d_a below d_min: capped, as above)

Why: the field of ``d`` alone rises as ``1/d^3`` and is 0.5 N at 1.1 m, so a follower
that drives at a post head-on at 2.5 m/s began to turn only about 1 m from it, and a
front-steered vehicle, which cannot move sideways, then needs more than that to get
round: it came within 0.34 m of a post of ``config/experiments/gate_straight.yaml``.
With the lookahead the follower turns (and its desired speed falls) where it would
reach the post within ``tau``: ``d_dot >= -(d - d*) / tau`` near the balance ``d*``, the
condition of a control barrier function, which the field enforces softly. Passing
abeam (``c = 0``) and moving away nothing changes; ``tau = 0`` is the field of the pose.
The rotation of the body is left out of ``c`` (its rear corners swing by at most
``body_overhang`` times the yaw rate).

SPEC section 9 writes the clearance of a disc body of diameter w about the reference
point, ``|r_i - c_o| - R_o - w/2``, with ``n_hat`` from ``c_o`` to ``r_i``. The body
here is the rectangle the metrics measure clearance on; for an obstacle abeam of the
reference point the two agree exactly (``test/test_obstacles.py``).

The leader is not repelled: its waypoints are the user's obstacle-free route, and
`check_course` refuses obstacles on it at the start; one that appears on it during the
run (on ``/obstacles``) it stops short of (`cfc_core.yielding`).

An obstacles file (YAML), or an experiment's ``obstacles`` key, holds::

    obstacles:                       # map frame [m]
      - {x: 60.0, y: 3.4, radius: 1.0}
      - {x: 80.0, y: 0.0, radius: 1.0, appear: 20.0, vanish: 40.0}

``appear`` and ``vanish`` [s] (an experiment's only, optional: from the start, never)
count from the leader's start, as a formation change's ``at``: the obstacle is there
from ``appear`` until ``vanish`` (`TimedObstacle`, `obstacle_sets`).

Live, ``/obstacles`` holds the whole set, and a set applies from its stamp
(`ObstacleSchedule`): a stamp at or before the latest instant a node has (0 included)
means "from the next step", a later one "from then" (a run hands out its timed sets so,
before they act: the same step in every run and in both engines).

One rule says what an obstacle may be, `obstacle`: x and y finite and within
``MAX_COORDINATE`` of the origin (`cfc_core.pose_track`, the same bound as a vehicle's
state), the radius finite, > 0 and at most that. The start-up check (`build_obstacles`)
and the live one (``/obstacles``, `cfc_common.conversions.obstacles_of`) both apply it.
"""

from dataclasses import asdict, dataclass, field
import math
from typing import NamedTuple

from .body import reach as body_reach
from .checks import checked_number
from .parameters import check_ranges, described
from .pose_track import MAX_COORDINATE
from .yaml_io import check_keys, load_yaml

_OBSTACLE_KEYS = {'x', 'y', 'radius'}
_TIMED_KEYS = _OBSTACLE_KEYS | {'appear', 'vanish'}


@dataclass(frozen=True)
class Obstacle:
    """A disc in the map frame: centre (x, y) [m], radius [m] (> 0)."""

    x: float
    y: float
    radius: float


@dataclass(frozen=True)
class RepulsionParameters:
    """
    k_o, d_0, d_min and tau of the repulsion law (module docstring); formation parameters.

    The defaults keep the followers of the gate and corner experiments (``config/
    experiments/gate_straight.yaml``, ``corner_racetrack.yaml``) 0.5 m or more off the
    obstacles (0.71 m and 1.03 m; 0.34 m and 0.37 m without the lookahead; without the
    repulsion a follower drives into each).
    """

    gain: float = field(default=1.0, metadata=described(
        'k_o of F = k_o (1/d - 1/d_0) / d^2 [N m^3].', 0.0, 1e4))
    sensing_range: float = field(default=3.0, metadata=described(
        'd_0: obstacles whose body clearance is below this repel [m].', 1e-3, 100.0))
    min_clearance: float = field(default=0.1, metadata=described(
        'd_min: below this clearance the force stays at its value there [m].', 1e-3, 100.0))
    lookahead: float = field(default=1.0, metadata=described(
        'tau: the force acts at the clearance d - tau * (closing speed) [s].', 0.0, 10.0))

    def __post_init__(self):
        check_ranges(self)
        if self.min_clearance >= self.sensing_range:
            raise ValueError(f'min_clearance must be below sensing_range '
                             f'({self.sensing_range:g}), not {self.min_clearance:g}')

    def anticipated(self, clearance, closing_speed):
        """Return the clearance [m] the force acts at: ``d - tau max(closing, 0)``."""
        return clearance - self.lookahead * max(closing_speed, 0.0)

    def reach(self, speed):
        """Return the largest clearance [m] at which a body closing at ``speed`` is repelled."""
        return self.sensing_range + self.lookahead * abs(speed)

    def magnitude(self, clearance):
        """Return |F| [N] at body clearance ``clearance`` [m] (capped below d_min)."""
        if clearance >= self.sensing_range:
            return 0.0
        d = max(clearance, self.min_clearance)
        return self.gain * (1.0 / d - 1.0 / self.sensing_range) / (d * d)

    def potential(self, clearance):
        """Return U [J] at ``clearance`` [m]; linear below d_min, so that F = -dU/dd."""
        if clearance >= self.sensing_range:
            return 0.0
        d = max(clearance, self.min_clearance)
        energy = 0.5 * self.gain * (1.0 / d - 1.0 / self.sensing_range) ** 2
        if clearance < self.min_clearance:
            energy += self.magnitude(self.min_clearance) * (self.min_clearance - clearance)
        return energy

    def blended(self, other, s):
        """Return the parameters a fraction ``s`` of the way from these to ``other``."""
        if s <= 0.0:
            return self
        if s >= 1.0:
            return other
        return RepulsionParameters(
            *((1.0 - s) * getattr(self, name) + s * getattr(other, name)
              for name in ('gain', 'sensing_range', 'min_clearance', 'lookahead')))


class ObstacleForce(NamedTuple):
    """The repulsion of one obstacle on a follower: world frame [N], its clearance [m]."""

    # the obstacle's place in the list (its index on /obstacles); the name hides tuple's
    # index(), which mypy (the compiled build, setup.py) would refuse unless told
    index: int  # type: ignore[assignment]
    clearance: float
    force: tuple  # (x, y)
    potential: float  # U [J]


def body_clearance(x, y, yaw, vehicle, obstacle):
    """
    Return (clearance [m], n_hat) of the body at pose (x, y, yaw) from ``obstacle``.

    ``vehicle`` is a `VehicleParameters` (its body rectangle, `cfc_core.body`). The
    clearance is negative when body and disc overlap; ``n_hat`` (x, y) is the direction
    in which moving the body raises it (module docstring).
    """
    cos_yaw, sin_yaw = math.cos(yaw), math.sin(yaw)
    dx, dy = obstacle.x - x, obstacle.y - y
    u, v = cos_yaw * dx + sin_yaw * dy, -sin_yaw * dx + cos_yaw * dy  # body frame
    rear = -vehicle.body_overhang
    front = vehicle.wheelbase + vehicle.body_overhang
    half = 0.5 * vehicle.body_width
    nearest_u, nearest_v = min(max(u, rear), front), min(max(v, -half), half)
    off_u, off_v = u - nearest_u, v - nearest_v
    distance = math.hypot(off_u, off_v)
    if distance > 0.0:
        nu, nv = -off_u / distance, -off_v / distance
    else:  # the centre is in the body: leave through the nearest side
        depths = ((u - rear, 1.0, 0.0), (front - u, -1.0, 0.0),
                  (v + half, 0.0, 1.0), (half - v, 0.0, -1.0))
        depth, nu, nv = min(depths)
        distance = -depth
    return (distance - obstacle.radius,
            (cos_yaw * nu - sin_yaw * nv, sin_yaw * nu + cos_yaw * nv))


def repulsion(obstacles, x, y, yaw, vehicle, parameters, speed=0.0):
    """
    Return the `ObstacleForce` of every obstacle within sensing range of the body.

    ``speed`` [m/s] is the vehicle's along its heading ``yaw``: the force acts at the
    anticipated clearance (`RepulsionParameters.anticipated`); 0 gives the field of the
    pose alone. Obstacles that exert no force give no entry; the rest come in the
    list's order. The potential is that of the clearance itself.
    """
    far = parameters.reach(speed)
    reach = body_reach(vehicle) + far
    velocity_x, velocity_y = speed * math.cos(yaw), speed * math.sin(yaw)
    forces = []
    for index, obstacle in enumerate(obstacles):
        if math.hypot(obstacle.x - x, obstacle.y - y) - obstacle.radius >= reach:
            continue  # too far for any body point to sense it
        clearance, (nx, ny) = body_clearance(x, y, yaw, vehicle, obstacle)
        if clearance >= far:
            continue
        closing = -(velocity_x * nx + velocity_y * ny)
        magnitude = parameters.magnitude(parameters.anticipated(clearance, closing))
        if magnitude == 0.0:
            continue
        forces.append(ObstacleForce(index, clearance, (magnitude * nx, magnitude * ny),
                                    parameters.potential(clearance)))
    return tuple(forces)


def _checked(value, where, positive=False):
    # A coordinate within the plausible world (`cfc_core.pose_track`), a radius in it.
    return checked_number(value, where, 0.0 if positive else -MAX_COORDINATE,
                          MAX_COORDINATE, low_open=positive, unit='m')


def obstacle(x, y, radius, where):
    """
    Return the `Obstacle` (x, y, radius), or raise ValueError of one line naming its field.

    The one rule of an obstacle (module docstring), at start and live: ``where`` names
    the entry (``file.yaml: obstacles[2]``, ``/obstacles: obstacles[1]``).
    """
    return Obstacle(_checked(x, f'{where}.x'), _checked(y, f'{where}.y'),
                    _checked(radius, f'{where}.radius', positive=True))


@dataclass(frozen=True)
class TimedObstacle:
    """An obstacle of an experiment, there from ``appear`` until ``vanish`` [s]."""

    obstacle: Obstacle
    appear: float = 0.0
    vanish: float = math.inf

    def entry(self):
        """Return its obstacles file entry, with ``appear`` and ``vanish`` where set."""
        entry = asdict(self.obstacle)
        if self.appear > 0.0:
            entry['appear'] = self.appear
        if math.isfinite(self.vanish):
            entry['vanish'] = self.vanish
        return entry


def _entries(entries, source, keys):
    if not isinstance(entries, list):
        raise ValueError(f'{source}: obstacles must be a list of {{x, y, radius}}')
    for index, entry in enumerate(entries, start=1):
        where = f'{source}: obstacles[{index}]'
        check_keys(entry, keys, where)
        for key in _OBSTACLE_KEYS:
            if key not in entry:
                raise ValueError(f'{where}: missing key {key!r}')
        yield where, entry, obstacle(entry['x'], entry['y'], entry['radius'], where)


def build_obstacles(entries, source):
    """
    Return a tuple of `Obstacle` from a list of ``{x, y, radius}`` mappings.

    Raises ValueError of one line naming ``source`` and the entry's field.
    """
    return tuple(disc for _, _, disc in _entries(entries, source, _OBSTACLE_KEYS))


def build_timed_obstacles(entries, source, time_limit=math.inf):
    """
    Return a tuple of `TimedObstacle` from ``{x, y, radius[, appear][, vanish]}`` mappings.

    ``appear`` finite, >= 0 and before ``time_limit`` [s]; ``vanish`` finite and after
    ``appear``. Raises ValueError of one line naming ``source`` and the entry's field.
    """
    timed = []
    for where, entry, disc in _entries(entries, source, _TIMED_KEYS):
        appear = checked_number(entry.get('appear', 0.0), f'{where}.appear', 0.0, unit='s')
        if appear >= time_limit:
            raise ValueError(f'{where}.appear: {appear:g} s is at or beyond the time limit '
                             f'({time_limit:g} s)')
        vanish = math.inf
        if 'vanish' in entry:
            vanish = checked_number(entry['vanish'], f'{where}.vanish', appear,
                                    low_open=True, unit='s')
        timed.append(TimedObstacle(disc, appear, vanish))
    return tuple(timed)


def obstacle_sets(timed):
    """
    Return ((t [s], obstacles), ...): the set of ``timed`` in force from each time t.

    The first is at 0; each later one where an obstacle appears or vanishes (and the set
    changes), in time order; within a set the obstacles keep the list's order.
    """
    times = sorted({0.0} | {o.appear for o in timed}
                   | {o.vanish for o in timed if math.isfinite(o.vanish)})
    sets = []
    for t in times:
        present = tuple(o.obstacle for o in timed if o.appear <= t < o.vanish)
        if not sets or sets[-1][1] != present:
            sets.append((t, present))
    return tuple(sets)


def _load(path):
    document = load_yaml(path)
    if not isinstance(document, dict) or 'obstacles' not in document:
        raise ValueError(f'{path}: expected a mapping with the key obstacles')
    check_keys(document, {'obstacles'}, str(path))
    return document['obstacles']


def load_obstacles(path):
    """Read an obstacles file (module docstring); raise ValueError of one line on bad input."""
    return build_obstacles(_load(path), str(path))


def load_timed_obstacles(path, time_limit=math.inf):
    """Read an experiment's obstacles file, ``appear`` and ``vanish`` allowed."""
    return build_timed_obstacles(_load(path), str(path), time_limit)


def obstacles_document(obstacles):
    """Return obstacles (`Obstacle` or `TimedObstacle`) as an obstacles file's document."""
    return {'obstacles': [o.entry() if isinstance(o, TimedObstacle) else asdict(o)
                          for o in obstacles]}


class ObstacleSchedule:
    """
    The obstacles in force at each instant: sets that apply from their stamps.

    `add` takes a set from ``from_ns``; one from at or before the latest instant asked
    for (`at`), or from None, applies from the next instant, so that a set published
    live with any stamp replaces the one in force. Of sets from the same instant the
    last added holds.
    """

    def __init__(self, obstacles=()):
        self.sets = [(0, tuple(obstacles))]  # (from [ns], obstacles), in from order
        self.latest = None  # [ns] the latest instant asked for
        self.count = 0  # the sets added

    def add(self, obstacles, from_ns=None):
        """Take the set ``obstacles`` (`Obstacle`) from ``from_ns`` (module docstring)."""
        if self.latest is not None and (from_ns is None or from_ns <= self.latest):
            from_ns = self.latest + 1
        elif from_ns is None:
            from_ns = 0
        entry = (int(from_ns), tuple(obstacles))
        index = len(self.sets)
        while index > 0 and self.sets[index - 1][0] > entry[0]:
            index -= 1
        self.sets.insert(index, entry)
        self.count += 1

    @property
    def newest(self):
        """Return the set in force last of those held (from the latest instant)."""
        return self.sets[-1][1]

    def at(self, t_ns):
        """Return the set in force at ``t_ns`` (the sets before it are forgotten)."""
        self.latest = t_ns if self.latest is None else max(self.latest, t_ns)
        while len(self.sets) > 1 and self.sets[1][0] <= t_ns:
            self.sets.pop(0)
        return self.sets[0][1]


def check_course(obstacles, path, start_poses, vehicle, where='obstacles', spacing=0.25):
    """
    Raise ValueError (one line) for an obstacle on a waypoint, a start or the leader's path.

    ``path`` is the leader's `cfc_core.path.Path` (its waypoints, and its points every
    ``spacing`` metres: the leader, which is not repelled, must not drive into an
    obstacle); ``start_poses`` maps every vehicle to its start (x, y, yaw), where its
    body must be clear of every obstacle.
    """
    for index, obstacle in enumerate(obstacles, start=1):
        entry = f'{where}[{index}]'
        for number, (wx, wy) in enumerate(path.waypoints, start=1):
            if math.hypot(wx - obstacle.x, wy - obstacle.y) <= obstacle.radius:
                raise ValueError(f'{entry} covers waypoint {number} ({wx:g}, {wy:g})')
        for name, (x, y, yaw) in start_poses.items():
            if body_clearance(x, y, yaw, vehicle, obstacle)[0] <= 0.0:
                raise ValueError(f'{entry} covers the start of {name} at '
                                 f'({x:.2f}, {y:.2f})')
    if not obstacles:
        return
    arc, xs, ys, headings, _ = path.sample_uniform(spacing)
    for s, x, y, yaw in zip(arc, xs, ys, headings):
        for index, obstacle in enumerate(obstacles, start=1):
            if body_clearance(float(x), float(y), float(yaw), vehicle, obstacle)[0] <= 0.0:
                raise ValueError(f"{where}[{index}] is on the leader's path at {s:.1f} m: "
                                 f'the leader is not repelled (move the obstacle or the '
                                 f'waypoints)')
