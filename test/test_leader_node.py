"""The leader node in-process: latched path, holding until start, driving, progress."""

import os

from cfc_common.messages import obstacles_message
from cfc_common.qos import LATCHED_QOS
from cfc_common.status import WARN
from cfc_core.obstacles import Obstacle
from cfc_leader.leader_node import LeaderNode
from cfc_msgs.msg import LeaderProgress, ObstacleArray, VehicleCommand
from helpers.ros_harness import Harness
from nav_msgs.msg import Odometry, Path
import pytest
import rclpy
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_srvs.srv import Trigger

TOP = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
STRAIGHT = os.path.join(TOP, 'config', 'trajectories', 'straight.yaml')


def leader_harness(domain, diagnostics_rate):
    h = Harness(domain)
    h.leader = h.add(LeaderNode(context=h.context, namespace='leader', parameter_overrides=[
        Parameter('use_sim_time', value=True), Parameter('waypoint_file', value=STRAIGHT),
        Parameter('diagnostics_rate', value=diagnostics_rate)]))
    h.commands = h.collect(VehicleCommand, '/leader/command')
    h.progress = h.collect(LeaderProgress, '/leader/progress')
    h.odom_pub = h.probe.create_publisher(Odometry, '/leader/odom', 10)
    h.start = h.probe.create_client(Trigger, '/leader/start')
    h.spin_until(lambda: h.probe.count_subscribers('/leader/odom') > 0
                 and h.start.service_is_ready(), timeout=30.0)  # discovery takes seconds
    return h


@pytest.fixture
def harness(ros_domain):
    h = leader_harness(ros_domain, 100.0)  # the progress at every step
    yield h
    h.close()


def send_odom(h, x=0.0, speed=0.0, progress=True):
    h.set_clock(h.now_ns + 10_000_000)
    odom = Odometry()
    odom.header.stamp = h.stamp()
    odom.header.frame_id = 'map'  # a vehicle that localises itself: no odom frame
    odom.pose.pose.position.x = x
    odom.pose.pose.orientation.w = 1.0
    odom.twist.twist.linear.x = speed
    count = len(h.commands)
    h.odom_pub.publish(odom)
    h.spin_until(lambda: len(h.commands) > count
                 and (len(h.progress) >= len(h.commands) or not progress))
    return h.commands[-1]


def test_path_is_latched_for_late_subscribers(harness):
    paths = []
    qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
    harness.probe.create_subscription(Path, '/leader/path', paths.append, qos)
    harness.spin_until(lambda: paths)
    poses = paths[0].poses
    assert paths[0].header.frame_id == 'map'
    assert poses[0].pose.position.x == pytest.approx(0.0)
    assert poses[-1].pose.position.x == pytest.approx(150.0)


def test_holds_at_rest_until_started_then_drives(harness):
    for _ in range(5):
        command = send_odom(harness)
        assert command.throttle_force == 0.0 and command.steering_angle == 0.0
    assert harness.progress[-1].fraction == 0.0 and not harness.progress[-1].done
    future = harness.start.call_async(Trigger.Request())
    harness.spin_until(future.done)
    assert future.result().success
    send_odom(harness)
    command = send_odom(harness)
    # At rest at the start: V_d = 0.2 m/s (the ramp's start speed), a_d = 0.3 m/s^2, so
    # k_d m V_d + m a_d + k_p (V_d - 0) = 3 + 22.5 + 30 N, clamped to the full 50 N; the
    # path straight ahead: no steering.
    assert command.throttle_force == 50.0
    assert command.steering_angle == 0.0
    progress = harness.progress[-1]
    assert progress.path_length == pytest.approx(150.0)
    assert progress.fraction == 0.0
    assert progress.header.stamp == command.header.stamp


def test_done_once_stopped_at_the_end(harness):
    harness.leader.core.start()
    send_odom(harness, x=150.0, speed=0.0)
    send_odom(harness, x=150.0, speed=0.0)
    assert harness.progress[-1].done
    assert harness.progress[-1].fraction == pytest.approx(1.0)


def test_a_non_finite_state_is_dropped_and_said_with_its_topic(harness):
    bad = Odometry()
    bad.header.stamp = harness.stamp()
    bad.header.frame_id = 'map'
    bad.pose.pose.position.x = float('nan')
    bad.pose.pose.orientation.w = 1.0
    count = len(harness.commands)
    harness.odom_pub.publish(bad)
    send_odom(harness)  # answered: the bad one, sent before on the same topic, is in
    assert len(harness.commands) == count + 1  # no command for the bad state
    level, message, values = harness.leader._assess()
    assert (level, message) == (WARN, 'dropped 1 non-finite odometry messages on /leader/odom')
    assert values['dropped states'] == 1


def test_refuses_a_waypoint_file_inside_the_turning_circle(ros_domain):
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=ros_domain.domain_id)
    refused = os.path.join(TOP, 'config', 'trajectories', 'refused_inside_turning_circle.yaml')
    try:
        with pytest.raises(ValueError, match='lies inside the turning circle'):
            LeaderNode(context=context, parameter_overrides=[
                Parameter('waypoint_file', value=refused)])
        with pytest.raises(ValueError, match='waypoint_file is required'):
            LeaderNode(context=context)
    finally:
        rclpy.try_shutdown(context=context)


def test_without_diagnostics_the_progress_is_sent_only_when_done(ros_domain):
    h = leader_harness(ros_domain, 0.0)
    try:
        h.leader.core.start()
        for _ in range(5):
            send_odom(h, x=150.0, speed=0.5, progress=False)
        send_odom(h, x=150.0, speed=0.0, progress=False)
        h.spin_until(lambda: h.progress)
        for _ in range(5):
            send_odom(h, x=150.0, speed=0.0, progress=False)
        h.spin_for(0.1)
        assert len(h.commands) == 11
        assert [(p.done, p.header.stamp) for p in h.progress] == [
            (True, h.commands[5].header.stamp)]
    finally:
        h.close()


def test_it_stops_short_of_an_obstacle_published_on_its_path_and_drops_a_bad_one(harness):
    # Driving at cruise at 40 m: a disc appears 4.5 m ahead of its body's front (its
    # braking at full force takes 3.2 m: `test/test_yielding.py`), after a bad one.
    publisher = harness.probe.create_publisher(ObstacleArray, '/obstacles', LATCHED_QOS)
    harness.leader.core.start()
    send_odom(harness, x=40.0, speed=2.5)
    assert send_odom(harness, x=40.0, speed=2.5).throttle_force > 0.0  # cruising
    bad = obstacles_message([Obstacle(46.6, 0.0, 1.0)])
    bad.obstacles[0].radius = float('nan')
    publisher.publish(bad)
    harness.spin_until(lambda: harness.leader.inputs_dropped.counts)
    assert send_odom(harness, x=40.0, speed=2.5).throttle_force > 0.0  # nothing held
    level, message, _ = harness.leader._assess()
    assert level == WARN and '1 on /obstacles (/obstacles: obstacles[1].radius' in message
    publisher.publish(obstacles_message([Obstacle(40.0 + 1.1 + 4.5 + 1.0, 0.0, 1.0)]))
    harness.spin_until(lambda: harness.leader.core.obstacle_schedule.newest)
    command = send_odom(harness, x=40.0, speed=2.5)
    # 4.5 - 0.5 (margin) m to its stop: its speed is capped at sqrt(2 * 0.3 * 4.0) =
    # 1.55 m/s, so far below 2.5 m/s that the speed loop brakes at its limit.
    assert command.throttle_force == -50.0
    assert harness.leader.last_step.blocked_by == 0
    # At rest at its stop it waits, with no force, and says why.
    assert send_odom(harness, x=44.0, speed=0.0).throttle_force == 0.0
    harness.leader.inputs_dropped.counts.clear()
    level, message, _ = harness.leader._assess()
    assert message.startswith('yielding to obstacle 0 on the path: stop 0.0')
    # Gone: it drives on.
    publisher.publish(obstacles_message([]))
    harness.spin_until(lambda: harness.leader.core.obstacle_schedule.newest == ())
    send_odom(harness, x=44.0, speed=0.0)
    assert send_odom(harness, x=44.0, speed=0.0).throttle_force > 0.0
    assert harness.leader.last_step.blocked_by == -1
