"""
One recorded experiment: start every node as its own process, run, stop, analyse.

`Run` is what ``scripts/cfc-run`` does. In order:

1. Everything the run needs is validated (`experiment.load_experiment`) before anything
   is written; the run folder is created only then.
2. The run gets a ROS domain of its own (`domain.claim_domain`) and discovery stays on
   this machine (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``), unless the run asks for
   ``subnet`` or the environment already sets the range or static peers
   (`discovery_environment`). With ``nodes`` it starts only the nodes of the experiment
   whose names match (`experiment_nodes`): the other hosts run the rest, on the same
   domain, and the readiness barrier waits for the whole graph.
3. The recorder starts first, then a dynamics node per vehicle, a follower per follower,
   the monitor and the leader, each a process with its own log in ``logs/``.
4. A readiness barrier waits until every node has matched its inputs and the recorder
   has matched every publisher of every topic (as its own subscriptions count them, on
   its ``/diagnostics``: so the bag holds every vehicle's first state), then calls the
   leader's ``start`` service. The experiment's
   scheduled formation changes go to the monitor's ``/formation/change`` service: in
   lockstep before that, waiting until every follower holds them (so they act from the
   step they name); in real time as the leader starts.
5. Progress (simulated time, leader progress, potential energy) is shown until the
   leader is done, the time limit passes, a node dies, or the user presses Ctrl-C.
6. Shutdown in order, the recorder last (SIGINT, SIGTERM, SIGKILL on timeouts).
7. From the bag alone: ``metrics.json`` and the figures. ``run.json`` says how the run
   ended; the bag is kept in every case.
"""

import json
import os
import signal
import sys
import time

from cfc_bag.bag import recover_bag
from cfc_common.conversions import stamp_to_seconds
from cfc_common.lockstep import ACK_TOPIC, START_SERVICE
from cfc_common.status import CHANGES_KEY, DIAGNOSTICS_TOPIC, MATCHED_KEY, PERIOD, WAITS_KEY
from cfc_common.teardown import bounded_teardown
from cfc_common.topics import (CHANGE_SERVICE, CLOCK_TOPIC, command_intruders,
                               command_topic, controller_node, ENERGY_TOPIC, OBSTACLES_TOPIC,
                               odom_topic, odometry_readers, path_topic, progress_topic,
                               run_topics, start_service, TRANSITION_TOPIC)
from cfc_core.obstacles import obstacles_document
from cfc_msgs.msg import FormationEnergy, LeaderProgress
from cfc_msgs.srv import ChangeFormation
from diagnostic_msgs.msg import DiagnosticArray
import rclpy
from rclpy.executors import SingleThreadedExecutor
from std_srvs.srv import Trigger
import yaml

from .domain import claim_domain
from .nodes import (discovery_environment, experiment_nodes, node_name as _node_name,
                    RECORDER_NODE, select_nodes)
from .processes import executable, NodeProcess, stop_all
from .run_folder import finish_run, ProgressDisplay, write_config, write_record
from .shm import files_of, remove_unused

READY_TIMEOUT = 60.0
CALL_TIMEOUT = 60.0  # [s] for a node's service to answer the orchestrator
START_RESEND = 5.0  # [s] without an answer before a start request goes again
# After a node dies the others run on this long [s], so their reaction (braking) is
# recorded before everything is stopped.
FAILURE_GRACE = 3.0
# Resident memory and CPU time of every process are sampled this often [s] (run.json,
# "memory" [s, KiB] and "cpu" [s, CPU s]).
MEMORY_PERIOD = 5.0
RECORDER = 'recorder'
# Added to the recorder's nice value: the nodes run first when the cores are busy (what
# the recorder takes late waits in its subscriptions' histories). Not the monitor's: in
# real time it computes the energy from its neighbours' latest states, and a monitor
# that lags computes it from stale ones (seen beside two busy loops at +5).
RECORDER_NICENESS = 10
# How often [s, wall] the orchestrator looks for nodes commanding a vehicle not theirs.
WATCH_PERIOD = 0.5
# In lockstep, a run whose simulated time stands still this long [s, wall] has stalled.
STALL_TIMEOUT = 30.0
# A host that runs part of a run fails when the others' nodes are gone this long [s, wall].
PEERS_GONE = 5.0


class Interrupted(Exception):
    """The user asked the run to stop (SIGINT or SIGTERM to the orchestrator)."""


class Run:
    """A recorded experiment, from start to figures."""

    def __init__(self, experiment, output, domain_id=None, show_progress=None,
                 time_limit=None, log=print, discovery=None, nodes=None):
        self.experiment = experiment
        source = '--discovery' if discovery else 'the experiment'
        self.discovery, self.discovery_text = discovery_environment(
            discovery or experiment.discovery, os.environ, source)
        self.selected = set(select_nodes(experiment, nodes) if nodes
                            else experiment_nodes(experiment))
        self.output = os.path.abspath(output)
        self.requested_domain = domain_id
        self.time_limit = time_limit or experiment.time_limit
        self.show_progress = sys.stderr.isatty() if show_progress is None else show_progress
        self.log = log
        self.processes = []
        self.failures = []
        self._dead = set()  # the processes named in failures
        self.status = 'starting'
        self.sim_time = 0.0
        self.progress = None
        self.energy = None
        self._interrupted = False
        self.intruders = {}  # command topic -> the other nodes seen publishing on it
        self.stall = {}  # lockstep: node -> what it said its step waits for (/diagnostics)
        self.recorder_matched = {}  # topic -> publishers the recorder matched (/diagnostics)
        self._last_watch = 0.0
        # the nodes of the run that other hosts run (--nodes), and whether they are here
        self.peers = set(experiment_nodes(experiment)) - self.selected
        self._last_peer_watch, self._peers_seen, self._peers_left = 0.0, False, None
        self.shm_files = {}
        self.memory = {}
        self.cpu = {}
        self._last_sample = None

    # -- set-up -------------------------------------------------------------------------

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

    def _plan(self):
        experiment = self.experiment
        formation = experiment.formation
        lockstep = experiment.clock == 'lockstep'
        common = ['--params-file', experiment.vehicle_file,
                  '-p', f'diagnostics_rate:={experiment.diagnostics_rate!r}']
        if lockstep:
            # No use_sim_time: a node in lockstep takes its time from its inputs' stamps,
            # and only the vehicles and the recorder receive /clock.
            common += ['-p', 'lockstep:=true']
        # The recorder yields the CPU to the nodes (RECORDER_NICENESS): what it takes
        # late waits in its subscriptions' histories, a vehicle's late step is lost.
        recorder = None
        if '/' + RECORDER_NODE in self.selected:
            recorder = self._node(RECORDER, [
                sys.executable, '-m', 'cfc_bringup.record_main',
                os.path.join(self.output, 'bag'),
                *(['--ros-args', '-p', 'use_sim_time:=true', '-p', 'lockstep:=true']
                  if lockstep else [])], niceness=RECORDER_NICENESS)
        # (robot, executable, ROS arguments) of every node of the formation.
        nodes = []
        for name, (x, y, yaw) in experiment.initial_poses().items():
            nodes.append((name, 'vehicle_sim', [
                '--ros-args', '-r', f'__ns:=/{name}', *common,
                '-p', f'controller:={controller_node(formation, name)}',
                '-p', f'initial_x:={x!r}', '-p', f'initial_y:={y!r}',
                '-p', f'initial_yaw:={yaw!r}', '-p', f'tf_rate:={experiment.tf_rate!r}',
                # Its first state reaches every reader, the recorder among them.
                '-p', f'wait_for_readers:={len(odometry_readers(formation, name))}']))
        gains = [arg for key, value in experiment.follower_parameters().items()
                 for arg in ('-p', f'{key}:={_ros_value(value)}')]
        for name in formation.followers:
            # The monitor publishes the obstacles at its start: the first step sees them.
            nodes.append((name, 'follower', [
                '--ros-args', '-r', f'__ns:=/{name}', *common,
                '-p', f'formation_file:={experiment.formation_file}',
                '-p', 'wait_for_obstacles:=true',
                '-p', f'damping:={str(experiment.damping).lower()}', *gains]))
        obstacles = []
        if experiment.obstacles:
            obstacles_file = os.path.join(self.output, 'obstacles.yaml')
            with open(obstacles_file, 'w') as handle:
                yaml.safe_dump(obstacles_document(experiment.obstacles), handle,
                               sort_keys=False)
            obstacles = ['-p', f'obstacles_file:={obstacles_file}']
        nodes.append((None, 'formation_monitor', [
            '--ros-args', *common, '-p', f'formation_file:={experiment.formation_file}',
            *obstacles]))
        nodes.append((formation.leader, 'leader', [
            '--ros-args', '-r', f'__ns:=/{formation.leader}', *common,
            '-p', f'waypoint_file:={experiment.trajectory_file}',
            '-p', f'speed_profile.cruise_speed:={experiment.cruise_speed!r}']))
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
                executable('lockstep_clock'), '--ros-args',
                '-p', f'participants:={json.dumps(self.participants)}',
                '-p', f'lagging:={json.dumps(["/" + RECORDER_NODE])}',
                '-p', f'end_time:={self.time_limit!r}'])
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

    # -- the run ------------------------------------------------------------------------

    def _on_signal(self, signum, frame):
        self._interrupted = True

    def _check(self):
        if self._interrupted:
            raise Interrupted()
        self._note_deaths()
        if self.failures:
            raise RuntimeError('; '.join(self.failures))
        self._watch_peers()

    def _note_deaths(self):
        """Name in ``failures``, once each, the processes that ended unasked."""
        for process in self.processes:
            if process.name not in self._dead and process.died():
                self._dead.add(process.name)
                self.failures.append(f'{process.name} exited with code {process.poll()} '
                                     f'(log: {process.log_path})')

    def _sample(self, force=False):
        """Note each process's shared-memory files and resident memory, now and then."""
        now = time.monotonic()
        if not force and self._last_sample is not None \
                and now - self._last_sample < MEMORY_PERIOD:
            return
        self._last_sample = now
        for process in self.processes:
            if process.pid is None or process.poll() is not None:
                continue
            self.shm_files.setdefault(process.name, set()).update(files_of(process.pid))
            rss = _resident_kib(process.pid)
            if rss is not None:
                self.memory.setdefault(process.name, []).append(
                    [round(now - self.started, 1), rss])
            cpu = _cpu_seconds(process.pid)
            if cpu is not None:
                self.cpu.setdefault(process.name, []).append(
                    [round(now - self.started, 2), round(cpu, 2)])

    def _spin(self, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=min(0.05, max(end - time.monotonic(), 0.0)))

    def _missing_inputs(self):
        """Return what is not matched yet, or an empty list when every node is ready."""
        node = self.node
        formation = self.experiment.formation
        missing = []

        def subscribers(topic):
            return {(info.node_namespace, info.node_name)
                    for info in node.get_subscriptions_info_by_topic(topic)}

        for name in formation.vehicles:
            odom, command = odom_topic(name), command_topic(name)
            if node.count_publishers(odom) == 0:
                missing.append(f'{odom} has no publisher')
            if node.count_subscribers(command) == 0:
                missing.append(f'{command} has no subscriber')
            if node.count_publishers(command) == 0:
                missing.append(f'{command} has no publisher')
        for name in formation.vehicles:
            odom = odom_topic(name)
            readers = subscribers(odom)
            for reader in odometry_readers(formation, name):  # the recorder's: below
                namespace, _, node_name = reader.rpartition('/')
                if reader != '/' + RECORDER_NODE and (namespace or '/', node_name) \
                        not in readers:
                    missing.append(f'{reader} does not receive {odom}')
        if node.count_publishers(ENERGY_TOPIC) == 0:
            missing.append(f'{ENERGY_TOPIC} has no publisher')
        # The monitor draws the path from its first markers on: it must have the latched
        # path before the first step (in lockstep the markers are compared run to run).
        if ('/', 'formation_monitor') not in subscribers(path_topic(formation.leader)):
            missing.append(f'the monitor does not receive {path_topic(formation.leader)}')
        for topic in (OBSTACLES_TOPIC, TRANSITION_TOPIC):
            if node.count_publishers(topic) == 0:
                missing.append(f'{topic} has no publisher')
            for follower in formation.followers:
                if (f'/{follower}', 'follower') not in subscribers(topic):
                    missing.append(f'{follower} does not receive {topic}')
        if self.experiment.changes and not self.change_client.service_is_ready():
            missing.append(f'{CHANGE_SERVICE} is not available')
        # Matched, as the recorder's own subscriptions count them (its /diagnostics): a
        # publisher on this node's graph may not have matched the recorder yet, and what
        # it sends until then is not in the bag. Each of the run's topics has a publisher
        # of the run, which this graph may not show yet (another host's, on a busy
        # machine): at least one.
        for topic in self.expected_topics():
            publishers = max(1, node.count_publishers(topic))
            matched = self.recorder_matched.get(topic)
            if matched is None:
                missing.append(f'the recorder does not record {topic}')
            elif matched < publishers:
                missing.append(f'the recorder has matched {matched} of the {publishers} '
                               f'publishers of {topic}')
        if not self.start_client.service_is_ready():
            missing.append(f'{start_service(formation.leader)} is not available')
        if self.clock is not None:
            if not self.clock_client.service_is_ready():
                missing.append(f'{START_SERVICE} is not available')
            acknowledging = {f'{info.node_namespace.rstrip("/")}/{info.node_name}'
                             for info in node.get_publishers_info_by_topic(ACK_TOPIC)}
            for name in self.participants + ['/' + RECORDER_NODE]:
                if name not in acknowledging:
                    missing.append(f'{name} does not acknowledge steps yet')
            ticking = subscribers(CLOCK_TOPIC)
            for name in formation.vehicles:
                if (f'/{name}', 'vehicle_sim') not in ticking:
                    missing.append(f'/{name}/vehicle_sim does not receive {CLOCK_TOPIC}')
        return missing

    def expected_topics(self):
        formation = self.experiment.formation
        topics = run_topics(formation)
        if self.experiment.clock == 'lockstep':
            topics.append(CLOCK_TOPIC)
        return topics

    def _wait_until_ready(self):
        deadline = time.monotonic() + READY_TIMEOUT
        while True:
            self._check()
            missing = self._missing_inputs()
            if not missing:
                return
            if time.monotonic() > deadline:
                raise RuntimeError(f'nodes not ready after {READY_TIMEOUT:g} s: '
                                   + '; '.join(missing[:5]))
            # The shared-memory files of a node killed before the start are known too.
            self._sample()
            self._spin(0.1)

    def _call(self, client, request, what, resend=None):
        """
        Return the response of a service call, spinning; RuntimeError after a while.

        ``resend`` [s]: for an idempotent service, the request goes again after each such
        wait. A server sends its response once, and drops it when it has not matched the
        client's response reader yet: on a busy machine (beside another run over DDS) a
        start request was answered into the void and the run failed 60 s later.
        """
        futures = [client.call_async(request)]
        # Generous: a service seen on the graph may still be matching its client, which
        # on a busy machine (two runs side by side beside other work) took over 10 s.
        start = time.monotonic()
        deadline = start + CALL_TIMEOUT
        while not any(future.done() for future in futures):
            self._check()
            now = time.monotonic()
            if now > deadline:
                raise RuntimeError(f'{what} did not answer in {CALL_TIMEOUT:g} s')
            if resend is not None and now > start + resend * len(futures):
                futures.append(client.call_async(request))
            self._spin(0.05)
        answered = next(future for future in futures if future.done())
        for future in futures:
            if future is not answered:
                client.remove_pending_request(future)
        return answered.result()

    def _call_start(self, client, what):
        # Starting is idempotent (the leader: "already driving", the clock: "running").
        result = self._call(client, Trigger.Request(), f"the {what}'s start service",
                            resend=START_RESEND)
        if not result.success:
            raise RuntimeError(f'the {what} refused to start: {result.message}')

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

    def _wait_for_energy(self):
        """Wait until the monitor has published its first energy (it has every state)."""
        deadline = time.monotonic() + READY_TIMEOUT
        while self.energy is None:
            self._check()
            if time.monotonic() > deadline:
                raise RuntimeError(f'no {ENERGY_TOPIC} in {READY_TIMEOUT:g} s after the '
                                   f'leader started')
            self._spin(0.05)

    def _wait_for_changes(self):
        """
        Wait until every follower holds the scheduled changes (its /diagnostics says so).

        In lockstep a change must be in every follower before the steps it acts on, for
        the run to give the same result every time (and the direct engine's).
        """
        if not self.experiment.changes:
            return
        count = str(len(self.experiment.changes))
        followers = {f'/{name}/follower' for name in self.experiment.formation.followers}
        holding = set()

        def on_diagnostics(message):
            for status in message.status:
                values = {pair.key: pair.value for pair in status.values}
                if status.name in followers and values.get(CHANGES_KEY) == count:
                    holding.add(status.name)

        subscription = self.node.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC,
                                                     on_diagnostics, 10)
        deadline = time.monotonic() + 3 * PERIOD + 5.0
        try:
            while holding != followers:
                self._check()
                if time.monotonic() > deadline:
                    raise RuntimeError(f'{", ".join(sorted(followers - holding))} did not '
                                       f'take the scheduled changes from {TRANSITION_TOPIC}')
                self._spin(0.05)
        finally:
            self.node.destroy_subscription(subscription)

    def _on_diagnostics(self, message):
        """Keep what the recorder matched, and what each node's lockstep step waits for."""
        for status in message.status:
            recorder = status.name == '/' + RECORDER_NODE
            for pair in status.values:
                if recorder and pair.key.startswith(MATCHED_KEY):
                    self.recorder_matched[pair.key[len(MATCHED_KEY):]] = int(pair.value)
                elif pair.key == WAITS_KEY:
                    if pair.value:
                        self.stall[status.name] = pair.value
                    else:
                        self.stall.pop(status.name, None)

    def _note_time(self, stamp):
        # The simulated time shown and limited: from the first stamp seen, progress (a
        # diagnostic, at diagnostics_rate) or energy (every step).
        t = stamp_to_seconds(stamp)
        if self.start_stamp is None:
            self.start_stamp = t
        self.sim_time = max(self.sim_time, t - self.start_stamp)

    def _on_progress(self, message):
        self.progress = message
        self._note_time(message.header.stamp)

    def _on_energy(self, message):
        self.energy = message.potential_energy
        self._note_time(message.header.stamp)

    def _drive(self):
        display = ProgressDisplay(self.experiment.name, self.show_progress, self.log)
        last_advance = (time.monotonic(), self.sim_time)
        try:
            while True:
                self._check()
                self._spin(0.1)
                if self.sim_time != last_advance[1]:
                    last_advance = (time.monotonic(), self.sim_time)
                elif self.clock is not None and \
                        time.monotonic() - last_advance[0] > STALL_TIMEOUT:
                    waits = '; '.join(f'{name} waits for {what}'
                                      for name, what in sorted(self.stall.items()))
                    raise RuntimeError(f'lockstep stalled at {self.sim_time:.2f} s for '
                                       f'{STALL_TIMEOUT:g} s: '
                                       f'{waits or "no node said what it waits for"} '
                                       f'(log: {self.clock.log_path})')
                self._sample()
                self._watch_commands()
                display.show(self.sim_time, self.progress.fraction if self.progress else 0.0,
                             self.energy)
                if self.progress is not None and self.progress.done:
                    self.status = 'completed'
                    if self.clock is None:
                        self._spin(0.5)  # let the final states reach the recorder
                    return
                if self.sim_time >= self.time_limit:
                    self.status = 'time limit'
                    return
        finally:
            display.close()

    def _watch_peers(self):
        """
        On a host that runs part of the run: fail once every node of the others has left.

        The other hosts end their part when they see the run end; a host that missed
        the last messages, or whose peers failed or were stopped, would otherwise wait
        for ever (or, in the middle of a call to one of them, for the call's timeout).
        """
        if not self.peers or getattr(self, 'node', None) is None \
                or time.monotonic() - self._last_peer_watch < WATCH_PERIOD:
            return
        now = self._last_peer_watch = time.monotonic()
        present = {f'{namespace.rstrip("/")}/{name}' for name, namespace
                   in self.node.get_node_names_and_namespaces()} & self.peers
        if present:
            self._peers_seen, self._peers_left = True, None
        elif self._peers_seen:
            if self._peers_left is None:
                self._peers_left = now
            elif now - self._peers_left > PEERS_GONE:
                raise RuntimeError(
                    f'the nodes of this run on other hosts ({", ".join(sorted(self.peers))}) '
                    f'left the graph at {self.sim_time:.2f} s simulated, before the run '
                    f'ended here')

    def _watch_commands(self):
        """Name, once each, the nodes other than its controller that command a vehicle."""
        now = time.monotonic()
        if now - self._last_watch < WATCH_PERIOD:
            return
        self._last_watch = now
        formation = self.experiment.formation
        for name in formation.vehicles:
            topic = command_topic(name)
            # named once the graph knows the intruder's name
            others = set(command_intruders(self.node.get_publishers_info_by_topic(topic),
                                           controller_node(formation, name)))
            new = others - set(self.intruders.get(topic, ()))
            if new:
                self.intruders.setdefault(topic, []).extend(sorted(new))
                self.log(f'{self.experiment.name}: ERROR: {", ".join(sorted(new))} '
                         f'publishes on {topic}: /{name}/vehicle_sim ignores its commands '
                         f'while it does (DDS is unauthenticated: see the README)')

    def _clean_shared_memory(self):
        """Remove the shared-memory files of our processes that were killed."""
        killed = set()
        for process in self.processes:
            code = process.poll()
            if code is not None and code < 0:  # ended by a signal: SIGKILL, SIGSEGV, ...
                killed |= self.shm_files.get(process.name, set())
        return remove_unused(killed)

    def _shutdown(self):
        results = {}
        for group in self.stop_order:
            results.update(stop_all(group))
        return results

    def execute(self):
        """Run the experiment; return the exit code."""
        started = self.started = time.monotonic()
        previous = {sig: signal.signal(sig, self._on_signal)
                    for sig in (signal.SIGINT, signal.SIGTERM)}
        self.domain = claim_domain(self.requested_domain)
        message = None
        try:
            self._plan()
            write_config(self.output, self.experiment, domain_id=self.domain.domain_id,
                         time_limit=self.time_limit)
            self.log(f'{self.experiment.name}: {len(self.experiment.formation.vehicles)} '
                     f'vehicles on ROS domain {self.domain.domain_id}, '
                     f'{self.discovery_text}; run folder {self.output}')
            if len(self.selected) < len(experiment_nodes(self.experiment)):
                self.log(f'{self.experiment.name}: this host runs '
                         f'{", ".join(sorted(self.selected))}; the other nodes must run '
                         f'elsewhere on domain {self.domain.domain_id}')
            if self.recorder:
                self.recorder.start()
            for group in self.stop_order[::-1]:
                for process in group:
                    if process is not self.recorder:
                        process.start()
            self._write_record({'experiment': self.experiment.name, 'status': 'running',
                                'domain_id': self.domain.domain_id,
                                'nodes': {p.name: {'pid': p.pid} for p in self.processes}})
            self.context = rclpy.Context()
            rclpy.init(context=self.context, domain_id=self.domain.domain_id,
                       signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
            self.node = rclpy.create_node('cfc_orchestrator', context=self.context)
            self.executor = SingleThreadedExecutor(context=self.context)
            self.executor.add_node(self.node)
            leader = self.experiment.formation.leader
            # In lockstep the run's time is the stamps' own (its first step is at 0), so a
            # host that missed the first messages still knows how far the run is.
            self.start_stamp = 0.0 if self.experiment.clock == 'lockstep' else None
            self.node.create_subscription(LeaderProgress, progress_topic(leader),
                                          self._on_progress, 10)
            self.node.create_subscription(FormationEnergy, ENERGY_TOPIC,
                                          self._on_energy, 10)
            self.node.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC,
                                          self._on_diagnostics, 100)
            self.start_client = self.node.create_client(Trigger, start_service(leader))
            self.clock_client = self.node.create_client(Trigger, START_SERVICE)
            self.change_client = self.node.create_client(ChangeFormation, CHANGE_SERVICE)
            self._wait_until_ready()
            self._sample(force=True)
            self.log(f'{self.experiment.name}: every node ready after '
                     f'{time.monotonic() - started:.1f} s; starting the leader')
            # In lockstep the host that starts the clock hands out the changes first; in
            # real time the monitor's host, as the leader starts.
            if self.clock is not None:
                self._schedule_changes(0.0)
                self._wait_for_changes()
            self._call_start(self.start_client, 'leader')
            if self.experiment.clock != 'lockstep' and _node_name(
                    None, 'formation_monitor') in self.selected and self.experiment.changes:
                # In real time the monitor refuses a change before it has the leader's
                # state ("now" is its stamp): its first energy says it has every state.
                self._wait_for_energy()
                self._schedule_changes(self.node.get_clock().now().nanoseconds * 1e-9)
            if self.clock is not None:
                # After the leader: in lockstep it starts driving at the first step.
                self._call_start(self.clock_client, 'lockstep clock')
            self._drive()
            self._sample(force=True)
        except Interrupted:
            self.status = 'interrupted'
            message = 'interrupted by a signal'
        except RuntimeError as error:
            self.status = 'failed'
            message = str(error)
            self.log(f'{self.experiment.name}: {message}')
            if self.failures:
                # Let the other nodes react (brake to rest) while the recorder records it.
                try:
                    self._spin(FAILURE_GRACE)
                    self._note_deaths()  # a node that died meanwhile is named too
                except Exception:  # noqa: B902 (shutting down anyway)
                    pass
        finally:
            stopping = time.monotonic()
            stopped = self._shutdown()
            self.shutdown_time = time.monotonic() - stopping
            # After the nodes are stopped: a teardown past its bound ends this process.
            if getattr(self, 'context', None) is not None:
                with bounded_teardown():
                    self.node.destroy_node()
                    rclpy.try_shutdown(context=self.context)
            self.removed_shm = self._clean_shared_memory()
            self.domain.release()
            for sig, handler in previous.items():
                signal.signal(sig, handler)
        return self._finish(stopped, message, time.monotonic() - started)

    def _write_record(self, record):
        write_record(self.output, record)

    def _finish(self, stopped, message, wall_time):
        bag = os.path.join(self.output, 'bag')
        record = {'experiment': self.experiment.name, 'status': self.status,
                  'message': message, 'wall_time': round(wall_time, 3),
                  'simulated_time': round(self.sim_time, 3),
                  'domain_id': self.domain.domain_id,
                  'nodes': {p.name: {'pid': p.pid, 'stopped': stopped.get(p.name)}
                            for p in self.processes},
                  'failures': self.failures, 'intruders': self.intruders,
                  'stall': self.stall if self.status == 'failed' else {},
                  'shutdown_time': round(self.shutdown_time, 3),
                  'removed_shared_memory': self.removed_shm,
                  'memory': self.memory, 'cpu': self.cpu,
                  'engine': 'ros', 'clock': self.experiment.clock,
                  'layout': self.experiment.layout}
        if self.recorder is None:
            record['bag'] = ('recorded on another host: this host ran '
                             + ', '.join(sorted(self.selected)))
        elif not os.path.exists(os.path.join(bag, 'metadata.yaml')) and os.path.isdir(bag):
            # The recorder was killed: its file is kept aside, a complete bag made of it.
            partial = bag + '.partial'
            try:
                os.replace(bag, partial)
                info = recover_bag(partial, bag)
                record['bag_recovered'] = True
                record['bag_partial'] = partial
                self.log(f'{self.experiment.name}: the recorder did not close the bag; '
                         f'recovered {info["message_count"]} messages into {bag} (what it '
                         f'wrote is kept in {partial})')
            except (OSError, ValueError) as error:
                record['bag_recovered'] = f'failed: {error}'
                if os.path.isdir(partial) and not os.path.exists(bag):
                    os.replace(partial, bag)
        return finish_run(self.output, self.experiment, self.status, message, record,
                          wall_time, self.sim_time, self.log)


def _ros_value(value):
    """Return a parameter value as ``-p name:=value`` takes it (YAML)."""
    return str(value).lower() if isinstance(value, bool) else repr(value)


def _resident_kib(pid):
    try:
        with open(f'/proc/{pid}/status') as handle:
            for line in handle:
                if line.startswith('VmRSS:'):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


def _cpu_seconds(pid):
    """Return the CPU time [s] a process has used (user and system), or None."""
    try:
        with open(f'/proc/{pid}/stat') as handle:
            fields = handle.read().rsplit(')', 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')
