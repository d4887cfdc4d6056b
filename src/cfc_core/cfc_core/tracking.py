"""
How the leader drives its path: pure pursuit, a speed profile and a speed loop.

Three laws, each usable alone, and `LeaderController`, which runs them together:

- `pure_pursuit_steering`: the steering angle phi [rad] that puts the rear-axle centre on
  a circle through a lookahead point of the path, with a lookahead distance that grows
  with the speed (`lookahead_distance`, gains in `PurePursuitGains`);
- `SpeedProfile`: the desired speed V_d(s) [m/s] along the path, from rest up to a cruise
  speed at a bounded acceleration, down to 0 at the end at a bounded deceleration, and,
  in arcs, low enough to bound the lateral acceleration (limits in `SpeedLimits`);
- the shared speed loop `cfc_core.speed_control.SpeedController`: the throttle
  force f [N] that makes the vehicle's speed follow V_d (friction and acceleration
  feed-forward, PI with anti-windup).

Why pure pursuit and not Stanley. The vehicle model (`cfc_core.model`) is
referenced at the centre of the rear axle, which is exactly the point pure pursuit
steers: for a rear-axle point the curvature of the circle through a target point is
2 sin(alpha) / l, with no approximation, and phi = atan(L * curvature). Stanley is
defined at the front axle and divides the cross-track error by the speed, so it is
violent starting from rest, which the leader does at every run. Pure pursuit needs
neither the path's heading derivative nor the speed in its law, and its lookahead
starts a turn early, which is what a vehicle needs whose arcs are at the steering limit
(the path's arcs have the radius L / tan(phi_max)) and whose steering rate is limited.

Frames and units: positions and the path are in the path's frame (``map``) [m], headings
[rad] counter-clockwise from x, speeds along the heading [m/s], forces [N], steering
angles [rad] positive left.
"""

import bisect
from dataclasses import dataclass, field
import math

from cfc_core.checks import checked_number
from cfc_core.parameters import check_ranges, described
from cfc_core.speed_control import SpeedController, SpeedLoopGains
import numpy as np

from ._mypyc import mypyc_attr
from .path import DEFAULT_SEARCH_AHEAD, wrap_angle


def _require(condition, message):
    if not condition:
        raise ValueError(message)


@mypyc_attr(native_class=False)
@dataclass(frozen=True)
class PurePursuitGains:
    """
    The lookahead of pure pursuit, Ld = clamp(k V + Ld0, Ld_min, Ld_max).

    A longer lookahead steers more smoothly and starts turns earlier (cutting corners);
    a shorter one tracks closer but reacts harder. Growing it with the speed keeps the
    time to reach the lookahead point roughly constant.

    Attributes
    ----------
    lookahead_gain : float
        k [s], >= 0: lookahead per unit speed.
    lookahead_offset : float
        Ld0 [m], >= 0: lookahead at rest.
    min_lookahead : float
        Ld_min [m], > 0.
    max_lookahead : float
        Ld_max [m], >= Ld_min.

    """

    lookahead_gain: float = field(default=0.4, metadata=described(
        'k of Ld = clamp(k V + Ld0, Ld_min, Ld_max): lookahead per unit speed [s].',
        0.0, 100.0))
    lookahead_offset: float = field(default=0.6, metadata=described(
        'Ld0: lookahead at rest [m].', 0.0, 100.0))
    min_lookahead: float = field(default=0.6, metadata=described(
        'Ld_min: shortest lookahead [m].', 1e-3, 100.0))
    max_lookahead: float = field(default=3.0, metadata=described(
        'Ld_max: longest lookahead [m], >= Ld_min.', 1e-3, 1000.0))

    def __post_init__(self):
        check_ranges(self)
        _require(self.min_lookahead <= self.max_lookahead,
                 f'max_lookahead must be >= min_lookahead ({self.min_lookahead!r} m), '
                 f'not {self.max_lookahead!r}')


def lookahead_distance(speed, gains):
    """
    Return the lookahead distance Ld = clamp(k |V| + Ld0, Ld_min, Ld_max) [m].

    Parameters
    ----------
    speed : float
        Vehicle speed V [m/s].
    gains : PurePursuitGains
        k, Ld0, Ld_min, Ld_max.

    """
    distance = gains.lookahead_gain * abs(speed) + gains.lookahead_offset
    return min(max(distance, gains.min_lookahead), gains.max_lookahead)


def lookahead_point(path, arc_length, lookahead):
    """
    Return the point (x, y) [m] of the path ``lookahead`` metres of arc length ahead.

    Past the end of the path the point continues on the end's tangent, so the vehicle
    arrives at the last waypoint straight rather than steering onto it.

    Parameters
    ----------
    path : cfc_core.path.Path
        The path.
    arc_length : float
        Arc length of the vehicle's closest point on the path [m].
    lookahead : float
        Lookahead distance Ld [m], measured along the path.

    """
    target = arc_length + lookahead
    if target <= path.length:
        x, y, _, _ = path.sample(target)
        return x, y
    x, y, heading, _ = path.sample(path.length)
    beyond = target - path.length
    return x + beyond * math.cos(heading), y + beyond * math.sin(heading)


def pure_pursuit_steering(x, y, yaw, target_x, target_y, wheelbase):
    """
    Return the pure-pursuit steering angle phi = atan(2 L sin(alpha) / l) [rad].

    The circle through the rear-axle centre, tangent to the heading, that passes
    through the target point has the curvature 2 sin(alpha) / l, where alpha is the
    angle from the heading to the target and l the distance to it; a front-steered
    vehicle drives that circle with phi = atan(L * curvature). On a straight path with
    the vehicle on it, l is the lookahead Ld of `lookahead_distance` and this is the
    textbook atan(2 L sin(alpha) / Ld). The law uses the true distance l to the target
    (measured along the path, Ld ahead of the closest point): on an arc of radius R the
    chord is l = 2 R sin(Ld / 2R) and the law gives exactly 1/R, whereas dividing by
    Ld would steer too little and drift outward in every turn.

    Parameters
    ----------
    x, y : float
        Rear-axle centre [m], path frame.
    yaw : float
        Heading theta [rad].
    target_x, target_y : float
        Lookahead point [m], path frame.
    wheelbase : float
        L [m].

    Returns
    -------
    float
        Steering angle [rad], positive left, in (-pi/2, pi/2); not yet clamped to the
        steering limit (the vehicle does that).

    """
    dx, dy = target_x - x, target_y - y
    distance = math.hypot(dx, dy)
    if distance == 0.0:
        return 0.0
    alpha = float(wrap_angle(math.atan2(dy, dx) - yaw))
    return math.atan(2.0 * wheelbase * math.sin(alpha) / distance)


@mypyc_attr(native_class=False)
@dataclass(frozen=True)
class SpeedLimits:
    """
    The limits of the leader's speed profile.

    Attributes
    ----------
    cruise_speed : float
        Speed on the straights [m/s], > 0; must stay below the vehicle's terminal
        speed f_max / (k_d m) so that the throttle can hold it (`check_vehicle`).
    max_acceleration : float
        Acceleration of the ramp from rest and out of turns [m/s^2], > 0.
    max_deceleration : float
        Deceleration before turns and before the end [m/s^2], > 0.
    max_lateral_acceleration : float
        Bound on V^2 |kappa| in arcs [m/s^2], in [1e-3, 1000]: at 1000 an arc of radius
        R slows the leader only above sqrt(1000 R) m/s (55 m/s for R = 3 m), which in
        effect is no bound.
    start_speed : float
        Desired speed at the first waypoint [m/s], in (0, cruise_speed]: the ramp
        V = sqrt(V0^2 + 2 a s) starts from it, since V = sqrt(2 a s) would ask a vehicle
        at rest for no speed at all.
    curvature_preview : float
        How far before an arc the arc's speed already applies [m], >= 0: pure pursuit
        starts the turn about one lookahead early and the steering needs time.
    resolution : float
        Arc-length step of the tabulated profile [m], > 0.

    """

    cruise_speed: float = field(default=2.5, metadata=described(
        'Speed on the straights [m/s]; below the terminal speed f_max / (k_d m).',
        1e-3, 100.0))
    max_acceleration: float = field(default=0.3, metadata=described(
        'Acceleration of the ramp from rest and out of turns [m/s^2].', 1e-3, 100.0))
    max_deceleration: float = field(default=0.3, metadata=described(
        'Deceleration before turns and before the end [m/s^2].', 1e-3, 100.0))
    max_lateral_acceleration: float = field(default=1.0, metadata=described(
        'Bound on V^2 |curvature| in arcs [m/s^2].', 1e-3, 1000.0))
    start_speed: float = field(default=0.2, metadata=described(
        'Desired speed at the first waypoint [m/s], in (0, cruise_speed].', 1e-3, 100.0))
    curvature_preview: float = field(default=2.0, metadata=described(
        'How far before an arc its speed already applies [m].', 0.0, 1000.0))
    resolution: float = field(default=0.02, metadata=described(
        'Arc-length step of the tabulated speed profile [m].', 1e-4, 10.0))

    def __post_init__(self):
        check_ranges(self)
        _require(self.start_speed <= self.cruise_speed,
                 f'start_speed must be in (0, cruise_speed = {self.cruise_speed!r}] m/s, '
                 f'not {self.start_speed!r}')

    def check_vehicle(self, vehicle):
        """
        Refuse limits that ``vehicle`` cannot follow.

        Parameters
        ----------
        vehicle : cfc_core.parameters.VehicleParameters
            The leader's vehicle.

        Raises
        ------
        ValueError
            If the cruise speed is not below the terminal speed f_max / (k_d m) or above
            the speed limit, or if the acceleration or deceleration exceed f_max / m,
            what the throttle alone gives at rest.

        """
        terminal = vehicle.terminal_speed
        _require(self.cruise_speed < terminal,
                 f'cruise_speed {self.cruise_speed!r} m/s must be below the terminal speed '
                 f'{terminal:.3f} m/s (f_max / (k_d m)), where full throttle only '
                 f'balances friction')
        _require(self.cruise_speed <= vehicle.max_speed,
                 f'cruise_speed {self.cruise_speed!r} m/s exceeds max_speed '
                 f'{vehicle.max_speed!r} m/s')
        force_limited = vehicle.max_throttle_force / vehicle.mass
        for name in ('max_acceleration', 'max_deceleration'):
            _require(getattr(self, name) <= force_limited,
                     f'{name} {getattr(self, name)!r} m/s^2 exceeds f_max / m = '
                     f'{force_limited:.3f} m/s^2')


def curvature_speed_limit(curvature, max_lateral_acceleration):
    """
    Return the speed sqrt(a_lat / |kappa|) [m/s] at which V^2 |kappa| = a_lat.

    Parameters
    ----------
    curvature : float or array_like
        Path curvature kappa [1/m]; 0 gives ``inf``.
    max_lateral_acceleration : float
        a_lat [m/s^2]; ``inf`` gives ``inf``.

    """
    curvature = np.abs(np.asarray(curvature, dtype=float))
    with np.errstate(divide='ignore'):
        return np.sqrt(max_lateral_acceleration / curvature)


class SpeedProfile:
    """
    Desired speed along a path: ramp up, cruise, slow in arcs, stop at the end.

    The profile is tabulated every ``limits.resolution`` metres of arc length. Its
    ceiling is the cruise speed, lowered to `curvature_speed_limit` over every arc and
    the ``curvature_preview`` before it, and 0 at the end. A forward pass then bounds
    the rise, V_i = min(ceiling_i, sqrt(V_(i-1)^2 + 2 a_max ds)) from V_0 =
    ``start_speed``, and a backward pass the fall, V_i = min(V_i, sqrt(V_(i+1)^2 +
    2 d_max ds)): a vehicle that follows V(s) accelerates at V dV/ds, at most a_max,
    and brakes at most d_max, and near the end V = sqrt(2 d_max (length - s)).
    """

    def __init__(self, path, limits, vehicle):
        """
        Tabulate the profile of ``path``.

        Parameters
        ----------
        path : cfc_core.path.Path
            The path to drive.
        limits : SpeedLimits
            Cruise speed and bounds.
        vehicle : cfc_core.parameters.VehicleParameters
            The vehicle; the limits are checked against it (`SpeedLimits.check_vehicle`).

        """
        limits.check_vehicle(vehicle)
        self.limits = limits
        self.length = path.length
        count = max(2, int(math.ceil(path.length / limits.resolution)) + 1)
        s = np.linspace(0.0, path.length, count)
        ceiling = np.full(count, limits.cruise_speed)
        for segment, start in zip(path.segments, path.segment_starts):
            if segment.curvature == 0.0:
                continue
            in_arc = (s >= start - limits.curvature_preview) & (s <= start + segment.length)
            ceiling[in_arc] = np.minimum(ceiling[in_arc], curvature_speed_limit(
                segment.curvature, limits.max_lateral_acceleration))
        ceiling[-1] = 0.0
        speed = ceiling.copy()
        step = np.diff(s)
        speed[0] = min(limits.start_speed, ceiling[0])
        for i in range(1, count):
            speed[i] = min(speed[i], math.sqrt(speed[i - 1] ** 2
                                               + 2.0 * limits.max_acceleration * step[i - 1]))
        for i in range(count - 2, -1, -1):
            speed[i] = min(speed[i], math.sqrt(speed[i + 1] ** 2
                                               + 2.0 * limits.max_deceleration * step[i]))
        self.arc_lengths = s
        self.speeds = speed
        # dV/dt = V dV/ds, per interval, assigned to the interval's start.
        slope = np.diff(speed ** 2) / (2.0 * step)
        self.accelerations = np.append(slope, 0.0)
        # The same tables as lists, for one point at a time (a controller's step).
        self._table = (s.tolist(), speed.tolist(), self.accelerations.tolist())

    def _index(self, arc_length):
        arc_lengths = self._table[0]
        return min(max(bisect.bisect_right(arc_lengths, arc_length) - 1, 0),
                   len(arc_lengths) - 1)

    def desired_speed(self, arc_length):
        """
        Return the desired speed V_d [m/s] at ``arc_length`` [m] (arrays too).

        Before the start it is the start speed; at and after the end, 0.
        """
        if isinstance(arc_length, float):
            if arc_length >= self.length:
                return 0.0
            arc_lengths, speeds, _ = self._table
            if arc_length <= arc_lengths[0]:
                return speeds[0]
            i = self._index(arc_length)
            slope = (speeds[i + 1] - speeds[i]) / (arc_lengths[i + 1] - arc_lengths[i])
            return slope * (arc_length - arc_lengths[i]) + speeds[i]  # as np.interp
        arc_length = np.asarray(arc_length, dtype=float)
        speed = np.interp(arc_length, self.arc_lengths, self.speeds)
        speed = np.where(arc_length >= self.length, 0.0, speed)
        return float(speed) if speed.ndim == 0 else speed

    def desired_acceleration(self, arc_length):
        """Return dV_d/dt = V_d dV_d/ds [m/s^2] at ``arc_length`` [m]; 0 past the end."""
        if isinstance(arc_length, float):
            return 0.0 if arc_length >= self.length else self._table[2][self._index(arc_length)]
        index = np.searchsorted(self.arc_lengths, arc_length, side='right') - 1
        index = np.clip(index, 0, len(self.arc_lengths) - 1)
        acceleration = np.where(np.asarray(arc_length) >= self.length, 0.0,
                                self.accelerations[index])
        return float(acceleration) if acceleration.ndim == 0 else acceleration


@mypyc_attr(native_class=False)
@dataclass(frozen=True)
class LeaderCommand:
    """
    One output of `LeaderController.update`, with what it was computed from.

    Attributes
    ----------
    throttle_force : float
        f [N], within the force limit.
    steering_angle : float
        phi [rad], within the steering limit.
    desired_speed : float
        V_d [m/s] from the profile.
    arc_length : float
        Arc length of the vehicle's closest point on the path [m].
    cross_track_error : float
        Lateral offset of the rear-axle centre from the path [m], positive left.
    lookahead : float
        Lookahead distance used [m].
    finished : bool
        Whether the vehicle has reached the end of the path; it then brakes to rest.

    """

    throttle_force: float
    steering_angle: float
    desired_speed: float
    arc_length: float
    cross_track_error: float
    lookahead: float
    finished: bool
    blocked_by: int = -1  # the obstacle the leader yields to (`cfc_core.yielding`)
    stop_distance: float = math.inf  # [m] to where it stops short of it
    paced: bool = False  # the speed cap (`cfc_core.pacing`) was below the profile's speed


class LeaderController:
    """
    Drive a vehicle along a path: pure pursuit, speed profile and speed loop together.

    The closest point of the path is searched near the previous one (see
    `cfc_core.path.Path.closest`), so a path that crosses itself is followed lap by
    lap. Once the closest point is within ``arrival_tolerance`` of the end, the
    controller is finished: the desired speed stays 0, the vehicle brakes to rest, and
    the steering holds its last command.
    """

    def __init__(self, path, vehicle, pursuit_gains=None, speed_limits=None,
                 speed_gains=None, arrival_tolerance=0.02, yielding=None):
        """
        Set up the three laws for ``path`` and ``vehicle``.

        Parameters
        ----------
        path : cfc_core.path.Path
            The path.
        vehicle : cfc_core.parameters.VehicleParameters
            The vehicle driven.
        pursuit_gains : PurePursuitGains, optional
            Default `PurePursuitGains()`.
        speed_limits : SpeedLimits, optional
            Default `SpeedLimits()`; checked against the vehicle.
        speed_gains : SpeedLoopGains, optional
            Default `SpeedLoopGains()`.
        arrival_tolerance : float
            Remaining arc length [m] at which the run is over, > 0.
        yielding : cfc_core.yielding.PathYield, optional
            The obstacles on the path it stops short of; none by default.

        """
        checked_number(arrival_tolerance, 'arrival_tolerance', 0.0, low_open=True, unit='m')
        self.path = path
        self.vehicle = vehicle
        self.pursuit_gains = pursuit_gains or PurePursuitGains()
        self.profile = SpeedProfile(path, speed_limits or SpeedLimits(), vehicle)
        self.speed_controller = SpeedController(speed_gains or SpeedLoopGains(), vehicle)
        self.arrival_tolerance = arrival_tolerance
        self.yielding = yielding
        self.reset()

    def reset(self):
        """Start over: search the whole path next time, clear the speed loop."""
        self.arc_length = None
        self.finished = False
        self.steering_angle = 0.0
        self.speed_controller.reset()
        if self.yielding is not None:
            self.yielding.ramp = None

    def update(self, x, y, yaw, speed, dt, speed_cap=math.inf):
        """
        Return the command for the vehicle at the given pose, for the next ``dt`` seconds.

        Parameters
        ----------
        x, y : float
            Rear-axle centre [m], path frame.
        yaw : float
            Heading [rad].
        speed : float
            Speed [m/s].
        dt : float
            Control period [s], > 0.
        speed_cap : float
            [m/s] a cap on the profile's speed (the formation's pacing: `cfc_core.pacing`);
            while it binds the feed-forward acceleration is 0.

        Returns
        -------
        LeaderCommand
            Throttle and steering, and the quantities behind them.

        """
        if not dt > 0.0:  # (its message made only then: this runs at every step)
            _require(False, f'dt must be > 0 s, not {dt!r}')
        window = max(DEFAULT_SEARCH_AHEAD, 3.0 * abs(speed) * dt)
        arc_length, _, cross_track_error = self.path.closest(
            (x, y), hint_s=self.arc_length, window=window)
        self.arc_length = arc_length
        if self.path.length - arc_length <= self.arrival_tolerance:
            self.finished = True
        lookahead = lookahead_distance(speed, self.pursuit_gains)
        held = None  # a stop short of an obstacle
        paced = False
        if self.finished:
            desired_speed, desired_acceleration = 0.0, 0.0
        else:
            target_x, target_y = lookahead_point(self.path, arc_length, lookahead)
            self.steering_angle = max(-self.vehicle.max_steering_angle, min(
                self.vehicle.max_steering_angle,
                pure_pursuit_steering(x, y, yaw, target_x, target_y, self.vehicle.wheelbase)))
            desired_speed = self.profile.desired_speed(arc_length)
            desired_acceleration = self.profile.desired_acceleration(arc_length)
            if speed_cap < desired_speed:
                desired_speed, desired_acceleration, paced = speed_cap, 0.0, True
            if self.yielding is not None:
                held = self.yielding.limit(arc_length, speed, desired_speed,
                                           desired_acceleration, dt,
                                           self.profile.limits.max_acceleration)
                desired_speed, desired_acceleration = held[:2]
        throttle = self.speed_controller.update(desired_speed, speed, dt, desired_acceleration)
        if self.finished and speed > 0.0:
            # Brake hard to rest: the speed loop alone would only let V decay toward 0.
            throttle = -self.vehicle.max_throttle_force
        if held is not None and held.brake:
            # Brake hard short of an obstacle, or wait at rest. This replaces the loop's
            # command: its integral would wind on an error it does not act on.
            self.speed_controller.reset()
            throttle = -self.vehicle.max_throttle_force if speed > 0.0 else 0.0
        blocked_by, stop_distance = (held.blocked_by, held.stop_distance) if held \
            else (-1, math.inf)
        return LeaderCommand(throttle_force=throttle, steering_angle=self.steering_angle,
                             desired_speed=desired_speed, arc_length=arc_length,
                             cross_track_error=cross_track_error, lookahead=lookahead,
                             finished=self.finished, blocked_by=blocked_by,
                             stop_distance=stop_distance, paced=paced)
