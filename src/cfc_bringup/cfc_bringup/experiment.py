"""
Experiment files (``config/experiments/*.yaml``): what one recorded run is made of.

::

    name: wedge3_straight          # optional; defaults to the file's stem
    description: ...               # optional
    formation: formations/wedge3.yaml      # relative to the experiment file's config/
    trajectory: trajectories/straight.yaml
    vehicle: vehicle.yaml          # optional; default config/vehicle.yaml
    damping: true                  # the dampers act (seed: "with damping")
    cruise_speed: 2.5              # leader's cruise speed [m/s]
    time_limit: 150                # stop after this long [s] of simulated time (from
                                   # the leader's start; in lockstep the first step)
    initial_errors:                # optional start offsets from the desired places [m]
      f1: [0.3, -0.2]
    output: runs/wedge3_straight   # optional, relative to the repository; default
                                   # runs/<name>-<date>-<time>, new for every run
    controller:                    # optional follower gains (cfc_core.controller)
      force_gain: 0.7
    speed_loop:                    # optional speed-loop gains (cfc_core.speed_control)
      integral_gain: 20.0
    clock: realtime                # realtime (default, live use) or lockstep: simulated
                                   # time advances by 10 ms steps once every node has
                                   # finished the last one, as fast as the machine can,
                                   # and two runs give identical results
    layout: node                   # processes: node (one per node, default), robot (one
                                   # per robot: its controller and its vehicle_sim) or
                                   # single (every node in one process)
    engine: ros                    # ros (default): the nodes over DDS; direct: every
                                   # node's core in one process, no middleware, in
                                   # lockstep order (cfc_bringup.direct); then clock may
                                   # only be lockstep and layout is not given
    diagnostics_rate: 10           # [Hz] of the diagnostic topics (vehicle_state,
                                   # formation_force, progress, markers), in [0, 100];
                                   # 0: none, 100: every step (cfc_core.diagnostics)
    tf_rate: 50                    # [Hz] of each vehicle's map -> <v>/base_link on /tf,
                                   # in [0, 100]
    discovery: localhost           # localhost (default: this machine only) or subnet
                                   # (other hosts may join: see the README on security)
    obstacles:                     # optional discs that repel the followers (map frame,
      - {x: 40.0, y: 3.5, radius: 1.0}   # cfc_core.obstacles), or an obstacles file's
                                   # path; none there at the start may cover a
                                   # waypoint, a vehicle's start or the leader's path
      - {x: 90.0, y: 0.0, radius: 1.0, appear: 20.0, vanish: 45.0}   # optional [s]
                                   # from the leader's start (appear before time_limit):
                                   # published then on /obstacles; on the leader's path
                                   # it stops short of it (cfc_core.yielding)
    changes:                       # optional formation changes while driving (SPEC
      - {at: 40.0, formation: vee3, transition: 10.0}   # section 9): from ``at`` [s]
                                   # over ``transition`` [s] > 0, to a formation named
                                   # beside the formation file (config/formations/) or a
                                   # file (relative to config/); the same vehicles,
                                   # in time order, none overlapping, done by time_limit
    pacing: false                  # optional: true, false (the default: the seed's
                                   # leader) or {lag_start: 1.5, lag_stop: 4.0,
                                   # stale_timeout: 0.45}: the leader slows while a
                                   # follower lags behind its place (cfc_core.pacing)
    foxglove: 8765                 # optional: a live view for Foxglove on this port
                                   # (true: 8765; cfc_bringup.live_view), every recorded
                                   # topic as the bag gets it
    foxglove_pace: sim             # the direct engine's stream: sim (as fast as it
                                   # runs, the default) or real (paced to the wall)
    faults:                        # optional scheduled stalls: from ``at`` [s] for
      - {at: 25.0, vehicle: f2, stall: 4.0}   # ``stall`` [s] > 0 the vehicle applies
                                   # none of its controller's commands, so it brakes as
                                   # on a command timeout (cfc_core.vehicle_core); done
                                   # by time_limit, one vehicle's not overlapping

Paths are relative to the folder that holds ``config/`` (the experiment file's parent's
parent), so the files of a run are found wherever the repository is. `load_experiment`
validates everything a run needs (formation, waypoints, path against the vehicle's
turning radius, vehicle parameters) before anything is started.
"""

from dataclasses import asdict, dataclass, field
import math
import os
import time

from cfc_core.checks import checked_number
from cfc_core.controller import ControllerGains
from cfc_core.diagnostics import check_rate, DEFAULT_DIAGNOSTICS_RATE, DEFAULT_TF_RATE
from cfc_core.formation import build_formation, formation_file, load_formation_text
from cfc_core.formation_change import check_morph
from cfc_core.obstacles import (build_timed_obstacles, check_course, load_timed_obstacles,
                                obstacle_sets, obstacles_document)
from cfc_core.pacing import PacingParameters
from cfc_core.parameters import dataclass_from, load_vehicle_parameters
from cfc_core.path import path_from
from cfc_core.speed_control import SpeedLoopGains
from cfc_core.tracking import SpeedLimits
from cfc_core.waypoints import waypoints_from
from cfc_core.yaml_io import check_keys, load_yaml
import yaml

from .live_view import check_port, DEFAULT_PORT, LiveViewError, PACES

_KEYS = {'name', 'description', 'formation', 'trajectory', 'vehicle', 'damping',
         'cruise_speed', 'time_limit', 'initial_errors', 'output',
         'controller', 'speed_loop', 'clock', 'layout', 'engine', 'diagnostics_rate',
         'tf_rate', 'discovery', 'obstacles', 'changes', 'faults', 'pacing', 'foxglove',
         'foxglove_pace'}
_CHANGE_KEYS = ('at', 'formation', 'transition')  # as its messages list them
_FAULT_KEYS = ('at', 'vehicle', 'stall')
DISCOVERY = ('localhost', 'subnet')
CLOCKS = ('realtime', 'lockstep')
ENGINES = ('ros', 'direct')
LAYOUTS = ('node', 'robot', 'single')
# Small spacing errors and no heading error at the start (seed ch. 6), when a file has none.
DEFAULT_ERROR = 0.3


@dataclass(frozen=True)
class Experiment:
    """A validated experiment: resolved file paths and the loaded models."""

    name: str
    description: str
    formation_file: str
    trajectory_file: str
    vehicle_file: str
    damping: bool
    cruise_speed: float
    time_limit: float
    initial_errors: dict
    output: str
    controller: object
    speed_loop: object
    clock: str
    layout: str
    engine: str
    diagnostics_rate: float
    tf_rate: float
    discovery: str  # None: not set in the file
    formation: object = field(repr=False, compare=False)
    path: object = field(repr=False, compare=False)
    vehicle: object = field(repr=False, compare=False)
    timed_obstacles: tuple = ()  # cfc_core.obstacles.TimedObstacle, as the file holds them
    changes: tuple = ()  # Change, in time order
    faults: tuple = ()  # Fault, in time order
    pacing: object = None  # cfc_core.pacing.PacingParameters, None: off
    foxglove: int = None  # the live view's port (`live_view`), None: none
    foxglove_pace: str = 'sim'  # the direct engine's stream: sim (as fast as it runs), real
    # the formation and trajectory files as read, for the run folder to stand alone
    formation_document: dict = field(default=None, repr=False, compare=False)
    trajectory_document: dict = field(default=None, repr=False, compare=False)

    @property
    def obstacles(self):
        """Return the `cfc_core.obstacles.Obstacle` discs there at the start."""
        return obstacle_sets(self.timed_obstacles)[0][1]

    @property
    def obstacle_events(self):
        """Return ((at [s], obstacles), ...): the sets in force from later times."""
        return obstacle_sets(self.timed_obstacles)[1:]

    def resolved(self):
        """
        Return the configuration as written to the run folder (plain values).

        It holds what the run used in full, not only where it came from: the formation
        and trajectory documents as their files held them (``formation_document``,
        ``trajectory_document``), each change's formation, the obstacles and the vehicle's
        values. Later readings (`cfc_analysis.analysis.run_formation`) take them from
        here, never from the files, which may have been edited or be on another machine.
        """
        values = asdict(self)
        for key in ('formation', 'path', 'vehicle', 'timed_obstacles'):
            values.pop(key)
        values.update(obstacles_document(self.timed_obstacles))
        values['changes'] = [dict(change.resolved(), formation_document=yaml.safe_load(
            change.text)) for change in self.changes]
        values['controller'] = asdict(self.controller)
        values['speed_loop'] = asdict(self.speed_loop)
        values['pacing'] = asdict(self.pacing) if self.pacing else False
        values['vehicle_parameters'] = self.vehicle.as_dict()
        values['path_length'] = self.path.length
        return values

    def initial_poses(self):
        """Return name -> (x, y, yaw): the leader at waypoint 1 facing waypoint 2."""
        x0, y0, yaw0, _ = self.path.sample(0.0)
        places = self.formation.world_positions(float(x0), float(y0), float(yaw0))
        poses = {}
        for name, (x, y) in places.items():
            dx, dy = self.initial_errors.get(name, (0.0, 0.0))
            poses[name] = (x + dx, y + dy, float(yaw0))
        return poses


@dataclass(frozen=True)
class Change:
    """A scheduled formation change: to ``formation`` from ``at`` over ``transition`` [s]."""

    at: float
    formation_file: str
    transition: float
    formation: object = field(repr=False, compare=False)
    text: str = field(default='', repr=False, compare=False)  # the file, for the message

    def resolved(self):
        return {'at': self.at, 'formation': self.formation_file,
                'transition': self.transition}

    def engine_change(self):
        """Return the (target, start, duration) the cores' schedules take."""
        return self.formation, self.at, self.transition


@dataclass(frozen=True)
class Fault:
    """A scheduled stall: ``vehicle`` applies no command from ``at`` for ``stall`` [s]."""

    at: float
    vehicle: str
    stall: float

    def window(self, offset=0.0):
        """Return the stall's [start, end) [s] with its times counted from ``offset``."""
        return offset + self.at, offset + self.at + self.stall


def stall_windows(faults, vehicle, offset=0.0):
    """
    Return a vehicle's ``stall_windows`` parameter: [start, end, ...] [s] of its faults.

    The times count from ``offset``, the stamp of the leader's start (0 in lockstep and
    the direct engine); [0, 0], a window of no length, when the vehicle has none (a ROS
    parameter array cannot be empty in a parameter file).
    """
    values = [t for fault in faults if fault.vehicle == vehicle for t in fault.window(offset)]
    return values or [0.0, 0.0]


def _entries(document, key, keys, path):
    """Yield (where, entry) of list ``key``: each a mapping of exactly ``keys``, all given."""
    entries = document.get(key) or []
    if not isinstance(entries, list):
        raise ValueError(f'{path}: {key} must be a list of {{{", ".join(keys)}}}')
    for index, entry in enumerate(entries, start=1):
        where = f'{path}: {key}[{index}]'
        check_keys(entry, set(keys), where)
        for name in sorted(keys):
            if name not in entry:
                raise ValueError(f'{where}: missing key {name!r}')
        yield where, entry


def _pacing(value, path):
    """Return the `PacingParameters` of ``pacing`` (true, false or a mapping), or None."""
    if value is True:
        return PacingParameters()
    if value is False or value is None:
        return None
    if isinstance(value, dict):
        return dataclass_from(PacingParameters, value, f'{path}: pacing')
    raise ValueError(f'{path}: pacing must be true, false or a mapping of lag_start, '
                     f'lag_stop, stale_timeout, not {value!r}')


def _faults(document, path, formation, time_limit):
    faults = []
    for where, entry in _entries(document, 'faults', _FAULT_KEYS, path):
        vehicle = entry['vehicle']
        if vehicle not in formation.vehicles:
            raise ValueError(f'{where}.vehicle: {vehicle!r} is not a vehicle of '
                             f'{formation.name} ({", ".join(formation.vehicles)})')
        fault = Fault(checked_number(entry['at'], f'{where}.at', 0.0, unit='s'), vehicle,
                      checked_number(entry['stall'], f'{where}.stall', 0.0, low_open=True,
                                     unit='s'))
        _check_fault_within(fault, time_limit, where, 'the time limit')
        for other in faults:
            if other.vehicle == vehicle and fault.at < other.at + other.stall \
                    and other.at < fault.at + fault.stall:
                raise ValueError(f'{where}: overlaps the stall of {vehicle} from '
                                 f'{other.at:g} s')
        faults.append(fault)
    return tuple(sorted(faults, key=lambda fault: fault.at))


def _check_fault_within(fault, time_limit, where, limit):
    if fault.at >= time_limit:
        raise ValueError(f'{where}.at: {fault.at:g} s is beyond {limit} ({time_limit:g} s)')
    if fault.at + fault.stall > time_limit:
        raise ValueError(f'{where}.stall: the stall would end at {fault.at + fault.stall:g} '
                         f's, after {limit} ({time_limit:g} s)')


def _check_within(at, transition, time_limit, where, limit):
    """Raise ValueError (one line, ``where``) unless a change is done by ``time_limit``."""
    if at >= time_limit:
        raise ValueError(f'{where}.at: {at:g} s is beyond {limit} ({time_limit:g} s)')
    if at + transition > time_limit:
        raise ValueError(f'{where}.transition: the change would end at '
                         f'{at + transition:g} s, after {limit} ({time_limit:g} s)')


def check_time_limit(experiment, time_limit, path, limit='--time-limit'):
    """
    Raise ValueError (one line naming ``changes[i]``) for a change not done by ``time_limit``.

    The check an experiment's own ``time_limit`` gets at load, for another limit (the
    command line's ``--time-limit``): a run stopped before a scheduled change ends would
    list it as done. ``path`` is the experiment file, as in the load's messages.
    """
    for index, change in enumerate(experiment.changes, start=1):
        _check_within(change.at, change.transition, time_limit,
                      f'{os.path.abspath(path)}: changes[{index}]', limit)
    for index, fault in enumerate(experiment.faults, start=1):
        _check_fault_within(fault, time_limit, f'{os.path.abspath(path)}: faults[{index}]',
                            limit)


def _changes(document, path, config, formation, formation_file_of, time_limit):
    changes, current, free_from = [], formation, 0.0
    for where, entry in _entries(document, 'changes', _CHANGE_KEYS, path):
        at = _number(entry, 'at', None, where)
        transition = _number(entry, 'transition', None, where)
        _check_within(at, transition, time_limit, where, 'the time limit')
        if at < free_from:
            raise ValueError(f'{where}.at: {at:g} s is before the change before it ends '
                             f'({free_from:g} s)')
        try:
            # a name: beside the starting formation's file (as the monitor looks it up)
            target_file = formation_file(entry['formation'], os.path.dirname(formation_file_of))
            if not os.path.isabs(target_file):
                target_file = os.path.join(config, target_file)
            target, text = load_formation_text(target_file)
            check_morph(current, target)
        except ValueError as error:
            raise ValueError(f'{where}.formation: {error}') from None
        changes.append(Change(at, target_file, transition, target, text))
        current, free_from = target, at + transition
    return tuple(changes)


def seeded_errors(formation, seed=1):
    """
    Return follower -> (dx, dy): start offsets of DEFAULT_ERROR metres, one pattern per seed.

    Seed 1 is the default of an experiment without ``initial_errors``: a fixed pattern of
    directions, different per follower. Another seed turns each follower's direction by
    a multiple of the golden angle, so that the seeds of one experiment start the same
    distance from their places in other directions (the matrix's repetitions).
    """
    errors = {}
    for index, name in enumerate(formation.followers):
        angle = 2.0 * math.pi * (index * 0.382 + 0.1 + 0.618 * (seed - 1) * (index + 1))
        errors[name] = (round(DEFAULT_ERROR * math.cos(angle), 3),
                        round(DEFAULT_ERROR * math.sin(angle), 3))
    return errors


def _number(document, key, default, where):
    """Return ``document[key]`` (or ``default``) as a float; it must be finite and > 0."""
    return checked_number(document.get(key, default), f'{where}: {key}', 0.0, low_open=True)


def _choice(document, key, choices, path):
    value = document.get(key, choices[0])
    if value not in choices:
        raise ValueError(f'{path}: {key} must be one of {", ".join(choices)}, not {value!r}')
    return value


def run_mode(engine, clock, layout, names):
    """
    Return (engine, clock, layout) of a run, refusing what the direct engine cannot do.

    ``clock`` and ``layout`` are None where they were not given; ``names`` says how the
    two settings are called where they were given (in a file, on the command line), for
    the one-line error. The direct engine steps in lockstep order in one process: it
    takes no layout and no real-time clock.
    """
    if engine == 'direct':
        if layout is not None:
            raise ValueError(f'{names["layout"]}: the direct engine runs every node in one '
                             f'process; leave it out or use the ros engine')
        if clock == 'realtime':
            raise ValueError(f'{names["clock"]}: the direct engine runs in lockstep only')
        return 'direct', 'lockstep', None
    return 'ros', clock or CLOCKS[0], layout or LAYOUTS[0]


def _foxglove(document, path):
    """Return (port or None, pace) of the ``foxglove`` and ``foxglove_pace`` keys."""
    value = document.get('foxglove')
    if value is True:
        value = DEFAULT_PORT
    elif value is False:
        value = None
    try:
        port = None if value is None else check_port(value, check_free=False)
    except LiveViewError as error:
        raise ValueError(f'{path}: {error}') from None
    return port, _choice(document, 'foxglove_pace', PACES, path)


def load_experiment(path, top=None):
    """
    Read and validate an experiment file and everything it names.

    Raises
    ------
    ValueError
        One line naming the file and the field, on any bad input.

    """
    path = os.path.abspath(path)
    document = load_yaml(path)
    if not isinstance(document, dict):
        raise ValueError(f'{path}: expected a mapping of experiment settings')
    if 'settle_time' in document:
        raise ValueError(f"{path}: settle_time is no longer a key: each run's settling time "
                         f'is measured from its free-length error (README, "Metrics")')
    check_keys(document, _KEYS, path)
    for key in ('formation', 'trajectory'):
        if key not in document:
            raise ValueError(f'{path}: missing key {key!r}')
    config = os.path.dirname(os.path.dirname(path))
    top = top or os.path.dirname(config)

    def resolve(key, default=None):
        value = document.get(key, default)
        if not isinstance(value, str) or not value:
            raise ValueError(f'{path}: {key} must be a file path, not {value!r}')
        return value if os.path.isabs(value) else os.path.join(config, value)

    vehicle_file = resolve('vehicle', 'vehicle.yaml')
    vehicle = load_vehicle_parameters(vehicle_file)
    formation_file = resolve('formation')
    formation_document = load_yaml(formation_file)
    formation = build_formation(formation_document, source=formation_file)
    trajectory_file = resolve('trajectory')
    trajectory_document = load_yaml(trajectory_file)  # read once: kept in config.yaml
    trajectory = path_from(waypoints_from(trajectory_document, trajectory_file),
                           vehicle.min_turning_radius)
    damping = document.get('damping', True)
    if not isinstance(damping, bool):
        raise ValueError(f'{path}: damping must be true or false, not {damping!r}')
    cruise = _number(document, 'cruise_speed', SpeedLimits().cruise_speed, path)
    try:
        SpeedLimits(cruise_speed=cruise).check_vehicle(vehicle)
    except ValueError as error:
        raise ValueError(f'{path}: cruise_speed: {error}') from None
    time_limit = _number(document, 'time_limit', 300.0, path)

    errors = document.get('initial_errors')
    if errors is None:
        errors = seeded_errors(formation)
    elif not isinstance(errors, dict):
        raise ValueError(f'{path}: initial_errors must map followers to [dx, dy]')
    checked = {}
    for name, offset in errors.items():
        if name not in formation.followers:
            raise ValueError(f'{path}: initial_errors: {name!r} is not a follower of '
                             f'{formation.name}')
        if not isinstance(offset, (list, tuple)) or len(offset) != 2:
            raise ValueError(f'{path}: initial_errors.{name} must be [dx, dy] in metres, '
                             f'not {offset!r}')
        checked[name] = tuple(checked_number(value, f'{path}: initial_errors.{name}[{i}]')
                              for i, value in enumerate(offset))

    controller = dataclass_from(ControllerGains, document.get('controller'),
                                f'{path}: controller')
    clock = _choice(document, 'clock', CLOCKS, path)
    layout = _choice(document, 'layout', LAYOUTS, path)
    engine, clock, layout = run_mode(
        _choice(document, 'engine', ENGINES, path), clock if 'clock' in document else None,
        layout if 'layout' in document else None,
        {'clock': f'{path}: clock', 'layout': f'{path}: layout'})
    speed_loop = dataclass_from(SpeedLoopGains, document.get('speed_loop'),
                                f'{path}: speed_loop')
    try:
        diagnostics_rate = check_rate(document.get('diagnostics_rate',
                                                   DEFAULT_DIAGNOSTICS_RATE))
        tf_rate = check_rate(document.get('tf_rate', DEFAULT_TF_RATE), 'tf_rate')
    except ValueError as error:
        raise ValueError(f'{path}: {error}') from None

    obstacles = document.get('obstacles') or []
    if isinstance(obstacles, str):
        timed = load_timed_obstacles(obstacles if os.path.isabs(obstacles)
                                     else os.path.join(config, obstacles), time_limit)
    else:
        timed = build_timed_obstacles(obstacles, path, time_limit)
    changes = _changes(document, path, config, formation, formation_file, time_limit)
    faults = _faults(document, path, formation, time_limit)
    pacing = _pacing(document.get('pacing', False), path)
    foxglove, foxglove_pace = _foxglove(document, path)

    name = document.get('name', os.path.splitext(os.path.basename(path))[0])
    output = document.get('output')
    if output is None:
        # Like ros2 bag record: a new folder per run, so running twice never collides.
        output = os.path.join('runs', f'{name}-{time.strftime("%Y%m%d-%H%M%S")}')
    if not isinstance(output, str) or not output:
        raise ValueError(f'{path}: output must be a folder path, not {output!r}')
    output = output if os.path.isabs(output) else os.path.join(top, output)
    experiment = Experiment(
        name=str(name), description=str(document.get('description', '')),
        formation_file=formation_file, trajectory_file=trajectory_file,
        vehicle_file=vehicle_file, damping=damping, cruise_speed=cruise,
        time_limit=time_limit, initial_errors=checked, output=output,
        controller=controller, speed_loop=speed_loop, clock=clock, layout=layout,
        engine=engine, diagnostics_rate=diagnostics_rate, tf_rate=tf_rate,
        discovery=_choice(document, 'discovery', DISCOVERY, path) if 'discovery' in document
        else None,
        formation=formation, path=trajectory, vehicle=vehicle, timed_obstacles=timed,
        changes=changes,
        faults=faults, pacing=pacing, foxglove=foxglove, foxglove_pace=foxglove_pace,
        formation_document=formation_document,
        trajectory_document=trajectory_document)
    try:
        check_course(experiment.obstacles, trajectory, experiment.initial_poses(), vehicle)
    except ValueError as error:
        raise ValueError(f'{path}: {error}') from None
    return experiment
