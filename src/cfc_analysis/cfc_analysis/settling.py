"""
The one settling rule, the cruise window it opens, and the energy's oscillation in it.

Every measure "after settling" (the run's metrics, every claim of the matrix report)
uses the same window of a run: from its settling time, measured here, to the start of
the leader's final stop (`analysis.braking_time`), which is a new disturbance and not
part of the cruise.

The rule (`RULE`): the cruise level of the free-length error is the median of its RMS
over the edges during the second half of the cruise; the run has settled at the first
instant after the leader's start from which that RMS stays at or below the level plus
`SETTLING_BAND` of it (at least `SHAPE_TOLERANCE` of the mean desired length, so that
a level near zero does not ask for numerical noise) for `SETTLING_HOLD` seconds. Only an
excess counts: the racetrack's corners deform the shape by force, and an error below
the level is no transient.

Free of ROS; numpy only.
"""

from dataclasses import dataclass
import math

import numpy as np

SHAPE_TOLERANCE = 0.01  # strain: the shape holds within 1 % of its desired lengths
SETTLING_BAND = 0.5  # settled: at most the cruise level + 50 % ...
SETTLING_HOLD = 5.0  # [s] ... for this long
DETREND_WINDOW = 5.0  # [s] moving mean taken off the energy for its oscillation
RATE = 100.0  # [Hz] grid of the detrending (the vehicles' step rate)

RULE = ('the cruise level is the median of the free-length error RMS over the second half '
        "of the cruise (from the leader's start to the start of its final stop); a run has "
        'settled at the first instant from which that RMS stays at or below the level plus '
        f'{100 * SETTLING_BAND:g} % (at least plus {100 * SHAPE_TOLERANCE:g} % of the mean '
        f'desired length) for {SETTLING_HOLD:g} s; the cruise window is from then to the '
        'start of the final stop')


@dataclass(frozen=True)
class CruiseWindow:
    """
    The window of a run that every "settled" measure uses [s since the leader's start].

    ``start`` is the settling time (None: the run never settled), ``end`` the start of
    the leader's final stop (or the end of the recording), ``level`` the cruise level of
    the free-length error RMS and ``limit`` the bound it had to stay under [m].
    """

    start: float
    end: float
    level: float
    limit: float

    @property
    def settled(self):
        return self.start is not None

    def contains(self, t):
        """Return a mask of the times ``t`` inside the window (none if not settled)."""
        t = np.asarray(t)
        if not self.settled:
            return np.zeros(t.shape, dtype=bool)
        return (t >= self.start) & (t <= self.end)


def cruise_window(t, error_rms, end, length_scale):
    """
    Return the `CruiseWindow` of a run by `RULE`.

    Parameters
    ----------
    t : numpy.ndarray
        Times of the samples since the leader's start [s], increasing.
    error_rms : numpy.ndarray
        The free-length error RMS over the edges at those times [m].
    end : float
        Start of the leader's final stop (or the end of the recording) [s].
    length_scale : float
        Mean desired length of the edges [m], for the band's floor.

    """
    t = np.asarray(t, dtype=float)
    error_rms = np.asarray(error_rms, dtype=float)
    cruise = (t >= 0.0) & (t <= end)
    second_half = cruise & (t >= 0.5 * end)
    if not second_half.any():
        return CruiseWindow(None, end, math.nan, math.nan)
    level = float(np.median(error_rms[second_half]))
    limit = level + max(SETTLING_BAND * level, SHAPE_TOLERANCE * length_scale)
    return CruiseWindow(first_holding(t[cruise], error_rms[cruise], limit, end), end, level,
                        limit)


def first_holding(times, errors, limit, end, hold=SETTLING_HOLD):
    """
    Return the first of ``times`` from which ``errors`` stay <= ``limit`` for ``hold`` s.

    Only until ``end`` [s]: a run that ends (or stops) earlier cannot show it. None when
    there is no such instant.
    """
    times, errors = np.asarray(times, dtype=float), np.asarray(errors, dtype=float)
    # For every sample: the time of the first sample at or after it above the limit.
    above = np.where(errors > limit, times, math.inf)
    next_above = np.minimum.accumulate(above[::-1])[::-1]
    holds = (np.minimum(next_above, end) - times >= hold - 1e-9)
    first = np.nonzero(holds)[0]
    return float(times[first[0]]) if first.size else None


def detrended(t, values, window=DETREND_WINDOW, rate=RATE):
    """
    Return (grid, residual): ``values`` on a regular grid less their moving mean.

    The moving mean is over ``window`` seconds centred on each instant; the grid covers
    only the instants whose whole window lies inside the samples, so no edge is biased.
    What is left is the oscillation about the slowly changing deformation (a corner's,
    the start transient's tail).
    """
    t = np.asarray(t, dtype=float)
    width = max(1, int(round(window * rate)) | 1)  # odd: centred
    grid = np.arange(t[0], t[-1], 1.0 / rate) if t.size > 1 else t[:1]
    if grid.size < width:
        return grid[:0], grid[:0]
    sampled = np.interp(grid, t, values)
    moving = np.convolve(sampled, np.ones(width) / width, mode='valid')
    half = width // 2
    return grid[half:grid.size - half], sampled[half:grid.size - half] - moving
