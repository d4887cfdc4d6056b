"""
The seed's experiments in one command: every run of the matrix, side by side, and a report.

    scripts/cfc-matrix [--output DIR] [--jobs N] [--short] [--only NAME ...] [--seeds N]
                       [--engine direct|ros] [--clock lockstep|realtime] [--retries N]
                       [--safety-margin M] [--overwrite] [--list]
    scripts/cfc-matrix --resume DIR [--jobs N] [--retries N]
    scripts/cfc-matrix ... --scheduler tcp://HOST:PORT   (the runs on a Dask cluster)

The matrix (`matrix_runs`):

- main (seed ch. 6, 16 runs): straight line and racetrack x wedge and vee x 3 and 5
  robots x without and with damping, the constants of Tables 5-2 (wedge) and 5-3 (vee);
- preliminary (seed ch. 4, 8 runs): tests 1-8 of Tables 4-1 and 4-2, the 3-robot wedge,
  on `PRELIMINARY_TRAJECTORY`;
- torsion (4 runs, not in the seed): the preliminary tests 2, 3, 6 and 7 (two pairs
  alike but for their torsional springs) on the straight line, ``prelim<n>_straight``,
  where the torsion claim judges whether the orientation is held;
- constants (4 runs, not in the seed): the vee of 3 and 5 robots with the wedge's
  constants (``config/formations/vee*_wedge_constants.yaml``) on both trajectories, with
  damping, beside the vee with its own: the seed's claim that the vee needs the stiffer
  constants;
- and each of those again with other initial errors (``--seeds N``, default 3: the run
  ``<name>`` starts with the experiments' default errors, ``<name>_seed2`` ... with
  `experiment.seeded_errors`, the same 0.3 m in other directions), so that the claims
  that compare runs can give the spread of their effect over the runs' only source of
  variation;
- beyond the seed (7 runs, once each: new results, no claims of the seed): the
  experiments `BEYOND_RUNS` of ``config/experiments/``, the gate on the straight line,
  the obstacle beside a racetrack corner, the wedge changed into a vee while driving,
  the change whose paths cross, the obstacle published on the leader's path, and a
  follower's stall without and with pacing (their obstacles, changes, faults and
  pacing, with the matrix's other settings).

Each run is an experiment file written to ``DIR/experiments/<name>.yaml`` and run by
``python -m cfc_bringup.run_main`` (what ``scripts/cfc-run`` runs) into
``DIR/runs/<name>/``, at most ``--jobs`` at once (default: one per core); on the direct
engine each run is that main in a child forked from the matrix's process, which has
imported it once (`cfc_bringup.forked`). The runs use
the direct engine by default (``--engine direct``: every node's core in the run's
process, no middleware, the messages of a lockstep run over DDS); ``--engine ros`` with
``--clock lockstep|realtime`` runs the nodes over DDS, each run on a ROS domain of its
own.
With ``--scheduler`` the runs go to a Dask distributed cluster instead
(`cfc_bringup.execution`, the layer ``cfc-sweep`` runs on): each experiment made
self-contained (`cfc_bringup.portable`), its run folder and log brought back through
Dask; ``--jobs`` then defaults to the workers' threads.
Its output goes to ``DIR/logs/<name>.log``. A table of the matrix shows each run's
status, simulated time and wall time. At the end ``DIR/matrix.json`` records the runs,
`report.write_report` writes ``DIR/report.md`` and ``DIR/figures/``, and the total wall
time is printed.

A run that fails is run again up to ``--retries`` times (default 1); the failed
attempts' folders and logs are kept (``runs/<name>.attempt<N>``) and the report names
them. ``--resume DIR`` runs again the runs of an earlier matrix that did not end
normally and writes the report anew. ``--short`` runs `SHORT_RUNS` (one run of each
kind) for `SHORT_TIME` simulated seconds each (the beyond runs `SHORT_BEYOND_TIME`): the
smoke test of CI. Exit codes: 0 every
run ended normally (and, with ``--short``, the short-mode claims hold); 1 a run failed
(or a short-mode claim does not hold); 2 bad input; 130 interrupted. Claims of a full
matrix are findings, stated in the report; they do not change the exit code.
"""

import argparse
import contextlib
from dataclasses import asdict, dataclass, replace
import fnmatch
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time

from cfc_analysis.analysis import handoff_path
from cfc_analysis.claims import SAFETY_MARGIN
from cfc_core.checks import checked_number
from cfc_core.formation import load_formation
from cfc_core.obstacles import obstacles_document
import yaml

from . import experiment as experiment_schema
from .execution import DaskExecutor, result_of, SchedulerError, unpack
from .experiment import ENGINES, load_experiment, seeded_errors
from .forked import ForkedRun, preload
from .paths import project_root
from .portable import experiment_files
from .run_folder import write_json

TOP = project_root()
CONFIG = os.path.join(TOP, 'config')
EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130

TRAJECTORIES = ('straight', 'racetrack')
# The seed's ch. 4 does not name the preliminary tests' path, but blames their spikes on
# "rapid changes in direction of the trajectory": a path that turns, the racetrack.
PRELIMINARY_TRAJECTORY = 'racetrack'
# The preliminary tests alike but for their torsional springs (2 -> 3, 6 -> 7), again on
# the straight line: the torsion claim judges "held" where nothing forces the shape to turn.
TORSION_TESTS = (2, 3, 6, 7)
CRUISE_SPEED = 2.5  # [m/s], as config/experiments/: below the terminal speed 3.33 m/s
# Simulated seconds; the leader is done after about 68 s (straight) and 138 s (racetrack).
TIME_LIMITS = {'straight': 120.0, 'racetrack': 240.0}
SHORT_TIME = 4.0  # [s] simulated per run with --short
# The beyond-the-seed runs: config/experiments/<name>.yaml, their obstacles and changes.
BEYOND_RUNS = ('gate_straight', 'corner_racetrack', 'wedge_to_vee_straight',
               'crossing_change_straight', 'obstacle_on_path_straight', 'stall_straight',
               'stall_paced_straight')
# [s] simulated of a beyond run with --short: past the gate (about 33 s), the corner's
# obstacle (about 40 s) and the change (25 s to 35 s).
SHORT_BEYOND_TIME = 45.0
SEEDS = 3  # runs of each experiment, with different initial errors
# One run of each kind: both trajectories, both shapes and sizes, with and without
# damping, a preliminary test without torsional springs and dampers and one with both,
# and a vee with the wedge's constants.
SHORT_RUNS = ('wedge3_straight_undamped', 'vee3_racetrack_damped', 'wedge5_racetrack_undamped',
              'vee5_straight_damped', 'prelim1', 'prelim7', 'prelim7_straight',
              'vee5_wedge_constants_racetrack',
              # beyond the seed: the obstacles and the change (the others have tests of
              # their own: test/test_obstacles.py, test_pacing.py, test_vehicle_repulsion.py)
              'gate_straight', 'corner_racetrack', 'wedge_to_vee_straight')
CLOCKS = ('lockstep', 'realtime')
# A progress line of cfc-run --no-progress: "<name>: t  12.3 s  leader  10.0 %  ...".
_PROGRESS = re.compile(r': t\s+([0-9.]+) s\s+leader\s+([0-9.]+) %')


@dataclass(frozen=True)
class MatrixRun:
    """
    One run of the matrix.

    Attributes
    ----------
    name : str
        The run's name: its experiment file, run folder and log are named after it.
    kind : str
        ``main`` (seed ch. 6), ``preliminary`` (seed ch. 4), ``torsion`` (preliminary
        tests on the straight line), ``constants`` (the vee with the wedge's constants)
        or ``beyond`` (obstacles and formation change).
    formation : str
        Stem of the formation file in ``config/formations/``.
    trajectory : str
        Stem of the waypoint file in ``config/trajectories/``.
    damping : bool
        Whether the dampers act.
    shape : str
        ``wedge`` or ``vee``.
    robots : int
        Number of vehicles, the leader included.
    constants : str
        Whose constants: ``wedge`` (Table 5-2), ``vee`` (Table 5-3), ``table 4-1`` or
        ``table 4-2``.
    test : int or None
        The preliminary test's number (Tables 4-1, 4-2).
    seed : int
        Which initial errors (`experiment.seeded_errors`): 1 the default.
    base : str
        The name of the run with seed 1 (the same as ``name`` for it).
    experiment : str or None
        A beyond run's experiment in ``config/experiments/``, whose obstacles and
        changes it takes.

    """

    name: str
    kind: str
    formation: str
    trajectory: str
    damping: bool
    shape: str
    robots: int
    constants: str
    test: int = None
    seed: int = 1
    base: str = None
    experiment: str = None

    def __post_init__(self):
        if self.base is None:
            object.__setattr__(self, 'base', self.name)


def matrix_runs(seeds=SEEDS):
    """Return every run of the matrix, in the order of the seed's figures, then its seeds."""
    runs = _seed_runs()
    return runs + [replace(run, name=f'{run.name}_seed{seed}', seed=seed)
                   for seed in range(2, seeds + 1) for run in runs] + _beyond_runs()


def _beyond_runs():
    runs = []
    for name in BEYOND_RUNS:
        experiment = load_experiment(os.path.join(CONFIG, 'experiments', f'{name}.yaml'),
                                     top=TOP)
        formation = experiment.formation
        shape = 'vee' if formation.name.startswith('vee') else 'wedge'
        runs.append(MatrixRun(name, 'beyond', os.path.splitext(os.path.basename(
            experiment.formation_file))[0], os.path.splitext(os.path.basename(
                experiment.trajectory_file))[0], experiment.damping, shape,
            len(formation.vehicles), shape, experiment=name))
    return runs


def _seed_runs():
    runs = []
    for trajectory in TRAJECTORIES:
        for damping in (False, True):
            for shape in ('wedge', 'vee'):
                for robots in (3, 5):
                    suffix = 'damped' if damping else 'undamped'
                    runs.append(MatrixRun(f'{shape}{robots}_{trajectory}_{suffix}', 'main',
                                          f'{shape}{robots}', trajectory, damping, shape,
                                          robots, shape))
    for test in range(1, 9):
        runs.append(MatrixRun(f'prelim{test}', 'preliminary', f'prelim{test}',
                              PRELIMINARY_TRAJECTORY, test >= 5, 'wedge', 3,
                              'table 4-1' if test <= 4 else 'table 4-2', test))
    for test in TORSION_TESTS:
        runs.append(MatrixRun(f'prelim{test}_straight', 'torsion', f'prelim{test}', 'straight',
                              test >= 5, 'wedge', 3,
                              'table 4-1' if test <= 4 else 'table 4-2', test))
    for robots in (3, 5):
        for trajectory in TRAJECTORIES:
            runs.append(MatrixRun(f'vee{robots}_wedge_constants_{trajectory}', 'constants',
                                  f'vee{robots}_wedge_constants', trajectory, True, 'vee',
                                  robots, 'wedge'))
    return runs


def select_runs(runs, patterns=None, short=False):
    """
    Return the runs to do: those matching any of ``patterns`` (shell globs), else all.

    With ``short`` and no patterns, `SHORT_RUNS`. Raises ValueError naming a pattern that
    matches no run.
    """
    if not patterns:
        return [run for run in runs if run.name in SHORT_RUNS] if short else list(runs)
    for pattern in patterns:
        if not any(fnmatch.fnmatchcase(run.name, pattern) for run in runs):
            raise ValueError(f'--only {pattern}: no run of the matrix matches (see --list)')
    return [run for run in runs if any(fnmatch.fnmatchcase(run.name, p) for p in patterns)]


def supported_clock(requested):
    """
    Return (clock key to write or None, note or None) for the requested clock.

    The experiment schema may not know ``clock`` yet; then the runs use real time and
    the note says so.
    """
    if 'clock' in experiment_schema._KEYS:
        return requested, None
    if requested == 'realtime':
        return None, None
    return None, ('note: this checkout\'s experiment schema has no "clock" key yet; '
                  'the runs use real time')


def experiment_document(run, short=False, clock=None, engine='ros'):
    """Return the experiment file's settings of ``run`` (see `cfc_bringup.experiment`)."""
    document = {
        'name': run.name,
        'description': f'cfc-matrix: {run.kind} run, {run.robots}-robot {run.shape}, '
                       f'{run.constants} constants, {run.trajectory}, '
                       f'{"with" if run.damping else "without"} damping',
        'formation': os.path.join(CONFIG, 'formations', f'{run.formation}.yaml'),
        'trajectory': os.path.join(CONFIG, 'trajectories', f'{run.trajectory}.yaml'),
        'vehicle': os.path.join(CONFIG, 'vehicle.yaml'),
        'damping': run.damping,
        'cruise_speed': CRUISE_SPEED,
        'time_limit': SHORT_TIME if short else TIME_LIMITS[run.trajectory],
    }
    if run.experiment:
        source = load_experiment(os.path.join(CONFIG, 'experiments', f'{run.experiment}.yaml'),
                                 top=TOP)
        document['description'] = f'cfc-matrix: beyond the seed, {source.description}'
        if short:
            document['time_limit'] = SHORT_BEYOND_TIME
        if source.timed_obstacles:
            document.update(obstacles_document(source.timed_obstacles))
        if source.changes:
            document['changes'] = [change.resolved() for change in source.changes]
        if source.faults:
            document['faults'] = [asdict(fault) for fault in source.faults]
        if source.pacing is not None:
            document['pacing'] = asdict(source.pacing)
    if run.seed != 1:
        formation = load_formation(document['formation'])
        document['initial_errors'] = {name: list(offset) for name, offset in
                                      seeded_errors(formation, run.seed).items()}
    if engine == 'direct':
        document['engine'] = 'direct'
    elif clock is not None:
        document['clock'] = clock
    return document


def write_experiments(runs, folder, short=False, clock=None, engine='ros'):
    """
    Write one experiment file per run into ``folder``/experiments and validate each.

    Returns name -> file path. Raises ValueError (one line) if one does not validate.
    """
    experiments = os.path.join(folder, 'experiments')
    os.makedirs(experiments, exist_ok=True)
    paths = {}
    for run in runs:
        path = os.path.join(experiments, f'{run.name}.yaml')
        with open(path, 'w') as handle:
            handle.write('# Written by scripts/cfc-matrix (cfc_bringup.matrix); '
                         'run it alone with scripts/cfc-run.\n')
            yaml.safe_dump(experiment_document(run, short, clock, engine), handle,
                           sort_keys=False)
        load_experiment(path, top=TOP)
        paths[run.name] = path
    return paths


def prepare_folder(folder, overwrite):
    """Make an empty matrix folder; replace an earlier matrix only with ``overwrite``."""
    if os.path.exists(folder) and os.listdir(folder):
        if not overwrite:
            raise ValueError(f'{folder}: output folder is not empty (use --overwrite to '
                             f'replace an earlier matrix)')
        if not os.path.exists(os.path.join(folder, 'matrix.json')) and not os.path.isdir(
                os.path.join(folder, 'runs')):
            raise ValueError(f'{folder}: not a matrix folder (no matrix.json): refusing to '
                             f'replace it')
        shutil.rmtree(folder)
    os.makedirs(os.path.join(folder, 'logs'))


class Job:
    """A run of the matrix as a child process: its files, state and result."""

    def __init__(self, run, experiment_file, folder):
        self.run = run
        self.experiment_file = experiment_file
        self.folder = os.path.join(folder, 'runs', run.name)
        self.log_path = os.path.join(folder, 'logs', f'{run.name}.log')
        self.process = None
        self.status = 'pending'
        self.started = self.ended = None
        self.exit_code = None
        self.simulated_time = None
        self.fraction = None
        self.message = None
        self.attempt = 1
        self.failed_attempts = []
        self.previous_wall_time = None
        self.cluster = None  # a `cfc_bringup.execution.DaskExecutor`: the run goes there
        self.handoff = None  # where a forked run leaves its decoded bag (the report's)
        self.future = None

    @classmethod
    def restored(cls, run, entry, folder):
        """
        Return the job of a run recorded in ``matrix.json`` (``--resume``).

        A run that ended normally stays as it was; any other is made pending again, the
        folder and log of its failed attempt kept aside.
        """
        job = cls(run, os.path.join(folder, entry['experiment']), folder)
        job.status, job.exit_code = entry['status'], entry['exit_code']
        job.simulated_time = entry['simulated_time']
        job.attempt = entry.get('attempts', 1)
        job.failed_attempts = list(entry.get('failed_attempts', []))
        job.previous_wall_time = entry['wall_time']
        job.ended = 0.0  # ended before this session
        if job.ok:
            job.fraction = 1.0 if job.status == 'completed' else None
        elif os.path.exists(job.folder):
            try:
                with open(os.path.join(job.folder, 'run.json')) as handle:
                    job.message = json.load(handle).get('message')
            except (OSError, ValueError):
                pass
            job.keep_failed_attempt()
        else:  # never started (an interrupted matrix)
            job.ended, job.status = None, 'pending'
        return job

    def keep_failed_attempt(self):
        """Move this failed attempt's folder and log aside and make the job pending again."""
        kept = f'{self.folder}.attempt{self.attempt}'
        log = f'{os.path.splitext(self.log_path)[0]}.attempt{self.attempt}.log'
        for source, target in ((self.folder, kept), (self.log_path, log)):
            if os.path.exists(source):
                os.replace(source, target)
        if self.handoff is not None:  # what this attempt read of its bag is not the run's
            with contextlib.suppress(FileNotFoundError):
                os.remove(handoff_path(self.handoff, self.folder))
        top = os.path.dirname(os.path.dirname(self.folder))
        message = (self.message or '').replace(self.folder + os.sep, kept + os.sep) or None
        self.failed_attempts.append({
            'status': self.status, 'exit_code': self.exit_code, 'message': message,
            'wall_time': None if self.wall_time is None else round(self.wall_time, 1),
            'folder': os.path.relpath(kept, top),
            'log': os.path.relpath(log, top)})
        self.attempt += 1
        self.process = self.future = self.started = self.ended = self.exit_code = None
        self.simulated_time = self.fraction = self.message = self.previous_wall_time = None
        self.status = f'pending #{self.attempt}'

    @property
    def wall_time(self):
        if self.started is None:
            return self.previous_wall_time
        return (self.ended or time.monotonic()) - self.started

    @property
    def expected_length(self):
        """Return the simulated seconds the run may take (for the order of the queue)."""
        return TIME_LIMITS[self.run.trajectory] * (1.0 + 0.1 * self.run.robots)

    def start(self, env, forked=False):
        """Start the run: on the cluster, forked from this process (`forked`), or anew."""
        if self.cluster is not None:  # on a worker, perhaps another host: a portable tree
            files = experiment_files(self.experiment_file, self.run.name)
            self.future = self.cluster.submit(files, self.run.name, None)
            self.started = time.monotonic()
            self.status = 'running' if self.attempt == 1 else f'running #{self.attempt}'
            return
        arguments = [self.experiment_file, '--output', self.folder, '--no-progress']
        if forked:  # the direct engine: its modules are imported already (`forked`)
            self.process = ForkedRun(['cfc-run', *arguments], self.log_path, env,
                                     self.handoff)
        else:
            with open(self.log_path, 'w') as log:
                self.process = subprocess.Popen(
                    [sys.executable, '-m', 'cfc_bringup.run_main', *arguments],
                    env=env, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                    start_new_session=True)  # Ctrl-C reaches the matrix, which forwards it
        self.started = time.monotonic()
        self.status = 'running' if self.attempt == 1 else f'running #{self.attempt}'

    def poll(self):
        """Update the state from the child; return True once it has ended."""
        if self.future is not None and self.ended is None:
            return self._poll_future()
        if self.process is None or self.ended is not None:
            return self.ended is not None
        self._read_progress()
        code = self.process.poll()
        if code is None:
            return False
        self.ended = time.monotonic()
        self.exit_code = code
        try:
            with open(os.path.join(self.folder, 'run.json')) as handle:
                record = json.load(handle)
            self.status = record.get('status', 'failed')
            self.simulated_time = record.get('simulated_time')
            self.message = record.get('message')
            if self.status == 'completed':
                self.fraction = 1.0
        except (OSError, ValueError):
            # Stopped before it wrote its record: by the forwarded Ctrl-C, or by bad input.
            self.status = ('interrupted' if code in (-signal.SIGINT, EXIT_INTERRUPTED)
                           else f'failed (exit {code})')
        if code not in (EXIT_OK, EXIT_INTERRUPTED) and self.status in (
                'completed', 'time limit'):
            self.status = f'failed (exit {code})'
        return True

    def _poll_future(self):
        if not self.future.done():
            return False
        result = result_of(self.future, self.run.name)
        self.ended = time.monotonic()
        if result.archive:
            unpack(result.archive, self.folder)
        with open(self.log_path, 'w') as log:
            log.write(result.log)
        self.exit_code, self.status, self.message = (result.exit_code, result.status,
                                                     result.message or None)
        record = os.path.join(self.folder, 'run.json')
        if os.path.exists(record):
            with open(record) as handle:
                self.simulated_time = json.load(handle).get('simulated_time')
        if self.status == 'completed':
            self.fraction = 1.0
        self.future = None
        return True

    def cancel(self):
        """Stop the run: SIGINT to its process, or its task cancelled on the cluster."""
        if self.future is not None:
            self.future.cancel()
            self.future, self.ended = None, time.monotonic()
            self.status, self.exit_code = 'interrupted', EXIT_INTERRUPTED
        elif self.ended is None and self.process is not None and self.process.poll() is None:
            try:
                self.process.send_signal(signal.SIGINT)
            except ProcessLookupError:
                pass

    def _read_progress(self):
        try:
            with open(self.log_path, 'rb') as handle:
                handle.seek(max(0, os.path.getsize(self.log_path) - 2000))
                tail = handle.read().decode(errors='replace')
        except OSError:
            return
        found = _PROGRESS.findall(tail)
        if found:
            self.simulated_time = float(found[-1][0])
            self.fraction = float(found[-1][1]) / 100.0

    @property
    def ok(self):
        return self.status in ('completed', 'time limit') and self.exit_code == EXIT_OK

    def record(self):
        """Return the run's entry in ``matrix.json``."""
        entry = asdict(self.run)
        entry.update(status=self.status, exit_code=self.exit_code, attempts=self.attempt,
                     failed_attempts=self.failed_attempts,
                     wall_time=None if self.wall_time is None else round(self.wall_time, 1),
                     simulated_time=self.simulated_time,
                     folder=os.path.join('runs', self.run.name),
                     experiment=os.path.join('experiments', f'{self.run.name}.yaml'),
                     log=os.path.join('logs', f'{self.run.name}.log'))
        return entry


def _clock_text(seconds):
    if seconds is None:
        return '-'
    minutes, seconds = divmod(int(round(seconds)), 60)
    return f'{minutes}:{seconds:02d}'


class Display:
    """
    The matrix's progress: a table redrawn in place on a terminal, else plain lines.

    Off a terminal a line is printed when a run starts or ends, and the table at the end.
    """

    HEADER = f'{"run":36s} {"kind":11s} {"status":14s} {"sim [s]":>8s} {"leader":>7s} ' \
             f'{"wall":>6s}'

    def __init__(self, jobs, stream=sys.stdout, tty=None):
        self.jobs = jobs
        self.stream = stream
        self.tty = stream.isatty() if tty is None else tty
        self.drawn = 0
        self.started = time.monotonic()
        self.last = 0.0

    def row(self, job):
        sim = '-' if job.simulated_time is None else f'{job.simulated_time:.1f}'
        leader = '-' if job.fraction is None else f'{100.0 * job.fraction:.0f} %'
        return (f'{job.run.name:36s} {job.run.kind:11s} {job.status:14s} {sim:>8s} '
                f'{leader:>7s} {_clock_text(job.wall_time):>6s}')

    def summary(self):
        done = sum(job.ended is not None for job in self.jobs)
        running = sum(job.status.startswith('running') for job in self.jobs)
        failed = sum(job.ended is not None and not job.ok for job in self.jobs)
        return (f'cfc-matrix: {done}/{len(self.jobs)} done, {running} running, {failed} '
                f'failed; {_clock_text(time.monotonic() - self.started)} elapsed')

    def table(self):
        return [self.summary(), self.HEADER] + [self.row(job) for job in self.jobs]

    def refresh(self, force=False):
        """Redraw the table on a terminal (at most once a second unless ``force``)."""
        if not self.tty or (not force and time.monotonic() - self.last < 1.0):
            return
        self.last = time.monotonic()
        lines = self.table()
        if self.drawn:
            self.stream.write(f'\x1b[{self.drawn}F')
        self.stream.write(''.join(f'\x1b[2K{line}\n' for line in lines))
        self.stream.flush()
        self.drawn = len(lines)

    def event(self, job):
        """Report that ``job`` started or ended (a line off a terminal)."""
        if self.tty:
            self.refresh(force=True)
            return
        index = self.jobs.index(job) + 1
        text = self.row(job) if job.ended is not None else f'{job.run.name:36s} started'
        print(f'[{index:2d}/{len(self.jobs)}] {text}', file=self.stream, flush=True)

    def close(self):
        if self.tty:
            self.refresh(force=True)
        else:
            print('\n'.join(self.table()), file=self.stream, flush=True)


def child_environment():
    """Return the environment of the runs: this one, unbuffered."""
    env = dict(os.environ)
    env['PYTHONUNBUFFERED'] = '1'
    return env


def run_jobs(jobs, max_jobs, display, retries=0, forked=False):
    """
    Run the jobs, at most ``max_jobs`` at once, the longest first; return True if interrupted.

    With ``forked`` each run is forked from this process (`cfc_bringup.forked`: the
    direct engine's runs, their imports paid once), else started as a new interpreter.

    A run that fails is run again, up to ``retries`` times; each failed attempt's run
    folder and log are kept beside the next (``<name>.attempt<N>``). SIGINT or SIGTERM
    stops the queue and is forwarded to the running runs, which stop their nodes and keep
    their bags.
    """
    interrupted = []

    def on_signal(signum, frame):
        interrupted.append(signum)
        for job in jobs:
            job.cancel()

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    queue = sorted((job for job in jobs if job.ended is None),
                   key=lambda job: -job.expected_length)
    running = []
    env = child_environment()
    try:
        while queue or running:
            while queue and len(running) < max_jobs and not interrupted:
                job = queue.pop(0)
                job.start(env, forked)
                running.append(job)
                display.event(job)
            if interrupted and not running:
                break
            for job in list(running):
                if job.poll():
                    running.remove(job)
                    display.event(job)
                    if not job.ok and job.attempt <= retries and not interrupted \
                            and job.exit_code != EXIT_INTERRUPTED:
                        job.keep_failed_attempt()
                        queue.insert(0, job)
            if interrupted:
                for job in queue:
                    job.status = 'not started'
                queue = []
            display.refresh()
            time.sleep(0.2)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return bool(interrupted)


def write_record(folder, jobs, settings, wall_time=None):
    """Write ``matrix.json``: how the matrix was run, every run's result, the wall time."""
    record = dict(settings, cpu_count=os.cpu_count(), runs=[job.record() for job in jobs])
    if wall_time is not None:
        record['wall_time'] = round(wall_time, 1)
    path = os.path.join(folder, 'matrix.json')
    write_json(path, record)
    return path


def _arguments():
    parser = argparse.ArgumentParser(
        prog='cfc-matrix', description="Run the seed's experiment matrix and write its report.",
        epilog='Exit codes: 0 done, 1 a run failed (with --short: or a short-mode claim '
               'failed), 2 bad input, 130 interrupted.')
    parser.add_argument('--output', help='matrix folder (default: runs/matrix-<date>-<time>)')
    parser.add_argument('--jobs', type=int,
                        help=f'runs side by side (default: one per core, {os.cpu_count()})')
    parser.add_argument('--short', action='store_true',
                        help=f'one run of each kind, {SHORT_TIME:g} simulated seconds each '
                             f'(the CI smoke test)')
    parser.add_argument('--only', nargs='+', metavar='NAME',
                        help='only the runs matching these names (shell patterns)')
    parser.add_argument('--seeds', type=int, default=SEEDS, metavar='N',
                        help='runs of each experiment with different initial errors, for '
                             'the spread of the compared claims (default: %(default)s; '
                             'with --short: 1)')
    parser.add_argument('--engine', choices=ENGINES, default='direct',
                        help='direct (every core in one process per run) or ros (the nodes '
                             'over DDS) (default: %(default)s)')
    parser.add_argument('--clock', choices=CLOCKS,
                        help='with --engine ros: simulation clock of the runs (default: '
                             'lockstep); the direct engine runs in lockstep only')
    parser.add_argument('--retries', type=int, default=1,
                        help='run a failed run again up to this many times; the failed '
                             'attempts are kept and named in the report (default: '
                             '%(default)s)')
    parser.add_argument('--safety-margin', type=float, default=SAFETY_MARGIN, metavar='M',
                        help="the collision claim's least clearance between two vehicles' "
                             'bodies [m] (default: %(default)s)')
    parser.add_argument('--overwrite', action='store_true',
                        help='replace an earlier matrix in the output folder')
    parser.add_argument('--animations', action='store_true',
                        help='the report draws one animation per main run too (more than '
                             "the rest of the report's time)")
    parser.add_argument('--resume', metavar='DIR',
                        help='in the matrix folder DIR, run again the runs that did not end '
                             'normally (failed, interrupted, not started), keep the others, '
                             "and write the report anew; DIR's experiment files are used")
    parser.add_argument('--scheduler', metavar='ADDRESS',
                        help='run on a Dask distributed cluster (tcp://HOST:PORT; the run '
                             'folders come back through it); --jobs then defaults to its '
                             "workers' threads")
    parser.add_argument('--connect-timeout', type=float, default=10.0,
                        help='seconds to wait for the scheduler (default: %(default)s)')
    parser.add_argument('--list', action='store_true', help='list the runs and exit')
    return parser.parse_args()


def main():
    """Run the matrix (see the module's docstring); return the exit code."""
    started = time.monotonic()
    args = _arguments()

    def refuse(message):
        print(f'cfc-matrix: {message}', file=sys.stderr)
        return EXIT_BAD_INPUT

    if args.jobs is not None and args.jobs < 1:
        return refuse(f'--jobs must be >= 1, not {args.jobs}')
    if args.engine == 'direct' and args.clock == 'realtime':
        return refuse('--clock realtime: the direct engine runs in lockstep only '
                      '(use --engine ros for real time)')
    if args.retries < 0:
        return refuse(f'--retries must be >= 0, not {args.retries}')
    if args.seeds < 1:
        return refuse(f'--seeds must be >= 1, not {args.seeds}')
    try:
        checked_number(args.safety_margin, '--safety-margin', 0.0)
    except ValueError as error:
        return refuse(str(error))
    try:
        runs = select_runs(matrix_runs(1 if args.short else args.seeds), args.only, args.short)
    except ValueError as error:
        return refuse(str(error))
    if args.list:
        for run in runs:
            print(f'{run.name:36s} {run.kind:11s} {run.formation:22s} {run.trajectory:10s} '
                  f'{"damped" if run.damping else "undamped"}')
        return EXIT_OK
    cluster = None  # the Dask cluster's, before anything is written
    if args.scheduler:
        try:
            cluster = DaskExecutor(args.scheduler, timeout=args.connect_timeout)
        except SchedulerError as error:
            return refuse(str(error))
        args.jobs = args.jobs or max(1, cluster.threads)
    args.jobs = args.jobs or os.cpu_count() or 2
    try:
        if args.resume:
            folder, jobs, settings = _resume(args)
        else:
            folder, jobs, settings = _start(args, runs)
    except (OSError, ValueError) as error:
        return refuse(str(error))
    for job in jobs:
        job.cluster = cluster
    pending = sum(job.ended is None for job in jobs)
    print(f'cfc-matrix: {len(jobs)} runs{" (short)" if settings["short"] else ""}'
          f'{f", {pending} to run" if args.resume else ""}, {args.jobs} at a time, engine '
          f'{settings.get("engine", "ros")}, clock {settings["clock"]}; matrix folder '
          f'{folder}', flush=True)
    display = Display(jobs)
    # A direct run's start (its imports) is paid once, here, not once per run.
    forked = cluster is None and settings.get('engine') == 'direct' and hasattr(os, 'fork')
    # Each forked run leaves the data its analysis read here, for the report; removed
    # once it is written.
    handoff = os.path.join(folder, '.handoff')
    shutil.rmtree(handoff, ignore_errors=True)
    if forked:
        preload()
        os.makedirs(handoff)
        for job in jobs:
            job.handoff = handoff
    try:
        interrupted = run_jobs(jobs, args.jobs, display, args.retries, forked)
    finally:
        if cluster is not None:
            cluster.close()
    display.close()
    session = time.monotonic() - started
    settings['runs_wall_time'] = round(settings.pop('earlier_runs_wall_time', 0.0) + session, 1)
    earlier = settings.pop('earlier_wall_time', 0.0)
    write_record(folder, jobs, settings)

    from cfc_analysis.report import write_report
    print('cfc-matrix: writing the report from the bags', flush=True)
    try:
        report = write_report(folder, animations=args.animations, handoff=handoff)
    finally:
        shutil.rmtree(handoff, ignore_errors=True)
    wall_time = time.monotonic() - started
    write_record(folder, jobs, settings, earlier + wall_time)
    for claim in report.claims:
        print(f'  {claim.verdict:12s} {claim.title}: {claim.summary}')
    print(f'cfc-matrix: report {report.path}')
    failed = [job.run.name for job in jobs if job.ended is not None and not job.ok
              and not (interrupted and job.status == 'interrupted')]
    retried = [f'{job.run.name} ({len(job.failed_attempts)})' for job in jobs
               if job.failed_attempts]
    if retried:
        print(f'cfc-matrix: failed attempts, run again: {", ".join(retried)} (kept as '
              f'runs/<name>.attempt<N>)', file=sys.stderr)
    if failed:
        print(f'cfc-matrix: {len(failed)} run(s) failed: {", ".join(failed)} (logs in '
              f'{os.path.join(folder, "logs")})', file=sys.stderr)
    where = cluster.where if cluster else f'{os.cpu_count()} cores'
    print(f'cfc-matrix: wall time {wall_time:.1f} s ({_clock_text(wall_time)}) for '
          f'{len(jobs) if not args.resume else pending} runs on {where}, '
          f'--jobs {args.jobs}', flush=True)
    if earlier:
        total = earlier + wall_time
        print(f'cfc-matrix: with the earlier sessions: {total:.1f} s ({_clock_text(total)})')
    if interrupted:
        return EXIT_INTERRUPTED
    if failed or (args.short and any(claim.verdict == 'FAIL' for claim in report.claims)):
        return EXIT_FAILED
    return EXIT_OK


def _start(args, runs):
    """Make the matrix folder and its experiment files; return (folder, jobs, settings)."""
    clock, note = supported_clock(args.clock or 'lockstep')
    if note:
        print(f'cfc-matrix: {note}', file=sys.stderr)
    stem = 'matrix-short' if args.short else 'matrix'
    folder = os.path.abspath(args.output or os.path.join(
        TOP, 'runs', f'{stem}-{time.strftime("%Y%m%d-%H%M%S")}'))
    prepare_folder(folder, args.overwrite)
    files = write_experiments(runs, folder, args.short, clock, args.engine)
    settings = {'command': ' '.join(['scripts/cfc-matrix'] + sys.argv[1:]),
                'short': args.short, 'engine': args.engine,
                'clock': 'lockstep' if args.engine == 'direct' else clock or 'realtime',
                'jobs': args.jobs,
                'retries': args.retries, 'clock_note': note,
                'safety_margin': args.safety_margin,
                'seeds': 1 if args.short else args.seeds,
                'date': time.strftime('%Y-%m-%d %H:%M:%S')}
    return folder, [Job(run, files[run.name], folder) for run in runs], settings


def _resume(args):
    """Take up the matrix in ``args.resume``; return (folder, jobs, settings)."""
    if args.output or args.short or args.only or args.overwrite:
        raise ValueError('--resume takes the runs and settings of its folder: no --output, '
                         '--short, --only or --overwrite')
    folder = os.path.abspath(args.resume)
    with open(os.path.join(folder, 'matrix.json')) as handle:
        record = json.load(handle)
    known = {run.name: run for run in matrix_runs(record.get('seeds', 1))}
    for entry in record['runs']:
        if entry['name'] not in known:
            raise ValueError(f'{folder}: run {entry["name"]!r} is not in this matrix')
    jobs = [Job.restored(known[entry['name']], entry, folder) for entry in record['runs']]
    settings = {key: value for key, value in record.items()
                if key not in ('runs', 'wall_time', 'runs_wall_time', 'cpu_count')}
    settings['resumed'] = record.get('resumed', []) + [
        {'command': ' '.join(['scripts/cfc-matrix'] + sys.argv[1:]),
         'date': time.strftime('%Y-%m-%d %H:%M:%S'), 'retries': args.retries}]
    settings['earlier_runs_wall_time'] = record.get('runs_wall_time', 0.0)
    settings['earlier_wall_time'] = record.get('wall_time', 0.0)
    return folder, jobs, settings


if __name__ == '__main__':
    sys.exit(main())
