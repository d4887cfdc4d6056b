"""
The formation's shape over a run: each follower's follow angle and side, and its fit.

Whether a rotation describes the shape at all: a fold is no rotation.

The seed measures the shape by each follower's follow angle, referenced from the leader's
heading (ch. 4, force modeling). At every instant of a grid `shape_series` takes, from
`cfc_core.energy.orientation_fit`:

- each follower's **follow-angle error**, the angle from its desired offset (its place,
  turned by the leader's heading) to its actual offset from the leader, in (-pi, pi];
- the **fit** of one rotation about the leader to all of them, in [0, 1], and that
  rotation. A fit below `FIT_MIN` (the followers' errors spread by more than 45 deg
  about their mean) claims no rotation: the rotation is NaN there, and the rotation is
  unwrapped over the instants where it is claimed only. A symmetric fold (the vee's
  followers swept back past the leader, one side turned by +phi, the other by -phi) has
  a fit of cos(phi) and a least-squares angle that jumps between 0 and pi: it reads as no
  rotation, not as a half turn;
- each follower's **side**: the signs of its position in the shape's own frame (the
  leader's heading turned by the fitted rotation, where one fits) against its place's,
  on each axis where the place is more than `SIDE_MARGIN` off it; a follower is on the
  wrong side when either sign is the other one by more than `SIDE_MARGIN` (ahead of the
  leader instead of behind it, or across its path). A shape turned as a whole, as a
  corner's lag turns it, keeps its sides; followers that swapped places do not.

The shape is **lost** at an instant when a follower is on the wrong side or no rotation
fits; `longest` gives the longest such stretch. For the corners of a path (`corners`,
from the leader's turn rate), `corner_lag` gives each corner's peak error and the time
the shape took to come back within a bound.

Free of ROS; numpy only.
"""

from dataclasses import dataclass
import math

from cfc_core.energy import orientation_fit
from cfc_core.forces import rotate_xy
import numpy as np

FIT_MIN = math.cos(math.radians(45.0))  # below: the followers' errors spread past +-45 deg
SIDE_MARGIN = 1.0  # [m] a body's length and a little: beyond it, a follower changed sides
CORNER_RATE = 0.05  # [rad/s] the leader turns faster than this in a corner
CORNER_GAP = 1.0  # [s] turns closer than this are one corner
RECOVERY_HOLD = 2.0  # [s] back within the bound for this long: recovered


@dataclass(frozen=True)
class ShapeSeries:
    """
    The shape at every instant of a grid.

    Attributes
    ----------
    t : numpy.ndarray
        The instants [s].
    followers : tuple of str
        The followers, in the order of the columns.
    errors : numpy.ndarray
        (instants, followers): follow-angle errors [rad], in (-pi, pi].
    wrong_side : numpy.ndarray
        (instants, followers) of bool: the follower is on the wrong side of the leader.
    fit : numpy.ndarray
        How well one rotation describes the shape, in [0, 1].
    rotation : numpy.ndarray
        The rotation about the leader [rad], unwrapped; NaN where no rotation fits.
    heading : numpy.ndarray
        The leader's heading [rad], unwrapped (its corners: `corners`).

    """

    t: np.ndarray
    followers: tuple
    errors: np.ndarray
    wrong_side: np.ndarray
    fit: np.ndarray
    rotation: np.ndarray
    heading: np.ndarray

    @property
    def error(self):
        """Return the RMS over the followers of their follow-angle errors [rad]."""
        if not self.followers:
            return np.zeros(self.t.shape)
        return np.sqrt(np.mean(self.errors ** 2, axis=1))

    @property
    def lost(self):
        """Return, per instant, whether a follower is on the wrong side or no rotation fits."""
        return np.any(self.wrong_side, axis=1) | ~(self.fit >= FIT_MIN)


def shape_series(formation, t, positions, headings):
    """
    Return the `ShapeSeries` of ``formation`` on the instants ``t``.

    Parameters
    ----------
    formation : Formation
        Its places and leader.
    t : numpy.ndarray
        The instants [s].
    positions : dict
        name -> (instants, 2) array of world positions [m], for the leader and followers.
    headings : numpy.ndarray
        The leader's heading at each instant [rad].

    """
    followers = tuple(formation.followers)
    count = len(t)
    errors = np.zeros((count, len(followers)))
    wrong = np.zeros((count, len(followers)), dtype=bool)
    fit = np.zeros(count)
    rotation = np.full(count, math.nan)
    leader = positions[formation.leader]
    for k in range(count):
        here = {name: positions[name][k] for name in (formation.leader,) + followers}
        angle, fit[k], per_follower = orientation_fit(formation, here, headings[k])
        if fit[k] >= FIT_MIN:
            rotation[k] = angle
        # The shape's own frame: the leader's heading turned by the fitted rotation, so
        # that a shape turned as a whole (a corner's lag) keeps its sides.
        frame = headings[k] + (angle if fit[k] >= FIT_MIN else 0.0)
        for j, name in enumerate(followers):
            errors[k, j] = per_follower[name]
            dx, dy = here[name][0] - leader[k][0], here[name][1] - leader[k][1]
            wrong[k, j] = wrong_side(formation.positions[name], rotate_xy(dx, dy, -frame))
    claimed = np.isfinite(rotation)
    rotation[claimed] = np.unwrap(rotation[claimed])
    return ShapeSeries(np.asarray(t, dtype=float), followers, errors, wrong, fit, rotation,
                       np.unwrap(np.asarray(headings, dtype=float)))


def wrong_side(place, body):
    """
    Return whether a follower at ``body`` (leader's body frame) is across from ``place``.

    On each axis where the place is more than `SIDE_MARGIN` from the leader, the follower
    is on the wrong side when it is more than `SIDE_MARGIN` beyond the axis the other way.
    """
    for desired, actual in zip(place, body):
        if abs(desired) > SIDE_MARGIN and math.copysign(1.0, desired) * actual < -SIDE_MARGIN:
            return True
    return False


def longest(t, mask):
    """Return the longest stretch of consecutive instants where ``mask`` holds [s]."""
    t, mask = np.asarray(t, dtype=float), np.asarray(mask, dtype=bool)
    if t.size < 2 or not mask.any():
        return 0.0
    step = float(np.median(np.diff(t)))
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    starts, ends = np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0]
    return float(np.max(ends - starts)) * step


def corners(t, headings, rate=CORNER_RATE, gap=CORNER_GAP):
    """
    Return the leader's corners as [(start, end)] [s]: where it turns faster than ``rate``.

    Turns less than ``gap`` apart are one corner.
    """
    t, headings = np.asarray(t, dtype=float), np.unwrap(np.asarray(headings, dtype=float))
    if t.size < 3:
        return []
    turning = np.abs(np.gradient(headings, t)) > rate
    edges = np.diff(np.concatenate([[0], turning.astype(np.int8), [0]]))
    spans = [(t[a], t[b - 1]) for a, b in zip(np.nonzero(edges == 1)[0],
                                              np.nonzero(edges == -1)[0])]
    merged = []
    for start, end in spans:
        if merged and start - merged[-1][1] < gap:
            merged[-1] = (merged[-1][0], end)
        else:
            merged.append((start, end))
    return merged


@dataclass(frozen=True)
class CornerLag:
    """One corner: when [s], the peak error after it [rad], the time to recover [s]."""

    start: float
    end: float
    peak: float
    recovery: float = None  # after the corner's end; None: not before the next corner


def corner_lag(t, error, spans, bound, hold=RECOVERY_HOLD, until=None):
    """
    Return a `CornerLag` for each corner of ``spans`` (`corners`).

    The peak is the largest ``error`` from the corner's start to the next corner's start
    (or ``until``, default the last instant); the recovery the time from the corner's end
    to the first instant from which the error stays within ``bound`` for ``hold``
    seconds, all before the next corner starts. None when it does not.
    """
    t, error = np.asarray(t, dtype=float), np.asarray(error, dtype=float)
    until = float(t[-1]) if until is None and t.size else until
    lags = []
    for index, (start, end) in enumerate(spans):
        stop = spans[index + 1][0] if index + 1 < len(spans) else until
        inside = (t >= start) & (t <= stop)
        if not inside.any():
            continue
        peak = float(np.max(error[inside]))
        after = (t >= end) & (t <= stop)
        times, within = t[after], error[after] <= bound
        recovery = None
        for k in np.nonzero(within)[0]:
            if times[k] + hold > stop:
                break
            if within[(times >= times[k]) & (times <= times[k] + hold)].all():
                recovery = float(times[k] - end)
                break
        lags.append(CornerLag(float(start), float(end), peak, recovery))
    return lags
