"""
Scaling benchmark: N robots, three process layouts, real time and lockstep; the direct engine.

    scripts/benchmark-scaling [--robots 3 5 10 20] [--layouts node robot single]
                              [--clocks realtime lockstep] [--direct-robots 5 20 50 100]
                              [--seconds 20] [--output DIR] [--json FILE]

Each case is a real recorded run through `cfc_bringup.runner` (the wedge of N robots from
`cfc_core.formation.generate_formation` on the racetrack, for ``--seconds`` of
simulated time). From its ``run.json`` and its bag alone it measures:

- ``rate``: real time: the vehicles' mean rate of published steps [Hz] (100 is full
  rate); lockstep: simulated seconds per wall second, from the ``/clock`` messages;
- ``late``: real time: the fraction of 10 ms steps of the run (from the leader's start,
  `analysis.read_run`, for the case's simulated seconds) whose odometry was published
  more than one step (10 ms) after the step's instant, or not at all (a late tick integrates
  several steps and publishes once);
- ``CPU``: per process, mean and max [% of one core], and the total, from /proc;
- ``latency``: state->command, the source timestamp of a follower's command minus that
  of its own odometry of the same stamp, p50 and p99 [ms];
- ``complete``: the recorder's lowest completeness over the topics (DDS sequence
  numbers);
- ``memory``: the largest resident memory of one process, and the sum [MiB].

The direct engine (``--direct-robots``, layout ``direct``: every core in one process,
full recording) gives ``rate`` as simulated seconds per wall second of its stepping and
writing (``run.json`` ``speed``), and ``memory`` as its peak resident memory.
``--robots 0`` or ``--direct-robots 0`` leaves that part out.

Prints a Markdown table, then each target of issues 13 and 14 that the cases measured,
met or not and by how much. Not part
of the test suite: the default grid takes about half an hour on 2 cores.
"""

import argparse
import json
import os
import platform
import struct
import subprocess
import sys
import tempfile
import time

from cfc_analysis.analysis import read_run
from cfc_bringup.paths import project_root
from cfc_core.formation import generate_formation
import numpy as np
import yaml

TOP = project_root()
CONFIG = os.path.join(TOP, 'config')
STEP_NS = 10_000_000


def header_stamp(data):
    """Return the stamp [ns] of a serialized message that starts with a Header or a Time."""
    order = '<' if data[1] & 1 else '>'
    sec, nanosec = struct.unpack_from(order + 'iI', data, 4)
    return sec * 1_000_000_000 + nanosec


def late_fraction(stamps, publish_times, step_ns=STEP_NS):
    """
    Return (late fraction, published steps per nominal step) of one vehicle's poses.

    A step is late when its pose was published more than one step after its instant,
    or never (merged into a catch-up). ``stamps`` and ``publish_times`` are [ns].
    """
    stamps = np.asarray(stamps, dtype=np.int64)
    publish_times = np.asarray(publish_times, dtype=np.int64)
    if len(stamps) < 2:
        return float('nan'), float('nan')
    nominal = int(round((stamps.max() - stamps.min()) / step_ns)) + 1
    on_time = int(np.count_nonzero(publish_times - stamps <= step_ns))
    return 1.0 - on_time / nominal, len(stamps) / nominal


def cpu_percent(samples):
    """Return the mean CPU [% of a core] over [[t, cpu s], ...], skipping the first one."""
    if len(samples) < 3:
        return float('nan')
    (t0, c0), (t1, c1) = samples[1], samples[-1]
    return 100.0 * (c1 - c0) / (t1 - t0) if t1 > t0 else float('nan')


def measure(run):
    """Return the figures of one finished run folder (see the module docstring)."""
    from mcap.reader import make_reader
    record = json.load(open(os.path.join(run, 'run.json')))
    config = yaml.safe_load(open(os.path.join(run, 'config.yaml')))
    followers = set()
    odom, commands, clock = {}, {}, []
    with open(os.path.join(run, 'bag', 'bag_0.mcap'), 'rb') as handle:
        for _, channel, message in make_reader(handle).iter_messages():
            parts = channel.topic.strip('/').split('/')
            if channel.topic == '/clock':
                clock.append((header_stamp(message.data), message.publish_time))
            elif len(parts) == 2 and parts[1] in ('odom', 'command'):
                table = {'odom': odom, 'command': commands}[parts[1]]
                table.setdefault(parts[0], []).append(
                    (header_stamp(message.data), message.publish_time))
            elif len(parts) == 2 and parts[1] == 'formation_force':
                followers.add(parts[0])
    result = {'status': record['status'], 'wall_time': record['wall_time'],
              'simulated_time': record['simulated_time']}
    if record.get('engine') == 'direct':
        peak = (record.get('peak_memory_kib') or 0) / 1024.0 or None
        result.update(rate=record.get('speed'), late=None, latency_p50=None,
                      latency_p99=None, cpu_mean=None, cpu_max=None, cpu_total=None,
                      processes=1, memory_max=peak, memory_total=peak, completeness=None,
                      vehicles=len(odom), layout='direct', clock='lockstep')
        return result
    if record.get('clock') == 'lockstep' and len(clock) > 1:
        clock = np.array(clock, dtype=np.int64)
        result['rate'] = float((clock[-1, 0] - clock[0, 0]) / (clock[-1, 1] - clock[0, 1]))
        result['late'] = None
    else:
        start = int(read_run(os.path.join(run, 'bag')).start_time * 1e9)
        window = (start, start + int(round(config['time_limit'] * 1e9)))
        lates, rates, whole = [], [], []
        for series in odom.values():
            series = np.array(series, dtype=np.int64)
            whole.append(late_fraction(series[:, 0], series[:, 1])[0])
            series = series[(series[:, 0] >= window[0]) & (series[:, 0] <= window[1])]
            late, published = late_fraction(series[:, 0], series[:, 1])
            lates.append(late)
            rates.append(100.0 * published)
        result['late'] = float(np.mean(lates)) if lates else None
        # The same over the whole recording: the start-up (the nodes discovering each
        # other while the vehicles already step) and the stop merge more steps.
        result['late_recording'] = float(np.mean(whole)) if whole else None
        result['rate'] = float(np.mean(rates)) if rates else None
    latencies = []
    for name in followers:
        sent = dict(odom.get(name, []))
        latencies += [(published - sent[stamp]) * 1e-6
                      for stamp, published in commands.get(name, []) if stamp in sent]
    result['latency_p50'] = float(np.percentile(latencies, 50)) if latencies else None
    result['latency_p99'] = float(np.percentile(latencies, 99)) if latencies else None
    cpus = {name: cpu_percent(samples) for name, samples in record.get('cpu', {}).items()}
    values = [v for v in cpus.values() if np.isfinite(v)]
    result['cpu_mean'] = float(np.mean(values)) if values else None
    result['cpu_max'] = float(np.max(values)) if values else None
    result['cpu_total'] = float(np.sum(values)) if values else None
    result['processes'] = len(record['nodes'])
    peaks = [max(rss for _, rss in samples) / 1024.0
             for samples in record.get('memory', {}).values() if samples]
    result['memory_max'] = max(peaks) if peaks else None
    result['memory_total'] = sum(peaks) if peaks else None
    info = yaml.safe_load(open(os.path.join(run, 'bag', 'metadata.yaml')))
    custom = (info['rosbag2_bagfile_information'].get('custom_data') or {}).get(
        'cfc_recorder_completeness')
    completeness = json.loads(custom) if custom else {}
    result['completeness'] = min((v['completeness'] for v in completeness.values()),
                                 default=None)
    result['vehicles'] = len(odom)
    result['layout'] = config.get('layout', 'node')
    result['clock'] = config.get('clock', 'realtime')
    return result


def run_case(folder, robots, layout, clock, seconds, output):
    """Run one case through cfc-run; return its run folder and exit code."""
    formation = generate_formation('wedge', robots)
    formation_file = os.path.join(folder, f'wedge{robots}.yaml')
    with open(formation_file, 'w') as handle:
        yaml.safe_dump(formation, handle, sort_keys=False)
    experiments = os.path.join(folder, 'config', 'experiments')
    os.makedirs(experiments, exist_ok=True)
    name = f'wedge{robots}-{layout}-{clock}'
    experiment = os.path.join(experiments, f'{name}.yaml')
    run = os.path.join(output, name)
    settings = ({'engine': 'direct'} if layout == 'direct'
                else {'clock': clock, 'layout': layout})
    with open(experiment, 'w') as handle:
        yaml.safe_dump({'name': name, 'formation': formation_file,
                        'trajectory': os.path.join(CONFIG, 'trajectories', 'racetrack.yaml'),
                        'vehicle': os.path.join(CONFIG, 'vehicle.yaml'),
                        'time_limit': seconds, 'output': run, **settings}, handle)
    code = subprocess.call([sys.executable, '-m', 'cfc_bringup.run_main', experiment,
                            '--overwrite', '--no-progress'],
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return run, code


def _cell(value, pattern):
    return '-' if value is None or not np.isfinite(value) else pattern.format(value)


def table(results):
    """Return the results as a Markdown table."""
    lines = ['| N | layout | clock | processes | rate | late steps (run / whole recording) '
             '| CPU mean / max / total [% core] | state->command p50 / p99 [ms] | recorder '
             'completeness | memory max / total [MiB] | status |',
             '|---|---|---|---|---|---|---|---|---|---|---|']
    for r in results:
        # three significant digits: 1000 robots run at a hundredth of real time
        rate = (_cell(r['rate'], '{:.3g}x') if r['clock'] == 'lockstep'
                else _cell(r['rate'], '{:.1f} Hz'))
        late = _cell(None if r['late'] is None else 100 * r['late'], '{:.2f} %')
        if r.get('late_recording') is not None:
            late += f' / {100 * r["late_recording"]:.2f} %'

        lines.append(
            f'| {r["vehicles"]} | {r["layout"]} | {r["clock"]} | {r["processes"]} | {rate} '
            f'| {late} | {_cell(r["cpu_mean"], "{:.0f}")} / {_cell(r["cpu_max"], "{:.0f}")}'
            f' / {_cell(r["cpu_total"], "{:.0f}")} | {_cell(r["latency_p50"], "{:.2f}")} / '
            f'{_cell(r["latency_p99"], "{:.2f}")} | '
            f'{_cell(None if r["completeness"] is None else 100 * r["completeness"], "{:.3f} %")}'
            f' | {_cell(r["memory_max"], "{:.0f}")} / {_cell(r["memory_total"], "{:.0f}")} '
            f'| {r["status"]} |')
    return '\n'.join(lines)


def _largest_on_time(results, layout):
    good = [r['vehicles'] for r in results if r['clock'] == 'realtime'
            and r['layout'] == layout and r['late'] is not None and r['late'] < 0.01]
    return max(good) if good else None


def targets(results):
    """Return lines that compare the results with the targets of issues 13 and 14."""
    lines = []
    for layout, wanted in (('node', 10), ('robot', 20), ('single', 30)):
        measured = [r for r in results if r['clock'] == 'realtime' and r['layout'] == layout]
        if not measured:
            continue
        largest = _largest_on_time(results, layout)
        verdict = 'met' if largest is not None and largest >= wanted else 'NOT met'
        lines.append(f'real time, < 1 % late steps, layout {layout}: N >= {wanted} wanted; '
                     f'largest N measured with < 1 %: {largest or "none"} ({verdict})')
    for r in results:
        if r['vehicles'] == 5 and r['clock'] == 'realtime' and r['latency_p99'] is not None:
            verdict = 'met' if r['latency_p99'] <= 2.0 else \
                f'NOT met, {r["latency_p99"] - 2.0:.2f} ms over'
            lines.append(f'state->command p99 <= 2 ms at N = 5, layout {r["layout"]}: '
                         f'{r["latency_p99"]:.2f} ms ({verdict})')
    for layout, wanted in (('node', 4.0), ('single', 8.0)):
        for r in results:
            if r['vehicles'] == 5 and r['clock'] == 'lockstep' and r['layout'] == layout:
                verdict = 'met' if r['rate'] >= wanted else \
                    f'NOT met, {wanted / r["rate"]:.1f} times too slow'
                lines.append(f'lockstep, 5 robots, layout {layout}: >= {wanted:g}x wanted; '
                             f'{r["rate"]:.2f}x ({verdict})')
    for wanted_robots, wanted in ((5, 30.0), (100, 1.0)):
        for r in results:
            if r['layout'] == 'direct' and r['vehicles'] == wanted_robots and r['rate']:
                verdict = 'met' if r['rate'] >= wanted else \
                    f'NOT met, {wanted / r["rate"]:.1f} times too slow'
                lines.append(f'direct engine, {wanted_robots} robots, full recording: '
                             f'>= {wanted:g}x wanted; {r["rate"]:.3g}x ({verdict})')
    for r in results:
        if r['layout'] == 'direct' and r['vehicles'] == 100 and r['memory_max']:
            verdict = 'met' if r['memory_max'] <= 1024.0 else 'NOT met'
            lines.append(f'direct engine, 100 robots: peak memory <= 1024 MiB wanted; '
                         f'{r["memory_max"]:.0f} MiB ({verdict})')
    for r in results:
        if r['vehicles'] == 10 and r['completeness'] is not None:
            verdict = 'met' if r['completeness'] >= 0.999 else 'NOT met'
            lines.append(f'recorder completeness >= 99.9 % at N = 10, {r["layout"]} '
                         f'{r["clock"]}: {100 * r["completeness"]:.3f} % ({verdict})')
    return lines


def machine():
    """Return a one-line description of this machine."""
    model = ''
    try:
        with open('/proc/cpuinfo') as handle:
            model = next((line.split(':', 1)[1].strip() for line in handle
                          if line.startswith('model name')), '')
    except OSError:
        pass
    memory = os.sysconf('SC_PAGE_SIZE') * os.sysconf('SC_PHYS_PAGES') / 2**30
    return (f'{os.cpu_count()} cores ({model}), {memory:.0f} GiB, '
            f'{platform.system()} {platform.release()}, Python {platform.python_version()}')


def main():
    parser = argparse.ArgumentParser(prog='benchmark-scaling',
                                     description=__doc__.strip().splitlines()[0])
    parser.add_argument('--robots', type=int, nargs='+', default=[3, 5, 10, 20])
    parser.add_argument('--layouts', nargs='+', default=['node', 'robot', 'single'],
                        choices=['node', 'robot', 'single'])
    parser.add_argument('--clocks', nargs='+', default=['realtime', 'lockstep'],
                        choices=['realtime', 'lockstep'])
    parser.add_argument('--direct-robots', type=int, nargs='+', default=[5, 20, 50, 100],
                        help='N of the direct-engine cases (0: none)')
    parser.add_argument('--seconds', type=float, default=20.0,
                        help='simulated seconds per case (default 20)')
    parser.add_argument('--output', default=os.path.join(TOP, 'runs', 'benchmark-scaling'))
    parser.add_argument('--json', help='also write the results to this file')
    args = parser.parse_args()
    robots = [n for n in args.robots if n != 0]
    direct = [n for n in args.direct_robots if n != 0]
    if any(n < 2 for n in robots + direct) or not args.seconds > 0.0:
        print('benchmark-scaling: --robots and --direct-robots must be >= 2 (or 0) and '
              '--seconds > 0', file=sys.stderr)
        return 2
    cases = [(n, layout, clock) for n in robots for layout in args.layouts
             for clock in args.clocks] + [(n, 'direct', 'lockstep') for n in direct]
    print(f'machine: {machine()}', flush=True)
    results = []
    with tempfile.TemporaryDirectory() as folder:
        for count, layout, clock in cases:
            started = time.monotonic()
            run, code = run_case(folder, count, layout, clock, args.seconds, args.output)
            try:
                result = measure(run)
            except (OSError, ValueError, KeyError) as error:
                print(f'N={count} {layout} {clock}: no result ({error})', flush=True)
                continue
            result['exit_code'] = code
            results.append(result)
            print(f'N={count} {layout} {clock}: {time.monotonic() - started:.0f} s, '
                  f'rate {result["rate"]}, late {result["late"]}', flush=True)
    print()
    print(table(results))
    print()
    for line in targets(results):
        print(line)
    if args.json:
        with open(args.json, 'w') as handle:
            json.dump({'machine': machine(), 'results': results}, handle, indent=2)
    return 0


if __name__ == '__main__':
    sys.exit(main())
