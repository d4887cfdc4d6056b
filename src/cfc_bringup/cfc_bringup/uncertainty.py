"""
Uncertainty of a measure over a time window, and verdicts that respect it.

The samples of a run are not independent (a follower's error at one instant says much
about the next), so the uncertainty of a mean or an RMS over a window is estimated by
the circular block bootstrap (Politis and Romano 1992): the window is cut into blocks
longer than the signal's memory, resampled with replacement, and the statistic
recomputed on every resample; the percentiles of those give the interval. Two runs of a
pair are resampled with the same blocks (they drive the same path at the same times), so
what they share cancels in their ratio.

Free of ROS; numpy only. The generator is seeded: a report is the same every time it is
written from the same bags.
"""

from dataclasses import dataclass
import math

import numpy as np

PASS, FAIL, INCONCLUSIVE = 'PASS', 'FAIL', 'INCONCLUSIVE'
BLOCK = 5.0  # [s] bootstrap block: longer than a follower's response to a corner
RATE = 20.0  # [Hz] grid the windows are resampled on for the bootstrap
RESAMPLES = 1000
CONFIDENCE = 0.95
SEED = 20261215


@dataclass(frozen=True)
class Estimate:
    """A measure over a window with its bootstrap interval (``low`` .. ``high``)."""

    value: float
    low: float
    high: float

    def text(self, digits=3, scale=1.0):
        """Return 'value [low, high]' with ``digits`` decimals, times ``scale``."""
        if not math.isfinite(self.value):
            return '-'
        return (f'{self.value * scale:.{digits}f} [{self.low * scale:.{digits}f}, '
                f'{self.high * scale:.{digits}f}]')


def on_grid(t, values, start, end, rate=RATE):
    """Return ``values`` (sampled at times ``t``) interpolated on a grid over [start, end]."""
    grid = np.arange(start, end, 1.0 / rate)
    return np.interp(grid, t, values)


def block_indices(n, rate=RATE, block=BLOCK, resamples=RESAMPLES, seed=SEED):
    """
    Return (resamples, m) indices into a series of ``n`` samples: circular block resamples.

    Each resample is ceil(n / b) blocks of b = ``block`` * ``rate`` consecutive samples
    (wrapping round the end) from uniformly drawn starts, cut to n samples.
    """
    length = max(1, min(n, int(round(block * rate))))
    count = math.ceil(n / length)
    rng = np.random.default_rng(seed)
    starts = rng.integers(0, n, size=(resamples, count))
    indices = (starts[:, :, None] + np.arange(length)) % n
    return indices.reshape(resamples, count * length)[:, :n]


def bootstrap(statistic, *series, rate=RATE, block=BLOCK):
    """
    Return the `Estimate` of ``statistic(*series)``; the series resampled with the same blocks.

    ``statistic`` takes arrays whose last axis is time (it is called on the series and on
    a (resamples, n) stack of each) and returns one value per row.
    """
    series = [np.asarray(s, dtype=float) for s in series]
    value = float(statistic(*(s[None, :] for s in series))[0])
    if series[0].size < 2:
        return Estimate(value, math.nan, math.nan)
    indices = block_indices(series[0].size, rate, block)
    values = statistic(*(s[indices] for s in series))
    values = values[np.isfinite(values)]
    if values.size < 0.9 * len(indices):
        return Estimate(value, math.nan, math.nan)
    tail = 100.0 * (1.0 - CONFIDENCE) / 2.0
    low, high = np.percentile(values, [tail, 100.0 - tail])
    return Estimate(value, float(low), float(high))


def rms(values):
    """Root mean square along the last axis."""
    return np.sqrt(np.mean(np.square(values), axis=-1))


def mean(values):
    """Mean along the last axis."""
    return np.mean(values, axis=-1)


def below(estimate, threshold):
    """
    Return PASS if the whole interval is below ``threshold``, FAIL if all above it.

    INCONCLUSIVE if the interval contains it (or is unknown).
    """
    if not (math.isfinite(estimate.low) and math.isfinite(estimate.high)):
        return INCONCLUSIVE
    if estimate.high < threshold:
        return PASS
    if estimate.low > threshold:
        return FAIL
    return INCONCLUSIVE


def above(estimate, threshold):
    """Return PASS if the whole interval is above ``threshold``, FAIL if all below it."""
    return {PASS: FAIL, FAIL: PASS}.get(below(estimate, threshold), INCONCLUSIVE)


def combine(verdicts):
    """Return one verdict of several: FAIL if any fails, PASS if all pass, else INCONCLUSIVE."""
    verdicts = list(verdicts)
    if FAIL in verdicts:
        return FAIL
    if verdicts and all(v == PASS for v in verdicts):
        return PASS
    return INCONCLUSIVE
