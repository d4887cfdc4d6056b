"""
The seed's claims, checked on the runs of a matrix (`report`).

Every claim says which runs it needs, uses those it can read and names the others: a
needed run that failed or whose bag cannot be read makes the claim INCOMPLETE, never a
pass on what is left. Every "settled" measure uses the run's one cruise window
(`settling.RULE`, which the report states once, above the claims). A claim that
compares runs gives the effect in each seed (the runs alike but for their initial errors)
and its mean with the 95 % interval over the seeds (`uncertainty`), and says PASS only
when the interval is beyond the bound, FAIL when it is beyond it the other way, and
INCONCLUSIVE when the interval contains it.

Verdicts: PASS, FAIL, INCONCLUSIVE, INCOMPLETE, NOT CHECKED (short mode, or none of the
runs it needs is in the matrix).
"""

from dataclasses import dataclass, field
from functools import cached_property
import math

from cfc_core.energy import ORIENTATION_HELD
import numpy as np

from . import uncertainty
from .analysis import run_window
from .settling import detrended, SHAPE_TOLERANCE
from .shape import SIDE_MARGIN
from .uncertainty import FAIL, INCONCLUSIVE, PASS

INCOMPLETE, NOT_CHECKED = 'INCOMPLETE', 'NOT CHECKED'
SAFETY_MARGIN = 0.5  # [m] default least clearance between two bodies
LOST_TIME = 5.0  # [s] a shape lost for this long in one stretch could not be maintained
# The vehicles publish their state (odometry: pose and speed) at 100 Hz; a run recorded
# below these is degraded.
MIN_POSE_RATE = 90.0  # [Hz]
MAX_POSE_GAP = 0.1  # [s]
ENDED = ('completed', 'time limit')  # how a run that did not fail ends (run.json)


@dataclass
class RunResult:
    """One run of the matrix as the report sees it: its entry, data and metrics."""

    entry: dict
    data: object = None
    formation: object = None
    metrics: dict = None
    error: str = None

    @property
    def name(self):
        return self.entry['name']

    @property
    def usable(self):
        """Whether the run ended normally and its bag was read."""
        return self.metrics is not None and self.entry['status'] in ENDED

    @property
    def why_not(self):
        """Why the run cannot be used (None if it can)."""
        if self.usable:
            return None
        status = self.entry['status']
        if status not in ENDED:
            return status if status.startswith('not ') else f'the run {status}'
        return self.error or 'no data'

    @property
    def seed(self):
        """Return which initial errors the run started with (1: the experiments' default)."""
        return self.entry.get('seed', 1)

    @property
    def base(self):
        """Return the name of the run's seed-1 run (its own for seed 1)."""
        return self.entry.get('base') or self.name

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

    def alike_but_torsion(self):
        """Return what the run is, its torsional constants aside (for pairing runs)."""
        formation = self.formation
        return (self.entry['trajectory'], self.entry['damping'],
                tuple(formation.positions.items()),
                tuple((e.a, e.b, e.spring_constant, e.damping) for e in formation.edges),
                tuple((s.follower, s.reference) for s in formation.torsional_springs))

    @cached_property
    def window(self):
        """Return the run's cruise window, by `analysis.run_window`."""
        return run_window(self.data)


@dataclass
class Claim:
    """A claim of the seed, checked: verdict, a line of numbers, a table, the method."""

    title: str
    verdict: str
    summary: str
    method: str
    rows: list = field(default_factory=list)
    columns: tuple = ()
    used: int = 0
    needed: int = 0
    cases: list = field(default_factory=list)  # [(case, verdict)]: what agrees with the seed


def number_text(value, digits=3, scale=1.0):
    """Return ``value`` times ``scale`` with ``digits`` decimals, '-' if None or not finite."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return '-'
    return f'{value * scale:.{digits}f}'


def degrees_text(value):
    """Return an angle [rad] in degrees with one decimal, '-' if None."""
    return number_text(value, 1, 180.0 / math.pi)


def _why_not(short):
    return ('needs the full runs (short mode: a few seconds each)' if short
            else 'the runs it needs are not in this matrix')


def _checked(title, method, needed, verdict, summary, rows, columns, cases=()):
    """
    Return the Claim with the runs it needed accounted for.

    ``needed`` lists the RunResults the claim needs; any that cannot be used makes the
    verdict INCOMPLETE (the partial verdict stays in the summary) and is named.
    """
    missing = [run for run in needed if not run.usable]
    used = len(needed) - len(missing)
    summary = f'{summary}; used {used} of {len(needed)} runs'
    if missing:
        summary += (f'; INCOMPLETE (on the usable runs: {verdict}), not usable: '
                    + ', '.join(f'{run.name} ({run.why_not})' for run in missing))
        verdict = INCOMPLETE
    return Claim(title, verdict, summary, method, rows, columns, used, len(needed), list(cases))


def claim_settled_energy(results, short=False):
    """Check that on the straight line the settled energy is at most a 1 % strain's."""
    tolerance = f'{100 * SHAPE_TOLERANCE:g} %'
    method = ('For every main run on the straight line, each seed: the mean of the eq. 4-42 '
              'potential energy over the cruise window, against the energy of the same '
              f'springs with every edge stretched by {tolerance} of its desired length (sum '
              f'of k ({SHAPE_TOLERANCE:g} DL)^2 / 2; each k read back from the bag): "tends '
              'toward zero" means down to the energy of a shape held within '
              f'{tolerance}. The peak is not the scale: it is the start transient, set by '
              'the chosen initial errors. PASS for a run when its mean is below that '
              'energy; FAIL when above it or when the run never settled.')
    title = (f'Straight line: the settled potential energy is at most that of a shape held '
             f'within {tolerance}')
    needed = [r for r in results if r.entry['kind'] == 'main'
              and r.entry['trajectory'] == 'straight']
    if short or not needed:
        return Claim(title, NOT_CHECKED, _why_not(short), method)
    rows, verdicts = [], []
    for run in (r for r in needed if r.usable):
        m = run.metrics
        mean, limit = m['potential_energy_mean_cruise'], m['strain_energy']
        verdict = PASS if mean is not None and limit is not None and mean <= limit else FAIL
        verdicts.append(verdict)
        rows.append([run.name, number_text(m['settling_time'], 1), number_text(m['cruise_end'], 1),
                     number_text(mean, 5) if mean is not None else 'did not settle',
                     number_text(limit, 5), number_text(m['potential_energy_peak']), verdict])
    verdict = uncertainty.combine(verdicts)
    by_case = {}
    for run, run_verdict in zip((r for r in needed if r.usable), verdicts):
        by_case.setdefault(run.base, []).append(run_verdict)
    cases = [(case, PASS if all(v == PASS for v in found) else FAIL)
             for case, found in by_case.items()]
    summary = (f'{_cases_text(cases)}, all seeds within the bound; '
               f'{verdicts.count(PASS)} of {len(verdicts)} runs')
    return _checked(title, method, needed, verdict, summary, rows,
                    ('run', 'settled at [s]', 'stop at [s]', 'PE mean, cruise [J]',
                     f'PE at {tolerance} strain [J]', 'PE peak (start) [J]', 'verdict'), cases)


def alike_pairs(results, constant, alike):
    """
    Return (without, with) pairs of runs (seed 1) alike in all but one kind of constant.

    ``constant(run)`` is the largest constant of that kind acting in the run (0 without
    it), ``alike(run)`` what the run is with those constants aside; a pair is a run with
    0 and one with more whose ``alike`` are equal.
    """
    runs = [r for r in results if r.formation is not None and r.seed == 1]
    return [(without, other) for without in runs if constant(without) == 0.0
            for other in runs if constant(other) > 0.0 and alike(other) == alike(without)]


def torsion_pairs(results):
    """
    Return (without, with) pairs of runs (seed 1) alike in all but their torsional springs.

    Alike: the same trajectory, places, springs and dampers, and torsional springs on the
    same followers and references; ``without`` has every k_t = 0, ``with`` some k_t > 0.
    """
    return alike_pairs(results, lambda run: run.torsional_constant,
                       RunResult.alike_but_torsion)


def _ratios(pairs, key):
    """Return the per-seed ratios b / a of metric ``key`` (None where either lacks it)."""
    values = []
    for a, b in pairs:
        first, second = a.metrics.get(key), b.metrics.get(key)
        values.append(second / first if first and second is not None else None)
    return values


def _mean_of(runs, key, digits=1, scale=180.0 / math.pi):
    values = [run.metrics.get(key) for run in runs]
    values = [v for v in values if v is not None]
    return number_text(float(np.mean(values)), digits, scale) if values else '-'


def corner_text(runs):
    """Return the corners' mean peak [deg] and how many recovered, over ``runs``."""
    lags = [lag for run in runs for lag in run.metrics.get('corners') or []]
    if not lags:
        return '-', '-'
    peak = degrees_text(float(np.mean([lag['peak'] for lag in lags])))
    recovered = [lag['recovery'] for lag in lags if lag['recovery'] is not None]
    text = f'{len(recovered)} of {len(lags)}'
    if recovered:
        text += f', median {float(np.median(recovered)):.1f} s'
    return peak, text


def claim_torsion(results, short=False):
    """Check that without torsional springs the shape turns more, and with them it is held."""
    held = math.degrees(ORIENTATION_HELD)
    method = ("A follower's orientation is its follow angle referenced from the leader's "
              'heading (seed ch. 4, force modeling); its error the angle from its desired '
              "offset (its place turned by the leader's heading) to its actual offset "
              '(`cfc_core.energy.orientation_fit`, at 10 Hz from the recorded poses). The '
              "seed's claim is comparative: without the torsional spring the shape can "
              'rotate about the leader, with it the orientation is maintained. Runs are '
              'paired when they are alike in all but their torsional springs (same '
              'trajectory, places, springs and dampers; k_t = 0 against k_t > 0): '
              'preliminary tests 2 -> 3 (Table 4-1) and 6 -> 7 (Table 4-2), on the '
              'straight line and on the racetrack. In each seed, the ratio with / without '
              'of the RMS follow-angle error over the cruise window and over its last 20 s '
              '(where a drift has taken it), each as a geometric mean over the seeds with '
              'its 95 % interval: the spring reduces both when the interval is below 1. '
              '"Held" is judged on the straight line, where nothing forces the shape to '
              f'turn: the cruise RMS error with the spring within {held:g} deg over the '
              f'seeds (`cfc_core.energy.ORIENTATION_HELD`; {held:g} deg moves a follower '
              'at the 5 m follow distance 0.87 m off its place, less than a body length, '
              'so that every follower keeps its own side of its neighbours). On the '
              'racetrack every corner kinks '
              'the shape, by a lag no follower within the vehicle limits can avoid (a place '
              '5 m out moves at about 3 m/s, a follower accelerates at 0.4-0.67 m/s^2): '
              "there the corners' peak error and the time to recover within the bound "
              '(`shape.corner_lag`: back within it for 2 s before the next corner) are '
              'given as measures of their own, not as the verdict. A pair PASSES when both '
              'ratios are below 1 beyond their intervals and, on the straight line, the '
              'shape with the spring is held; FAILS when a ratio is above 1 or the shape '
              'is not held; INCONCLUSIVE otherwise.')
    title = 'k_t > 0 holds the orientation that k_t = 0 lets turn (seed ch. 4, ch. 7)'
    pairs = torsion_pairs([r for r in results
                          if r.entry['kind'] in ('preliminary', 'torsion')])
    if short or not pairs:
        return Claim(title, NOT_CHECKED, _why_not(short), method)
    groups = replicates(results)
    rows, verdicts, needed, cases = [], [], [], []
    for without, spring in pairs:
        usable, runs = _paired(without, spring, groups)
        needed += runs
        rms = uncertainty.over_runs(_ratios(usable, 'follow_angle_error_rms_cruise'))
        late = uncertainty.over_runs(_ratios(usable, 'follow_angle_error_late'))
        parts = [uncertainty.below(rms, 1.0), uncertainty.below(late, 1.0)]
        straight = spring.entry['trajectory'] == 'straight'
        held_text = '-'
        if straight:
            values = [b.metrics.get('follow_angle_error_rms_cruise') for _, b in usable]
            estimate = uncertainty.over_runs(values)
            held_text = estimate.text(1, 180.0 / math.pi)
            parts.append(FAIL if None in values else uncertainty.below(estimate,
                                                                       ORIENTATION_HELD))
        verdict = uncertainty.combine(parts)
        verdicts.append(verdict)
        cases.append((f'{without.name} -> {spring.name}', verdict))
        peak, recovered = corner_text([b for _, b in usable])
        rows.append([without.name, spring.name,
                     _mean_of([a for a, _ in usable], 'follow_angle_error_rms_cruise'),
                     _mean_of([b for _, b in usable], 'follow_angle_error_rms_cruise'),
                     rms.text(3), late.text(3), held_text, peak, recovered,
                     _mean_of([b for _, b in usable], 'held_fraction_after_corner', 2, 1.0),
                     verdict])
    verdict = uncertainty.combine(verdicts)
    summary = _cases_text(cases)
    return _checked(title, method, _unique(needed), verdict, summary, rows,
                    ('k_t = 0', 'k_t > 0', 'RMS error without [deg]', 'RMS error with [deg]',
                     'ratio with / without, cruise [95 %]', 'ratio, last 20 s [95 %]',
                     f'held: RMS with [deg, 95 %], bound {held:g}',
                     'with: corner peak, mean [deg]', 'with: corners recovered',
                     'with: held fraction after 1st corner', 'verdict'), cases)


def _cases_text(cases):
    """Return 'k of n cases agree with the seed', naming those that do not and why."""
    agree = sum(verdict == PASS for _, verdict in cases)
    text = f'{agree} of {len(cases)} cases agree with the seed'
    others = [f'{case} ({verdict})' for case, verdict in cases if verdict != PASS]
    return text + ('; not: ' + ', '.join(others) if others else '')


def replicates(results):
    """Return base name -> its runs, one per seed, in the order of their seeds."""
    groups = {}
    for run in sorted(results, key=lambda r: r.seed):
        groups.setdefault(run.base, []).append(run)
    return groups


def _paired(first, second, groups):
    """
    Return the usable [(a, b)] of ``first`` and ``second`` with the same seed, and all runs.

    All runs: those of both in every seed, and for a seed one of them lacks, a stand-in
    named after it, "not in this matrix" (so that the claim is INCOMPLETE and names it).
    """
    mine = {run.seed: run for run in groups.get(first.base, [first])}
    theirs = {run.seed: run for run in groups.get(second.base, [second])}
    seeds = sorted(set(mine) | set(theirs))
    missing = [RunResult({'name': f'{base}_seed{seed}', 'status': 'not in this matrix'})
               for seed in seeds for base, runs in ((first.base, mine), (second.base, theirs))
               if seed not in runs]
    pairs = [(mine[seed], theirs[seed]) for seed in seeds if seed in mine and seed in theirs]
    usable = [(a, b) for a, b in pairs if a.usable and b.usable]
    return usable, list(mine.values()) + list(theirs.values()) + missing


def damping_pairs(results):
    """Return (without, with) pairs of runs (seed 1) alike in all but their dampers."""
    return alike_pairs(results, lambda run: run.damping_constant, RunResult.springs)


def oscillation_ratio(without, damped):
    """
    Return the damped run's energy oscillation over the undamped one's, or None.

    Both over the window they share (the later settling to the earlier stop), the
    oscillation the RMS of the detrended energy (`settling.detrended`). None if either
    never settled or they share no window.
    """
    first, second = without.window, damped.window
    if not (first.settled and second.settled) or min(first.end, second.end) <= max(
            first.start, second.start):
        return None
    start, end = max(first.start, second.start), min(first.end, second.end)
    values = []
    for run in (without, damped):
        grid, residual = detrended(run.data.energy_t - run.data.start_time,
                                   run.data.potential_energy)
        inside = (grid >= start) & (grid <= end)
        if not inside.any():
            return None
        values.append(math.sqrt(float(np.mean(residual[inside] ** 2))))
    return values[1] / values[0] if values[0] > 0.0 else None


def claim_damping(results, short=False):
    """Check that damping lowers the potential energy's oscillation, beyond its spread."""
    method = ('Runs are paired when they are alike in all but their dampers (same '
              'trajectory, places, springs and torsional springs; one without dampers '
              'acting, one with): the 8 main pairs, the preliminary tests 1 -> 5 and 1 -> 6, '
              'and the undamped 3-robot wedge -> test 7 on each trajectory (the same '
              'springs, c = 0.4). The oscillation of a run is the RMS of its eq. 4-42 '
              "potential energy less the energy's 5 s moving mean (`settling.detrended`), "
              'over the window the pair shares (the later settling time to the earlier '
              'start of the final stop). '
              "Detrended, because the racetrack's corners deform the shape by force over "
              'several seconds, which is no oscillation and which dampers on the relative '
              'velocities are not meant to remove; the energy rather than the decay rate of '
              'the free-length error after a disturbance, because the only disturbance in '
              "these runs is the start, which overlaps the leader's acceleration. The effect "
              'of a pair is the ratio with / without in each seed (the same initial errors on '
              'both sides), and its geometric mean over the seeds with the 95 % Student t '
              'interval: PASS when the whole interval is below 1, FAIL when above, '
              'INCONCLUSIVE otherwise; the claim passes when every pair does.')
    title = "Damping lowers the potential energy's oscillation"
    pairs = damping_pairs(results)
    if short or not pairs:
        return Claim(title, NOT_CHECKED, _why_not(short), method)
    groups = replicates(results)
    rows, verdicts, needed, cases = [], [], [], []
    for without, damped in pairs:
        usable, runs = _paired(without, damped, groups)
        needed += runs
        ratios = [oscillation_ratio(a, b) for a, b in usable]
        estimate = uncertainty.over_runs(ratios)
        verdict = uncertainty.below(estimate, 1.0)
        verdicts.append(verdict)
        cases.append((f'{without.name} -> {damped.name}', verdict))
        rows.append([without.name, damped.name, ', '.join(number_text(r, 3) for r in ratios),
                     estimate.text(3), verdict])
    verdict = uncertainty.combine(verdicts)
    return _checked(title, method, _unique(needed), verdict, _cases_text(cases), rows,
                    ('without dampers', 'with dampers', 'ratio with / without, per seed',
                     'mean [95 % interval]', 'verdict'), cases)


def _unique(runs):
    return list({run.name: run for run in runs}.values())


def shape_lost(runs):
    """
    Return (verdict, reason): whether the seeds of a run lost their shape.

    A seed lost it when, after the leader's start, a follower was on the wrong side of
    the leader or no rotation fitted the followers (`shape.ShapeSeries.lost`) for
    `LOST_TIME` or longer in one stretch. PASS (lost) when every seed lost it, FAIL (kept)
    when none did, INCONCLUSIVE when some did.
    """
    times = [run.metrics.get('shape_lost_time') for run in runs]
    lost = [t is not None and t >= LOST_TIME for t in times]
    verdict = PASS if all(lost) else (FAIL if not any(lost) else INCONCLUSIVE)
    longest = max((t for t in times if t is not None), default=None)
    reason = (f'{"lost" if verdict == PASS else "kept" if verdict == FAIL else "lost in"}'
              f'{"" if verdict != INCONCLUSIVE else f" {sum(lost)} of {len(lost)} seeds"}'
              f' (longest {number_text(longest, 1)} s with a follower on the wrong side or '
              'no rotation fitting)')
    return verdict, reason


def claim_vee_constants(results, short=False):
    """Check that the vee could not maintain its shape with the wedge's constants."""
    method = ("Each vee run with the wedge's constants (Table 5-2) is compared with the vee "
              'of the same size on the same trajectory with its own constants (Table 5-3), '
              'both with damping, seed by seed. A run "could not maintain the shape" when, '
              f'for {LOST_TIME:g} s or longer in one stretch after the start, a follower was '
              "on the wrong side of the leader (its position in the leader's body frame "
              f'more than {SIDE_MARGIN:g} m across the axis from its place: a follower '
              'swept back past the leader, or across its path) or no one rotation about '
              'the leader fitted the followers (their follow-angle errors spread by more '
              'than 45 deg: a fold, `shape.FIT_MIN`). A fold is not a rotation: the vee '
              'folding back symmetrically turns its two sides opposite ways, and no angle of '
              'the shape is claimed then. '
              f'{LOST_TIME:g} s is longer than any corner takes to pass. It kept the shape '
              'when no seed lost it. A pair PASSES when every seed with the '
              "wedge's constants lost the shape and every seed with the vee's own kept "
              'it, FAILS when either is the other way in every seed, and is INCONCLUSIVE '
              'otherwise. Beside it: the ratio of the cruise free-length error RMS, '
              "wedge's / own, with its 95 % interval over the seeds (how much more the "
              'weaker constants deform the shape while it keeps its sides).')
    title = "The vee needs the stiffer constants (with the wedge's it cannot keep its shape)"
    by_name = {r.name: r for r in results}
    groups = replicates(results)
    pairs = []
    for run in results:
        if run.entry['kind'] == 'constants' and run.seed == 1:
            own_name = f'vee{run.entry["robots"]}_{run.entry["trajectory"]}_damped'
            own = by_name.get(own_name) or RunResult(
                {'name': own_name, 'status': 'not in this matrix'})
            pairs.append((own, run))
    if short or not pairs:
        return Claim(title, NOT_CHECKED, _why_not(short), method)
    rows, verdicts, needed, cases = [], [], [], []
    for own, weak in pairs:
        usable, runs = _paired(own, weak, groups)
        needed += runs
        if not usable:
            continue
        weak_lost, weak_why = shape_lost([b for _, b in usable])
        own_lost, own_why = shape_lost([a for a, _ in usable])
        own_kept = {PASS: FAIL, FAIL: PASS}.get(own_lost, INCONCLUSIVE)
        verdict = uncertainty.combine([weak_lost, own_kept])
        ratio = uncertainty.over_runs(_ratios(usable, 'free_length_error_rms_cruise'))
        verdicts.append(verdict)
        cases.append((f'{weak.entry["robots"]} robots, {weak.entry["trajectory"]}', verdict))
        rows.append([own.name, weak.name, own_why, weak_why, ratio.text(2), verdict])
    verdict = uncertainty.combine(verdicts)
    return _checked(title, method, _unique(needed), verdict, _cases_text(cases), rows,
                    ('own constants', "wedge's constants", 'own: shape', "wedge's: shape",
                     "FLE RMS wedge's / own [95 %]", 'verdict'), cases)


def claim_clearance(results, short=False, safety_margin=SAFETY_MARGIN):
    """Check that no two vehicles' bodies came closer than the safety margin in any run."""
    method = ('For every run: the smallest clearance between the bodies of any two vehicles '
              '(`cfc_core.body`: rectangles from body_overhang behind the rear axle to '
              "body_overhang ahead of the front one, body_width wide, from the run's vehicle "
              'parameters), their poses interpolated on a common 100 Hz grid over the whole '
              'recording (`analysis.min_body_clearance`); negative when they overlap. The '
              f'claim holds if it is >= the safety margin ({safety_margin:g} m; '
              '`--safety-margin`) in every run. The table also gives the closest approach of '
              'the reference points (the rear-axle centres).')
    title = f"No two vehicles' bodies closer than {safety_margin:g} m in any run"
    needed = list(results)
    if not needed:
        return Claim(title, NOT_CHECKED, 'no runs', method)
    rows, failing = [], []
    for run in (r for r in needed if r.usable):
        m = run.metrics
        gap = m['min_body_clearance']
        holds = gap is not None and gap >= safety_margin
        if not holds:
            failing.append(run.name)
        rows.append([run.name, number_text(gap, 2),
                     '-'.join(m['min_body_clearance_pair'] or []),
                     number_text(m['min_body_clearance_time'], 1),
                     number_text(m['min_separation'], 2),
                     PASS if holds else FAIL])
    gaps = [row[1] for row in rows if row[1] != '-']
    summary = f'holds in {len(rows) - len(failing)} of {len(rows)} runs'
    if gaps:
        summary += f'; least clearance {min(gaps, key=float)} m'
    if failing:
        summary += f'; not in: {", ".join(failing)}'
    return _checked(title, method, needed, FAIL if failing else PASS, summary, rows,
                    ('run', 'least body clearance [m]', 'pair', 'at [s]',
                     'closest reference points [m]', 'verdict'))


def claim_finite(results, short=False):
    """Check that every run recorded finite potential and torsional energies."""
    method = ('For every run: the bag holds /formation/energy samples and every potential '
              'and torsional energy in them is finite.')
    title = 'Every run recorded finite energies'
    return _every_run(results, title, method, lambda m: m['energies_finite'],
                      lambda m: 'finite' if m['energies_finite'] else 'NOT finite', 'energies')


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

    def holds(m):
        return (m['pose_rate_min'] is not None and m['pose_rate_min'] >= MIN_POSE_RATE
                and (m['pose_gap_max'] or 0.0) <= MAX_POSE_GAP)

    return _every_run(results, title, method, holds,
                      lambda m: f'{number_text(m["pose_rate_min"], 1)} Hz, longest gap '
                                f'{number_text(m["pose_gap_max"], 2)} s',
                      'lowest pose rate, longest gap')


def _every_run(results, title, method, holds, describe, label):
    needed = list(results)
    if not needed:
        return Claim(title, NOT_CHECKED, 'no runs', method)
    rows, failing = [], []
    for run in (r for r in needed if r.usable):
        ok = bool(holds(run.metrics))
        rows.append([run.name, describe(run.metrics), PASS if ok else FAIL])
        if not ok:
            failing.append(run.name)
    summary = f'holds in {len(rows) - len(failing)} of {len(rows)} runs'
    if failing:
        summary += f'; not in: {", ".join(failing)}'
    return _checked(title, method, needed, FAIL if failing else PASS, summary, rows,
                    ('run', label, 'verdict'))


def check_claims(results, short=False, safety_margin=SAFETY_MARGIN):
    """Return the claims, checked on ``results`` (short mode checks only the last three)."""
    # The runs beyond the seed (obstacles, formation change) are no evidence for its
    # claims (a gate squeezes the bodies together by design); the evidence of the
    # recording covers them too.
    seed = [r for r in results if r.entry.get('kind') != 'beyond']
    claims = [check(seed, short) for check in (
        claim_settled_energy, claim_torsion, claim_damping, claim_vee_constants)]
    claims.append(claim_clearance(seed, short, safety_margin))
    return claims + [claim_finite(results, short), claim_recording(results, short)]
