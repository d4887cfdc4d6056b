"""
The dynamics node of one vehicle: commands in, pose, odometry and vehicle state out.

The vehicle's name is the node's namespace (``/f1/vehicle_sim`` simulates ``f1``); every
topic is relative to it:

========  ==========================  ====  ============================================
 dir       topic                       type  notes
========  ==========================  ====  ============================================
 in        ``command``                 cfc_msgs/VehicleCommand       reliable, depth 100
 out       ``pose``                    geometry_msgs/PoseStamped     reliable, depth 100
 out       ``odom``                    nav_msgs/Odometry             reliable, depth 100
 out       ``vehicle_state``           cfc_msgs/VehicleState         reliable, depth 100
========  ==========================  ====  ============================================

Time comes only from the node's clock, so with ``use_sim_time`` the model advances with
``/clock``. Each timer tick integrates as many fixed steps of 1/update_rate as the clock
moved since the last one, so a late tick does not slow simulated time down.

With ``lockstep`` (`cfc_vehicle_sim.lockstep`) there is no timer: each ``/clock`` step
integrates from the previous instant to the new one with the command that answered the
previous state (stamped with that instant; the step waits for it), publishes, and
acknowledges the step.
"""

import math
import sys

from cfc_msgs.msg import VehicleCommand, VehicleState
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.time import Time
from rosgraph_msgs.msg import Clock

from . import model
from .conversions import yaw_to_quaternion
from .lockstep import CLOCK_QOS, CLOCK_TOPIC, declare_lockstep, stamp_to_ns
from .node_main import run_node
from .parameters import VehicleParameters
from .qos import data_qos
from .ros_parameters import declare_dataclass, declare_value

NODE_NAME = 'vehicle_sim'
WORLD_FRAME = 'map'
# A stalled process catches up at most this many steps at once; beyond, time is skipped.
MAX_CATCH_UP_STEPS = 100


class VehicleSimNode(Node):
    """Integrates the vehicle model (`cfc_vehicle_sim.model`) at a fixed rate."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        self.params = declare_dataclass(self, VehicleParameters)
        self.update_rate = declare_value(
            self, 'update_rate', 100.0, 'Integration and publishing rate [Hz]; step = 1/rate.',
            (1.0, 10000.0))
        self.command_timeout = declare_value(
            self, 'command_timeout', 0.2,
            'Without a valid command for this long [s], the vehicle brakes to rest.',
            (1e-3, 3600.0))
        self.dt = 1.0 / self.update_rate
        self.state = model.make_state(
            x=declare_value(self, 'initial_x', 0.0, 'Initial x of the rear axle [m], map.'),
            y=declare_value(self, 'initial_y', 0.0, 'Initial y of the rear axle [m], map.'),
            yaw=declare_value(self, 'initial_yaw', 0.0, 'Initial heading [rad], map.'))
        if not all(math.isfinite(value) for value in self.state):
            raise ValueError('initial pose must be finite')

        namespace = self.get_namespace().strip('/')
        self.vehicle_name = namespace or self.get_name()
        self.body_frame = f'{self.vehicle_name}/base_link'

        self.command = (0.0, 0.0)
        self.last_command_time = None
        self.dropped_commands = 0
        self.timed_out = True
        self.applied_throttle = 0.0
        self.steering_rate = 0.0

        self.lockstep = declare_lockstep(self)
        qos = data_qos(self.lockstep is not None)
        self.create_subscription(VehicleCommand, 'command', self._on_command, qos)
        self.pose_pub = self.create_publisher(PoseStamped, 'pose', qos)
        self.odom_pub = self.create_publisher(Odometry, 'odom', qos)
        self.state_pub = self.create_publisher(VehicleState, 'vehicle_state', qos)
        self.sim_time = None  # the instant of self.state; set by the first tick
        if self.lockstep is None:
            self.timer = self.create_timer(self.dt, self._on_timer)
        else:
            self.command_stamp = None  # [ns] of the latest command
            self.pending = None  # [ns] of a /clock step waiting for its command
            self.create_subscription(Clock, CLOCK_TOPIC, self._on_clock, CLOCK_QOS)
        self.get_logger().info(
            f'simulating {self.vehicle_name} at {self.update_rate:g} Hz, '
            f'R_min {self.params.min_turning_radius:.3f} m')

    def _on_command(self, message):
        throttle, steering = message.throttle_force, message.steering_angle
        if not (math.isfinite(throttle) and math.isfinite(steering)):
            self.dropped_commands += 1
            self.get_logger().warning(
                f'dropped a command with a non-finite field ({self.dropped_commands} so far)',
                throttle_duration_sec=1.0)
            return
        self.command = (throttle, steering)
        if self.lockstep is None:
            self.last_command_time = self.get_clock().now()
            return
        # In lockstep the command's own stamp is its time: no race with /clock.
        self.last_command_time = Time.from_msg(message.header.stamp,
                                               clock_type=self.get_clock().clock_type)
        self.command_stamp = max(stamp_to_ns(message.header.stamp), self.command_stamp or 0)
        self._lockstep_step()

    def _on_clock(self, message):
        now = stamp_to_ns(message.clock)
        if self.sim_time is not None and now <= self.sim_time.nanoseconds:
            if now == self.sim_time.nanoseconds:  # a resent /clock: our ack may be lost
                self.lockstep.ack(self.sim_time.to_msg())
            return
        self.pending = now
        self._lockstep_step()

    def _lockstep_step(self):
        """Do the pending /clock step once the command for the previous instant is in."""
        if self.pending is None:
            return
        clock_type = self.get_clock().clock_type
        if self.sim_time is None:
            self.sim_time = Time(nanoseconds=self.pending, clock_type=clock_type)
        else:
            if self.command_stamp is None or self.command_stamp < self.sim_time.nanoseconds:
                return
            steps = int(round((self.pending - self.sim_time.nanoseconds) * 1e-9 / self.dt))
            for _ in range(max(steps, 1)):
                self.sim_time += Duration(nanoseconds=int(round(self.dt * 1e9)))
                self._step()
            self.sim_time = Time(nanoseconds=self.pending, clock_type=clock_type)
        self.pending = None
        self._publish()
        self.lockstep.ack(self.sim_time.to_msg())

    def _on_timer(self):
        now = self.get_clock().now()
        if self.sim_time is None:
            # First tick (with use_sim_time: the first /clock): publish the initial state.
            self.sim_time = now
            self._publish()
            return
        elapsed = (now - self.sim_time).nanoseconds * 1e-9
        if elapsed < 0.0:  # the clock went back (a restarted /clock): start again from now
            self.sim_time = now
            return
        steps = int(round(elapsed / self.dt))
        if steps == 0:
            return
        if steps > MAX_CATCH_UP_STEPS:
            self.get_logger().warning(
                f'{elapsed:.3f} s since the last step: skipping all but '
                f'{MAX_CATCH_UP_STEPS} steps', throttle_duration_sec=5.0)
            self.sim_time = now - Duration(nanoseconds=int(MAX_CATCH_UP_STEPS * self.dt * 1e9))
            steps = MAX_CATCH_UP_STEPS
        for _ in range(steps):
            self.sim_time += Duration(nanoseconds=int(round(self.dt * 1e9)))
            self._step()
        self._publish()

    def _step(self):
        self.timed_out = (self.last_command_time is None or
                          (self.sim_time - self.last_command_time).nanoseconds * 1e-9
                          > self.command_timeout)
        throttle, steering = self.command
        if self.timed_out:
            throttle = -self.params.max_throttle_force
        self.state, self.applied_throttle, self.steering_rate = model.step(
            self.state, throttle, steering, self.dt, self.params)

    def _publish(self):
        stamp = self.sim_time.to_msg()
        x, y, yaw, speed, steer = (float(value) for value in self.state)
        qx, qy, qz, qw = yaw_to_quaternion(yaw)

        pose = PoseStamped()
        pose.header.stamp = stamp
        pose.header.frame_id = WORLD_FRAME
        pose.pose.position.x, pose.pose.position.y = x, y
        orientation = pose.pose.orientation
        orientation.x, orientation.y, orientation.z, orientation.w = qx, qy, qz, qw
        self.pose_pub.publish(pose)

        odom = Odometry()
        odom.header = pose.header
        odom.child_frame_id = self.body_frame
        odom.pose.pose = pose.pose
        # Twist in the body frame (REP-105): forward speed and yaw rate.
        odom.twist.twist.linear.x = speed
        odom.twist.twist.angular.z = speed * math.tan(steer) / self.params.wheelbase
        self.odom_pub.publish(odom)

        state = VehicleState()
        state.header.stamp = stamp
        state.header.frame_id = self.body_frame
        state.speed = speed
        state.steering_angle = steer
        state.steering_rate = float(self.steering_rate)
        state.commanded_throttle_force = float(self.command[0])
        state.throttle_force = float(self.applied_throttle)
        state.friction_force = float(model.friction_force(speed, self.params))
        state.generalized_mass = float(model.generalized_mass(steer, self.params))
        state.command_timed_out = self.timed_out
        state.dropped_commands = self.dropped_commands
        self.state_pub.publish(state)


def main(args=None):
    return run_node(VehicleSimNode, 'vehicle_sim', args)


if __name__ == '__main__':
    sys.exit(main())
