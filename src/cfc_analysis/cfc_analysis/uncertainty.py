"""
Uncertainty of a measure over repeated runs, and verdicts that respect it.

The runs are deterministic: a run's only source of variation is its initial state, the
small spacing errors it starts with (seed ch. 6). So a measure's uncertainty is its
spread over runs alike in all but those errors (the matrix's seeds,
`cfc_bringup.matrix`): the Student t interval of the mean over the n runs. The samples
within one run are not replicates (one trajectory, every instant tied to the last), and
resampling blocks of a window whose transient decays misstates it: on the straight
line's damping pairs the block bootstrap's percentile and basic intervals did not even
agree on which side of the estimate the uncertainty lies.

A positive measure (a ratio, an RMS) is averaged on the log scale, so its interval stays
positive and a ratio and its inverse get mirrored intervals. Free of ROS; numpy only.
"""

from dataclasses import dataclass
import math

import numpy as np

PASS, FAIL, INCONCLUSIVE = 'PASS', 'FAIL', 'INCONCLUSIVE'
CONFIDENCE = 0.95


@dataclass(frozen=True)
class Estimate:
    """A measure over n runs: its mean and the interval ``low`` .. ``high``."""

    value: float
    low: float
    high: float
    n: int

    def text(self, digits=3, scale=1.0):
        """Return 'value [low, high]' with ``digits`` decimals, times ``scale``."""
        if not math.isfinite(self.value):
            return '-'
        if not (math.isfinite(self.low) and math.isfinite(self.high)):
            return f'{self.value * scale:.{digits}f} [one run]'
        return (f'{self.value * scale:.{digits}f} [{self.low * scale:.{digits}f}, '
                f'{self.high * scale:.{digits}f}]')


def t_quantile(probability, dof):
    """
    Return the ``probability`` quantile of Student's t with ``dof`` degrees of freedom.

    By bisection on its distribution function (the regularised incomplete beta function
    by its continued fraction), to 1e-10; numpy has no t distribution and this is all
    the intervals need.
    """
    if dof <= 0:
        return math.nan
    low, high = -1e3, 1e3
    for _ in range(200):
        middle = 0.5 * (low + high)
        if _t_cdf(middle, dof) < probability:
            low = middle
        else:
            high = middle
        if high - low < 1e-10:
            break
    return 0.5 * (low + high)


def _t_cdf(t, dof):
    x = dof / (dof + t * t)
    tail = 0.5 * _incomplete_beta(0.5 * dof, 0.5, x)
    return 1.0 - tail if t > 0 else tail


def _incomplete_beta(a, b, x):
    """Return the regularised incomplete beta function I_x(a, b) (Numerical Recipes, 6.4)."""
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return 1.0
    front = math.exp(math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b)
                     + a * math.log(x) + b * math.log1p(-x))
    if x < (a + 1.0) / (a + b + 2.0):
        return front * _beta_fraction(a, b, x) / a
    return 1.0 - front * _beta_fraction(b, a, 1.0 - x) / b


def _beta_fraction(a, b, x):
    tiny = 1e-300
    c, d = 1.0, 1.0 - (a + b) * x / (a + 1.0)
    d = 1.0 / (d if abs(d) > tiny else tiny)
    result = d
    for m in range(1, 300):
        for numerator in (m * (b - m) * x / ((a + 2 * m - 1) * (a + 2 * m)),
                          -(a + m) * (a + b + m) * x / ((a + 2 * m) * (a + 2 * m + 1))):
            d = 1.0 + numerator * d
            d = 1.0 / (d if abs(d) > tiny else tiny)
            c = 1.0 + numerator / c
            c = c if abs(c) > tiny else tiny
            result *= c * d
        if abs(c * d - 1.0) < 1e-15:
            break
    return result


def over_runs(values):
    """
    Return the `Estimate` of a measure from its values in n runs alike but for their start.

    The mean and its Student t interval at `CONFIDENCE`; on the log scale when every value
    is positive (the geometric mean). With one run the interval is unknown (nan).
    """
    values = np.asarray([v for v in values if v is not None and math.isfinite(v)],
                        dtype=float)
    if values.size == 0:
        return Estimate(math.nan, math.nan, math.nan, 0)
    positive = bool(np.all(values > 0.0))
    scaled = np.log(values) if positive else values
    centre = float(np.mean(scaled))
    if values.size < 2:
        low = high = math.nan
    else:
        half = (t_quantile(0.5 + CONFIDENCE / 2.0, values.size - 1)
                * float(np.std(scaled, ddof=1)) / math.sqrt(values.size))
        low, high = centre - half, centre + half
    if positive:
        centre, low, high = (math.exp(v) if math.isfinite(v) else v
                             for v in (centre, low, high))
    return Estimate(centre, low, high, int(values.size))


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
