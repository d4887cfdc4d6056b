"""The diagnostics' pace and the pose tracks' exact instants: the ROS-free rules."""

import math

from cfc_core.diagnostics import check_rate, Pacer
from cfc_core.pose_track import PoseTrack
import pytest

MS = 1_000_000


def due_instants(pacer, stamps):
    return [t for t in stamps if pacer.due(t)]


def test_ten_hertz_from_the_first_instant_on_the_stamps():
    assert due_instants(Pacer(10.0), range(0, 401 * MS, 10 * MS)) == [
        0, 100 * MS, 200 * MS, 300 * MS, 400 * MS]


def test_every_step_at_100_hz_none_at_0():
    steps = list(range(0, 50 * MS, 10 * MS))
    assert due_instants(Pacer(100.0), steps) == steps
    assert due_instants(Pacer(0.0), steps) == []


def test_irregular_real_time_stamps_take_the_first_at_least_a_period_later():
    # 0.5 us short of a period counts (tolerance 1 us); 2 us short does not.
    stamps = [0, 40 * MS, 99_998_000, 99_999_500, 150 * MS, 230 * MS]
    assert due_instants(Pacer(10.0), stamps) == [0, 99_999_500, 230 * MS]


def test_asking_twice_about_an_instant_and_a_clock_that_went_back():
    pacer = Pacer(10.0)
    assert pacer.due(500 * MS) and pacer.due(500 * MS)
    assert not pacer.due(510 * MS)
    assert pacer.due(0)  # a restarted clock: due again at once


@pytest.mark.parametrize('rate', [-1.0, 100.5, math.nan, math.inf, 'fast', True, None])
def test_a_rate_outside_0_to_100_or_not_a_number_is_refused(rate):
    with pytest.raises(ValueError,
                       match=r'diagnostics_rate must be a finite number in \[0, 100\] Hz, not '):
        check_rate(rate)
    with pytest.raises(ValueError):
        Pacer(rate)


def test_a_track_keeps_the_state_before_its_latest_for_an_exact_instant():
    track = PoseTrack()
    assert track.update(0.01, 1.0, 2.0, 0.0, 1.0) and track.at(0.01) == (
        (1.0, 2.0), 0.0, (1.0, 0.0))
    assert track.update(0.02, 1.01, 2.0, math.pi / 2, 2.0)
    assert track.at(0.01) == ((1.0, 2.0), 0.0, (1.0, 0.0))  # still there
    position, heading, velocity = track.at(0.02)
    assert position == (1.01, 2.0) and heading == math.pi / 2
    assert velocity == pytest.approx((0.0, 2.0))  # measured: speed along the heading
    assert track.at(0.03) is None
    assert track.update(0.03, 1.02, 2.0, 0.0, 0.0) and track.at(0.01) is None
    assert not track.update(0.04, math.nan, 0.0, 0.0, 0.0)  # dropped, nothing changed
    assert not track.update(0.04, 0.0, 0.0, 0.0, math.inf)
    assert track.stamp == 0.03


def test_a_node_on_simulated_time_reports_on_wall_time_before_any_clock(ros_domain):
    """
    A node on simulated time reports every second of wall time, /clock or not.

    The recorder of a lockstep run has use_sim_time and no /clock until the run starts;
    its reports (what it matched) must still come every second, or an orchestrator that
    missed the reports made on each change waits for ever.
    """
    from cfc_common.status import DIAGNOSTICS_TOPIC, OK, PERIOD, StatusReporter
    from diagnostic_msgs.msg import DiagnosticArray
    from helpers.ros_harness import Harness
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    h = Harness(ros_domain)
    try:
        node = h.add(Node('sim_timed', context=h.context, parameter_overrides=[
            Parameter('use_sim_time', value=True)]))
        StatusReporter(node, '', lambda: (OK, 'fine', {}))
        reports = h.collect(DiagnosticArray, DIAGNOSTICS_TOPIC)
        h.spin_for(4.5 * PERIOD)  # no /clock: simulated time stays at 0
        assert node.get_clock().now().nanoseconds == 0
        assert len([r for r in reports if r.status[0].name == '/sim_timed']) >= 3
    finally:
        h.close()
