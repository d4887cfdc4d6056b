"""
The report of a matrix folder (`cfc_bringup.matrix`): ``report.md`` and ``figures/*.png``.

    python -m cfc_analysis.report MATRIX_FOLDER [--safety-margin M] [--animations]

Everything is computed from the run folders' bags (`analysis.read_run`), with the
formation and the vehicle parameters each run's ``config.yaml`` records (the run
folder stands alone: the source files are never read again); ``matrix.json`` says only
which run is which and how it ended. The figures are drawn by `plots`, the code
``scripts/cfc-bag plot`` and ``scripts/cfc-bag compare`` run on any bag. The seed's
claims are checked from the same data (`claims.check_claims`) and stated as PASS, FAIL,
INCONCLUSIVE, INCOMPLETE or NOT CHECKED with their numbers. A missing or unreadable
bag still gets a report: the claims that need the run are INCOMPLETE and name it.
"""

import argparse
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
import json
import math
import os
import sys

from cfc_core.checks import checked_number
from cfc_core.energy import ORIENTATION_HELD
from cfc_core.parameters import VehicleParameters
import numpy as np

from .analysis import (claim_metrics, handed_off, METRICS_VERSION, read_run, run_formation,
                       run_vehicle)
from .claims import (check_claims, corner_text, degrees_text, number_text, replicates,
                     RunResult, SAFETY_MARGIN)
from .plots import (draw_all, plot_energy, plot_energy_comparison,
                    plot_follow_angle_comparison, plot_free_length_error_comparison,
                    plot_free_length_errors, plot_positions)
from .settling import RULE

# Seed figures of positions: (trajectory, damping, shape, robots) -> figure number.
POSITION_FIGURES = {
    ('straight', False, 'wedge', 3): '6-2', ('straight', False, 'vee', 3): '6-3',
    ('straight', False, 'wedge', 5): '6-7', ('straight', False, 'vee', 5): '6-8',
    ('straight', True, 'wedge', 3): '6-4', ('straight', True, 'vee', 3): '6-5',
    ('straight', True, 'wedge', 5): '6-10', ('straight', True, 'vee', 5): '6-11',
    ('racetrack', False, 'wedge', 3): '6-13', ('racetrack', False, 'vee', 3): '6-14',
    ('racetrack', False, 'wedge', 5): '6-17', ('racetrack', False, 'vee', 5): '6-18',
    ('racetrack', True, 'wedge', 3): '6-15', ('racetrack', True, 'vee', 3): '6-16',
    ('racetrack', True, 'wedge', 5): '6-19', ('racetrack', True, 'vee', 5): '6-19 (second)',
}
# Seed figures of potential energy per trajectory: (trajectory, damping) -> number.
ENERGY_FIGURES = {('straight', False): '6-20', ('racetrack', False): '6-21',
                  ('straight', True): '6-22', ('racetrack', True): '6-23'}


@dataclass
class Report:
    """What `write_report` wrote."""

    path: str
    claims: list
    figures: list


def load_results(folder, jobs=None, handoff=None):
    """
    Read ``matrix.json`` and every run's bag; return (matrix record, [RunResult]).

    Each run's formation comes from its experiment file (written before the run, so known
    even for a run that failed), else from its run folder. A run whose bag is missing or
    cannot be read keeps its error, which the claims that need it name. The bags are read
    ``jobs`` at a time (default: one per core). A run that left what it read of its bag
    in ``handoff`` (the matrix's: `cfc_bringup.run_folder.hand_off`) is not read again.
    """
    with open(os.path.join(folder, 'matrix.json')) as handle:
        record = json.load(handle)
    if not isinstance(record, dict) or not isinstance(record.get('runs'), list):
        raise ValueError('matrix.json: not a matrix record (no list of runs)')
    for entry in record['runs']:
        if not isinstance(entry, dict) or not {'name', 'folder', 'status'} <= set(entry):
            raise ValueError('matrix.json: a run without its name, folder and status')
    jobs = jobs or os.cpu_count() or 1
    if jobs > 1 and len(record['runs']) > 1:
        with ProcessPoolExecutor(jobs) as pool:
            results = list(pool.map(_load_run, [folder] * len(record['runs']),
                                    record['runs'], [handoff] * len(record['runs'])))
    else:
        results = [_load_run(folder, entry, handoff) for entry in record['runs']]
    return record, results


def _load_run(folder, entry, handoff=None):
    result = RunResult(entry)
    bag = os.path.join(folder, entry['folder'], 'bag')
    result.formation = run_formation(bag)
    if not os.path.isfile(os.path.join(bag, 'metadata.yaml')):
        result.error = f'no complete bag: {os.path.relpath(bag, folder)}'
        return result
    try:
        result.data = (handoff and handed_off(handoff, entry['folder'])) or read_run(bag)
        result.metrics = claim_metrics(result.data, result.formation, run_vehicle(bag),
                                       _written_metrics(bag, result.data))
    except Exception as error:  # noqa: B902 (a corrupt bag raises what its reader does)
        result.data = None
        result.error = (f'bag unreadable: {os.path.relpath(bag, folder)} '
                        f'({type(error).__name__}: {error})')
    return result


def _written_metrics(bag, data):
    """
    Return the metrics the run wrote (its ``metrics.json``) if they are this bag's.

    They are when this tree's analysis wrote them (`analysis.METRICS_VERSION`), they
    count the messages of each topic as the bag does and name its vehicles; else
    (missing, unreadable, of an older tree, of another bag) None: the report computes
    them.
    """
    try:
        with open(os.path.join(os.path.dirname(bag), 'metrics.json')) as handle:
            metrics = json.load(handle)
    except (OSError, ValueError):
        return None
    if not isinstance(metrics, dict) or metrics.get('metrics_version') != METRICS_VERSION \
            or metrics.get('messages_per_topic') != data.counts \
            or metrics.get('vehicles') != data.vehicles:
        return None
    return metrics


def _ok(results):
    """Return the runs that ended normally and whose bag could be read."""
    return [r for r in results if r.usable]


def draw_figures(results, folder, jobs=None):
    """
    Draw the report's figures into ``folder``; return [(file name, caption)].

    They are drawn ``jobs`` at a time (default: one per core), each by a process forked
    from this one, which has the runs' data already (`plots.draw_all`).
    """
    os.makedirs(folder, exist_ok=True)
    ok = [run for run in _ok(results) if run.seed == 1]  # the other seeds are in the tables
    figures, draws = [], []

    def save(name, caption, draw):
        draws.append((os.path.join(folder, name), draw))
        figures.append((name, caption))

    main = {(r.entry['trajectory'], r.entry['damping'], r.entry['shape'],
             r.entry['robots']): r for r in ok if r.entry['kind'] == 'main'}
    for key, number in POSITION_FIGURES.items():
        if key in main:
            run = main[key]
            save(f'fig{_figure_stem(number)}_positions_{run.name}.png',
                 f'Seed Fig. {number}: positions over the path, {run.entry["robots"]}-robot '
                 f'{run.entry["shape"]}, {run.entry["trajectory"]}, '
                 f'{"with" if run.entry["damping"] else "without"} damping '
                 f'(`scripts/cfc-bag plot runs/{run.name}`: positions.png)',
                 lambda path, run=run: plot_positions(run.data, path, run.name))
    for (trajectory, damping), number in ENERGY_FIGURES.items():
        runs = [main[key] for key in sorted(main) if key[:2] == (trajectory, damping)]
        if runs:
            which = 'with' if damping else 'without'
            save(f'fig{number}_potential_energy_{trajectory}_'
                 f'{"damped" if damping else "undamped"}.png',
                 f'Seed Fig. {number}: potential energy (eq. 4-42) on the {trajectory} '
                 f'{which} damping' + _compare_command(runs),
                 lambda path, runs=runs, t=trajectory, w=which: plot_energy_comparison(
                     [(_label(r), r.data) for r in runs], path,
                     f'Potential energy, {t}, {w} damping'))
    prelim = sorted((r for r in ok if r.entry['kind'] == 'preliminary'),
                    key=lambda r: r.entry['test'])
    for number, tests, which in (('4-8', range(1, 5), 'without'),
                                 ('4-9', range(5, 9), 'with')):
        runs = [r for r in prelim if r.entry['test'] in tests]
        if runs:
            save(f'fig{_figure_stem(number)}_potential_energy_prelim'
                 f'{tests[0]}-{tests[-1]}.png',
                 f'Seed Fig. {number}: potential energy of the preliminary tests '
                 f'{tests[0]}-{tests[-1]} ({which} damping)' + _compare_command(runs),
                 lambda path, runs=runs, w=which: plot_energy_comparison(
                     [(_label(r), r.data) for r in runs], path,
                     f'Potential energy, preliminary tests {w} damping'))
    for number, tests, which in (('4-10', range(1, 5), 'without'),
                                 ('4-11', range(5, 9), 'with')):
        runs = [r for r in prelim if r.entry['test'] in tests]
        if runs:
            seed_label = number if number == '4-10' else '4-11 (printed as a second 4-10)'
            save(f'fig{number}_free_length_errors_prelim{tests[0]}-{tests[-1]}.png',
                 f'Seed Fig. {seed_label}: free-length errors of the preliminary tests '
                 f'{tests[0]}-{tests[-1]} ({which} damping), RMS over the edges'
                 + _compare_command(runs),
                 lambda path, runs=runs, w=which: plot_free_length_error_comparison(
                     [(_label(r), r.data) for r in runs], path,
                     f'Free-length errors, preliminary tests {w} damping'))
    racetrack = [main[key] for key in sorted(main) if key[:2] == ('racetrack', True)]
    if racetrack:
        save('finding_follow_angle_racetrack.png',
             "A finding, not a seed figure: the followers' RMS follow-angle error of the "
             'damped runs on the racetrack, its corners shaded, against the 10 deg held '
             'bound: the shape is not back within it before the next corner'
             + _compare_command(racetrack),
             lambda path: plot_follow_angle_comparison(
                 [(_label(r), r.data, r.formation) for r in racetrack], path,
                 'Follow-angle error on the racetrack, with damping', shade_corners=True))
    straight = sorted((r for r in ok if r.entry['kind'] == 'torsion'),
                      key=lambda r: r.entry['test'])
    for runs, where, stem in ((prelim, 'the racetrack', 'prelim'),
                              (straight, 'the straight line', 'prelim_straight')):
        if runs:
            save(f'extra_follow_angle_errors_{stem}.png',
                 "Not a seed figure: the followers' RMS follow-angle error in the "
                 f'preliminary tests on {where} (the torsional-spring claim)'
                 + _compare_command(runs),
                 lambda path, runs=runs, where=where: plot_follow_angle_comparison(
                     [(_label(r), r.data, r.formation) for r in runs], path,
                     f'Follow-angle error, preliminary tests, {where}'))
    constants = [r for r in ok if r.entry['kind'] == 'constants']
    for trajectory in sorted({r.entry['trajectory'] for r in constants}):
        runs = []
        for weak in (r for r in constants if r.entry['trajectory'] == trajectory):
            own = main.get((trajectory, True, 'vee', weak.entry['robots']))
            runs += ([own] if own else []) + [weak]
        save(f'extra_vee_constants_{trajectory}.png',
             "Not a seed figure: the vee with its own constants and with the wedge's, "
             f'{trajectory}, with damping: RMS free-length error' + _compare_command(runs),
             lambda path, runs=runs, t=trajectory: plot_free_length_error_comparison(
                 [(_label(r), r.data) for r in runs], path,
                 f"Vee: own constants and the wedge's, {t}"))
    for run in (r for r in ok if r.entry['kind'] == 'beyond'):
        what = ('with obstacles' if run.data.obstacles else 'with a formation change'
                if run.data.changes else 'with a stall')
        save(f'beyond_positions_{run.name}.png',
             f'Beyond the seed: positions over the path, {run.name} ({what}; obstacles in '
             f'grey) (`scripts/cfc-bag plot runs/{run.name}`: positions.png)',
             lambda path, run=run: plot_positions(run.data, path, run.name))
        save(f'beyond_potential_energy_{run.name}.png',
             f'Beyond the seed: energy of {run.name}: the springs (eq. 4-42), the torsional '
             "springs and the obstacles' repulsion; a formation change shaded "
             f'(`scripts/cfc-bag plot runs/{run.name}`: potential_energy.png)',
             lambda path, run=run: plot_energy(run.data, path, f'{run.name}: energy'))
        if run.data.changes:
            save(f'beyond_free_length_errors_{run.name}.png',
                 f'Beyond the seed: free-length errors of {run.name}, the change shaded: the '
                 "edges of both formations while it goes, the new one's after it "
                 f'(`scripts/cfc-bag plot runs/{run.name}`: free_length_errors.png)',
                 lambda path, run=run: plot_free_length_errors(
                     run.data, path, f'{run.name}: free-length errors'))
    draw_all(draws, jobs)
    return figures


def finding_lines(results):
    """Return the report's section on the shape between the racetrack's corners."""
    runs = [r for r in _ok(results) if r.entry['trajectory'] == 'racetrack'
            and r.entry['kind'] in ('main', 'preliminary', 'constants')
            and r.torsional_constant > 0.0]
    if not runs:
        return []
    held = math.degrees(ORIENTATION_HELD)
    lines = ['', '## A finding: on the racetrack the shape does not settle between corners',
             '', 'Not a claim of the seed, which says "the formations are maintained as the '
             'robots traverse the given trajectory" (ch. 6). Every corner kinks the shape '
             "(each follower's follow-angle error, RMS over the followers; `shape.corners`: "
             "where the leader turns faster than 0.05 rad/s); a corner's recovery is the "
             f'time from its end until the error is back within {held:g} deg for 2 s, '
             'before the next corner starts (`shape.corner_lag`). The held fraction is the '
             'share of the cruise from the first corner on within the bound. What it '
             'depends on (the follow distance, k_t, the cruise speed): '
             '`scripts/cfc-sweep config/sweeps/racetrack_settling.yaml`, and the README.', '',
             '| run (all seeds) | corners | peak, mean [deg] | recovered before the next | '
             'held fraction after the first corner |', '|---|---|---|---|---|']
    for base, seeds in replicates(runs).items():
        peak, recovered = corner_text(seeds)
        count = [len(run.metrics.get('corners') or []) for run in seeds]
        fractions = [run.metrics.get('held_fraction_after_corner') for run in seeds]
        fractions = [f for f in fractions if f is not None]
        lines.append(f'| {base} ({len(seeds)}) | {", ".join(map(str, count))} | {peak} | '
                     f'{recovered} | '
                     f'{number_text(float(np.mean(fractions)), 2) if fractions else "-"} |')
    return lines


def beyond_lines(results):
    """Return the report's section on the runs beyond the seed (Markdown lines)."""
    beyond = [r for r in results if r.entry.get('kind') == 'beyond']
    if not beyond:
        return []
    lines = ['', '## Beyond the seed: obstacles and formation change', '',
             'New results, not claims of the seed: its ch. 7 names obstacles that repel as '
             'the next step, and formation change while driving is what users of formation '
             'frameworks ask for first (SPEC section 9). Followers are repelled by every '
             "obstacle within the sensing range of their body (Khatib's potential field on "
             'the body clearance, capped below d_min, taken at the clearance anticipated '
             'over a lookahead at the closing speed; `cfc_core/obstacles.py`), and by the '
             "other vehicles' bodies alike (`cfc_core/vehicle_repulsion.py`); the leader "
             'keeps its planned path and stops short of what blocks it. A change morphs the '
             'desired places, free lengths and torsional references by smoothstep over its '
             'transition time (`cfc_core/formation_change.py`).', '']
    obstacles = [r for r in beyond if r.usable and r.metrics.get('obstacles')]
    if obstacles:
        lines += ['Obstacles. Least clearance: between a body and an obstacle (negative: '
                  'inside it). Passage: while the repulsion acts (its recorded energy above '
                  'zero). Recovery: from the end of the passage until the free-length error '
                  'RMS is back within the settling band about its level before the passage '
                  "(the settling rule's, limit given) and stays there for the hold time.", '']
        lines += _table_header(('run', 'obstacles', 'least clearance [m]', 'vehicle, at [s]',
                                'passage [s]', 'PE peak in passage [J]',
                                'repulsion energy peak [J]', 'recovery [s]',
                                'recovery limit [m]', 'body clearance [m]'))
        for run in obstacles:
            m = run.metrics
            passage = m.get('obstacle_passage')
            recovery = m.get('recovery_time')
            lines.append('| ' + ' | '.join([
                run.name, str(len(m['obstacles'])), number_text(m['min_obstacle_clearance'], 2),
                f'{m["min_obstacle_clearance_vehicle"]}, '
                f'{number_text(m["min_obstacle_clearance_time"], 1)}',
                '-' if not passage else f'{passage[0]:.1f}-{passage[1]:.1f}',
                number_text(m.get('potential_energy_peak_obstacles')),
                number_text(m.get('obstacle_energy_peak')),
                'not within the run' if recovery is None else number_text(recovery, 1),
                number_text(m.get('recovery_limit')),
                number_text(m.get('min_body_clearance'), 2)]) + ' |')
        lines.append('')
    changes = [r for r in beyond if r.usable and r.metrics.get('changes')]
    if changes:
        lines += ['Formation changes. Re-settled: from the end of the last change until the '
                  "free-length error RMS stays within the run's settling limit (its cruise "
                  'level, measured after the change, plus the band) for the hold time; FLE '
                  "RMS: over the new formation's edges from then to the final stop.", '']
        lines += _table_header(('run', 'change', 'from-to [s]', 're-settled after [s]',
                                'FLE RMS after [m]', 'settling limit [m]',
                                'body clearance [m]'))
        for run in changes:
            m = run.metrics
            settled = m.get('change_settling_time')
            lines.append('| ' + ' | '.join([
                run.name, ', '.join(f'to {c["formation"]}' for c in m['changes']),
                ', '.join(f'{c["start"]:.1f}-{c["end"]:.1f}' for c in m['changes']),
                'not within the run' if settled is None else number_text(settled, 1),
                number_text(m.get('free_length_error_rms_after_change')),
                number_text(m.get('settling_limit')),
                number_text(m.get('min_body_clearance'), 2)]) + ' |')
        lines.append('')
    usable = [r for r in beyond if r.usable]
    if usable:
        lines += ["Lag and the leader's waiting. Largest lag: a follower's distance behind "
                  "its desired place along the leader's heading (from the poses; - for a run "
                  'with a change). Paced: the time the leader said it drove below its profile '
                  'for its followers (`cfc_core/pacing.py`, on with `pacing`); yielding: the '
                  'time it slowed or waited for an obstacle on its path '
                  '(`cfc_core/yielding.py`). Body clearance: the least between any two '
                  'vehicles.', '']
        lines += _table_header(('run', 'largest lag [m]', 'follower, at [s]', 'paced [s]',
                                'yielding [s]', 'leader done at [s]', 'body clearance [m]'))
        for run in usable:
            m = run.metrics
            lags = m.get('follower_max_lag') or {}
            worst = max(lags, key=lambda name: lags[name]['lag']) if lags else None
            lines.append('| ' + ' | '.join([
                run.name, number_text(lags[worst]['lag'], 2) if worst else '-',
                f'{worst}, {number_text(lags[worst]["time"], 1)}' if worst else '-',
                number_text(m.get('leader_paced_time'), 1),
                number_text(m.get('leader_yield_time'), 1),
                number_text(m.get('leader_done_time'), 1),
                number_text(m.get('min_body_clearance'), 2)]) + ' |')
        lines.append('')
    missing = [r for r in beyond if not r.usable]
    if missing:
        reasons = [f'{r.name} ({r.error or r.entry["status"]})' for r in missing]
        lines += [f'Not measured: {", ".join(reasons)}.', '']
    return lines


# The report's animations: coarser than `cfc-bag animate`'s defaults, 16 of them to draw.
ANIMATION_FPS = 5.0
ANIMATION_SPEED = 8.0  # simulated seconds per second


def draw_animations(results, folder, jobs=None):
    """
    Draw one animation per main run into ``folder`` (`animation.animate`), side by side.

    Returns [(file name, run name)], in the order of the matrix.
    """
    os.makedirs(folder, exist_ok=True)
    runs = [run for run in _ok(results) if run.seed == 1 and run.entry['kind'] == 'main']
    draws = [(os.path.join(folder, f'animation_{run.name}.gif'),
              lambda path, run=run: _animate(run.data, path, run.name,
                                             run.metrics.get('body'))) for run in runs]
    draw_all(draws, jobs)  # side by side, as the figures
    return [(os.path.basename(path), run.name) for (path, _), run in zip(draws, runs)]


def _animate(data, path, title, body):
    from .animation import animate  # matplotlib's animation: only where it is drawn
    vehicle = VehicleParameters(**body) if body else None
    animate(data, path, vehicle, fps=ANIMATION_FPS, speed=ANIMATION_SPEED, title=title)


def _figure_stem(number):
    """Return a seed figure number as file names sort it: 6-2 -> 6-02, 6-19 (second) -> 6-19b."""
    chapter, rest = number.split('-', 1)
    index, _, second = rest.partition(' ')
    return f'{chapter}-{int(index):02d}{"b" if second else ""}'


def _label(run):
    entry = run.entry
    if entry['kind'] in ('preliminary', 'torsion'):
        return f'test {entry["test"]} (k_t = {run.torsional_constant:g})'
    if entry['kind'] == 'constants':
        return f'{entry["shape"]}{entry["robots"]}, wedge constants'
    return f'{entry["shape"]}{entry["robots"]}'


def _compare_command(runs):
    return (' (`scripts/cfc-bag compare ' + ' '.join(f'runs/{r.name}' for r in runs) + '`)')


def metrics_table(results):
    """Return the Markdown lines of the table of every run's metrics."""
    columns = ('run', 'kind', 'status', 'wall [s]', 'sim [s]', 'settled at [s]',
               'stop at [s]', 'PE peak [J]', 'PE mean cruise [J]', 'PE oscillation [J]',
               'FLE RMS cruise [m]', 'max orient. err. [deg]', 'body clearance [m]',
               'min sep. [m]', 'leader XTE RMS [m]')
    lines = _table_header(columns)
    for run in results:
        entry, m = run.entry, run.metrics or {}
        status = entry['status']
        if entry.get('attempts', 1) > 1:
            status += f' (attempt {entry["attempts"]})'
        cells = [entry['name'], entry['kind'], status, number_text(entry['wall_time'], 1),
                 number_text(entry['simulated_time'], 1)]
        if run.metrics is None:
            cells += [f'no data: {run.error}'] + [''] * (len(columns) - 6)
        else:
            cells += [number_text(m.get('settling_time'), 1), number_text(m.get('cruise_end'), 1),
                      number_text(m.get('potential_energy_peak')),
                      number_text(m.get('potential_energy_mean_cruise'), 4),
                      number_text(m.get('potential_energy_oscillation_cruise'), 4),
                      number_text(m.get('free_length_error_rms_cruise')),
                      degrees_text(m.get('orientation_error_max')),
                      number_text(m.get('min_body_clearance'), 2),
                      number_text(m.get('min_separation'), 2),
                      number_text(m.get('leader_cross_track_rms'))]
        lines.append('| ' + ' | '.join(cells) + ' |')
    return lines


def _table_header(columns):
    return ['| ' + ' | '.join(columns) + ' |', '|' + '---|' * len(columns)]


def render(record, results, claims, figures, animations=()):
    """Return the text of ``report.md``."""
    short = record.get('short', False)
    lines = [f'# cfc: the seed\'s experiments{" (short)" if short else ""}', '',
             f'Written by `{record.get("command", "scripts/cfc-matrix")}` on '
             f'{record.get("date", "?")}: {len(results)} runs, {record.get("jobs", "?")} '
             f'side by side on {record.get("cpu_count", "?")} cores, engine '
             f'`{record.get("engine", "ros")}`, clock '
             f'`{record.get("clock", "realtime")}`. The runs took '
             f'{number_text(record.get("runs_wall_time"), 1)} s of wall time'
             + (f'; the whole command, this report included, {record["wall_time"]:.1f} s.'
                if 'wall_time' in record else '.'), '']
    for session in record.get('resumed', []):
        lines += [f'Resumed by `{session["command"]}` on {session["date"]}: the runs that had '
                  'not ended normally were run again; the wall times above include it.', '']
    if record.get('clock_note'):
        lines += [f'Note: {record["clock_note"]}.', '']
    if short:
        lines += [f'Short mode: {len(results)} runs, one of each kind, a few simulated '
                  'seconds each (the runs beyond the seed 45 s: past their obstacles and '
                  'change). Only the claims that make sense for a few seconds are '
                  'checked; the others need the full matrix (`scripts/cfc-matrix`).', '']
    lines += ["Every number and figure below comes from the runs' bags (`runs/<run>/bag`), "
              "each run's `config.yaml` giving the formation and the vehicle parameters it "
              'used; the figures are drawn by the code of `scripts/cfc-bag '
              'plot` and `scripts/cfc-bag compare`, and the command under each figure '
              "redraws it. Run it from this folder with the repository's `scripts/` on the "
              'path.', '',
              '## Claims of the seed', '',
              f"**Settling**, one rule for every run and claim: {RULE}. Each run's settling "
              'time and window are in the metrics table below.', '',
              '**Verdicts**: PASS or FAIL when the measure, with its 95 % interval over the '
              'seeds where it compares runs, is beyond its bound one way or the other; '
              'INCONCLUSIVE when the interval contains the bound; INCOMPLETE when a run the '
              'claim needs failed or its bag cannot be read (named; the verdict on the rest '
              'is given, not taken); NOT CHECKED when the matrix holds none of the runs it '
              'needs, or in short mode. Each claim says how many runs it used of how many it '
              'needs.', '',
              '| claim | result | numbers |', '|---|---|---|']
    lines += [f'| {c.title} | **{c.verdict}** | {c.summary} |' for c in claims]
    for claim in claims:
        lines += ['', f'### {claim.title}: {claim.verdict}', '', claim.method, '']
        if claim.rows:
            lines += _table_header(claim.columns)
            lines += ['| ' + ' | '.join(str(cell) for cell in row) + ' |'
                      for row in claim.rows]
    lines += finding_lines(results)
    lines += beyond_lines(results)
    lines += ['', '## How the runs were made', '',
              '- Main runs (seed ch. 6): straight line (`config/trajectories/straight.yaml`, '
              '150 m) and racetrack (`racetrack.yaml`, 237 m) x wedge and vee x 3 and 5 '
              'robots x without and with damping; the constants of Table 5-2 (wedge) and '
              '5-3 (vee); leader cruise 2.5 m/s; the robots start in formation with small '
              'spacing errors and no heading error, from rest.',
              '- Preliminary tests 1-8 (seed ch. 4, Tables 4-1 and 4-2): the 3-robot wedge '
              "with each test's constants (`config/formations/prelim<N>.yaml`), tests 1-4 "
              'without dampers, 5-8 with. The seed does not say which trajectory they used; '
              'it blames their spikes on "rapid changes in direction of the trajectory", so '
              'they run on the racetrack (on the straight line a shape without torsional '
              'springs has nothing to turn it). Tests 2, 3, 6 and 7, the two pairs alike '
              'but for their torsional springs, run again on the straight line '
              '(`prelim<N>_straight`, not seed runs), where the torsion claim judges whether '
              'the orientation is held.',
              "- Vee with the wedge's constants (not a seed run): "
              '`config/formations/vee3_wedge_constants.yaml`, `vee5_wedge_constants.yaml`, '
              'on both trajectories with damping, for the claim that the vee needs Table '
              '5-3.',
              '- Beyond the seed (once each; no claim of the seed uses them): '
              '`config/experiments/gate_straight.yaml` (a gate narrower than the formation '
              'on the straight line), `corner_racetrack.yaml` (an obstacle outside the '
              'first corner, where the outer follower swings wide) and '
              '`wedge_to_vee_straight.yaml` (the wedge changed into the vee from 25 s over '
              "10 s), with the matrix's other settings.",
              f'- Settling, measured per run: {RULE}. Every claim that speaks of the settled '
              "cruise uses that window; the leader's final stop is in none of them.",
              '- Runs that failed (status other than completed or time limit) or whose bag '
              'cannot be read are listed in the metrics table and left out of the figures; '
              'every claim that needs one is INCOMPLETE and names it.', '',
              '## Figures', '']
    for name, caption in figures:
        lines += [f'![{name}](figures/{name})', '', caption, '']
    if animations:
        lines += ['## Animations', '',
                  f'One per main run, at {ANIMATION_SPEED:g} times real time: the bodies, the '
                  'springs coloured by their stretch (red stretched, blue compressed), the '
                  "leader's path and the time (`scripts/cfc-bag animate runs/<run>` draws "
                  'one, finer).', '']
        lines += [f'- [{run}](figures/{name})' for name, run in animations] + ['']
    else:
        lines += ['Animations of the runs: `scripts/cfc-bag animate runs/<run>` draws one; '
                  '`cfc-matrix --animations` (or `python -m cfc_analysis.report DIR '
                  '--animations`) draws one per main run with the report.', '']
    lines += ['## Metrics of every run', '',
              "Times are since the leader's start. PE: the linear-spring potential energy of "
              'eq. 4-42; cruise: the window from the settling time to the start of the final '
              'stop; PE oscillation: the RMS of the PE less its 5 s moving mean there; FLE '
              'RMS: the RMS free-length error DL - |L| over all edges and samples there; '
              'max orient. err.: '
              'the largest rotation of the shape about the leader after the start; body '
              "clearance: the least distance between two vehicles' bodies (negative: "
              'overlap); min sep.: the closest two reference points (rear-axle centres) '
              "came; leader XTE: the leader's cross-track error.",
              '']
    lines += metrics_table(results)
    retried = [(r.entry['name'], attempt) for r in results
               for attempt in r.entry.get('failed_attempts', [])]
    if retried:
        lines += ['', '## Failed attempts, run again', '',
                  f'`--retries {record.get("retries", "?")}`: these attempts failed and the run '
                  'was started again; their folders and logs are kept.', '',
                  '| run | status | exit code | message | folder |', '|---|---|---|---|---|']
        lines += [f'| {name} | {a["status"]} | {a["exit_code"]} | '
                  f'{(a["message"] or "").replace("|", "/")} | `{a["folder"]}` |'
                  for name, a in retried]
    return '\n'.join(lines) + '\n'


def write_report(folder, safety_margin=None, animations=False, handoff=None):
    """
    Write ``report.md`` and ``figures/`` of the matrix in ``folder``; return a `Report`.

    ``safety_margin`` [m]: the least body clearance of the collision claim; default the
    matrix's (``matrix.json``), else `claims.SAFETY_MARGIN`. With ``animations`` one GIF
    per main run is drawn too (`draw_animations`: more than the rest of the report's
    time); without, the report says how to draw them. ``handoff``: `load_results`'.

    Raises
    ------
    OSError
        If ``folder`` holds no ``matrix.json``.
    ValueError
        If ``matrix.json`` is not a matrix record.

    """
    record, results = load_results(folder, handoff=handoff)
    short = record.get('short', False)
    if safety_margin is None:
        safety_margin = record.get('safety_margin', SAFETY_MARGIN)
    claims = check_claims(results, short, safety_margin)
    figures = draw_figures(results, os.path.join(folder, 'figures'))
    animations = draw_animations(results, os.path.join(folder, 'figures')) \
        if animations else ()
    path = os.path.join(folder, 'report.md')
    with open(path + '.tmp', 'w') as handle:
        handle.write(render(record, results, claims, figures, animations))
    os.replace(path + '.tmp', path)
    return Report(path, claims, figures)


def main(argv=None):
    """Write the report of the matrix folder named on the command line."""
    parser = argparse.ArgumentParser(
        prog='python -m cfc_analysis.report',
        description="Write the report of a matrix folder from its runs' bags.")
    parser.add_argument('folder', help='the matrix folder (holds matrix.json)')
    parser.add_argument('--safety-margin', type=float, metavar='M',
                        help='least clearance between two bodies [m] (default: the '
                             f"matrix's, else {SAFETY_MARGIN:g})")
    parser.add_argument('--animations', action='store_true',
                        help='draw one animation per main run too (figures/animation_*.gif)')
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    folder = args.folder
    try:
        if args.safety_margin is not None:
            checked_number(args.safety_margin, '--safety-margin', 0.0)
    except ValueError as error:
        print(f'cfc-report: {error}', file=sys.stderr)
        return 2
    if not os.path.isfile(os.path.join(folder, 'matrix.json')):
        print(f'cfc-report: {folder}: not a matrix folder (no matrix.json)', file=sys.stderr)
        return 2
    try:
        report = write_report(folder, args.safety_margin, args.animations)
    except (OSError, ValueError, KeyError, TypeError) as error:
        print(f'cfc-report: {folder}: not a matrix folder ({error})', file=sys.stderr)
        return 2
    for claim in report.claims:
        print(f'{claim.verdict:12s} {claim.title}: {claim.summary}')
    print(report.path)
    return 0


if __name__ == '__main__':
    sys.exit(main())
