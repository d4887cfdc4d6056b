"""
The leader's path through a list of waypoints: straight lines and arcs (seed ch. 5).

Construction (`generate_path`, SPEC section 3, seed "Trajectory Generation Algorithm"):

1. the first segment is the straight line from waypoint 1 to waypoint 2 (Fig. 5-6);
2. at every later waypoint k the path keeps the heading it arrives with and turns on an
   arc of the turning radius R, whose centre lies R to the left or to the right of
   waypoint k, by the sign of the cross product of the heading and the vector from
   waypoint k to waypoint k+1 (Fig. 5-8); the arc sweeps until the heading points at
   waypoint k+1, and a straight line runs from there (the tangent point) to waypoint k+1
   (Fig. 5-7).

So the path passes *through* every waypoint and the arc of a turn starts *at* its
waypoint: the seed's vector ``w2c`` runs "from a waypoint (the second waypoint in this
example) to the center point", i.e. the turn's circle touches the waypoint, and "after
sweeping through the arc, alpha, the path segment is completed with a straight line
segment that begins at the endpoint of the current arc and continues to the next
waypoint". Every straight therefore ends exactly at its waypoint, and the path overshoots
a sharp corner on the outside of the waypoint rather than cutting it.

All coordinates are metres in the waypoints' frame (``map``); headings are radians,
counter-clockwise from x; curvature is 1/m, positive for a left (counter-clockwise) turn;
``s`` is the arc length along the path from waypoint 1 [m].
"""

import bisect
from dataclasses import dataclass
import math
from typing import Any, Tuple

import numpy as np

from ._mypyc import mypyc_attr
from .waypoints import format_waypoint, load_waypoints, validate_waypoints

TWO_PI = 2.0 * math.pi
# Sines of the angle between the heading and the next leg below this count as collinear.
COLLINEAR_TOLERANCE = 1e-12
# A tangent point closer than this to its waypoint [m] leaves no straight to draw; a
# waypoint this close outside the turning circle is reached at the end of the arc.
LENGTH_TOLERANCE = 1e-9
# Rounding can turn a sweep of +0 into 2 pi - epsilon [rad]. A genuine sweep this close to
# 2 pi needs a waypoint nanometres behind the previous one, which nobody writes.
FULL_TURN_TOLERANCE = 1e-9
# closest() with a hint searches from hint - this [m] to hint + window.
DEFAULT_SEARCH_BEHIND = 2.0
DEFAULT_SEARCH_AHEAD = 5.0


def wrap_angle(angle):
    """Return ``angle`` [rad] wrapped to [-pi, pi), elementwise for arrays."""
    if isinstance(angle, float):
        return (angle + math.pi) % TWO_PI - math.pi
    return (np.asarray(angle) + math.pi) % TWO_PI - math.pi


@mypyc_attr(native_class=False)
@dataclass(frozen=True)
class Line:
    """
    A straight segment from ``start`` to ``end``, driven in that direction.

    Attributes
    ----------
    start : tuple of float
        (x, y) of the first point [m].
    end : tuple of float
        (x, y) of the last point [m]; must differ from ``start``.

    """

    start: Any  # (x, y): any pair (compiled code reads a field as its annotation says)
    end: Any  # (x, y)

    def __post_init__(self):
        if self.length <= 0.0:
            raise ValueError(f'a line needs two distinct points, got {self.start} twice')

    @property
    def length(self) -> Any:
        """Length [m]."""
        return math.hypot(self.end[0] - self.start[0], self.end[1] - self.start[1])

    @property
    def heading(self) -> Any:
        """Direction of travel [rad], counter-clockwise from x."""
        return math.atan2(self.end[1] - self.start[1], self.end[0] - self.start[0])

    # A line keeps its heading and has no curvature [1/m].
    @property
    def start_heading(self) -> Any:
        """Direction of travel at the first point [rad]: `heading`."""
        return self.heading

    @property
    def end_heading(self) -> Any:
        """Direction of travel at the last point [rad]: `heading`."""
        return self.heading

    curvature = 0.0

    @property
    def start_point(self) -> Any:
        """(x, y) where the segment begins [m]."""
        return self.start

    @property
    def end_point(self) -> Any:
        """(x, y) where the segment ends [m]."""
        return self.end

    def evaluate(self, t):
        """
        Return (x [m], y [m], heading [rad]) at local arc lengths ``t`` [m] (arrays).

        ``t`` runs from 0 at ``start`` to `length` at ``end``.
        """
        heading = self.heading
        if isinstance(t, float):
            return (self.start[0] + t * math.cos(heading),
                    self.start[1] + t * math.sin(heading), heading)
        t = np.asarray(t, dtype=float)
        return (self.start[0] + t * math.cos(heading), self.start[1] + t * math.sin(heading),
                np.full_like(t, heading))

    def project(self, point, t_min=0.0, t_max=None):
        """
        Return the closest point of the part [t_min, t_max] of the segment to ``point``.

        Parameters
        ----------
        point : sequence of float
            (x, y) [m].
        t_min, t_max : float
            Local arc lengths [m] bounding the searched part; default the whole segment.

        Returns
        -------
        (float, float)
            The local arc length of the closest point [m] and the distance to it [m].

        """
        t_max = self.length if t_max is None else t_max
        return _project_on_line(point[0], point[1], self.start[0], self.start[1],
                                self.heading, t_min, t_max)


def _project_on_line(px: float, py: float, start_x: float, start_y: float, heading: float,
                     t_min: float, t_max: float) -> Tuple[float, float]:
    """`Line.project` on floats, typed (compiled: C's arithmetic, in Python's order)."""
    cos_h, sin_h = math.cos(heading), math.sin(heading)
    along = (px - start_x) * cos_h + (py - start_y) * sin_h
    t = min(max(along, t_min), t_max)
    x = start_x + t * cos_h
    y = start_y + t * sin_h
    return t, math.hypot(px - x, py - y)


@mypyc_attr(native_class=False)
@dataclass(frozen=True)
class Arc:
    """
    A circular arc about ``center``, from the polar angle ``start_angle`` through ``sweep``.

    Attributes
    ----------
    center : tuple of float
        (x, y) of the centre [m].
    radius : float
        Radius [m], > 0.
    start_angle : float
        Polar angle of the first point seen from the centre [rad], counter-clockwise
        from x.
    sweep : float
        Signed angle swept [rad]: positive counter-clockwise (a left turn), negative
        clockwise (a right turn); 0 < |sweep| < 2 pi.

    """

    center: Any  # (x, y)
    radius: float
    start_angle: float
    sweep: float

    def __post_init__(self):
        if not self.radius > 0.0:
            raise ValueError(f'an arc needs a radius > 0, got {self.radius!r}')
        if not 0.0 < abs(self.sweep) < TWO_PI:
            raise ValueError(f'an arc needs 0 < |sweep| < 2 pi, got {self.sweep!r}')

    @property
    def direction(self) -> Any:
        """+1.0 for a counter-clockwise (left) arc, -1.0 for a clockwise (right) one."""
        return math.copysign(1.0, self.sweep)

    @property
    def length(self) -> Any:
        """Length R |sweep| [m]."""
        return self.radius * abs(self.sweep)

    @property
    def curvature(self) -> Any:
        """Signed curvature [1/m]: +1/R for a left arc, -1/R for a right one."""
        return self.direction / self.radius

    @property
    def start_heading(self) -> Any:
        """Direction of travel at the first point [rad]."""
        return float(wrap_angle(self.start_angle + self.direction * math.pi / 2.0))

    @property
    def end_heading(self) -> Any:
        """Direction of travel at the last point [rad]."""
        return float(wrap_angle(self.start_angle + self.sweep
                                + self.direction * math.pi / 2.0))

    def _point_at_angle(self, angle):
        return (self.center[0] + self.radius * np.cos(angle),
                self.center[1] + self.radius * np.sin(angle))

    @property
    def start_point(self) -> Any:
        """(x, y) where the arc begins [m]."""
        x, y = self._point_at_angle(self.start_angle)
        return float(x), float(y)

    @property
    def end_point(self) -> Any:
        """(x, y) where the arc ends [m]."""
        x, y = self._point_at_angle(self.start_angle + self.sweep)
        return float(x), float(y)

    def evaluate(self, t):
        """
        Return (x [m], y [m], heading [rad]) at local arc lengths ``t`` [m] (arrays).

        ``t`` runs from 0 at the first point to `length` at the last.
        """
        if isinstance(t, float):
            angle = self.start_angle + self.direction * t / self.radius
            return (self.center[0] + self.radius * math.cos(angle),
                    self.center[1] + self.radius * math.sin(angle),
                    wrap_angle(angle + self.direction * math.pi / 2.0))
        angle = self.start_angle + self.direction * np.asarray(t, dtype=float) / self.radius
        x, y = self._point_at_angle(angle)
        return x, y, wrap_angle(angle + self.direction * math.pi / 2.0)

    def project(self, point, t_min=0.0, t_max=None):
        """
        Return the closest point of the part [t_min, t_max] of the arc to ``point``.

        Exact: the foot of the radial line through ``point`` when it falls inside the
        part, otherwise the nearer end of the part (the distance to a point of the
        circle grows with the angle between it and the foot).

        Parameters
        ----------
        point : sequence of float
            (x, y) [m].
        t_min, t_max : float
            Local arc lengths [m] bounding the searched part; default the whole arc.

        Returns
        -------
        (float, float)
            The local arc length of the closest point [m] and the distance to it [m].

        """
        t_max = self.length if t_max is None else t_max
        dx, dy = point[0] - self.center[0], point[1] - self.center[1]
        # The angle of the foot, counted from the start in the direction of travel.
        turned = (self.direction * (math.atan2(dy, dx) - self.start_angle)) % TWO_PI
        t = turned * self.radius
        if t_min <= t <= t_max:
            return t, abs(math.hypot(dx, dy) - self.radius)
        candidates = []
        for t_end in (t_min, t_max):
            x, y, _ = self.evaluate(t_end)
            candidates.append((math.hypot(point[0] - float(x), point[1] - float(y)), t_end))
        distance, t = min(candidates)
        return t, distance


@mypyc_attr(native_class=False)
class Path:
    """
    A heading-continuous path of `Line` and `Arc` segments, parametrised by arc length.

    Build it with `generate_path` or `load_path`. ``s`` is the arc length from the
    first waypoint [m]; positions are in `frame_id` [m]; headings [rad] are
    counter-clockwise from x; curvature [1/m] is positive to the left.
    """

    def __init__(self, segments, waypoints, waypoint_arc_lengths, turning_radius,
                 frame_id='map', name=''):
        """
        Hold ``segments`` (a sequence of `Line` and `Arc`, end to end).

        Parameters
        ----------
        segments : sequence of Line or Arc
            The segments in driving order; each starts where the previous one ends.
        waypoints : numpy.ndarray
            (N, 2) waypoints the path was built through [m].
        waypoint_arc_lengths : sequence of float
            Arc length of each waypoint along the path [m].
        turning_radius : float
            Radius of every arc [m].
        frame_id : str
            Frame of the coordinates.
        name : str
            Label of the trajectory.

        """
        if not segments:
            raise ValueError('a path needs at least one segment')
        self.segments = tuple(segments)
        self.waypoints = np.array(waypoints, dtype=float)
        self.waypoints.setflags(write=False)
        self.waypoint_arc_lengths = np.array(waypoint_arc_lengths, dtype=float)
        self.waypoint_arc_lengths.setflags(write=False)
        self.turning_radius = float(turning_radius)
        self.frame_id = frame_id
        self.name = name
        lengths = np.array([segment.length for segment in self.segments])
        self.segment_starts = np.concatenate(([0.0], np.cumsum(lengths)[:-1]))
        self.segment_starts.setflags(write=False)
        self._starts = self.segment_starts.tolist()  # for scalar lookups (bisect)
        self.length = float(np.sum(lengths))

    @property
    def arcs(self) -> Any:
        """Return the `Arc` segments, in driving order."""
        return tuple(segment for segment in self.segments if isinstance(segment, Arc))

    def __repr__(self):
        """Summarise the path: name, length and segment count."""
        return (f'Path({self.name!r}, length={self.length:.3f} m, '
                f'{len(self.segments)} segments, {len(self.arcs)} arcs)')

    def segment_index(self, s):
        """Return the index of the segment that holds arc length ``s`` [m] (arrays too)."""
        if isinstance(s, float):
            return min(max(bisect.bisect_right(self._starts, s) - 1, 0),
                       len(self.segments) - 1)
        index = np.searchsorted(self.segment_starts, s, side='right') - 1
        return np.clip(index, 0, len(self.segments) - 1)

    def sample(self, s):
        """
        Return the pose and curvature at arc length ``s``.

        Parameters
        ----------
        s : float or array_like
            Arc length [m]; values outside [0, `length`] are clamped to it. At a joint
            the later segment is used (its curvature, for the curvature).

        Returns
        -------
        (x, y, heading, curvature)
            Position [m], heading [rad] in [-pi, pi), curvature [1/m]. Floats for a
            scalar ``s``, arrays of its shape otherwise.

        Raises
        ------
        ValueError
            If ``s`` is not finite.

        """
        if isinstance(s, (float, int)) and not isinstance(s, bool):
            # One point (a controller's step): plain floats, no numpy per-call cost.
            s = float(s)
            if not math.isfinite(s):
                raise ValueError('arc length s must be finite')
            clamped = min(max(s, 0.0), self.length)
            number = self.segment_index(clamped)
            segment = self.segments[number]
            x, y, heading = segment.evaluate(min(clamped - self._starts[number],
                                                 segment.length))
            return float(x), float(y), float(heading), float(segment.curvature)
        s = np.asarray(s, dtype=float)
        if not np.all(np.isfinite(s)):
            raise ValueError('arc length s must be finite')
        clamped = np.clip(s, 0.0, self.length)
        index = self.segment_index(clamped)
        x, y, heading, curvature = (np.empty_like(clamped) for _ in range(4))
        for segment_number in np.unique(index):
            mask = index == segment_number
            segment = self.segments[segment_number]
            local = clamped[mask] - self.segment_starts[segment_number]
            local = np.minimum(local, segment.length)
            x[mask], y[mask], heading[mask] = segment.evaluate(local)
            curvature[mask] = segment.curvature
        if s.ndim == 0:
            return float(x), float(y), float(heading), float(curvature)
        return x, y, heading, curvature

    def sample_uniform(self, spacing):
        """
        Sample the whole path at equal arc-length steps no longer than ``spacing``.

        Parameters
        ----------
        spacing : float
            Largest step [m], > 0.

        Returns
        -------
        (s, x, y, heading, curvature)
            Arrays: arc length [m] from 0 to `length` inclusive, position [m],
            heading [rad], curvature [1/m].

        """
        if not (math.isfinite(spacing) and spacing > 0.0):
            raise ValueError(f'spacing must be finite and > 0, got {spacing!r}')
        count = max(2, int(math.ceil(self.length / spacing)) + 1)
        s = np.linspace(0.0, self.length, count)
        return (s,) + self.sample(s)

    def closest(self, point, hint_s=None, window=None, behind=DEFAULT_SEARCH_BEHIND):
        """
        Return the point of the path closest to ``point``, exactly (lines and arcs).

        On a path that crosses or nears itself the closest point in the plane may lie
        on another lap. A tracker therefore passes the arc length it found last time
        as ``hint_s``: the search then covers only [hint_s - behind, hint_s + window],
        so it stays on the branch being driven. Without a hint the whole path is
        searched (start-up); ties go to the smaller arc length.

        Parameters
        ----------
        point : sequence of float
            (x, y) [m].
        hint_s : float, optional
            Arc length near which to search [m], e.g. the previous result.
        window : float, optional
            How far ahead of ``hint_s`` to search [m]; default
            `DEFAULT_SEARCH_AHEAD`. Must exceed the distance driven between calls.
        behind : float
            How far behind ``hint_s`` to search [m].

        Returns
        -------
        (s, distance, cross_track_error)
            Arc length of the closest point [m]; distance to it [m]; the signed lateral
            offset of ``point`` from the path's tangent there [m], positive to the left
            of the direction of travel (equal to +-distance except beyond the ends).

        """
        px, py = float(point[0]), float(point[1])
        if not (math.isfinite(px) and math.isfinite(py)):
            raise ValueError(f'point must be finite, got ({px!r}, {py!r})')
        if hint_s is None:
            low, high = 0.0, self.length
        else:
            window = DEFAULT_SEARCH_AHEAD if window is None else window
            if not (math.isfinite(hint_s) and window >= 0.0 and behind >= 0.0):
                raise ValueError('hint_s must be finite, window and behind >= 0')
            low = min(max(hint_s - behind, 0.0), self.length)
            high = min(max(hint_s + window, 0.0), self.length)
        first, last = int(self.segment_index(low)), int(self.segment_index(high))
        best_distance, best_s = math.inf, low
        for number in range(first, last + 1):
            segment = self.segments[number]
            start = self._starts[number]  # a float: no numpy scalars in the sums
            t_min = max(low - start, 0.0)
            t_max = min(high - start, segment.length)
            if t_min > t_max:
                continue
            t, distance = segment.project((px, py), t_min, t_max)
            if distance < best_distance:
                best_distance, best_s = distance, start + t
        x, y, heading, _ = self.sample(best_s)
        cross_track_error = math.cos(heading) * (py - y) - math.sin(heading) * (px - x)
        return best_s, best_distance, cross_track_error


def _unit(vector):
    return vector / math.hypot(vector[0], vector[1])


def _turn(position, heading, target, radius, index):
    """
    Return the arc of the turn at waypoint ``index`` toward ``target``, or None.

    The seed resolves the sweep alpha with the angles phi, theta, gamma of Fig. 5-9 and
    the quadrant checks (5-1) ... (5-3). Here the tangent point comes directly: seen from
    the centre c, the target lies at the polar angle psi = atan2(target - c) and
    distance D >= R, and the two tangent points at psi -+ gamma with gamma = acos(R / D);
    a counter-clockwise turn leaves the circle at psi - gamma, a clockwise one at
    psi + gamma. The sweep is the angle from the waypoint's polar angle to the tangent
    point's, taken in the turning direction in [0, 2 pi): no quadrant cases.

    Parameters
    ----------
    position : numpy.ndarray
        (x, y) of waypoint ``index`` [m], where the arc starts.
    heading : numpy.ndarray
        Unit vector of the direction of travel there.
    target : numpy.ndarray
        (x, y) of waypoint ``index + 1`` [m].
    radius : float
        Turning radius R [m].
    index : int
        Zero-based index of the turn's waypoint, for messages.

    Raises
    ------
    ValueError
        When the target lies inside the turning circle.

    """
    to_target = target - position
    cross = heading[0] * to_target[1] - heading[1] * to_target[0]
    dot = heading[0] * to_target[0] + heading[1] * to_target[1]
    if abs(cross) <= COLLINEAR_TOLERANCE * math.hypot(to_target[0], to_target[1]):
        if dot > 0.0:
            return None  # straight ahead: no arc
        # Straight behind: both sides need the same half turn and more; turn left
        # (counter-clockwise), the positive sense of the frame, so the result is
        # deterministic.
        direction = 1.0
    else:
        direction = math.copysign(1.0, cross)
    center = position + direction * radius * np.array([-heading[1], heading[0]])
    center_to_target = target - center
    distance = math.hypot(center_to_target[0], center_to_target[1])
    if distance < radius - LENGTH_TOLERANCE:
        raise ValueError(
            f'{format_waypoint(index + 1, target)} lies inside the turning circle '
            f'(R = {radius:.3f} m) of the turn at waypoint {index + 1}; that part of the '
            f'path cannot be generated')
    tangent_offset = math.acos(min(1.0, radius / distance))
    target_angle = math.atan2(center_to_target[1], center_to_target[0])
    start_angle = math.atan2(position[1] - center[1], position[0] - center[0])
    tangent_angle = target_angle - direction * tangent_offset
    sweep = (direction * (tangent_angle - start_angle)) % TWO_PI
    if sweep >= TWO_PI - FULL_TURN_TOLERANCE or sweep * radius <= LENGTH_TOLERANCE:
        return None  # a target straight ahead up to rounding
    return Arc(center=(float(center[0]), float(center[1])), radius=float(radius),
               start_angle=float(start_angle), sweep=float(direction * sweep))


def generate_path(waypoints, turning_radius, frame_id='map', name=''):
    """
    Build the path of lines and arcs through ``waypoints`` (seed ch. 5, SPEC section 3).

    A straight from waypoint 1 to waypoint 2; then, at every later waypoint k, an arc of
    radius ``turning_radius`` that starts at waypoint k with the arriving heading, its
    centre to the side of waypoint k+1 (sign of heading x (w_k+1 - w_k)), and sweeps
    until the heading points at waypoint k+1; then the straight from the tangent point
    to waypoint k+1. The path passes through every waypoint, each straight ending
    exactly on its waypoint; the arc of a turn follows its waypoint.

    Degenerate cases:

    - waypoint k+1 straight ahead (collinear): no arc;
    - waypoint k+1 straight behind, c metres back (a 180 degree reversal): the cross
      product is 0 and both sides are as long, mirror images; the turn goes left
      (counter-clockwise, the frame's positive sense), sweeping 2 (pi - atan(c / R)),
      then a straight of c metres runs to waypoint k+1;
    - waypoint k+1 on the turning circle: the arc ends on it, no straight follows;
    - waypoint k+1 inside the turning circle (D < R): it cannot be reached with this
      radius, and the seed says that part of the path "cannot be generated": refused.

    The tangent point comes from acos(R / D) and atan2 (see `_turn`), which replaces the
    seed's angles phi, theta, gamma of Fig. 5-9 and its quadrant checks (5-1) ... (5-3).

    Parameters
    ----------
    waypoints : array_like
        (N, 2) waypoints (x, y) [m], N >= 2, in driving order.
    turning_radius : float
        Radius of every arc [m], usually the vehicle's ``min_turning_radius``
        (L / tan(phi_max)); the path's curvature never exceeds its inverse.
    frame_id : str
        Frame of the waypoints, kept on the path.
    name : str
        Label, kept on the path.

    Returns
    -------
    Path
        Heading-continuous; ``waypoint_arc_lengths[k]`` is where it passes waypoint k.

    Raises
    ------
    ValueError
        One line naming the waypoint: a waypoint inside a turning circle, or a bad
        waypoint list (see `cfc_core.waypoints.validate_waypoints`), or a turning
        radius that is not finite and > 0.

    """
    points = validate_waypoints(waypoints)
    turning_radius = float(turning_radius)
    if not (math.isfinite(turning_radius) and turning_radius > 0.0):
        raise ValueError(f'turning_radius must be finite and > 0, got {turning_radius!r}')
    segments = [Line(start=tuple(points[0].tolist()), end=tuple(points[1].tolist()))]
    arc_lengths = [0.0, segments[0].length]
    heading = _unit(points[1] - points[0])
    for index in range(1, len(points) - 1):
        position, target = points[index], points[index + 1]
        arc = _turn(position, heading, target, turning_radius, index)
        start = position
        if arc is not None:
            segments.append(arc)
            start = np.array(arc.end_point)
            heading = np.array([math.cos(arc.end_heading), math.sin(arc.end_heading)])
        if math.hypot(*(target - start)) > LENGTH_TOLERANCE:
            segments.append(Line(start=tuple(start.tolist()), end=tuple(target.tolist())))
            heading = _unit(target - start)
        arc_lengths.append(sum(segment.length for segment in segments))
    return Path(segments, points, arc_lengths, turning_radius, frame_id=frame_id, name=name)


def load_path(file_path, turning_radius):
    """
    Load a waypoint file and build its path.

    Parameters
    ----------
    file_path : str or os.PathLike
        The waypoint file (see `cfc_core.waypoints.load_waypoints`).
    turning_radius : float
        Radius of every arc [m] (the vehicle's ``min_turning_radius``).

    Returns
    -------
    Path
        With the file's ``frame_id`` and ``name``.

    Raises
    ------
    ValueError
        One line starting with the file path: any error of the file or of the path.

    """
    return path_from(load_waypoints(file_path), turning_radius)


def path_from(waypoint_file, turning_radius):
    """Build the path of a validated `WaypointFile`, as `load_path` does."""
    try:
        return generate_path(waypoint_file.waypoints, turning_radius,
                             frame_id=waypoint_file.frame_id, name=waypoint_file.name)
    except ValueError as error:
        raise ValueError(f'{waypoint_file.source}: {error}') from None
