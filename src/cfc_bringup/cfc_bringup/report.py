"""
The report of a matrix folder (`cfc_bringup.matrix`): ``report.md`` and ``figures/*.png``.

    python -m cfc_bringup.report MATRIX_FOLDER

Everything is computed from the run folders' bags (`analysis.read_run`), with the
formation and settling time each run recorded in its ``config.yaml``; ``matrix.json``
says only which run is which and how it ended. The figures are drawn by `plots`, the
code ``scripts/cfc-bag plot`` and ``scripts/cfc-bag compare`` run on any bag. The
seed's claims are checked from the same data (`check_claims`) and stated as PASS, FAIL
or NOT CHECKED with their numbers.
"""

from dataclasses import dataclass, field
import json
import math
import os
import sys

import yaml

from .analysis import claim_metrics, read_run, run_formation
from .plots import (plot_energy_comparison, plot_free_length_error_comparison,
                    plot_orientation_comparison, plot_positions)

PASS, FAIL, NOT_CHECKED = 'PASS', 'FAIL', 'NOT CHECKED'
SETTLED_FRACTION = 0.01  # straight line: mean PE after settling <= 1 % of the peak
ROTATED = math.radians(90.0)  # a quarter turn: the followers left their sides
MIN_SEPARATION = 1.0  # [m]
# The vehicles publish their state (odometry: pose and speed) at 100 Hz; a run recorded
# below these is degraded.
MIN_POSE_RATE = 90.0  # [Hz]
MAX_POSE_GAP = 0.1  # [s]
ENDED = ('completed', 'time limit')  # how a run that did not fail ends (run.json)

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
class RunResult:
    """One run of the matrix as the report sees it: its entry, data and metrics."""

    entry: dict
    data: object = None
    formation: object = None
    metrics: dict = None
    error: str = None
    settle_time: float = None

    @property
    def name(self):
        return self.entry['name']

    @property
    def torsional_constant(self):
        springs = self.formation.torsional_springs if self.formation else ()
        return max((spring.constant for spring in springs), default=0.0)

    @property
    def damping_constant(self):
        """Return the largest damper constant acting in the run [N s/m] (0 without dampers)."""
        if not self.entry['damping'] or self.formation is None:
            return 0.0
        return max((edge.damping for edge in self.formation.edges), default=0.0)

    def springs(self):
        """Return what the run's springs are, dampers aside (for pairing runs)."""
        formation = self.formation
        return (self.entry['trajectory'], tuple(formation.positions.items()),
                tuple((e.a, e.b, e.spring_constant) for e in formation.edges),
                tuple((s.follower, s.reference, s.constant)
                      for s in formation.torsional_springs))


@dataclass
class Claim:
    """A claim of the seed, checked: verdict, a line of numbers, a table, the method."""

    title: str
    verdict: str
    summary: str
    method: str
    rows: list = field(default_factory=list)
    columns: tuple = ()


@dataclass
class Report:
    """What `write_report` wrote."""

    path: str
    claims: list
    figures: list


def load_results(folder):
    """Read ``matrix.json`` and every run's bag; return (matrix record, [RunResult])."""
    with open(os.path.join(folder, 'matrix.json')) as handle:
        record = json.load(handle)
    results = []
    for entry in record['runs']:
        result = RunResult(entry)
        run_folder = os.path.join(folder, entry['folder'])
        bag = os.path.join(run_folder, 'bag')
        if not os.path.isfile(os.path.join(bag, 'metadata.yaml')):
            result.error = 'no complete bag'
            results.append(result)
            continue
        try:
            result.settle_time = _settle_time(run_folder)
            result.data = read_run(bag)
            result.formation = run_formation(bag)
            result.metrics = claim_metrics(result.data, result.settle_time, result.formation)
        except (OSError, ValueError, LookupError) as error:
            result.error = f'{type(error).__name__}: {error}'
        results.append(result)
    return record, results


def _settle_time(run_folder):
    try:
        with open(os.path.join(run_folder, 'config.yaml')) as handle:
            return float(yaml.safe_load(handle)['settle_time'])
    except (OSError, KeyError, TypeError, ValueError, yaml.YAMLError):
        return 30.0


def _ok(results):
    """Return the runs that ended normally and whose bag could be read."""
    return [r for r in results if r.metrics is not None and r.entry['status'] in ENDED]


def _number(value, digits=3, scale=1.0):
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return '-'
    return f'{value * scale:.{digits}f}'


def _degrees(value):
    return _number(value, 1, 180.0 / math.pi)


def claim_settled_energy(results, short=False):
    """Check that on the straight line the mean PE after settling is <= 1 % of its peak."""
    method = ('For every main run on the straight line: the mean of the eq. 4-42 potential '
              'energy over the samples from the settling time (see below) to the start of '
              "the leader's final stop, divided by its peak before that stop; the claim "
              f'holds if that is <= {100 * SETTLED_FRACTION:g} % in every such run. The '
              "stop begins at the last instant the leader's speed (from its recorded "
              'positions, averaged over 0.5 s) is at least 95 % of its top speed '
              '(`analysis.braking_time`): the leader brakes to rest at the end of the line, '
              'a new disturbance, not part of the settled cruise. The table also gives the '
              'mean over everything after settling, the stop included, over the peak of the '
              'whole run.')
    title = 'Straight line: potential energy after settling averages <= 1 % of its peak'
    runs = [r for r in _ok(results) if r.entry['kind'] == 'main'
            and r.entry['trajectory'] == 'straight']
    if short or not runs:
        return Claim(title, NOT_CHECKED, _why_not(short), method)
    rows, worst = [], None
    for run in runs:
        m = run.metrics
        fraction = m['potential_energy_cruise_fraction']
        rows.append([run.name, _number(m['potential_energy_peak_before_braking']),
                     _number(m['potential_energy_mean_cruising'], 4),
                     _number(fraction, 2, 100.0), _number(m['settle_time'], 0),
                     _number(m['braking_time'], 1),
                     _number(m['potential_energy_settled_fraction'], 2, 100.0)])
        fraction = math.inf if fraction is None else fraction
        if worst is None or fraction > worst[0]:
            worst = (fraction, run.name)
    verdict = PASS if worst[0] <= SETTLED_FRACTION else FAIL
    summary = (f'largest mean/peak {_number(worst[0], 2, 100.0)} % ({worst[1]}), limit '
               f'{100 * SETTLED_FRACTION:g} %, {len(runs)} runs')
    return Claim(title, verdict, summary, method, rows,
                 ('run', 'PE peak before the stop [J]', 'PE mean, settled cruise [J]',
                  'mean / peak [%]', 'from [s]', 'to [s]',
                  'mean / peak with the stop [%]'))


def claim_torsion(results, short=False):
    """Check that the shape rotates with k_t = 0 and stays bounded with k_t > 0."""
    method = ('For every preliminary test (Tables 4-1, 4-2; the 3-robot wedge): the '
              'orientation error is the rotation about the leader that best maps the '
              "desired offsets of the followers, turned by the leader's heading, onto "
              'their actual offsets (least squares, `cfc_core.energy.orientation_error`'
              '), evaluated at 10 Hz from the recorded poses and unwrapped; its largest '
              'magnitude after the leader starts is compared with a quarter turn '
              f'({math.degrees(ROTATED):g} deg: the followers have left their sides of '
              'the leader). The claim holds if every test with k_t = 0 reaches a quarter '
              'turn (the shape rotated) and every test with k_t > 0 stays below it.')
    title = 'k_t = 0: the shape rotates about the leader; k_t > 0: its orientation stays bounded'
    runs = [r for r in _ok(results) if r.entry['kind'] == 'preliminary'
            and r.formation is not None]
    free = [r for r in runs if r.torsional_constant == 0.0]
    held = [r for r in runs if r.torsional_constant > 0.0]
    if short or not free or not held:
        return Claim(title, NOT_CHECKED, _why_not(short), method)
    rows = [[run.name, f'{run.torsional_constant:g}',
             _degrees(run.metrics['orientation_error_max']),
             _degrees(run.metrics['orientation_error_final']),
             _degrees(run.metrics['orientation_error_drift'])] for run in runs]

    def largest(group):
        return [run.metrics['orientation_error_max'] or 0.0 for run in group]

    verdict = PASS if min(largest(free)) >= ROTATED and max(largest(held)) < ROTATED else FAIL
    summary = (f'k_t = 0: largest |error| {_degrees(min(largest(free)))} .. '
               f'{_degrees(max(largest(free)))} deg ({len(free)} tests); k_t > 0: '
               f'{_degrees(min(largest(held)))} .. {_degrees(max(largest(held)))} deg '
               f'({len(held)} tests); quarter turn {math.degrees(ROTATED):g} deg')
    return Claim(title, verdict, summary, method, rows,
                 ('test', 'k_t [N m/rad]', 'largest abs. orientation error [deg]',
                  'final [deg]', 'growth: mean abs. error, last 20 s - first 20 s [deg]'))


def damping_pairs(results):
    """Return (without, with) pairs of runs alike in all but their dampers."""
    runs = [r for r in _ok(results) if r.formation is not None]
    pairs = []
    for without in runs:
        if without.damping_constant > 0.0:
            continue
        for damped in runs:
            if damped.damping_constant > 0.0 and damped.springs() == without.springs():
                pairs.append((without, damped))
    return pairs


def claim_damping(results, short=False):
    """Check that damping lowers the potential energy's oscillation."""
    method = ('The oscillation of a run is the standard deviation of its eq. 4-42 potential '
              'energy over the samples after settling (see below). Runs '
              'are paired when they are alike in all but their dampers (same trajectory, '
              'places, springs and torsional springs; one without dampers acting, one with): '
              'the 8 main pairs, the preliminary tests 1 -> 5 and 1 -> 6, and the '
              'undamped 3-robot wedge on the racetrack -> test 7 (the same springs, c = '
              '0.4). The claim holds if the oscillation is lower with damping in every pair.')
    title = "Damping lowers the potential energy's oscillation"
    pairs = damping_pairs(results)
    if short or not pairs:
        return Claim(title, NOT_CHECKED, _why_not(short), method)
    rows, lower = [], 0
    for without, damped in pairs:
        a = without.metrics['potential_energy_std_after_settling']
        b = damped.metrics['potential_energy_std_after_settling']
        better = a is not None and b is not None and b < a
        lower += better
        rows.append([without.name, damped.name, _number(a, 4), _number(b, 4),
                     _number(None if not a or b is None else b / a, 2),
                     'yes' if better else 'no'])
    verdict = PASS if lower == len(pairs) else FAIL
    summary = f'lower with damping in {lower} of {len(pairs)} pairs'
    return Claim(title, verdict, summary, method, rows,
                 ('without dampers', 'with dampers', 'PE std without [J]', 'PE std with [J]',
                  'ratio', 'lower'))


def claim_vee_constants(results, short=False):
    """Check that the vee needs its stiffer constants: with the wedge's it does worse."""
    method = ("Each vee run with the wedge's constants (Table 5-2) is compared with the vee "
              'of the same size on the same trajectory with its own constants (Table 5-3), '
              'both with damping. Worse means a larger RMS free-length error DL - |L| over '
              'all edges and samples after settling (a measure of the shape that does not '
              'depend on the spring constants, unlike the energy). The claim holds if the '
              "wedge's constants do worse in every pair.")
    title = "The vee needs the stiffer constants (with the wedge's it does worse)"
    ok = {r.name: r for r in _ok(results)}
    pairs = []
    for run in ok.values():
        if run.entry['kind'] == 'constants':
            own = f'vee{run.entry["robots"]}_{run.entry["trajectory"]}_damped'
            if own in ok:
                pairs.append((ok[own], run))
    if short or not pairs:
        return Claim(title, NOT_CHECKED, _why_not(short), method)
    rows, worse = [], 0
    for own, weak in pairs:
        a = own.metrics['free_length_error_rms_after_settling']
        b = weak.metrics['free_length_error_rms_after_settling']
        is_worse = a is not None and b is not None and b > a
        worse += is_worse
        rows.append([own.name, weak.name, _number(a), _number(b),
                     _degrees(own.metrics['orientation_error_max']),
                     _degrees(weak.metrics['orientation_error_max']),
                     'yes' if is_worse else 'no'])
    verdict = PASS if worse == len(pairs) else FAIL
    summary = f"worse with the wedge's constants in {worse} of {len(pairs)} pairs"
    return Claim(title, verdict, summary, method, rows,
                 ('own constants', "wedge's constants", 'FLE RMS own [m]',
                  "FLE RMS wedge's [m]", 'largest abs. orientation error own [deg]',
                  "largest abs. orientation error wedge's [deg]", 'worse'))


def claim_separation(results, short=False):
    """Check that no two vehicles came closer than 1 m in any run."""
    method = ('For every run: the smallest distance between the reference points of any two '
              'vehicles, their poses interpolated on a common 100 Hz grid over the whole '
              f'recording (`analysis.min_separation`); the claim holds if it is >= '
              f'{MIN_SEPARATION:g} m in every run.')
    title = f'No two vehicles closer than {MIN_SEPARATION:g} m in any run'
    return _every_run(results, title, method, 'min_separation',
                      lambda value: value is not None and value >= MIN_SEPARATION,
                      lambda run: f'{_number(run.metrics["min_separation"], 2)} m '
                                  f'({"-".join(run.metrics["min_separation_pair"] or [])})',
                      'closest approach', min)


def claim_finite(results, short=False):
    """Check that every run recorded finite potential and torsional energies."""
    method = ('For every run: the bag holds /formation/energy samples and every potential '
              'and torsional energy in them is finite.')
    title = 'Every run recorded finite energies'
    return _every_run(results, title, method, 'energies_finite', bool,
                      lambda run: 'finite' if run.metrics['energies_finite'] else 'NOT finite',
                      'energies', None)


def claim_recording(results, short=False):
    """Check that every run's poses were recorded at close to their 100 Hz."""
    method = ('Not a claim of the seed but of the evidence: the claims above are only as good '
              "as the recording. For every run and vehicle, from the leader's start to the "
              'end: the number of recorded poses over that time, and the longest time '
              'between two consecutive poses (`analysis.pose_recording`; a pose is a '
              "vehicle's odometry message, its one state message per step). The vehicles "
              f'publish at 100 Hz; the check holds if every vehicle has >= {MIN_POSE_RATE:g} '
              f'Hz and no gap over {MAX_POSE_GAP:g} s. A run in real time on a machine too '
              'loaded to keep up (`--clock realtime` with several runs side by side, or '
              'other work on the machine) fails it; lockstep runs cannot.')
    title = (f'Evidence: every run recorded its poses at >= {MIN_POSE_RATE:g} Hz, no gap over '
             f'{MAX_POSE_GAP:g} s')
    claim = _every_run(
        results, title, method, 'pose_rate_min',
        lambda rate: rate is not None and rate >= MIN_POSE_RATE,
        lambda run: f'{_number(run.metrics["pose_rate_min"], 1)} Hz, longest gap '
                    f'{_number(run.metrics["pose_gap_max"], 2)} s',
        'lowest pose rate, longest gap', None)
    gaps = [r.name for r in _ok(results) if (r.metrics['pose_gap_max'] or 0.0) > MAX_POSE_GAP
            and (r.metrics['pose_rate_min'] or 0.0) >= MIN_POSE_RATE]
    if gaps:
        claim.verdict = FAIL
        claim.summary += f'; gaps over {MAX_POSE_GAP:g} s in: {", ".join(gaps)}'
    return claim


def _every_run(results, title, method, key, holds, describe, label, pick):
    usable = _ok(results)
    if not usable:
        return Claim(title, NOT_CHECKED, 'no run ended normally', method)
    rows, failing = [], []
    for run in results:
        if run not in usable:
            rows.append([run.name, f'not counted: the run {run.entry["status"]}'
                         + (f' ({run.error})' if run.error else '')])
            continue
        rows.append([run.name, describe(run)])
        if not holds(run.metrics[key]):
            failing.append(run.name)
    verdict = FAIL if failing else PASS
    summary = f'holds in {len(usable) - len(failing)} of {len(usable)} runs'
    values = [r.metrics[key] for r in usable if r.metrics[key] is not None]
    if pick and values:
        summary += f'; smallest {_number(pick(values), 2)} m'
    if failing:
        summary += f'; not in: {", ".join(failing)}'
    if len(usable) < len(results):
        summary += f'; {len(results) - len(usable)} failed run(s) not counted'
    return Claim(title, verdict, summary, method, rows, ('run', label))


def _why_not(short):
    return ('needs the full runs (short mode: a few seconds each)' if short
            else 'the runs it needs are not in this matrix')


def check_claims(results, short=False):
    """Return the claims, checked on ``results`` (short mode checks only the last three)."""
    return [check(results, short) for check in (
        claim_settled_energy, claim_torsion, claim_damping, claim_vee_constants,
        claim_separation, claim_finite, claim_recording)]


def draw_figures(results, folder):
    """Draw the report's figures into ``folder``; return [(file name, caption)]."""
    os.makedirs(folder, exist_ok=True)
    ok = _ok(results)
    figures = []

    def save(name, caption, draw):
        draw(os.path.join(folder, name))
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
    if prelim:
        save('extra_orientation_errors_prelim.png',
             'Not a seed figure: the orientation error of the shape about the leader in '
             'every preliminary test (the torsional-spring claim)'
             + _compare_command(prelim),
             lambda path: plot_orientation_comparison(
                 [(_label(r), r.data, r.formation) for r in prelim], path,
                 'Orientation error, preliminary tests'))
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
    return figures


def _figure_stem(number):
    """Return a seed figure number as file names sort it: 6-2 -> 6-02, 6-19 (second) -> 6-19b."""
    chapter, rest = number.split('-', 1)
    index, _, second = rest.partition(' ')
    return f'{chapter}-{int(index):02d}{"b" if second else ""}'


def _label(run):
    entry = run.entry
    if entry['kind'] == 'preliminary':
        return f'test {entry["test"]} (k_t = {run.torsional_constant:g})'
    if entry['kind'] == 'constants':
        return f'{entry["shape"]}{entry["robots"]}, wedge constants'
    return f'{entry["shape"]}{entry["robots"]}'


def _compare_command(runs):
    return (' (`scripts/cfc-bag compare ' + ' '.join(f'runs/{r.name}' for r in runs) + '`)')


def metrics_table(results):
    """Return the Markdown lines of the table of every run's metrics."""
    columns = ('run', 'kind', 'status', 'wall [s]', 'sim [s]', 'PE peak [J]',
               'PE mean settled [J]', 'mean/peak [%]', 'PE std settled [J]',
               'FLE RMS settled [m]', 'max orient. err. [deg]', 'min sep. [m]',
               'leader XTE RMS [m]')
    lines = _table_header(columns)
    for run in results:
        entry, m = run.entry, run.metrics or {}
        status = entry['status']
        if entry.get('attempts', 1) > 1:
            status += f' (attempt {entry["attempts"]})'
        cells = [entry['name'], entry['kind'], status, _number(entry['wall_time'], 1),
                 _number(entry['simulated_time'], 1)]
        if run.metrics is None:
            cells += [f'no data: {run.error}'] + [''] * (len(columns) - 6)
        else:
            cells += [_number(m.get('potential_energy_peak')),
                      _number(m.get('potential_energy_mean_after_settling'), 4),
                      _number(m.get('potential_energy_settled_fraction'), 2, 100.0),
                      _number(m.get('potential_energy_std_after_settling'), 4),
                      _number(m.get('free_length_error_rms_after_settling')),
                      _degrees(m.get('orientation_error_max')),
                      _number(m.get('min_separation'), 2),
                      _number(m.get('leader_cross_track_rms'))]
        lines.append('| ' + ' | '.join(cells) + ' |')
    return lines


def _table_header(columns):
    return ['| ' + ' | '.join(columns) + ' |', '|' + '---|' * len(columns)]


def render(record, results, claims, figures):
    """Return the text of ``report.md``."""
    short = record.get('short', False)
    settle = ', '.join(sorted({f'{r.settle_time:g}' for r in results if r.settle_time}))
    lines = [f'# cfc: the seed\'s experiments{" (short)" if short else ""}', '',
             f'Written by `{record.get("command", "scripts/cfc-matrix")}` on '
             f'{record.get("date", "?")}: {len(results)} runs, {record.get("jobs", "?")} '
             f'side by side on {record.get("cpu_count", "?")} cores, engine '
             f'`{record.get("engine", "ros")}`, clock '
             f'`{record.get("clock", "realtime")}`. The runs took '
             f'{_number(record.get("runs_wall_time"), 1)} s of wall time'
             + (f'; the whole command, this report included, {record["wall_time"]:.1f} s.'
                if 'wall_time' in record else '.'), '']
    for session in record.get('resumed', []):
        lines += [f'Resumed by `{session["command"]}` on {session["date"]}: the runs that had '
                  'not ended normally were run again; the wall times above include it.', '']
    if record.get('clock_note'):
        lines += [f'Note: {record["clock_note"]}.', '']
    if short:
        lines += [f'Short mode: {len(results)} runs, one of each kind, a few simulated '
                  'seconds each. Only the claims that make sense for a few seconds are '
                  'checked; the others need the full matrix (`scripts/cfc-matrix`).', '']
    lines += ["Every number and figure below comes from the runs' bags (`runs/<run>/bag`), "
              "the runs' `config.yaml` giving the formation and the settling time; the "
              'figures are drawn by the code of `scripts/cfc-bag plot` and '
              '`scripts/cfc-bag compare`, and the command under each figure redraws it. '
              "Run it from this folder with the repository's `scripts/` on the path.", '',
              '## Claims of the seed', '',
              '| claim | result | numbers |', '|---|---|---|']
    lines += [f'| {c.title} | **{c.verdict}** | {c.summary} |' for c in claims]
    for claim in claims:
        lines += ['', f'### {claim.title}: {claim.verdict}', '', claim.method, '']
        if claim.rows:
            lines += _table_header(claim.columns)
            lines += ['| ' + ' | '.join(str(cell) for cell in row) + ' |'
                      for row in claim.rows]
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
              'springs has nothing to turn it).',
              "- Vee with the wedge's constants (not a seed run): "
              '`config/formations/vee3_wedge_constants.yaml`, `vee5_wedge_constants.yaml`, '
              'on both trajectories with damping, for the claim that the vee needs Table '
              '5-3.',
              f'- "After settling" is from {settle} s after the leader starts to the end of '
              "the recording (which includes the leader's stop): each run's `settle_time`.",
              '- Runs that failed (status other than completed or time limit) are listed '
              'in the metrics table and left out of the claims and figures.', '',
              '## Figures', '']
    for name, caption in figures:
        lines += [f'![{name}](figures/{name})', '', caption, '']
    lines += ['## Metrics of every run', '',
              'PE: the linear-spring potential energy of eq. 4-42; settled: from the settling '
              "time after the leader's start; PE std: its standard deviation there; FLE RMS: "
              'the RMS free-length error DL - |L| over all edges and samples there; '
              'max orient. err.: '
              'the largest rotation of the shape about the leader after the start; min sep.: '
              "the closest two vehicles came; leader XTE: the leader's cross-track error.",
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


def write_report(folder):
    """
    Write ``report.md`` and ``figures/`` of the matrix in ``folder``; return a `Report`.

    Raises
    ------
    OSError
        If ``folder`` holds no ``matrix.json``.

    """
    record, results = load_results(folder)
    short = record.get('short', False)
    claims = check_claims(results, short)
    figures = draw_figures(results, os.path.join(folder, 'figures'))
    path = os.path.join(folder, 'report.md')
    with open(path, 'w') as handle:
        handle.write(render(record, results, claims, figures))
    return Report(path, claims, figures)


def main(argv=None):
    """Write the report of the matrix folder named on the command line."""
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1 or argv[0].startswith('-'):
        print('usage: python -m cfc_bringup.report MATRIX_FOLDER', file=sys.stderr)
        return 2
    folder = argv[0]
    if not os.path.isfile(os.path.join(folder, 'matrix.json')):
        print(f'cfc-report: {folder}: not a matrix folder (no matrix.json)', file=sys.stderr)
        return 2
    try:
        report = write_report(folder)
    except (OSError, ValueError, KeyError) as error:
        print(f'cfc-report: {folder}: {error}', file=sys.stderr)
        return 2
    for claim in report.claims:
        print(f'{claim.verdict:11s} {claim.title}: {claim.summary}')
    print(report.path)
    return 0


if __name__ == '__main__':
    sys.exit(main())
