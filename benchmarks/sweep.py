"""
Sweep benchmark: the local overhead of ``cfc-sweep``, and one Dask worker against two.

    scripts/benchmark-sweep [--runs 12] [--seconds 20] [--output DIR]

A sweep of ``--runs`` short runs (the 3-robot wedge on a 20 m line, ``--seconds`` of
simulated time at most, the runs differing in their spring constant) goes

1. on this machine, ``--jobs`` one per core: the overhead is the sweep's wall time over
   the runs' own wall times divided by the jobs (issue 28's target: at most 1.10);
2. on a Dask scheduler of this machine with one worker, then with two (each started by
   ``scripts/cfc-worker``, one thread, no nanny): the speed-up is the first wall time
   over the second (target: at least 1.7 on two cores).

Each sweep is the real command (``python -m cfc_sweep.sweep_main``, its wall time from
start to exit, the spec's checks and the results included). Prints the figures as a
Markdown table and the load average before each case. Run it alone: it is a timing.
"""

from argparse import ArgumentParser
import csv
import json
import os
import subprocess
import sys
import tempfile
import time

TOP = os.environ.get('CFC_HOME', os.getcwd())
CONFIG = os.path.join(TOP, 'config')
PATH = 'name: short\nframe_id: map\nwaypoints:\n  - [0.0, 0.0]\n  - [20.0, 0.0]\n'


def _write_spec(top, runs, seconds):
    os.makedirs(os.path.join(top, 'config', 'experiments'))
    os.makedirs(os.path.join(top, 'config', 'trajectories'))
    with open(os.path.join(top, 'config', 'trajectories', 'short.yaml'), 'w') as handle:
        handle.write(PATH)
    with open(os.path.join(top, 'config', 'experiments', 'short.yaml'), 'w') as handle:
        handle.write(f'formation: {CONFIG}/formations/wedge3.yaml\n'
                     'trajectory: trajectories/short.yaml\n'
                     f'vehicle: {CONFIG}/vehicle.yaml\ncruise_speed: 2.0\n'
                     f'time_limit: {seconds}\n')
    values = ', '.join(f'{0.5 + 0.1 * i:.1f}' for i in range(runs))
    spec = os.path.join(top, 'spec.yaml')
    with open(spec, 'w') as handle:
        handle.write('experiment: config/experiments/short.yaml\n'
                     f'vary:\n  formation.k: [{values}]\n')
    return spec


def _sweep(spec, folder, *arguments):
    load = os.getloadavg()[0]
    started = time.monotonic()
    subprocess.run([sys.executable, '-m', 'cfc_sweep.sweep_main', spec, '--output', folder,
                    *arguments], check=True, stdout=subprocess.DEVNULL)
    wall = time.monotonic() - started
    with open(os.path.join(folder, 'results.csv')) as handle:
        runs = [float(row['wall_time']) for row in csv.DictReader(handle)]
    return wall, runs, load


def _cluster(top, workers):
    scheduler_file = os.path.join(top, f'scheduler-{workers}.json')
    bin_dir = os.path.dirname(sys.executable)
    processes = [subprocess.Popen(
        [os.path.join(bin_dir, 'dask'), 'scheduler', '--host', '127.0.0.1', '--port', '0',
         '--no-dashboard', '--scheduler-file', scheduler_file],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=top)]
    while not os.path.exists(scheduler_file):
        time.sleep(0.1)
    time.sleep(0.5)
    with open(scheduler_file) as handle:
        address = json.load(handle)['address']
    for index in range(workers):  # as a user starts them: scripts/cfc-worker
        processes.append(subprocess.Popen(
            [os.path.join(TOP, 'scripts', 'cfc-worker'), address, '--no-nanny',
             '--no-dashboard', '--local-directory', os.path.join(top, f'w{workers}-{index}')],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=top))
    from distributed import Client
    with Client(address, timeout='30s') as client:
        client.wait_for_workers(workers, timeout=60)
    return address, processes


def _stop(processes):
    for process in reversed(processes):
        process.terminate()
    for process in processes:
        try:
            process.wait(timeout=20)
        except subprocess.TimeoutExpired:
            process.kill()


def main():
    parser = ArgumentParser(prog='benchmark-sweep', description=__doc__.split('\n')[1])
    parser.add_argument('--runs', type=int, default=12)
    parser.add_argument('--seconds', type=float, default=20.0)
    parser.add_argument('--output', help='folder for the sweeps (default: a temporary one)')
    args = parser.parse_args()
    top = args.output or tempfile.mkdtemp(prefix='benchmark-sweep-')
    spec = _write_spec(top, args.runs, args.seconds)
    jobs = os.cpu_count() or 1
    rows = []
    wall, runs, load = _sweep(spec, os.path.join(top, 'local'), '--jobs', str(jobs))
    ideal = sum(runs) / jobs
    rows.append(('local', f'--jobs {jobs}', wall, sum(runs), wall / ideal, load))
    dask = {}
    for workers in (1, 2):
        address, processes = _cluster(top, workers)
        try:
            wall, runs, load = _sweep(spec, os.path.join(top, f'dask{workers}'),
                                      '--scheduler', address)
        finally:
            _stop(processes)
        dask[workers] = wall
        rows.append((f'dask, {workers} worker{"s" if workers > 1 else ""}', address, wall,
                     sum(runs), wall / (sum(runs) / workers), load))
    print(f'{args.runs} runs of at most {args.seconds:g} s simulated, {jobs} cores; '
          f'{time.strftime("%Y-%m-%d %H:%M")}\n')
    print("| case | where | sweep wall [s] | runs' wall, sum [s] | wall / ideal | load "
          'before |')
    print('|---|---|---|---|---|---|')
    for case, where, wall, total, ratio, load in rows:
        print(f'| {case} | {where} | {wall:.1f} | {total:.1f} | {ratio:.3f} | {load:.2f} |')
    print(f'\nlocal overhead (wall / (sum of runs / jobs)): {rows[0][4]:.3f} (target <= 1.10)')
    print(f'two Dask workers against one: {dask[1] / dask[2]:.2f}x (target >= 1.7)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
