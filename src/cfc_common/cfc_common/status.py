"""
Each node's health on ``/diagnostics``, as ROS 2 tools expect it (REP-107).

`StatusReporter` publishes a ``diagnostic_msgs/DiagnosticArray`` with one
``DiagnosticStatus`` for its node once a second of wall time: ``rqt_robot_monitor``,
Foxglove's diagnostics panels and ``diagnostic_aggregator`` show it. The node counts its
steps (`step`) and its inputs (`heard`); at each report its ``assess`` function gives
the level and message (OK, WARN: a neighbour stale, a command timed out, states dropped;
ERROR: braking for safety, an intruder on its command topic) and the key values; the
reporter adds the step rate and the age of the last input. Wall-clock paced, so a bag's
``/diagnostics`` is not the same from run to run: it says how a node fared, not what it
computed.
"""

import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType

DIAGNOSTICS_TOPIC = '/diagnostics'
PERIOD = 1.0  # [s] of wall time
OK, WARN, ERROR = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR
LEVEL_NAMES = {OK: 'OK', WARN: 'WARN', ERROR: 'ERROR'}
# A follower's key of the formation changes it holds: in lockstep cfc-run waits until
# every follower holds the experiment's before it starts the clock.
CHANGES_KEY = 'formation changes held'
# The obstacle sets a follower, the leader or the monitor has taken (`cfc_core.obstacles.
# ObstacleSchedule`): in lockstep cfc-run waits likewise for the experiment's later sets.
OBSTACLE_SETS_KEY = 'obstacle sets taken'
# In lockstep, what a node's next step waits for ('' when nothing): the clock names the
# participants it lacks, a vehicle its command; a stalled run's run.json quotes them.
WAITS_KEY = 'lockstep waits for'
# The recorder's key prefix of the publishers each recorded topic's subscription has
# matched ('matched /f1/odom': '1'): cfc-run starts the leader once it has them all.
MATCHED_KEY = 'matched '


class StatusReporter:
    """
    One node's DiagnosticStatus on /diagnostics, every `PERIOD` seconds.

    Parameters
    ----------
    node : rclpy.node.Node
        The node (its fully qualified name is the status's name).
    hardware_id : str
        The vehicle the node belongs to ('' for the monitor).
    assess : callable
        ``assess()`` returns (level, message, {key: value}) for the report.

    """

    def __init__(self, node, hardware_id, assess):
        self.node = node
        self.name = node.get_fully_qualified_name()
        self.hardware_id = hardware_id
        self.assess = assess
        self.steps = 0
        self.last_input = None  # monotonic [s]
        self._since = time.monotonic()
        self.publisher = node.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, 10)
        # On the steady clock: a node with use_sim_time (the recorder in lockstep) would
        # otherwise report only once /clock runs, and the orchestrator, which starts the
        # clock only once the recorder's reports say it matched every publisher, missed
        # the reports made on each change while its own subscription was still matching
        # (a busy machine): it waited out its 120 s.
        node.create_timer(PERIOD, self.report, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def step(self):
        """Count one step of the node's law."""
        self.steps += 1

    def heard(self):
        """Note that an input arrived."""
        self.last_input = time.monotonic()

    def report(self):
        """Publish the node's status now (the timer calls this every `PERIOD`)."""
        now = time.monotonic()
        level, message, values = self.assess()
        rate = self.steps / max(now - self._since, 1e-9)
        self.steps, self._since = 0, now
        age = '-' if self.last_input is None else f'{now - self.last_input:.3f}'
        pairs = {'step rate [Hz]': f'{rate:.1f}', 'last input age [s]': age, **values}
        status = DiagnosticStatus(
            level=level, name=self.name, message=message, hardware_id=self.hardware_id,
            values=[KeyValue(key=key, value=str(value)) for key, value in pairs.items()])
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.node.get_clock().now().to_msg()
        self.publisher.publish(array)
