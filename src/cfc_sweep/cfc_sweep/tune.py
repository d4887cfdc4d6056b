"""
``cfc-tune``: an Optuna study over an experiment's keys, its trials run as a sweep's.

::

    experiment: config/experiments/wedge3_straight.yaml   # relative to the spec's folder
    tune:                              # the keys of a sweep (cfc_sweep.spec), as ranges
      formation.k: {low: 0.5, high: 4.0, log: true}
      formation.k_t: {low: 0.5, high: 10.0}
    objective: {metric: free_length_error_rms_cruise, direction: minimize}
    constraints:                       # optional: each "<metric> <= value" or ">="
      - min_body_clearance >= 0.5
    trials: 20
    parallel: 2                        # optional: trials at once (default: --jobs, or
                                       # the cluster's workers)
    sampler: tpe                       # optional: tpe (default) or random
    seed: 0                            # optional: the sampler's seed
    storage: null                      # optional: an Optuna storage URL (a database, for
                                       # hosts that share it) or a journal file's path;
                                       # default DIR/study.journal
    engine: direct                     # optional, as a sweep's
    metrics: [...]                     # optional: the sweep figures' metrics

Each trial is a point of a sweep folder (`cfc_sweep.sweep`, ids ``t0001`` ...): the same
run folders, ``results.csv`` and figures, on this machine or a Dask cluster. A trial
whose run fails, or whose run lacks the objective's metric, is a failed trial; one that
misses a constraint is infeasible (Optuna's ``constraints_func``: the TPE sampler steers
away from it, and it is never the best). At the end ``DIR/trials.csv`` lists every trial
(its values, objective, constraints, state), ``DIR/figures/optimisation_history.png``
draws the objective per trial with the best so far, and the best feasible trial is
written as an experiment, ``DIR/best/config/experiments/best.yaml``, that
``scripts/cfc-run`` runs as it is (with its own formation file beside it).
"""

import contextlib
import csv
import math
import os
import re
import signal
import threading

from cfc_bringup.portable import write_files

from .results import flatten, metric_value, OK
from .spec import (base_experiment, canonical_key, check_point, count, parse_range, Point,
                   point_files, read_spec_document, SpecError, SweepSpec)
from .sweep import add_points, metrics_of, run_points, save_state

TUNE_KEYS = {'experiment', 'tune', 'objective', 'constraints', 'trials', 'parallel',
             'sampler', 'seed', 'storage', 'engine', 'metrics'}
SAMPLERS = ('tpe', 'random')
_CONSTRAINT = re.compile(r'^\s*([A-Za-z0-9_.]+)\s*(<=|>=)\s*(\S+)\s*$')


def _flat(metrics, name):
    """Return the metric ``name`` (dotted, as results.csv names it) as a float, or None."""
    return metric_value(flatten(metrics).get(name))


def load_tune_spec(path):
    """Read and check a tuning spec; return (`SweepSpec` without points, settings)."""
    path, document = read_spec_document(path, TUNE_KEYS)
    experiment_file, base, engine, metrics = base_experiment(document, path)
    tune = document.get('tune')
    if not isinstance(tune, dict) or not tune:
        raise SpecError(f'{path}: tune must map the keys to tune to ranges {{low, high}}')
    ranges = {}
    for raw_key, values in tune.items():
        where = f'{path}: tune.{raw_key}'
        key = canonical_key(str(raw_key), base.formation, f'{path}: tune')
        if key in ranges:
            raise SpecError(f'{where}: the same key as tune.{key}')
        if not isinstance(values, dict):
            raise SpecError(f'{where} must be a range {{low, high}}, not {values!r}')
        ranges[key] = parse_range(values, where)
    objective = document.get('objective')
    if not isinstance(objective, dict) or not isinstance(objective.get('metric'), str):
        raise SpecError(f'{path}: objective must be {{metric: <name>, direction: '
                        'minimize|maximize}}')
    direction = objective.get('direction', 'minimize')
    if direction not in ('minimize', 'maximize') or set(objective) - {'metric', 'direction'}:
        raise SpecError(f'{path}: objective.direction must be minimize or maximize, and '
                        'objective has only metric and direction')
    constraints = []
    for index, text in enumerate(document.get('constraints') or []):
        match = _CONSTRAINT.match(str(text))
        try:
            bound = float(match.group(3)) if match else math.nan
        except ValueError:
            bound = math.nan
        if not match or not math.isfinite(bound):
            raise SpecError(f'{path}: constraints[{index}] must read "<metric> <= <number>" '
                            f'or ">=", not {text!r}')
        constraints.append((match.group(1), match.group(2), bound))
    settings = {'ranges': ranges, 'metric': objective['metric'], 'direction': direction,
                'constraints': constraints}
    for key, default, low in (('trials', None, 1), ('parallel', 0, 0), ('seed', 0, 0)):
        settings[key] = count(document, key, default, path, low, math.inf)
    sampler = document.get('sampler', 'tpe')
    if sampler not in SAMPLERS:
        raise SpecError(f'{path}: sampler must be one of {", ".join(SAMPLERS)}, '
                        f'not {sampler!r}')
    settings['sampler'] = sampler
    storage = document.get('storage')
    if storage is not None and (not isinstance(storage, str) or not storage):
        raise SpecError(f'{path}: storage must be a storage URL or a file path')
    settings['storage'] = storage
    spec = SweepSpec(path, experiment_file, tuple(ranges), (), engine, metrics, document,
                     base)
    for corner in ('low', 'high'):  # the ranges' ends, by the one experiment path
        point = Point(f'check-{corner}', {key: value[0 if corner == 'low' else 1]
                                          for key, value in ranges.items()})
        check_point(spec, point, f'{path}: tune ({corner} ends)')
    return spec, settings


def _storage(settings, folder):
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend
    storage = settings['storage']
    if storage and '://' in storage:
        return storage  # a database URL, opened by Optuna
    path = storage or os.path.join(folder, 'study.journal')
    return JournalStorage(JournalFileBackend(os.path.abspath(path)))


def _constraint_values(settings, metrics):
    """Return each constraint's violation (<= 0 feasible), or None when a metric is missing."""
    values = []
    for metric, operator, bound in settings['constraints']:
        value = _flat(metrics, metric)
        if value is None:
            return None
        values.append(value - bound if operator == '<=' else bound - value)
    return values


def run_study(spec, settings, folder, state, executor, study_name, say=print):
    """
    Run the study's trials (resuming the stored study); return (study, interrupted).

    Trials go ``parallel`` at once to ``executor``; each one's point is added to the
    sweep folder before it runs.
    """
    import optuna
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(storage=_storage(settings, folder),
                                sampler=_sampler(settings, settings['seed']),
                                study_name=study_name, direction=settings['direction'],
                                load_if_exists=True)
    if study.trials:
        # Resumed: the sampler seeded as in the first session would draw its values again
        # (a random sampler its first trial's); seeded past the trials it holds, it goes
        # on, as deterministic for the same history.
        study.sampler = _sampler(settings, settings['seed'] + len(study.trials))
    # A trial counts toward ``trials`` once its run ended, failed or not. An interrupted
    # session's trials (told FAIL as interrupted, or never told) do not: the budget is the
    # trials that ran.
    finished = sum(1 for trial in study.trials if _ran(trial))
    for trial in study.trials:  # a trial asked but never told (an interrupted session)
        if not trial.state.is_finished():
            study.tell(trial.number, state=optuna.trial.TrialState.FAIL)
    parallel = settings['parallel'] or getattr(executor, 'jobs', None) or 2
    remaining = settings['trials'] - finished
    with _Interrupts() as interrupts:
        while remaining > 0 and not interrupts.requested:
            batch = []
            for _ in range(min(parallel, remaining)):
                trial = study.ask()
                values = {}
                for key, (low, high, log) in settings['ranges'].items():
                    values[key] = trial.suggest_float(key, low, high, log=log)
                batch.append((trial, Point(f't{trial.number + 1:04d}', values)))
            points = add_points(folder, state, spec, [point for _, point in batch])
            if not interrupts.requested:
                with interrupts.raising():
                    if not run_points(folder, state, executor, points, say=say):
                        interrupts.requested = True
            _tell(study, settings, folder, state, batch, interrupts.requested)
            remaining -= len(batch)
    save_state(folder, state)
    return study, interrupts.requested


class _Interrupts:
    """
    Ctrl-C in a study: raised while its runs run, else noted until its records are written.

    A `KeyboardInterrupt` only while the runs run (`run_points` stops them); while the
    study's storage and the sweep's state are written it is noted, and the study stops once
    they are (a journal's line cut short would lose the study; a traceback would say
    nothing a user needs).
    """

    def __init__(self):
        self.requested = False
        self._raise = False

    def __enter__(self):
        # a study driven from another thread than the main one has no signal of its own
        self._previous = signal.signal(signal.SIGINT, self._note) \
            if threading.current_thread() is threading.main_thread() else None
        return self

    def __exit__(self, *exc_info):
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)

    def _note(self, signum, frame):
        self.requested = True
        if self._raise:
            raise KeyboardInterrupt

    @contextlib.contextmanager
    def raising(self):
        self._raise = True
        try:
            yield
        except KeyboardInterrupt:  # in the instant after the runs, before the bookkeeping
            self.requested = True
        finally:
            self._raise = False


def _tell(study, settings, folder, state, batch, interrupted):
    """
    Tell the study each trial's result: the metric, or FAIL (failed, or interrupted).

    A trial is interrupted when its run did not run, or was stopped while the study was
    (``interrupted``: its Ctrl-C). A run stopped by anything else is a failed trial, which
    counts: a study whose every run something else stops still ends.
    """
    import optuna
    for trial, point in batch:
        run = state['runs'].get(point.id)
        if run is None or (interrupted and run['status'] == 'interrupted'):
            if run is not None:
                trial.set_user_attr('run', point.id)
            trial.set_user_attr('interrupted', True)
            study.tell(trial, state=optuna.trial.TrialState.FAIL)
            continue
        metrics = metrics_of(folder, point.id)
        objective = _flat(metrics, settings['metric']) if run['status'] in OK else None
        constraints = _constraint_values(settings, metrics) if metrics else None
        if objective is None or (settings['constraints'] and constraints is None):
            trial.set_user_attr('run', point.id)
            study.tell(trial, state=optuna.trial.TrialState.FAIL)
            continue
        trial.set_user_attr('run', point.id)
        trial.set_user_attr('constraints', constraints or [])
        study.tell(trial, objective)


def _sampler(settings, seed):
    import optuna
    if settings['sampler'] == 'tpe':
        return optuna.samplers.TPESampler(
            seed=seed, constraints_func=lambda trial: trial.user_attrs.get(
                'constraints', [1.0] * len(settings['constraints'])))
    return optuna.samplers.RandomSampler(seed=seed)


def _ran(trial):
    """Whether a trial's run ended, failed or not, so that it counts as one of the study's."""
    return (trial.state.is_finished() and 'run' in trial.user_attrs
            and not trial.user_attrs.get('interrupted'))


def feasible(trial):
    return all(value <= 0.0 for value in trial.user_attrs.get('constraints', []))


def best_trial(study):
    """Return the best complete trial that meets every constraint, or None."""
    import optuna
    trials = [trial for trial in study.trials
              if trial.state == optuna.trial.TrialState.COMPLETE and feasible(trial)]
    if not trials:
        return None
    pick = min if study.direction == optuna.study.StudyDirection.MINIMIZE else max
    return pick(trials, key=lambda trial: trial.value)


def write_trials(folder, study, settings):
    """Write ``trials.csv`` and the optimisation-history figure; return the best trial."""
    keys = list(settings['ranges'])
    constraint_names = [f'{metric} {operator} {bound:g}'
                        for metric, operator, bound in settings['constraints']]
    best = best_trial(study)
    path = os.path.join(folder, 'trials.csv')
    with open(path + '.part', 'w', newline='') as handle:
        writer = csv.writer(handle)
        writer.writerow(['trial', 'run', 'state', *keys, settings['metric'], 'feasible',
                         *constraint_names, 'best'])
        for trial in study.trials:
            constraints = trial.user_attrs.get('constraints', [])
            state = trial.state.name if _ran(trial) or trial.state.name != 'FAIL' \
                else 'INTERRUPTED'  # its run did not end: it does not count (`run_study`)
            writer.writerow([trial.number, trial.user_attrs.get('run', ''), state,
                             *(trial.params.get(key, '') for key in keys),
                             '' if trial.value is None else trial.value,
                             feasible(trial) if trial.value is not None else '',
                             *(constraints or [''] * len(constraint_names)),
                             best is not None and trial.number == best.number])
    os.replace(path + '.part', path)
    _history_figure(folder, study, settings, best)
    return best


def _history_figure(folder, study, settings, best):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    import optuna
    complete = [trial for trial in study.trials
                if trial.state == optuna.trial.TrialState.COMPLETE]
    figure, axes = plt.subplots(figsize=(6.5, 4.0))
    ok = [trial for trial in complete if feasible(trial)]
    missed = [trial for trial in complete if not feasible(trial)]
    axes.plot([t.number for t in ok], [t.value for t in ok], 'o', label='feasible trials')
    if missed:
        axes.plot([t.number for t in missed], [t.value for t in missed], 'x', color='grey',
                  label='missed a constraint')
    pick = min if settings['direction'] == 'minimize' else max
    running, line = None, []
    for trial in sorted(ok, key=lambda t: t.number):
        running = trial.value if running is None else pick(running, trial.value)
        line.append((trial.number, running))
    if line:
        axes.step(*zip(*line), where='post', label='best so far')
    axes.set_xlabel('trial')
    axes.set_ylabel(f'{settings["metric"]} ({settings["direction"]})')
    axes.grid(True, alpha=0.3)
    axes.legend(fontsize=8)
    figure.tight_layout()
    os.makedirs(os.path.join(folder, 'figures'), exist_ok=True)
    figure.savefig(os.path.join(folder, 'figures', 'optimisation_history.png'), dpi=100)
    plt.close(figure)


def write_best(folder, spec, best):
    """Write the best trial as ``best/config/experiments/best.yaml``; return its path."""
    point = Point('best', {key: best.params[key] for key in spec.keys})
    return write_files(point_files(spec, point), os.path.join(folder, 'best'))
