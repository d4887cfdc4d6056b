"""
The plan of a run over DDS: which processes start, with which command lines and parameters.

A mixin of `cfc_bringup.runner.Run`: every node's ROS 2 parameter file in the run folder
(``params/``), the process layout (one process per node, per robot or one for all), the
recorder and the lockstep clock.
"""

import json
import os
import sys

from cfc_core.obstacles import obstacles_document
import yaml

from .node_parameters import node_parameters
from .nodes import node_name as _node_name, RECORDER_NODE
from .processes import executable, NodeProcess

RECORDER = 'recorder'
# Added to the recorder's nice value once every node is ready (`Run.execute`): while the
# run goes the nodes run first when the cores are busy (what the recorder takes late
# waits in its subscriptions' histories). Not before: matching some 30 publishers at its
# start, a recorder niced from the first was starved past its participant's lease beside
# stress-ng (20 s: its matches lost again, the run not ready after 60 s). Not the
# monitor's: in real time it computes the energy from its neighbours' latest states, and
# a monitor that lags computes it from stale ones (seen beside two busy loops at +5).
RECORDER_NICENESS = 10


class Plan:
    """The processes of a run and their command lines (`Run._plan`)."""

    def _env(self):
        env = dict(os.environ)
        env['ROS_DOMAIN_ID'] = str(self.domain.domain_id)
        env.update(self.discovery)
        env.pop('ROS_LOCALHOST_ONLY', None)
        env['PYTHONUNBUFFERED'] = '1'
        env['RCUTILS_COLORIZED_OUTPUT'] = '0'
        return env

    def _node(self, name, argv, niceness=0):
        process = NodeProcess(name, argv, self._env(),
                              os.path.join(self.output, 'logs', f'{name}.log'), niceness)
        self.processes.append(process)
        return process

    def _parameters(self, name, values, vehicle=True):
        """
        Write a node's ROS 2 parameter file into the run folder; return its arguments.

        ``params/<node>.yaml`` holds ``<fully qualified name>: ros__parameters: {...}``,
        the form ``ros2 run ... --ros-args --params-file`` and launch files take, after the
        experiment's vehicle file (its values for every node, and per node): the node's
        whole configuration, readable and reusable from the run folder.
        """
        folder = os.path.join(self.output, 'params')
        os.makedirs(folder, exist_ok=True)
        path = os.path.join(folder, f'{name.strip("/").replace("/", ".")}.yaml')
        with open(path, 'w') as handle:
            yaml.safe_dump({name: {'ros__parameters': values}}, handle, sort_keys=False)
        return (['--params-file', self.experiment.vehicle_file] if vehicle else []) + [
            '--params-file', path]

    def _plan(self):
        experiment = self.experiment
        lockstep = experiment.clock == 'lockstep'
        # The recorder yields the CPU to the nodes once they are ready (RECORDER_NICENESS):
        # what it takes late waits in its subscriptions' histories, a late step is lost.
        recorder = None
        if '/' + RECORDER_NODE in self.selected:
            recorder = self._node(RECORDER, [
                sys.executable, '-m', 'cfc_bringup.record_main',
                os.path.join(self.output, 'bag'),
                *(['--foxglove', str(experiment.foxglove)] if experiment.foxglove is not None
                  else []),
                *(['--ros-args', *self._parameters('/' + RECORDER_NODE, {
                    'use_sim_time': True, 'lockstep': True}, vehicle=False)]
                  if lockstep else [])], niceness=RECORDER_NICENESS)
        obstacles_file = None
        if experiment.obstacles:
            obstacles_file = os.path.join(self.output, 'obstacles.yaml')
            with open(obstacles_file, 'w') as handle:
                yaml.safe_dump(obstacles_document(experiment.obstacles), handle,
                               sort_keys=False)
        # (robot, executable, ROS arguments) of every node of the formation: the
        # parameters both engines take (`node_parameters`), in the node's parameter file.
        nodes = []
        for robot, executable_name, values in node_parameters(experiment, obstacles_file):
            remap = ['-r', f'__ns:=/{robot}'] if robot else []
            nodes.append((robot, executable_name, ['--ros-args', *remap, *self._parameters(
                _node_name(robot, executable_name), values)]))
        nodes = [node for node in nodes if _node_name(*node[:2]) in self.selected]
        groups = self._layout(nodes)
        # Stopped in this order: the clock, the leader, the followers, the monitor, the
        # vehicles, the recorder last, so it records everything up to the end.
        self.stop_order = groups + ([[recorder]] if recorder else [])
        # The monitor's acknowledgement of an instant says every vehicle has done it: the
        # one participant of the barrier (cfc_bringup.lockstep_clock).
        self.participants = [_node_name(None, 'formation_monitor')]
        self.clock = None
        if lockstep and _node_name(None, 'lockstep_clock') in self.selected:
            self.clock = self._node('lockstep_clock', [
                executable('lockstep_clock'), '--ros-args', *self._parameters(
                    _node_name(None, 'lockstep_clock'), {
                        'participants': self.participants,
                        'lagging': ['/' + RECORDER_NODE],
                        'end_time': float(self.time_limit)}, vehicle=False)])
            self.stop_order.insert(0, [self.clock])
        self.recorder = recorder

    def _layout(self, nodes):
        """Group the nodes into processes; return the groups in their stopping order."""
        layout = self.experiment.layout
        leader = self.experiment.formation.leader

        def order(robot, executable):
            # leader, followers, monitor, vehicles
            if executable == 'leader':
                return 0
            return {'follower': 1, 'formation_monitor': 2, 'vehicle_sim': 3}[executable]

        if layout == 'node':
            processes = {}
            for robot, executable_name, arguments in nodes:
                name = executable_name if robot is None else f'{robot}.{executable_name}'
                processes.setdefault(order(robot, executable_name), []).append(self._node(
                    name, [executable(executable_name), *arguments]))
            return [processes[key] for key in sorted(processes)]
        if layout == 'single':
            return [[self._container('nodes', nodes)]] if nodes else []
        robots = {}
        for robot, executable_name, arguments in nodes:
            robots.setdefault(robot, []).append((robot, executable_name, arguments))
        leaders, monitor = robots.pop(leader, None), robots.pop(None, None)
        groups = [[self._container(leader, leaders)]] if leaders else []
        groups.append([self._container(robot, members) for robot, members in robots.items()])
        if monitor:
            groups.append([self._container('formation_monitor', monitor)])
        return groups

    def _container(self, name, nodes):
        spec = os.path.join(self.output, 'logs', f'{name}.nodes.json')
        with open(spec, 'w') as handle:
            json.dump([{'executable': executable_name, 'arguments': arguments}
                       for _, executable_name, arguments in nodes], handle, indent=2)
        return self._node(name, [sys.executable, '-m', 'cfc_bringup.container', name, spec])
