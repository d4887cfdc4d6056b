"""
A sweep's specification: a base experiment, the keys to vary and how, made into points.

::

    experiment: config/experiments/wedge3_straight.yaml   # relative to the spec's folder
    vary:
      cruise_speed: [2.0, 2.5]       # an experiment key (dotted for nested ones:
                                     # controller.force_gain, speed_loop.*, pacing.*)
      formation.k: [0.5, 1.0, 2.0]   # every edge's k; formation.c, formation.k_t alike;
                                     # formation.scale: every desired place (the follow
                                     # distances, the free lengths) times the value;
                                     # formation.<a>-<b>.k (.c) one edge, formation.<f>-<r>.k_t
                                     # one torsional spring, as the live parameters name them;
                                     # formation.vehicle_repulsion.<field>,
                                     # formation.obstacle_repulsion.<field>
    seeds: 1                         # initial-error seeds per point, as the matrix's
    engine: direct                   # optional: direct (default) or ros (lockstep)
    metrics: [free_length_error_rms_cruise, min_body_clearance]   # optional: the figures'

Instead of lists, ranges ``{low: 0.5, high: 2.0}`` (``log: true`` for a log scale) with
``samples: N`` at the top: N points of a Latin hypercube over every key (``sample_seed``,
default 0, makes it repeatable). Lists make the grid of every combination.

A point is one experiment: the base experiment's document with the point's values put in
(`point_files`), written as a self-contained ``config/`` tree (the experiment, its own
formation file with the constants set, the trajectory, the vehicle): so a run needs no
file of the machine that made the sweep, and ``scripts/cfc-run`` runs it again as it is.
Every value is checked by the one path every experiment goes through
(`cfc_bringup.experiment.load_experiment`, the owners' ranges), for every point before
any run starts: a bad spec is one line naming the file and field (`SpecError`).
"""

from dataclasses import dataclass, field, fields
import itertools
import os
import re
import shutil
import tempfile

from cfc_bringup.experiment import load_experiment, seeded_errors
from cfc_bringup.portable import experiment_files, write_files
from cfc_core.checks import checked_number, range_text
from cfc_core.controller import ControllerGains
from cfc_core.obstacles import RepulsionParameters
from cfc_core.pacing import PacingParameters
from cfc_core.speed_control import SpeedLoopGains
from cfc_core.yaml_io import check_keys, load_yaml
import numpy as np

SPEC_KEYS = {'experiment', 'vary', 'seeds', 'samples', 'sample_seed', 'engine', 'metrics'}
EXPERIMENT_NUMBERS = ('cruise_speed', 'time_limit', 'diagnostics_rate', 'tf_rate')
NESTED = {'controller': ControllerGains, 'speed_loop': SpeedLoopGains,
          'pacing': PacingParameters}
FORMATION_ALL = ('formation.k', 'formation.c', 'formation.k_t')
FORMATION_SCALE = 'formation.scale'  # the follow distances: every desired place scaled
MAX_SCALE = 10.0
LIVE_VIEW_KEYS = ('foxglove', 'foxglove_pace')  # a base experiment's, left out of points
REPULSIONS = ('vehicle_repulsion', 'obstacle_repulsion')
ENGINES = ('direct', 'ros')
DEFAULT_METRICS = ('free_length_error_rms_cruise', 'potential_energy_mean_cruise',
                   'settling_time', 'min_body_clearance')
MAX_POINTS = 100_000


class SpecError(ValueError):
    """A spec refused: one line naming the file and field."""


@dataclass(frozen=True)
class Point:
    """One run of a sweep: its id, the varied values, the seed."""

    id: str  # noqa: A003 (the point's id, as results.csv names it)
    values: dict = field(hash=False)  # key -> value, in the spec's order
    seed: int = 1


@dataclass(frozen=True)
class SweepSpec:
    """A checked spec: the base experiment, the keys, the points."""

    source: str
    experiment_file: str
    keys: tuple
    points: tuple
    engine: str = 'direct'
    metrics: tuple = DEFAULT_METRICS
    document: dict = field(default=None, repr=False, compare=False)  # the spec as read
    base: object = field(default=None, repr=False, compare=False)  # the base Experiment


def known_keys(formation):
    """Return every key a sweep may vary for a base experiment with ``formation``."""
    keys = list(EXPERIMENT_NUMBERS)
    for prefix, cls in NESTED.items():
        keys += [f'{prefix}.{item.name}' for item in fields(cls)]
    keys += list(FORMATION_ALL) + [FORMATION_SCALE]
    for edge in formation.edges:
        keys += [f'formation.{edge.a}-{edge.b}.k', f'formation.{edge.a}-{edge.b}.c']
    keys += [f'formation.{s.follower}-{s.reference}.k_t' for s in formation.torsional_springs]
    for group in REPULSIONS:
        keys += [f'formation.{group}.{item.name}' for item in fields(RepulsionParameters)]
    return keys


def _edge_key(key, formation):
    """Return (edge index, 'k' | 'c') for formation.<a>-<b>.k|c in either order, else None."""
    match = re.fullmatch(r'formation\.([^.]+)-([^.]+)\.(k|c)', key)
    if not match:
        return None
    a, b, kind = match.groups()
    for index, edge in enumerate(formation.edges):
        if {a, b} == {edge.a, edge.b}:
            return index, kind
    return None


def canonical_key(key, formation, where):
    """Return the key as `known_keys` names it (an edge either way round), or refuse it."""
    edge = _edge_key(key, formation)
    if edge is not None:
        index, kind = edge
        return f'formation.{formation.edges[index].a}-{formation.edges[index].b}.{kind}'
    try:
        check_keys({key: None}, set(known_keys(formation)), where)
    except ValueError as error:
        raise SpecError(str(error)) from None
    return key


def count(document, key, default, where, low=1, high=MAX_POINTS):
    """Return the integer ``document[key]`` (or ``default``) in [low, high]; or refuse it."""
    value = document.get(key, default)
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise SpecError(f'{where}: {key} must be an integer{range_text(low, high)}, '
                        f'not {value!r}')
    return value


def _number(value, where):
    try:
        return checked_number(value, where)
    except ValueError as error:
        raise SpecError(str(error)) from None


def _hypercube(ranges, samples, seed):
    """Return ``samples`` rows of a Latin hypercube over ``ranges`` ((low, high, log))."""
    rng = np.random.default_rng(seed)
    columns = []
    for low, high, log in ranges:
        u = (rng.permutation(samples) + rng.uniform(size=samples)) / samples
        if log:
            columns.append(np.exp(np.log(low) + u * (np.log(high) - np.log(low))))
        else:
            columns.append(low + u * (high - low))
    return [tuple(float(column[i]) for column in columns) for i in range(samples)]


def read_spec_document(path, allowed):
    """Return (absolute path, mapping) of a spec file whose keys are all ``allowed``."""
    path = os.path.abspath(path)
    try:
        document = load_yaml(path)
    except ValueError as error:
        raise SpecError(str(error)) from None
    if not isinstance(document, dict):
        raise SpecError(f'{path}: expected a mapping of spec keys')
    try:
        check_keys(document, allowed, path)
    except ValueError as error:
        raise SpecError(str(error)) from None
    return path, document


def base_experiment(document, path):
    """Return (experiment file, `Experiment`, engine, metrics) of a spec's common keys."""
    if not isinstance(document.get('experiment'), str):
        raise SpecError(f'{path}: experiment must name an experiment file')
    experiment_file = document['experiment']
    if not os.path.isabs(experiment_file):
        experiment_file = os.path.join(os.path.dirname(path), experiment_file)
    try:
        base = load_experiment(experiment_file)
    except ValueError as error:
        raise SpecError(f'{path}: experiment: {error}') from None
    engine = document.get('engine', 'direct')
    if engine not in ENGINES:
        raise SpecError(f'{path}: engine must be one of {", ".join(ENGINES)}, not {engine!r}')
    metrics = document.get('metrics', list(DEFAULT_METRICS))
    if not isinstance(metrics, list) or not metrics or \
            not all(isinstance(m, str) and m for m in metrics):
        raise SpecError(f'{path}: metrics must be a list of metric names, not {metrics!r}')
    return os.path.abspath(experiment_file), base, engine, tuple(metrics)


def parse_range(values, where):
    """Return (low, high, log) of a range ``{low, high, log}``; raise `SpecError`."""
    try:
        check_keys(values, {'low', 'high', 'log'}, where)
    except ValueError as error:
        raise SpecError(str(error)) from None
    if 'low' not in values or 'high' not in values:
        raise SpecError(f'{where}: a range needs low and high')
    low = _number(values['low'], f'{where}.low')
    high = _number(values['high'], f'{where}.high')
    log = values.get('log', False)
    if not isinstance(log, bool):
        raise SpecError(f'{where}.log must be true or false, not {log!r}')
    if low > high:
        raise SpecError(f'{where}: low ({low:g}) is above high ({high:g})')
    if log and low <= 0.0:
        raise SpecError(f'{where}: a log range needs low > 0, not {low:g}')
    return low, high, log


def load_spec(path):
    """Read and check a sweep spec and every point it makes; raise `SpecError`."""
    path, document = read_spec_document(path, SPEC_KEYS)
    experiment_file, base, engine, metrics = base_experiment(document, path)
    seeds = count(document, 'seeds', 1, path)

    vary = document.get('vary')
    if not isinstance(vary, dict) or not vary:
        raise SpecError(f'{path}: vary must map the keys to vary to their values')
    keys, lists, ranges = [], [], []
    for raw_key, values in vary.items():
        where = f'{path}: vary.{raw_key}'
        key = canonical_key(str(raw_key), base.formation, f'{path}: vary')
        if key in keys:
            raise SpecError(f'{where}: the same key as vary.{key}')
        keys.append(key)
        if isinstance(values, list):
            if not values:
                raise SpecError(f'{where}: an empty list')
            lists.append([_number(v, f'{where}[{i}]') for i, v in enumerate(values)])
        elif isinstance(values, dict):
            ranges.append(parse_range(values, where))
        else:
            raise SpecError(f'{where} must be a list of values or {{low, high}}, '
                            f'not {values!r}')
    if lists and ranges:
        raise SpecError(f'{path}: vary: give every key a list (a grid) or every key a range '
                        '(samples), not both')
    if ranges:
        if 'samples' not in document:
            raise SpecError(f'{path}: samples: ranges need the number of samples')
        rows = _hypercube(ranges, count(document, 'samples', 0, path),
                          count(document, 'sample_seed', 0, path, low=0))
    else:
        if 'samples' in document:
            raise SpecError(f'{path}: samples: only with ranges ({{low, high}})')
        rows = list(itertools.product(*lists))
    if len(rows) * seeds > MAX_POINTS:
        raise SpecError(f'{path}: {len(rows) * seeds} runs, more than {MAX_POINTS}')

    width = len(str(len(rows)))
    points = tuple(Point(f'p{index + 1:0{width}d}-s{seed}', dict(zip(keys, row)), seed)
                   for index, row in enumerate(rows) for seed in range(1, seeds + 1))
    spec = SweepSpec(path, experiment_file, tuple(keys), points, engine, metrics, document,
                     base)
    check_points(spec)
    return spec


def _set_formation(document, key, value):
    """Put a formation key's value into a formation document (a dict, changed in place)."""
    if key == FORMATION_SCALE:  # every place (so every free length) times the value
        scale = checked_number(value, key, 0.0, MAX_SCALE, low_open=True)
        document['positions'] = {name: [scale * float(c) for c in place]
                                 for name, place in (document.get('positions') or {}).items()}
        return
    if key in FORMATION_ALL:
        field_name = key.split('.')[1]
        entries = document.get('torsional_springs' if field_name == 'k_t' else 'edges') or []
        for entry in entries:
            entry[field_name] = value
        return
    group = key.split('.')[1]
    if group in REPULSIONS:
        document[group] = dict(document.get(group) or {}, **{key.split('.')[2]: value})
        return
    pair, kind = key[len('formation.'):].rsplit('.', 1)
    a, b = pair.split('-', 1)
    if kind == 'k_t':
        for entry in document.get('torsional_springs') or []:
            if (entry.get('follower'), entry.get('reference')) == (a, b):
                entry['k_t'] = value
        return
    for entry in document.get('edges') or []:
        if set(entry.get('vehicles') or ()) == {a, b}:
            entry[kind] = value


def point_files(spec, point):
    """
    Return {relative path: text}: the ``config/`` tree of one point's experiment.

    The base experiment made self-contained (`cfc_bringup.portable.experiment_files`),
    with the point's values in it: ``formations/<id>.yaml`` holds the formation
    constants, the experiment file the rest, the seed's initial errors and the engine;
    a live view of the base experiment (`LIVE_VIEW_KEYS`) is left out.
    """
    base = spec.base or load_experiment(spec.experiment_file)

    def edit(document, formation):
        if point.seed > 1:
            document['initial_errors'] = {name: list(offset) for name, offset in
                                          seeded_errors(base.formation, point.seed).items()}
        document['engine'] = spec.engine
        if spec.engine == 'ros':
            document['clock'] = 'lockstep'
        # No live view: the points run side by side, and would all take one port. A point
        # is watched by running it again: cfc-run <its experiment> --foxglove.
        for key in LIVE_VIEW_KEYS:
            document.pop(key, None)
        for key, value in point.values.items():
            if key.startswith('formation.'):
                _set_formation(formation, key, value)
            elif '.' in key:
                group, name = key.split('.', 1)
                current = document.get(group)
                current = {} if current in (None, True, False) else dict(current)
                document[group] = dict(current, **{name: value})
            else:
                document[key] = value

    return experiment_files(spec.experiment_file, point.id, edit, base)


def check_point(spec, point, where):
    """Load one point's experiment as a run would; raise `SpecError` prefixed ``where``."""
    top = tempfile.mkdtemp(prefix='cfc-sweep-check-')
    try:
        load_experiment(write_files(point_files(spec, point), top))
    except ValueError as error:
        raise SpecError(f'{where}: {str(error).replace(top + os.sep, "")}') from None
    finally:
        shutil.rmtree(top, ignore_errors=True)


def check_points(spec):
    """Check every point of a sweep (`check_point`); the first bad one is named."""
    for point in spec.points:
        where = f'{spec.source}: vary: ' + ', '.join(
            f'{key}={value:g}' for key, value in point.values.items())
        check_point(spec, point, where + (f' (seed {point.seed})' if point.seed > 1 else ''))
