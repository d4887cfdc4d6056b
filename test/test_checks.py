"""The one check of a number from outside (cfc_core.checks): its ranges and its message."""

import math

from cfc_core.checks import checked_number, range_text
import pytest


@pytest.mark.parametrize('bounds, text', [
    ({}, ''),
    ({'low': 0.0}, ' >= 0'),
    ({'low': 0.0, 'low_open': True}, ' > 0'),
    ({'high': 100.0}, ' <= 100'),
    ({'high': 100.0, 'high_open': True}, ' < 100'),
    ({'low': 0.0, 'high': 100.0}, ' in [0, 100]'),
    ({'low': 0.0, 'high': 1e6, 'low_open': True, 'unit': 'm'}, ' in (0, 1e+06] m'),
    ({'low': 1e-3, 'high': 1.0, 'high_open': True}, ' in [0.001, 1)'),
    ({'low': 0.0, 'unit': 's'}, ' >= 0 s')])
def test_the_range_is_said_as_a_person_writes_it(bounds, text):
    assert range_text(**bounds) == text


@pytest.mark.parametrize('value, expected', [(3, 3.0), (2.5, 2.5), (0, 0.0), (100, 100.0)])
def test_a_number_in_its_range_comes_back_as_a_float(value, expected):
    got = checked_number(value, 'x', 0.0, 100.0)
    assert got == expected and type(got) is float


@pytest.mark.parametrize('value, bounds, message', [
    (-1, {'low': 0.0}, 'x must be a finite number >= 0, not -1'),
    (0.0, {'low': 0.0, 'low_open': True}, 'x must be a finite number > 0, not 0.0'),
    (100.0, {'low': 0.0, 'high': 100.0, 'high_open': True},
     'x must be a finite number in [0, 100), not 100.0'),
    (math.nan, {}, 'x must be a finite number, not nan'),
    (math.inf, {'low': 0.0}, 'x must be a finite number >= 0, not inf'),
    (-math.inf, {}, 'x must be a finite number, not -inf'),
    (True, {}, 'x must be a finite number, not True'),  # a bool is a slip, not 1
    ('5', {}, "x must be a finite number, not '5'"),
    (None, {'low': 0.0, 'high': 1.0}, 'x must be a finite number in [0, 1], not None'),
    (2.0, {'high': 1.0, 'unit': 'Hz'}, 'x must be a finite number <= 1 Hz, not 2.0')])
def test_anything_else_is_refused_in_the_one_form(value, bounds, message):
    with pytest.raises(ValueError) as raised:
        checked_number(value, 'x', **bounds)
    assert str(raised.value) == message
