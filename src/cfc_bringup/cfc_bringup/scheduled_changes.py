"""
Scheduled formation changes, obstacle sets and faults: handed out before they act.

A mixin of `cfc_bringup.runner.Run`.
"""

import time

from cfc_common.messages import obstacles_message
from cfc_common.qos import OBSTACLES_QOS
from cfc_common.status import CHANGES_KEY, DIAGNOSTICS_TOPIC, OBSTACLE_SETS_KEY, PERIOD
from cfc_common.topics import CHANGE_SERVICE, ENERGY_TOPIC, OBSTACLES_TOPIC
from cfc_msgs.msg import ObstacleArray
from cfc_msgs.srv import ChangeFormation
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters

from .experiment import stall_windows
from .nodes import node_name
from .readiness import READY_TIMEOUT

# A set of parameters is idempotent: sent again after this long [s] without an answer.
RESEND_PERIOD = 5.0


class ScheduledChanges:
    """The experiment's formation changes, sent through ``/formation/change`` (`Run`)."""

    def _schedule_changes(self, offset):
        """
        Have the monitor accept every scheduled formation change.

        ``offset`` [s] is the stamp of the leader's start, from which the changes' times
        count (as the metrics' times do): 0 in lockstep, where the changes go out before
        the clock starts (so that every follower has them before the steps they act on);
        in real time the stamps are the clock's, and the changes go out as the leader
        starts, once the monitor has its state (its first energy: on a busy machine a
        moment after the start).
        """
        for index, change in enumerate(self.experiment.changes, start=1):
            request = ChangeFormation.Request(formation=change.formation_file,
                                              transition_time=change.transition,
                                              start_time=offset + change.at)
            result = self._call(self.change_client, request, CHANGE_SERVICE)
            if not result.accepted:
                raise RuntimeError(f'{CHANGE_SERVICE} refused changes[{index}]: '
                                   f'{result.message}')
            self.log(f'{self.experiment.name}: {result.message}')

    def _create_obstacle_publisher(self, here):
        """Publish the experiment's later obstacle sets on /obstacles if ``here``."""
        self.obstacle_pub = None
        if here and self.experiment.obstacle_events:
            self.obstacle_pub = self.node.create_publisher(ObstacleArray, OBSTACLES_TOPIC,
                                                           OBSTACLES_QOS)

    def _schedule_obstacles(self, offset):
        """
        Publish every later obstacle set, stamped ``offset`` + its time [s].

        Each applies from its stamp (`cfc_core.obstacles.ObstacleSchedule`), so they all
        go out at once: before the clock starts in lockstep (``offset`` 0, and
        `_wait_until_held` waits for every node to take them), as the leader starts in
        real time.
        """
        if self.obstacle_pub is None:
            return
        for at, obstacles in self.experiment.obstacle_events:
            self.obstacle_pub.publish(obstacles_message(
                obstacles, int(round((offset + at) * 1e9))))
        self.log(f'{self.experiment.name}: obstacle sets from '
                 + ', '.join(f'{at:g} s ({len(obstacles)} obstacles)'
                             for at, obstacles in self.experiment.obstacle_events)
                 + " from the leader's start")

    def _schedule_faults(self, offset):
        """
        Set the stall windows of every faulted vehicle this host runs (real time).

        ``offset`` [s] is the clock's stamp of the leader's start, from which the faults'
        times count. (In lockstep the windows are the vehicles' start-up parameters.)
        """
        for name in dict.fromkeys(fault.vehicle for fault in self.experiment.faults):
            node = node_name(name, 'vehicle_sim')
            if node not in self.selected:
                continue
            client = self.node.create_client(SetParameters, f'{node}/set_parameters')
            values = stall_windows(self.experiment.faults, name, offset)
            request = SetParameters.Request(parameters=[Parameter(
                name='stall_windows', value=ParameterValue(
                    type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=values))])
            result = self._call(client, request, f'{node}/set_parameters',
                                resend=RESEND_PERIOD).results[0]
            if not result.successful:
                raise RuntimeError(f'{node} refused its stall windows: {result.reason}')
            self.log(f'{self.experiment.name}: {name} stalls '
                     + ', '.join(f'{fault.at:g}-{fault.at + fault.stall:g} s'
                                 for fault in self.experiment.faults if fault.vehicle == name)
                     + " from the leader's start")
            self.node.destroy_client(client)

    def _wait_for_energy(self):
        """Wait until the monitor has published its first energy (it has every state)."""
        deadline = time.monotonic() + READY_TIMEOUT
        while self.energy is None:
            self._check()
            if time.monotonic() > deadline:
                raise RuntimeError(f'no {ENERGY_TOPIC} in {READY_TIMEOUT:g} s after every '
                                   f'node was ready: the monitor lacks some vehicle state')
            self._spin(0.05)

    def _wait_until_held(self):
        """
        Wait until every node holds what was handed out before the clock (/diagnostics).

        In lockstep a formation change must be in every follower, and a later obstacle set
        in every follower, the leader and the monitor, before the steps they act on, for
        the run to give the same result every time (and the direct engine's).
        """
        experiment = self.experiment
        wanted = {}  # node -> {key: count}
        if experiment.changes:
            for name in experiment.formation.followers:
                wanted.setdefault(f'/{name}/follower', {})[CHANGES_KEY] = \
                    len(experiment.changes)
        if experiment.obstacle_events:
            sets = 1 + len(experiment.obstacle_events)  # the monitor's at its start too
            for node in [f'/{name}/follower' for name in experiment.formation.followers] \
                    + [f'/{experiment.formation.leader}/leader', '/formation_monitor']:
                wanted.setdefault(node, {})[OBSTACLE_SETS_KEY] = sets
        if not wanted:
            return
        holding = set()

        def on_diagnostics(message):
            for status in message.status:
                if status.name not in wanted:
                    continue
                values = {pair.key: pair.value for pair in status.values}
                if all(values.get(key, '').isdigit() and int(values[key]) >= count
                       for key, count in wanted[status.name].items()):
                    holding.add(status.name)

        subscription = self.node.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC,
                                                     on_diagnostics, 10)
        deadline = time.monotonic() + 3 * PERIOD + 5.0
        try:
            while holding != set(wanted):
                self._check()
                if time.monotonic() > deadline:
                    lacking = sorted(set(wanted) - holding)
                    raise RuntimeError(f'{", ".join(lacking)} did not take the scheduled '
                                       f'changes and obstacle sets')
                self._spin(0.05)
        finally:
            self.node.destroy_subscription(subscription)
