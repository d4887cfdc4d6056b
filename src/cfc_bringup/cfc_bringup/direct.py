"""
The direct engine: one experiment, every node's core in this process, no middleware.

``cfc-run --engine direct`` (or ``engine: direct`` in the experiment) runs the same cores
the rclpy nodes run (`cfc_core.engine.FormationEngine`, in the order of a lockstep run),
builds the same messages with the same builders (`cfc_common.messages`,
`cfc_common.markers`) out of plain classes of the same shape, encodes them to the CDR
bytes rclpy would write (`cfc_common.cdr`), and writes the run folder
a ``cfc-run`` over DDS writes: the rosbag2 MCAP bag (the same data topics, types, stamps,
offered QoS and type hashes as a lockstep run; ``/clock`` at every step; log and publish
times on the simulated clock), ``config.yaml``, ``metrics.json``, the figures and
``run.json``. No DDS participant is created: rclpy's message classes are read only for
their fields.

The run ends when the leader is done, at the time limit (inclusive, as the lockstep
clock's ``end_time``), or on SIGINT/SIGTERM (status ``interrupted``, exit 130); the bag
is closed in every case. A write that fails (a full disk) ends it too: one line, exit 1,
``run.json`` ``failed`` with the reason, the bag closed with what reached it
(`bag.BagWriteError`) and no analysis.

The bag is written by a process of its own (`cfc_bag.forked_writer`, on the machine's
other core), which decodes it for the analysis as it writes (`analysis.RunTap`): the run
does not read back what it wrote. A run killed with SIGKILL so leaves a closed bag too.
Where no process can be forked (beside other threads, in a matrix's runs) or with the
live view, the run writes the bag itself and reads it back for the analysis.
"""

import gc
import os
import signal
import sys
import time

from cfc_analysis.analysis import RunTap
from cfc_bag.bag import as_discovered, BagWriteError, BagWriter, qos_to_dict
from cfc_bag.forked_writer import start_bag_writer
from cfc_bag.msgdefs import type_hash, type_name_of
from cfc_common.markers import formation_markers
from cfc_common.message_wire import (ClockWriter, CommandWriter, EnergyWriter,
                                     TransformWriter)
from cfc_common.messages import (change_message, formation_force_message, obstacles_message,
                                 path_message, path_points, PLAIN, progress_message,
                                 serialized, static_transform_message,
                                 vehicle_state_message)
from cfc_common.odometry_wire import OdometryWriter
from cfc_common.qos_profiles import (CHANGES, CLOCK, LATCHED, LOCKSTEP_DATA, OBSTACLES,
                                     TF_STATIC)
from cfc_common.topics import (CLOCK_TOPIC, command_topic, ENERGY_TOPIC,
                               formation_force_topic, MARKERS_TOPIC, OBSTACLES_TOPIC,
                               odom_topic, path_topic, progress_topic, TF_STATIC_TOPIC,
                               TF_TOPIC, TRANSITION_TOPIC, vehicle_state_topic)
from cfc_core.controller import ControllerGains
from cfc_core.engine import EngineSettings, FormationEngine
from cfc_core.pacing import PacingParameters
from cfc_core.speed_control import SpeedLoopGains
from cfc_core.timebase import seconds
from cfc_core.tracking import SpeedLimits
from cfc_core.vehicle_core import stall_pairs
from cfc_msgs.msg import (FormationChange, FormationEnergy, FormationForce, LeaderProgress,
                          ObstacleArray, VehicleCommand, VehicleState)
from nav_msgs.msg import Odometry, Path
from rosgraph_msgs.msg import Clock
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import MarkerArray

from .figure_drawer import FigureDrawer
from .live_view import FoxgloveView, LiveViewError
from .node_parameters import Consumed, node_parameters
from .nodes import node_name
from .processes import status_kib
from .run_folder import EXIT_FAILED, finish_run, ProgressDisplay, write_config, write_record

# The bag is flushed at least this often [s, wall], as the recorder does: a killed run
# loses at most that much.
FLUSH_PERIOD = 0.25
CHUNK_SIZE = 1024 * 1024  # [bytes]


def engine_settings(experiment):
    """
    Return the `EngineSettings` of an experiment: what ``cfc-run`` gives the nodes.

    Read from the nodes' own parameters (`node_parameters`), as each node reads its
    own, so that the two engines cannot be given different settings; the formation, the
    path and the obstacles are the objects the experiment loaded from the files those
    parameters name.
    """
    return _settings(Consumed(node_parameters(experiment)), experiment)


def _settings(nodes, experiment):
    formation = experiment.formation

    def each(names, executable, read, default=None):
        # One value for every node of a kind (the engine takes one): the same in all.
        values = {read(node_name(name, executable)) for name in names}
        if not values:
            return default  # a formation without followers
        if len(values) != 1:
            raise ValueError(f'the {executable} nodes differ: {sorted(map(str, values))}')
        return values.pop()

    vehicles = [node_name(name, 'vehicle_sim') for name in formation.vehicles]
    followers = [node_name(name, 'follower') for name in formation.followers]
    monitor = node_name(None, 'formation_monitor')
    leader = node_name(formation.leader, 'leader')
    rate = {nodes.get(name, 'diagnostics_rate') for name in vehicles + followers
            + [monitor, leader]}
    if len(rate) != 1:
        raise ValueError(f'the nodes differ in diagnostics_rate: {sorted(rate)}')
    return EngineSettings(
        formation=formation, path=experiment.path, vehicle=experiment.vehicle,
        initial_poses={name: tuple(nodes.get(node, key) for key in (
            'initial_x', 'initial_y', 'initial_yaw'))
            for name, node in zip(formation.vehicles, vehicles)},
        damping=each(formation.followers, 'follower', lambda node: nodes.get(node, 'damping'),
                     True),
        controller=each(formation.followers, 'follower',
                        lambda node: nodes.gains(node, ControllerGains, 'controller'),
                        ControllerGains()),
        speed_loop=each(formation.followers, 'follower',
                        lambda node: nodes.gains(node, SpeedLoopGains, 'speed_loop'),
                        SpeedLoopGains()),
        speed_limits=SpeedLimits(cruise_speed=nodes.get(leader,
                                                        'speed_profile.cruise_speed')),
        pacing=nodes.gains(leader, PacingParameters, 'pacing')
        if nodes.get(leader, 'pacing') else None,
        diagnostics_rate=rate.pop(),
        tf_rate=each(formation.vehicles, 'vehicle_sim',
                     lambda node: nodes.get(node, 'tf_rate')),
        obstacles=experiment.obstacles,
        obstacle_events=tuple((int(round(at * 1e9)), obstacles)
                              for at, obstacles in experiment.obstacle_events),
        changes=tuple(change.engine_change() for change in experiment.changes),
        stalls={name: stall_pairs(nodes.get(node, 'stall_windows'))
                for name, node in zip(formation.vehicles, vehicles)})


class _Topics:
    """The bag's topics of a run, registered once with the nodes' offered QoS."""

    def __init__(self, writer, formation):
        self.writer = writer
        self.pending = []

        def offered(profile):
            return as_discovered(qos_to_dict(profile))

        data = offered(LOCKSTEP_DATA)
        self.entries = {}

        def add(topic, cls, qos):
            type_name = type_name_of(cls)
            self.entries[topic] = writer.add_topic(topic, type_name, [qos],
                                                   type_hash(type_name))

        add(CLOCK_TOPIC, Clock, offered(CLOCK))
        leader = formation.leader
        add(path_topic(leader), Path, offered(LATCHED))
        add(progress_topic(leader), LeaderProgress, data)
        # One publisher per vehicle, all with the same QoS (a bag lists the profiles the
        # recorder saw, which on a live graph depends on discovery: one is what it means).
        add(TF_TOPIC, TFMessage, data)
        add(TF_STATIC_TOPIC, TFMessage, offered(TF_STATIC))
        for name in formation.vehicles:
            add(odom_topic(name), Odometry, data)
            add(vehicle_state_topic(name), VehicleState, data)
            add(command_topic(name), VehicleCommand, data)
        for name in formation.followers:
            add(formation_force_topic(name), FormationForce, data)
        add(ENERGY_TOPIC, FormationEnergy, data)
        add(MARKERS_TOPIC, MarkerArray, data)  # in lockstep: as the data topics
        add(OBSTACLES_TOPIC, ObstacleArray, offered(OBSTACLES))
        add(TRANSITION_TOPIC, FormationChange, offered(CHANGES))

    def write(self, topic, message):
        """Encode ``message``; it goes to the bag with the rest of its step (`flush`)."""
        self.pending.append((self.entries[topic], serialized(message)))

    def write_serialized(self, topic, data):
        """Queue the CDR bytes ``data`` of a message of ``topic``, as `write` does."""
        self.pending.append((self.entries[topic], data))

    def flush(self, t_ns):
        """Write the messages of the instant ``t_ns`` (log and publish time)."""
        self.writer.write_batch(self.pending, t_ns, t_ns)
        self.pending = []


class StepWriters:
    """
    The bytes of a run's most frequent messages, written over templates (`message_wire`).

    Each vehicle's odometry (`OdometryWriter`: the bytes its node publishes) and /tf, the
    commands, the clock and the energy: what their builders make, for every value.
    """

    def __init__(self, origins):
        self.odometry = {name: OdometryWriter(name, origin) for name, origin in origins.items()}
        self.transform = {name: TransformWriter(name, origin)
                          for name, origin in origins.items()}
        self.command = CommandWriter()
        self.clock = ClockWriter()
        self.energy = EnergyWriter()
        # the topics' names, made once
        self.topics = {name: (odom_topic(name), vehicle_state_topic(name),
                              command_topic(name)) for name in origins}
        self.force_topics = {name: formation_force_topic(name) for name in origins}


def write_step(topics, step, engine, writers, path_frame):
    """Write every message of one `EngineStep` to the bag, in the lockstep order."""
    t = step.t_ns
    write, write_serialized, names = topics.write, topics.write_serialized, writers.topics
    write_serialized(CLOCK_TOPIC, writers.clock(t))
    transform = writers.transform
    for name, write_odometry in writers.odometry.items():
        sample = step.vehicles[name]
        write_serialized(names[name][0], write_odometry(sample))
        if name in step.vehicle_diagnostics:
            write(names[name][1], vehicle_state_message(sample, name, PLAIN))
        if name in step.vehicle_transforms:
            write_serialized(TF_TOPIC, transform[name](sample))
    command = writers.command
    leader = engine.leader_name
    write_serialized(names[leader][2], command(
        t, step.leader.throttle_force, step.leader.steering_angle))
    if step.leader.diagnostics:
        write(progress_topic(leader), progress_message(step.leader, path_frame, PLAIN))
    for name, follower in step.followers.items():
        write_serialized(names[name][2], command(
            t, follower.throttle_force, follower.steering_angle))
        if follower.diagnostics:
            write(writers.force_topics[name], formation_force_message(name, follower, PLAIN))
    if step.monitor is not None:
        write_serialized(ENERGY_TOPIC, writers.energy(step.monitor))
        if step.monitor.markers is not None:
            write(MARKERS_TOPIC, formation_markers(
                step.monitor, step.monitor.formation, engine.settings.vehicle, PLAIN,
                engine.monitor.obstacles))
    topics.flush(t)


class DirectRun:
    """A recorded experiment on the direct engine, from the first step to the figures."""

    def __init__(self, experiment, output, time_limit=None, show_progress=None, log=print):
        self.experiment = experiment
        self.output = os.path.abspath(output)
        self.time_limit = time_limit or experiment.time_limit
        self.show_progress = sys.stderr.isatty() if show_progress is None else show_progress
        self.log = log
        self._interrupted = False
        # Built before anything is written: a run that cannot build its first step
        # (ValueError) leaves nothing behind.
        self.engine = FormationEngine(engine_settings(experiment))

    def _on_signal(self, signum, frame):
        self._interrupted = True

    def execute(self):
        """Run the experiment; return the exit code."""
        # Forked first (no thread yet, no file open): it imports the figures' modules
        # while the run steps, and draws them while the metrics are computed.
        drawer = FigureDrawer()
        try:
            return self._execute(drawer)
        finally:
            drawer.close()

    def _execute(self, drawer):
        started = time.monotonic()
        previous = {sig: signal.signal(sig, self._on_signal)
                    for sig in (signal.SIGINT, signal.SIGTERM)}
        experiment, engine = self.experiment, self.engine
        view = None
        try:
            write_config(self.output, experiment, time_limit=self.time_limit)
            write_record(self.output, {'experiment': experiment.name, 'status': 'running',
                                       'engine': 'direct', 'pid': os.getpid()})
            if experiment.foxglove is not None:  # before the bag: it mirrors every topic
                view = FoxgloveView(experiment.foxglove, pace=experiment.foxglove_pace,
                                    name=f'cfc: {experiment.name}',
                                    log=lambda text: self.log(f'{experiment.name}: {text}'))
                self.log(f'{experiment.name}: live view for Foxglove at {view.url} '
                         f'(paced {experiment.foxglove_pace}; {view.app_url})')
            folder = os.path.join(self.output, 'bag')
            if view is None:  # written by a process of its own, read as it is written
                writer = start_bag_writer(folder, flush_period=FLUSH_PERIOD,
                                          chunk_size=CHUNK_SIZE, tap=RunTap(folder))
            else:  # the live view is given every message by the writer, here
                writer = BagWriter(folder, flush_period=FLUSH_PERIOD, chunk_size=CHUNK_SIZE,
                                   mirror=view)
        except (OSError, LiveViewError) as error:  # a full disk, a taken port: no run
            message = (str(error) if isinstance(error, LiveViewError) else
                       f'cannot write the run folder {self.output}: {_reason(error)}')
            self.log(f'{experiment.name}: {message}')
            if view is not None:
                view.close()
            self._record_failure({'experiment': experiment.name, 'engine': 'direct',
                                  'pid': os.getpid()}, message)
            for sig, handler in previous.items():
                signal.signal(sig, handler)
            return EXIT_FAILED
        self.log(f'{experiment.name}: {len(experiment.formation.vehicles)} vehicles on the '
                 f'direct engine; run folder {self.output}')
        status, message, sim_time = 'failed', None, 0.0
        write_error = data = None
        display = ProgressDisplay(experiment.name, self.show_progress, self.log)
        end_ns = int(round(self.time_limit * 1e9))
        try:
            topics = _Topics(writer, experiment.formation)
            path = path_message(experiment.path, 0, types=PLAIN)
            topics.write(path_topic(engine.leader_name), path)
            # What the monitor publishes at its start, the later obstacle sets and every
            # change the orchestrator hands out before the first step.
            topics.write(OBSTACLES_TOPIC, obstacles_message(experiment.obstacles, 0, PLAIN))
            for from_ns, obstacles in engine.settings.obstacle_events:
                topics.write(OBSTACLES_TOPIC, obstacles_message(obstacles, from_ns, PLAIN))
            for sequence, (change, scheduled) in enumerate(
                    zip(engine.monitor.schedule.changes, experiment.changes), start=1):
                topics.write(TRANSITION_TOPIC, change_message(
                    change, scheduled.text, sequence, PLAIN))
            # Each vehicle's map -> <v>/odom, latched at its start (stamped 0 in lockstep).
            for name in experiment.formation.vehicles:
                topics.write(TF_STATIC_TOPIC, static_transform_message(
                    name, engine.settings.initial_poses[name], 0, PLAIN))
            topics.flush(0)
            engine.take_path(path_points(path))
            writers = StepWriters({name: engine.origins[name]
                                   for name in experiment.formation.vehicles})
            frame = experiment.path.frame_id
            energy = None
            next_show = 0.0
            # What is alive now (the modules, the cores, the path) lives for the run: kept
            # out of the garbage collector's full passes, which would otherwise walk it
            # again and again while the steps make their short-lived objects (at 100
            # vehicles 6 % of the stepping).
            gc.freeze()
            while True:
                if self._interrupted:
                    status, message = 'interrupted', 'interrupted by a signal'
                    break
                step = engine.step()
                write_step(topics, step, engine, writers, frame)
                sim_time = seconds(step.t_ns)
                if step.monitor is not None:
                    energy = step.monitor.energy.potential_energy
                if step.leader.just_done:
                    self.log(f'{experiment.name}: leader done: stopped '
                             f'{step.leader.path_length - step.leader.arc_length:.3f} m '
                             f'before the last waypoint')
                if step.leader.done:
                    status = 'completed'
                    break
                if step.t_ns + engine.step_ns > end_ns:
                    status = 'time limit'
                    break
                now = time.monotonic()
                if now >= next_show:
                    display.show(sim_time, step.leader.fraction, energy)
                    next_show = now + 0.1
        except BagWriteError as error:
            write_error = error
        except Exception as error:  # noqa: B902 (the run record says what went wrong)
            status, message = 'failed', f'{type(error).__name__}: {error}'
            self.log(f'{experiment.name}: {message}')
        finally:
            gc.unfreeze()  # a process that runs again (a sweep's worker) collects it then
            display.close()
            try:
                data = writer.close()  # nothing more on a bag a failed write has closed
            except BagWriteError as error:
                write_error = error
            if view is not None:
                view.close()
                self.log(f'{experiment.name}: {view.report()}')
            for sig, handler in previous.items():
                signal.signal(sig, handler)
        wall_time = time.monotonic() - started
        record = {'experiment': experiment.name, 'status': status, 'message': message,
                  'wall_time': round(wall_time, 3), 'simulated_time': round(sim_time, 3),
                  'speed': round(sim_time / wall_time, 2) if wall_time > 0 else None,
                  'engine': 'direct', 'clock': 'lockstep', 'layout': None,
                  'pid': os.getpid(), 'peak_memory_kib': status_kib('self', 'VmHWM')}
        if write_error is not None:
            # No analysis of a run cut short by its disk (figures would not fit either):
            # the record says so, and the bag holds what reached it.
            if writer.failed_at is not None:  # a forked writer's, a few steps back
                sim_time = seconds(writer.failed_at)
            message = f'at {sim_time:.2f} s simulated: {write_error}'
            self.log(f'{experiment.name}: failed: {message}')
            bag = writer.folder
            record['bag'] = bag if os.path.isfile(os.path.join(bag, 'metadata.yaml')) else (
                f'incomplete: "scripts/cfc-bag recover {bag}" salvages it')
            self._record_failure(record, message)
            return EXIT_FAILED
        try:
            return finish_run(self.output, experiment, status, message, record, wall_time,
                              sim_time, self.log, figures=drawer, data=data)
        except OSError as error:  # run.json or the analysis's files: the disk is full
            message = f'cannot write the results into {self.output}: {_reason(error)}'
            self.log(f'{experiment.name}: failed: {message}')
            self._record_failure(record, message)
            return EXIT_FAILED

    def _record_failure(self, record, message):
        """Write ``run.json`` as failed with ``message``, if the disk still takes it."""
        record.update(status='failed', message=message, exit_code=EXIT_FAILED)
        try:
            write_record(self.output, record)
        except OSError:
            pass  # the message said why; the bag is what counts


def _reason(error):
    return error.strerror or str(error)
