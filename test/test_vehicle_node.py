"""The vehicle dynamics node, in-process on a private context, driven by /clock."""

import math
import os
import subprocess

from cfc_core import model
from cfc_core.frames import Frame
from cfc_core.parameters import VehicleParameters
from cfc_msgs.msg import VehicleCommand, VehicleState
from cfc_vehicle_sim.vehicle_node import VehicleSimNode
from helpers.ros_harness import Harness
from nav_msgs.msg import Odometry
import pytest
import rclpy
from rclpy.exceptions import ParameterException
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from tf2_msgs.msg import TFMessage

TOP = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
STEP_NS = 10_000_000


class SimHarness(Harness):
    """A vehicle node plus the probe, which owns /clock, sends commands, reads outputs."""

    def __init__(self, domain, **overrides):
        super().__init__(domain)
        overrides.setdefault('diagnostics_rate', 100.0)  # the vehicle state at every step
        self.every_step = overrides['diagnostics_rate'] == 100.0
        parameters = [Parameter('use_sim_time', value=True)]
        parameters += [Parameter(name, value=value) for name, value in overrides.items()]
        self.vehicle = self.add(VehicleSimNode(context=self.context, namespace='f1',
                                               parameter_overrides=parameters))
        self.command_pub = self.probe.create_publisher(VehicleCommand, '/f1/command', 10)
        self.states = self.collect(VehicleState, '/f1/vehicle_state')
        self.odoms = self.collect(Odometry, '/f1/odom')
        self.spin_until(lambda: self.probe.count_subscribers('/f1/command') > 0
                        and self.vehicle.count_subscribers('/f1/vehicle_state') > 0,
                        timeout=30.0)  # discovery takes seconds on a loaded machine
        self.advance(1)  # the first tick publishes the initial state

    def advance(self, steps=1):
        """Advance /clock by whole steps, waiting for the state of each one."""
        for _ in range(steps):
            counts = (len(self.states), len(self.odoms))
            self.set_clock(self.now_ns + STEP_NS)
            self.spin_until(lambda: (len(self.states) > counts[0] or not self.every_step)
                            and len(self.odoms) > counts[1])

    def send(self, throttle, steering):
        command = VehicleCommand(throttle_force=throttle, steering_angle=steering)
        command.header.stamp = self.stamp()
        before = (self.vehicle.core.command_ns, self.vehicle.core.dropped_commands)
        self.command_pub.publish(command)
        self.spin_until(lambda: (self.vehicle.core.command_ns,
                                 self.vehicle.core.dropped_commands) != before)


@pytest.fixture
def sim(ros_domain):
    harness = SimHarness(ros_domain)
    yield harness
    harness.close()


def test_commands_in_odometry_out_matching_the_model(sim):
    params = VehicleParameters()
    x = model.make_state()
    for _ in range(150):
        sim.send(40.0, 0.25)
        sim.advance()
        x, _, _ = model.step(x, 40.0, 0.25, 0.01, params)
    odom = sim.odoms[-1]
    # Started at the map's origin: its odom frame is the map's, the pose the same.
    assert odom.header.frame_id == 'f1/odom'
    assert odom.child_frame_id == 'f1/base_link'
    assert odom.header.stamp.sec == 1 and odom.header.stamp.nanosec == 510_000_000
    assert odom.pose.pose.position.x == pytest.approx(x[model.X], abs=1e-12)
    assert odom.pose.pose.position.y == pytest.approx(x[model.Y], abs=1e-12)
    assert 2.0 * math.atan2(odom.pose.pose.orientation.z, odom.pose.pose.orientation.w) \
        == pytest.approx(x[model.YAW], abs=1e-12)
    assert odom.twist.twist.linear.x == pytest.approx(x[model.SPEED], abs=1e-12)
    assert odom.twist.twist.angular.z == pytest.approx(
        x[model.SPEED] * math.tan(x[model.STEER]), abs=1e-12)
    state = sim.states[-1]
    assert not state.command_timed_out
    assert state.throttle_force == 40.0
    assert state.friction_force == pytest.approx(0.2 * 75.0 * state.speed)


def test_the_odometry_is_in_the_odom_frame_of_its_start_latched_on_tf_static(ros_domain):
    start = (5.0, -2.0, 0.5)
    sim = SimHarness(ros_domain, initial_x=start[0], initial_y=start[1],
                     initial_yaw=start[2])
    try:
        statics = []  # latched: published when the node started, before this subscription
        latched = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        sim.probe.create_subscription(TFMessage, '/tf_static', statics.append, latched)
        sim.spin_until(lambda: statics, timeout=30.0)
        (transform,), = [message.transforms for message in statics]
        assert (transform.header.frame_id, transform.child_frame_id) == ('map', 'f1/odom')
        t, q = transform.transform.translation, transform.transform.rotation
        assert (t.x, t.y, q.z, q.w) == (5.0, -2.0, math.sin(0.25), math.cos(0.25))
        first = sim.odoms[0].pose.pose  # the start: the odom frame's origin
        assert (first.position.x, first.position.y, first.orientation.z) == (0.0, 0.0, 0.0)
        x = model.make_state(*start)
        for _ in range(100):
            sim.send(40.0, 0.2)
            sim.advance()
            x, _, _ = model.step(x, 40.0, 0.2, 0.01, VehicleParameters())
        pose = sim.odoms[-1].pose.pose
        frame = Frame(t.x, t.y, 2.0 * math.atan2(q.z, q.w))
        in_map = frame.to_parent(pose.position.x, pose.position.y,
                                 2.0 * math.atan2(pose.orientation.z, pose.orientation.w))
        assert in_map == pytest.approx((x[model.X], x[model.Y], x[model.YAW]), abs=1e-9)
        # In the odom frame it moved 0.5 rad less than in map, from (0, 0).
        assert 2.0 * math.atan2(pose.orientation.z, pose.orientation.w) == pytest.approx(
            x[model.YAW] - 0.5, abs=1e-9)
    finally:
        sim.close()


def test_a_localiser_owns_map_to_odom_when_the_vehicle_does_not_publish_it(ros_domain):
    sim = SimHarness(ros_domain, publish_map_odom=False, initial_x=3.0)
    try:
        assert sim.vehicle.count_publishers('/tf_static') == 0
        assert sim.odoms[-1].header.frame_id == 'f1/odom'
        assert sim.odoms[-1].pose.pose.position.x == 0.0
    finally:
        sim.close()


def test_no_command_for_the_timeout_brakes_to_rest(sim):
    for _ in range(200):
        sim.send(50.0, 0.0)
        sim.advance()
    moving = sim.states[-1].speed
    # 2 s of 50 N from rest: V = f / (k_d m) (1 - e^(-k_d t)) = 1.099 m/s.
    assert moving == pytest.approx(50.0 / 15.0 * (1.0 - math.exp(-0.2 * 2.0)), rel=1e-6)
    # The last command is now one step old; 19 more make it exactly 0.2 s old.
    sim.advance(19)
    assert not sim.states[-1].command_timed_out
    sim.advance(1)
    state = sim.states[-1]
    assert state.command_timed_out
    assert state.throttle_force == -50.0
    sim.advance(600)
    assert sim.states[-1].speed == 0.0
    assert sim.states[-1].throttle_force == 0.0  # at rest the brake only holds


def test_non_finite_commands_are_dropped_and_counted(sim):
    sim.send(30.0, 0.1)
    for bad in ((math.nan, 0.0), (0.0, math.inf), (-math.inf, math.nan)):
        sim.send(*bad)
        sim.advance(5)
    state = sim.states[-1]
    assert state.dropped_commands == 3
    assert sim.vehicle.core.command == (30.0, 0.1)
    for message in sim.states:
        assert all(math.isfinite(getattr(message, name)) for name in
                   ('speed', 'steering_angle', 'throttle_force', 'friction_force'))


def test_out_of_range_commands_are_clamped(sim):
    for _ in range(100):
        sim.send(1e9, -10.0)
        sim.advance()
    state = sim.states[-1]
    assert state.commanded_throttle_force == 1e9
    assert state.throttle_force == 50.0
    assert state.steering_angle == pytest.approx(-math.radians(30.0))


def test_odometry_at_every_step_and_the_vehicle_state_at_the_diagnostics_rate(ros_domain):
    sim = SimHarness(ros_domain, diagnostics_rate=10.0)
    try:
        sim.advance(30)
        sim.spin_until(lambda: len(sim.states) == 4)  # 0, 0.1, 0.2, 0.3 s
        sim.spin_for(0.1)
        assert [rclpy.time.Time.from_msg(o.header.stamp).nanoseconds for o in sim.odoms] \
            == [STEP_NS * k for k in range(1, 32)]
        assert [rclpy.time.Time.from_msg(s.header.stamp).nanoseconds for s in sim.states] \
            == [STEP_NS * k for k in (1, 11, 21, 31)]
    finally:
        sim.close()


def test_invalid_parameters_are_refused_at_start(ros_domain):
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=ros_domain.domain_id)
    try:
        with pytest.raises(ParameterException, match='mass'):
            VehicleSimNode(context=context, parameter_overrides=[Parameter('mass', value=-1.0)])
        with pytest.raises(ParameterException, match='max_steering_angle'):
            VehicleSimNode(context=context, parameter_overrides=[
                Parameter('max_steering_angle', value=math.pi / 2)])
        with pytest.raises(ParameterException, match='expecting type'):
            VehicleSimNode(context=context, parameter_overrides=[
                Parameter('allow_reverse', value=1.0)])
    finally:
        rclpy.try_shutdown(context=context)


@pytest.mark.parametrize('parameter', [
    'max_speed:=-3.0', 'diagnostics_rate:=100.5', 'diagnostics_rate:=-1.0',
    'diagnostics_rate:=fast'])
def test_executable_refuses_bad_parameters_with_one_line_and_exit_2(ros_domain, parameter):
    executable = os.path.join(TOP, '.venv', 'bin', 'vehicle_sim')
    result = subprocess.run(
        [executable, '--ros-args', '-p', parameter], env=ros_domain.env(),
        capture_output=True, text=True, timeout=30)
    assert result.returncode == 2
    assert result.stderr.startswith('vehicle_sim: ')
    assert parameter.split(':=')[0] in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize('signal_name', ['SIGINT', 'SIGTERM'])
def test_executable_shuts_down_cleanly_on_signals(ros_domain, signal_name):
    import signal
    executable = os.path.join(TOP, '.venv', 'bin', 'vehicle_sim')
    harness = Harness(ros_domain)
    odoms = harness.collect(Odometry, '/f9/odom')
    process = subprocess.Popen([executable, '--ros-args', '-r', '__ns:=/f9'],
                               env=ros_domain.env(), stderr=subprocess.PIPE, text=True)
    try:
        # The start-up log line says the node is built; its odometry (100 Hz on the wall
        # clock) that it spins.
        assert 'simulating f9' in process.stderr.readline()
        harness.spin_until(lambda: odoms, timeout=30.0)
        process.send_signal(getattr(signal, signal_name))
        assert process.wait(timeout=10) == 0
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
        harness.close()
