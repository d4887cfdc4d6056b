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

import os
import signal
import sys
import time

from cfc_bag.bag import recover_bag
from cfc_common.conversions import stamp_to_seconds
from cfc_common.lockstep import START_SERVICE
from cfc_common.status import DIAGNOSTICS_TOPIC
from cfc_common.teardown import bounded_teardown
from cfc_common.topics import (CHANGE_SERVICE, ENERGY_TOPIC, progress_topic,
                               start_service)
from cfc_msgs.msg import FormationEnergy, LeaderProgress
from cfc_msgs.srv import ChangeFormation
from diagnostic_msgs.msg import DiagnosticArray
import rclpy
from rclpy.executors import SingleThreadedExecutor
from std_srvs.srv import Trigger

from .domain import claim_domain
from .live_view import DEFAULT_HOST as LIVE_VIEW_HOST
from .nodes import (dds_profile_environment, discovery_environment, experiment_nodes,
                    node_name as _node_name, select_nodes)
from .plan import Plan
from .processes import stop_all
from .readiness import Readiness
from .run_folder import finish_run, ProgressDisplay, write_config, write_record
from .scheduled_changes import ScheduledChanges
from .supervision import Interrupted, Supervision

# After a node dies the others run on this long [s], so their reaction (braking) is
# recorded before everything is stopped.
FAILURE_GRACE = 3.0
# In lockstep, a run whose simulated time stands still this long [s, wall] has stalled.
STALL_TIMEOUT = 30.0


class Run(Plan, Readiness, ScheduledChanges, Supervision):
    """
    A recorded experiment, from start to figures.

    In parts, each a mixin of its own module: the plan of processes and parameters
    (`cfc_bringup.plan`), readiness and service calls (`cfc_bringup.readiness`), the
    scheduled formation changes (`cfc_bringup.scheduled_changes`), supervision
    (`cfc_bringup.supervision`); here the drive, the shutdown and the run's record.
    """

    def __init__(self, experiment, output, domain_id=None, show_progress=None,
                 time_limit=None, log=print, discovery=None, nodes=None):
        self.experiment = experiment
        source = '--discovery' if discovery else 'the experiment'
        self.discovery, self.discovery_text = discovery_environment(
            discovery or experiment.discovery, os.environ, source)
        # The nodes' DDS environment: discovery, and the Fast DDS profile (config/).
        profile, profile_text = dds_profile_environment(os.environ)
        self.discovery.update(profile)
        self.discovery_text += f', {profile_text}'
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

    def _on_signal(self, signum, frame):
        self._interrupted = True

    def _spin(self, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=min(0.05, max(end - time.monotonic(), 0.0)))

    def _note_time(self, stamp):
        # The simulated time shown and limited, on the stamps of progress (a diagnostic, at
        # diagnostics_rate) and energy (every step): from the run's time 0, the first step
        # in lockstep, the leader's start in real time (none before it: the vehicles
        # publish from their own start, and the wait for discovery is not the run's).
        if self.start_stamp is not None:
            self.sim_time = max(self.sim_time, stamp_to_seconds(stamp) - self.start_stamp)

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
                if self.experiment.foxglove is not None:
                    self.log(f'{self.experiment.name}: live view for Foxglove at '
                             f'ws://{LIVE_VIEW_HOST}:{self.experiment.foxglove} (the recorder '
                             'serves it; its log says when it is up)')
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
            real_time = self.experiment.clock != 'lockstep'
            monitor_here = _node_name(None, 'formation_monitor') in self.selected
            # The later obstacle sets go out from the host that hands out the changes: in
            # lockstep the clock's, in real time the monitor's (matched by the readiness).
            self._create_obstacle_publisher(monitor_here if real_time
                                            else self.clock is not None)
            self._watch_first_states()
            self._wait_until_ready()
            if self.recorder is not None:
                self.recorder.lower_priority()  # matched: now the nodes first
            self._sample(force=True)
            self.log(f'{self.experiment.name}: every node ready after '
                     f'{time.monotonic() - started:.1f} s; starting the leader')
            # In lockstep the host that starts the clock hands out the changes first; in
            # real time the monitor's host, as the leader starts.
            if self.clock is not None:
                self._schedule_changes(0.0)
                self._schedule_obstacles(0.0)
                self._wait_until_held()
            if real_time and monitor_here:
                # The monitor's first energy says it has every vehicle's state: from the
                # start on, every step has its energy (and the monitor takes a change,
                # which it refuses before it has the leader's state: "now" is its stamp).
                self._wait_for_energy()
            self._call_start(self.start_client, 'leader')
            if real_time:
                # The run's time 0, on this host's clock (the one the stamps are on).
                self.start_stamp = self.node.get_clock().now().nanoseconds * 1e-9
                if self.experiment.faults:
                    self._schedule_faults(self.start_stamp)
                if monitor_here and self.experiment.changes:
                    self._schedule_changes(self.start_stamp)
                self._schedule_obstacles(self.start_stamp)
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
