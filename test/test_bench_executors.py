"""The executor benchmark's aggregation, on synthetic data with known answers (no DDS)."""

import math

from benchmarks import executors as bench
from numpy.testing import assert_allclose
import pytest

PERIOD = 0.01  # [s]


def _ticks(slots, late_by=0.001):
    """Return tick times 1 ms after each due time of ``slots`` (10 ms period, from 0)."""
    return [slot * PERIOD + late_by for slot in slots]


def test_percentiles_known_values():
    values = list(range(1, 101))
    assert_allclose(bench.percentiles(values, [0, 50, 99, 100]), [1.0, 50.5, 99.01, 100.0],
                    atol=1e-12)
    assert_allclose(bench.percentiles([3.0], [50, 99]), [3.0, 3.0])


def test_percentiles_of_nothing_are_nan():
    assert all(math.isnan(value) for value in bench.percentiles([], [50, 99]))


def test_regular_ticks_are_on_time():
    assert bench.late_ticks(_ticks(range(10)), 0.0, PERIOD, 0.0, 0.1) == (0, 10)
    # Exactly at the tolerance still counts as on time.
    assert bench.late_ticks(_ticks(range(10), late_by=0.005), 0.0, PERIOD, 0.0, 0.1) == (0, 10)


def test_one_late_tick():
    ticks = _ticks(range(10))
    ticks[3] = 3 * PERIOD + 0.006
    assert bench.late_ticks(ticks, 0.0, PERIOD, 0.0, 0.1) == (1, 10)


def test_one_missed_tick():
    ticks = _ticks([0, 1, 2, 3, 4, 6, 7, 8, 9])
    assert bench.late_ticks(ticks, 0.0, PERIOD, 0.0, 0.1) == (1, 10)


def test_tick_later_than_a_period_costs_one_slot():
    # rcl skips the slot a late tick overran: slot 3 fires at 42 ms, slot 4 is skipped;
    # the tick at 42 ms is then on time for slot 4 (due at 40 ms), so one slot is lost.
    ticks = _ticks([0, 1, 2]) + [0.042] + _ticks([5, 6, 7, 8, 9])
    assert bench.late_ticks(ticks, 0.0, PERIOD, 0.0, 0.1) == (1, 10)


def test_ticks_in_any_order():
    ticks = list(reversed(_ticks(range(10))))
    assert bench.late_ticks(ticks, 0.0, PERIOD, 0.0, 0.1) == (0, 10)


def test_window_counts_slots_due_inside_it():
    # Due times 20, 30, 40 ms lie in [15, 50) ms; the tick of slot 5 is outside.
    assert bench.late_ticks(_ticks(range(10)), 0.0, PERIOD, 0.015, 0.05) == (0, 3)
    assert bench.late_ticks(_ticks([2, 4]), 0.0, PERIOD, 0.015, 0.05) == (1, 3)


def test_timer_that_never_fired():
    assert bench.late_ticks([], 0.0, PERIOD, 0.0, 0.1) == (10, 10)


def test_window_before_the_first_due_time():
    assert bench.late_ticks([], 1.0, PERIOD, 0.0, 0.5) == (0, 0)


def test_phase_of_the_timer_matters():
    # Ticks 7 ms after a grid that starts at 0 are late for that grid, on time for a grid
    # starting at 3 ms.
    ticks = _ticks(range(10), late_by=0.007)
    assert bench.late_ticks(ticks, 0.0, PERIOD, 0.0, 0.1) == (10, 10)
    assert bench.late_ticks(ticks, 0.003, PERIOD, 0.0, 0.1) == (0, 10)


def test_period_must_be_positive():
    with pytest.raises(ValueError, match='period'):
        bench.late_ticks([0.0], 0.0, 0.0, 0.0, 1.0)


def test_achieved_rate():
    ticks = _ticks(range(100))  # 100 ticks in one second
    assert bench.achieved_rate(ticks, 0.0, 1.0) == pytest.approx(100.0)
    assert bench.achieved_rate(ticks, 0.0, 2.0) == pytest.approx(50.0)
    assert bench.achieved_rate([], 0.0, 1.0) == 0.0


def test_received_fraction_by_stamp():
    published = _ticks(range(10))
    received = published[:4] + published[5:]  # the fifth was lost
    assert bench.received_fraction(published, received, 0.0, 0.1) == (9, 10)
    assert bench.received_fraction(published, received, 0.05, 0.1) == (5, 5)


def test_cpu_seconds_with_awkward_command_name():
    fields = ['S'] + ['0'] * 10 + ['250', '50'] + ['0'] * 30
    text = '1234 (py (thon) x) ' + ' '.join(fields)
    assert bench.cpu_seconds(text, 100) == pytest.approx(3.0)


def test_rss_mib():
    assert bench.rss_mib('Name:\tpython\nVmRSS:\t   69632 kB\n') == pytest.approx(68.0)
    assert math.isnan(bench.rss_mib('Name:\tzombie\n'))


def test_summarise_signal():
    assert bench.summarise_signal([0.2, 0.25]) == '0.25'
    assert bench.summarise_signal([None, None]) == 'ignored (2/2)'
    assert bench.summarise_signal([0.2, None, 0.3]) == '0.30, 1/3 ignored'
    assert bench.summarise_signal([]) == '-'


def _ring(latency_ns, lost=()):
    """Three children publishing 100 ticks each, every message arriving after latency_ns."""
    start_ns = 1_700_000_000 * bench.NS
    children = []
    ticks = {index: [start_ns + slot * 10_000_000 + 1_000_000 for slot in range(100)]
             for index in range(3)}
    for index in range(3):
        received = {}
        for source in ((index - 1) % 3, (index + 1) % 3):
            stamps = [stamp for slot, stamp in enumerate(ticks[source])
                      if (index, source, slot) not in lost]
            received[str(source)] = {'stamp_ns': stamps,
                                     'receive_ns': [stamp + latency_ns for stamp in stamps]}
        children.append({'index': index, 'first_due_ns': start_ns, 'ticks_ns': ticks[index],
                         'received': received})
    return children, start_ns, start_ns + bench.NS


def test_summarise_trial_known_answers():
    children, start_ns, end_ns = _ring(latency_ns=500_000, lost={(0, 1, 7), (2, 1, 50)})
    result = bench.summarise_trial(children, start_ns, end_ns)
    assert result['late_fraction'] == 0.0
    assert_allclose(result['rate_hz'], 100.0)
    assert_allclose([result['latency_p50_ms'], result['latency_p99_ms']], [0.5, 0.5],
                    atol=1e-6)
    assert (result['received'], result['expected']) == (598, 600)
    assert [row['received'] for row in result['per_process']] == [199, 200, 199]


def test_summarise_trial_of_a_child_that_wrote_nothing():
    children, start_ns, end_ns = _ring(latency_ns=1_000_000)
    children[1] = {'index': 1}
    result = bench.summarise_trial(children, start_ns, end_ns)
    # Its 100 slots are all missed; its neighbours lose everything it would have sent.
    assert result['late_fraction'] == pytest.approx(100 / 300)
    assert (result['received'], result['expected']) == (200, 200)
    assert result['per_process'][1]['rate_hz'] == 0.0


def test_markdown_table_has_one_row_per_trial_and_aligned_columns():
    children, start_ns, end_ns = _ring(latency_ns=1_000_000)
    result = bench.summarise_trial(children, start_ns, end_ns)
    result.update({'processes': 3, 'executor': 'events-loop', 'cpu_percent_mean': 7.0,
                   'cpu_percent_max': 8.0, 'rss_mib_mean': 68.0,
                   'signal_exit_s': {'SIGINT': [0.2, 0.3], 'SIGTERM': [None]}})
    lines = bench.markdown_table([result, result]).splitlines()
    assert len(lines) == 4
    assert len({line.count('|') for line in lines}) == 1
    assert '`events-loop`' in lines[2] and 'ignored (1/1)' in lines[2]


def test_machine_busy_seconds_leaves_out_idle_and_iowait():
    text = 'cpu  100 5 50 1000 20 3 2 0 0 0\ncpu0 50 2 25 500 10 1 1 0 0 0\n'
    assert bench.machine_busy_seconds(text, 100) == pytest.approx(1.6)
