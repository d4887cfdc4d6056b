"""
A sweep's folder and its run loop, shared by ``cfc-sweep`` and ``cfc-tune``.

::

    DIR/sweep.json        the spec, the points (id, values, seed, files) and each run's
                          status: written after every run, so an interrupted sweep
                          resumes from it (``--resume DIR``)
    DIR/config/           every point's experiment tree (`cfc_sweep.spec.point_files`):
                          ``scripts/cfc-run DIR/config/experiments/<id>.yaml`` runs one
                          again as it is
    DIR/runs/<id>/        each a normal run folder (bag, config.yaml, metrics.json, ...)
    DIR/logs/<id>.log     each run's output
    DIR/results.csv       one row per run (`cfc_sweep.results`)
    DIR/figures/          each chosen metric against each varied key

A run that fails is recorded with its reason and the sweep goes on; ``--resume`` runs
again only the points not finished (missing, failed or interrupted).
"""

from dataclasses import asdict
import json
import os
import shutil
import threading
import time

from cfc_bringup.execution import result_of, unpack
from cfc_bringup.portable import write_files

from .results import OK, write_figures, write_results
from .spec import point_files

STATE = 'sweep.json'


def save_state(folder, state):
    """Write ``sweep.json`` whole (a crash leaves the previous one, never half of one)."""
    path = os.path.join(folder, STATE)
    with open(path + '.part', 'w') as handle:
        json.dump(state, handle, indent=1)
    os.replace(path + '.part', path)


def load_state(folder):
    """Return the ``sweep.json`` of a sweep folder; ValueError of one line if there is none."""
    path = os.path.join(folder, STATE)
    try:
        with open(path) as handle:
            state = json.load(handle)
    except OSError:
        raise ValueError(f'{folder}: not a sweep folder (no {STATE})') from None
    except ValueError:
        raise ValueError(f'{path}: not readable JSON') from None
    if not isinstance(state, dict) or not isinstance(state.get('points'), list):
        raise ValueError(f'{path}: not a sweep record')
    return state


def prepare(spec, folder, tool='cfc-sweep'):
    """Make the sweep folder of a checked spec: its config trees and ``sweep.json``."""
    os.makedirs(folder)
    points = []
    for point in spec.points:
        files = point_files(spec, point)
        write_files(files, folder)
        points.append({**asdict(point), 'files': sorted(files)})
    state = {'tool': tool, 'spec_file': spec.source, 'spec': spec.document,
             'experiment_file': spec.experiment_file, 'keys': list(spec.keys),
             'engine': spec.engine, 'metrics': list(spec.metrics), 'points': points,
             'runs': {}, 'sessions': []}
    save_state(folder, state)
    return state


def add_points(folder, state, spec, points):
    """Add ``points`` (`cfc_sweep.spec.Point`) to a prepared sweep (a tuner's trials)."""
    added = []
    for point in points:
        files = point_files(spec, point)
        write_files(files, folder)
        entry = {**asdict(point), 'files': sorted(files)}
        state['points'].append(entry)
        added.append(entry)
    save_state(folder, state)
    return added


def _files(folder, point):
    files = {}
    for relative in point['files']:
        with open(os.path.join(folder, relative)) as handle:
            files[relative] = handle.read()
    return files


def pending(state):
    """Return the points whose run has not finished (missing, failed, interrupted)."""
    return [point for point in state['points']
            if state['runs'].get(point['id'], {}).get('status') not in OK]


def run_points(folder, state, executor, points, say=print):
    """
    Run ``points`` of the sweep on ``executor``; record each as it ends.

    Returns True if every one ran to its end, False if interrupted (Ctrl-C): the runs
    that ended are recorded, the rest are left for ``--resume``.
    """
    for name in ('runs', 'logs'):
        os.makedirs(os.path.join(folder, name), exist_ok=True)
    futures = {}
    for point in points:
        run_folder = os.path.join(folder, 'runs', point['id'])
        shutil.rmtree(run_folder, ignore_errors=True)  # a failed attempt's
        futures[executor.submit(_files(folder, point), point['id'], run_folder)] = point
    executor.futures = list(futures)  # what an interrupted cluster executor cancels
    total, ended, recorded = len(futures), 0, set()
    interrupted = False
    slots = getattr(executor, 'jobs', None) or getattr(executor, 'threads', 1) or 1
    try:
        for future in executor.as_completed(list(futures)):
            ended += 1
            if total - ended == slots - 1:  # a slot is idle from now on: the figures' turn
                threading.Thread(target=_load_figures, daemon=True).start()
            _record(folder, state, futures[future], result_of(future, futures[future]['id']))
            recorded.add(future)
            _say_progress(say, state, futures[future]['id'], ended, total)
    except KeyboardInterrupt:
        interrupted = True
        executor.close(interrupted=True)
        for future, point in futures.items():
            if future.done() and not future.cancelled() and future not in recorded:
                _record(folder, state, point, result_of(future, point['id']))
        save_state(folder, state)
    return not interrupted


def _load_figures():
    """Import matplotlib (0.5-1 s) on a core the last runs leave idle, not after them."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot  # noqa: F401


def _record(folder, state, point, result):
    run_folder = os.path.join(folder, 'runs', point['id'])
    if result.archive:
        unpack(result.archive, run_folder)
    with open(os.path.join(folder, 'logs', f'{point["id"]}.log'), 'w') as handle:
        handle.write(result.log)
    state['runs'][point['id']] = {
        'status': result.status, 'exit_code': result.exit_code,
        'wall_time': result.wall_time, 'host': result.host, 'message': result.message}
    save_state(folder, state)


def _say_progress(say, state, run_id, ended, total):
    run = state['runs'][run_id]
    failed = sum(1 for entry in state['runs'].values() if entry['status'] not in OK)
    done = sum(1 for entry in state['runs'].values() if entry['status'] in OK)
    remaining = len(state['points']) - done - failed
    say(f'[{ended}/{total}] {run_id:<14} {run["status"]:<12} {run["wall_time"]:7.1f} s   '
        f'done {done}, failed {failed}, remaining {remaining}'
        + (f'   {run["message"]}' if run['status'] not in OK and run['message'] else ''))


def metrics_of(folder, run_id):
    """Return a run's ``metrics.json`` (None if it has none)."""
    try:
        with open(os.path.join(folder, 'runs', run_id, 'metrics.json')) as handle:
            return json.load(handle)
    except (OSError, ValueError):
        return None


def finish(folder, state, started, where, interrupted):
    """Write ``results.csv`` and the figures; record the session in ``sweep.json``."""
    runs = {run_id: dict(entry, metrics=metrics_of(folder, run_id))
            for run_id, entry in state['runs'].items()}
    rows = write_results(folder, state['keys'], state['points'], runs)
    figures = write_figures(folder, state['keys'], rows, state['metrics'])
    stamp = time.strftime('%Y-%m-%d %H:%M:%S', time.localtime(started))
    state['sessions'].append({'started': stamp, 'where': where,
                              'wall_time': round(time.time() - started, 1),
                              'interrupted': interrupted})
    save_state(folder, state)
    return rows, figures
