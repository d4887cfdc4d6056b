"""
The one check of a number taken from outside: a file, a ROS parameter, a command line.

`checked_number` is the only place that decides whether such a value is a number, is
finite and lies in its range, and the only place that words the refusal:

    <name> must be a finite number[ <range>][ <unit>], not <value>

with ``<range>`` one of ``>= 0``, ``> 0``, ``<= 100`` or ``in [0, 100]`` (a parenthesis
for an open end). The parameter dataclasses check their fields through it, against the
range each field declares (`cfc_core.parameters.check_ranges`), and so do the formation,
obstacle, change and experiment readers. A bool is not a number here, though Python
counts it as one: ``true`` in a file is a typing slip, not 1.
"""

import math


def range_text(low=-math.inf, high=math.inf, low_open=False, high_open=False, unit=''):
    """Return the range part of the message, e.g. ``' in [0, 100] s'`` or ``' > 0'``."""
    if low == -math.inf and high == math.inf:
        text = ''
    elif high == math.inf:
        text = f' {">" if low_open else ">="} {low:g}'
    elif low == -math.inf:
        text = f' {"<" if high_open else "<="} {high:g}'
    else:
        text = (f' in {"(" if low_open else "["}{low:g}, {high:g}'
                f'{")" if high_open else "]"}')
    return text + (f' {unit}' if unit else '')


def checked_number(value, name, low=-math.inf, high=math.inf, low_open=False,
                   high_open=False, unit=''):
    """
    Return ``value`` as a float, or raise ValueError of one line saying what it must be.

    Parameters
    ----------
    value : object
        What was read.
    name : str
        What it is, as the user wrote it (``mass``, ``edges[2].k``, ``--time-limit``).
    low, high : float
        The range's ends (default: unbounded).
    low_open, high_open : bool
        Whether the end itself is refused (``> 0`` rather than ``>= 0``).
    unit : str
        Appended to the range in the message (``s``, ``m``).

    """
    number = isinstance(value, (int, float)) and not isinstance(value, bool)
    inside = number and math.isfinite(value) and (
        (value > low if low_open else value >= low)
        and (value < high if high_open else value <= high))
    if not inside:
        raise ValueError(f'{name} must be a finite number'
                         f'{range_text(low, high, low_open, high_open, unit)}, '
                         f'not {value!r}')
    return float(value)
