"""
Lockstep simulation: a clock node advances ``/clock`` one step at a time, on acknowledgement.

In real time every node runs on its own timer or reacts to messages as they come, and a
loaded machine delivers some of them late. In lockstep (an experiment's
``clock: lockstep``) the ``lockstep_clock`` node publishes ``/clock`` one 10 ms step at a
time, and announces step k + 1 only when step k is done. Within a step data flows one
way, so nothing waits on itself:

1. each ``vehicle_sim`` (the only nodes of the formation that receive ``/clock``)
   integrates from the previous instant to the new one with the command that answered
   its previous state (it waits for that command if it is not there yet) and publishes
   its odometry stamped with the new instant;
2. each follower, on its own odometry, waits for its neighbours' and the leader's
   odometry of the same instant and publishes its command; the leader does the same on
   its odometry alone;
3. the monitor, on the leader's odometry, waits for every vehicle's odometry of that
   instant, publishes the energy, and acknowledges the instant on ``/_lockstep/ack``
   (`cfc_msgs/StepAck`, a hidden topic: not recorded, as ``ros2 bag record --all``
   leaves hidden topics out).

The monitor's acknowledgement is the only one the barrier needs: it means every vehicle
has published the instant, so announcing the next one cannot make a vehicle skip a
step, and a vehicle that has the next ``/clock`` before its command waits for the
command. The followers and the leader acknowledge nothing; no node but the vehicles and
the recorder subscribes to ``/clock`` (the nodes run without ``use_sim_time``: they take
each step's instant from the stamps), so a step costs one ``/clock``, one
acknowledgement and the data itself. Two lockstep runs publish the same numbers,
whatever the machine's load or the process layout. The recorder is a *lagging*
participant (`step_barrier`): it acknowledges each ``/clock`` it records, and the clock
keeps at most ``max_lead`` steps ahead of it, so its subscriptions' histories (depth 100)
never overflow.

``/lockstep_clock/start`` (std_srvs/Trigger) starts the clock: the orchestrator calls it
once every node is on the graph. Each pair of processes matches its endpoints in its own
time, so a message may be sent before its subscriber has matched: the acknowledgements
and, in lockstep, the data topics are transient-local (`cfc_common.qos.data_qos`), so a
late subscriber still gets it, and while the step is not acknowledged the clock
republishes it every ``resend_period`` of wall time (a vehicle that already did that
step ignores it). Without these, about one run in five stalled at its first step on a
loaded machine. The clock names the missing participants in its log every 10 s and on
``/diagnostics`` (key ``lockstep waits for``, as every vehicle says what its step waits
for); the orchestrator gives up after 30 s without progress and writes what each node
said it waited for into ``run.json`` (``stall``).
"""

import sys
import time

from cfc_common.conversions import stamp_to_ns
from cfc_common.lockstep import ACK_QOS, ACK_TOPIC, CLOCK_QOS, STEP
from cfc_common.messages import clock_message, PLAIN, serialized
from cfc_common.node_main import run_node
from cfc_common.ros_parameters import declare_value
from cfc_common.status import OK, StatusReporter, WAITS_KEY, WARN
from cfc_common.topics import CLOCK_TOPIC
from cfc_core.step_barrier import StepBarrier
from cfc_msgs.msg import StepAck
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMessage
from std_srvs.srv import Trigger

STALL_REPORT_PERIOD = 10.0  # [s] of wall time


class LockstepClock(Node):
    """Publishes ``/clock`` one step at a time, once every participant has acknowledged."""

    def __init__(self, **kwargs):
        super().__init__('lockstep_clock', **kwargs)
        participants = declare_value(
            self, 'participants', [''],
            'Fully qualified names of the nodes that acknowledge every step.')
        lagging = declare_value(
            self, 'lagging', [''],
            'Nodes that acknowledge the steps they have caught up with (the recorder).')
        step = declare_value(self, 'step', STEP, 'Simulated time per step [s].',
                             (1e-6, 10.0))
        max_lead = declare_value(
            self, 'max_lead', 20, 'Steps the clock may run ahead of a lagging node.',
            (1, 1000))
        self.end_time = declare_value(
            self, 'end_time', 0.0, 'Stop advancing at this simulated time [s]; 0: never.',
            (0.0, 1e9))
        self.resend_period = declare_value(
            self, 'resend_period', 0.5,
            'Republish the current step after this long [s, wall] without progress.',
            (0.01, 60.0))
        participants = [name for name in participants if name]
        if not participants:
            raise ValueError('participants must name at least one node')
        self.barrier = StepBarrier(participants, int(round(step * 1e9)),
                                   lagging=[name for name in lagging if name],
                                   max_lead=max_lead)
        self.running = False
        self.wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.last_progress = time.monotonic()
        self.last_report = time.monotonic()
        self.clock_pub = self.create_publisher(ClockMessage, CLOCK_TOPIC, CLOCK_QOS)
        self.create_subscription(StepAck, ACK_TOPIC, self._on_ack, ACK_QOS)
        self.create_service(Trigger, '~/start', self._on_start)
        self.create_timer(min(self.resend_period, 1.0) / 2.0, self._watch, clock=self.wall)
        self.status = StatusReporter(self, '', self._assess)
        self.get_logger().info(
            f'lockstep over {len(participants)} nodes, step {step:g} s; waiting for start')

    def _assess(self):
        """Return the clock's level, message and key values for /diagnostics."""
        waiting = self.barrier.missing() + self.barrier.lagging_behind()
        values = {'step [s]': f'{self.barrier.now_ns * 1e-9:.2f}',
                  WAITS_KEY: ', '.join(waiting) if self.running is True else ''}
        if self.running is not True:
            return OK, 'ended' if self.running else 'waiting for start', values
        stalled = time.monotonic() - self.last_progress
        if stalled >= self.resend_period:
            return (WARN, f'step at {self.barrier.now_ns * 1e-9:.2f} s waits for '
                          f'{", ".join(waiting)} ({stalled:.0f} s)', values)
        return OK, 'stepping', values

    def _publish(self):
        self.clock_pub.publish(serialized(clock_message(self.barrier.now_ns, PLAIN)))

    def _on_start(self, request, response):
        if not self.running:
            self.running = True
            self.last_progress = time.monotonic()
            self._publish()
            self.get_logger().info('started')
        response.success, response.message = True, 'running'
        return response

    def _on_ack(self, message):
        self.barrier.acknowledge(message.node, stamp_to_ns(message.stamp))
        if self.running is True and self.barrier.complete():
            if self.end_time and self.barrier.now_ns + self.barrier.step_ns \
                    > int(round(self.end_time * 1e9)):
                if self.running != 'ended':
                    self.running = 'ended'
                    self.get_logger().info(f'end time {self.end_time:g} s reached')
                return
            self.barrier.advance()
            self.last_progress = time.monotonic()
            self.status.step()
            self._publish()

    def _watch(self):
        if self.running is not True:
            return
        now = time.monotonic()
        if now - self.last_progress < self.resend_period:
            return
        self._publish()
        if now - self.last_report >= STALL_REPORT_PERIOD:
            self.last_report = now
            waiting = self.barrier.missing() + self.barrier.lagging_behind()
            self.get_logger().warning(
                f'step at {self.barrier.now_ns * 1e-9:.2f} s waits for '
                f'{", ".join(waiting)} ({now - self.last_progress:.0f} s)')


def main(args=None):
    return run_node(LockstepClock, 'lockstep_clock', args)


if __name__ == '__main__':
    sys.exit(main())
