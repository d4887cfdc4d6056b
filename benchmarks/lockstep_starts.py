"""
How often a lockstep run fails to start on a busy machine (issue 23): N short runs.

    scripts/benchmark-lockstep-starts [--runs N] [--simulated S] [--load none|cpu|dds]

Each run is ``scripts/cfc-run`` of the 3-robot wedge on the straight line in lockstep,
for ``--simulated`` seconds, cycling through the process layouts (node, robot, single).
``--load cpu`` keeps both cores busy beside them (``stress-ng --cpu 2``, else two busy
Python loops); ``--load dds`` adds a real-time experiment over DDS on its own domain at
nice 19, as another user of the machine would run. Prints each run's outcome, the
stalls with what ``run.json`` says was missing, the machine's load, and the count.
"""

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time

TOP = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RUN = os.path.join(TOP, 'scripts', 'cfc-run')
CONFIG = os.path.join(TOP, 'config')
LAYOUTS = ('node', 'robot', 'single')


def experiment(folder, name, **settings):
    values = {'formation': os.path.join(CONFIG, 'formations', 'wedge3.yaml'),
              'trajectory': os.path.join(CONFIG, 'trajectories', 'straight.yaml'),
              'vehicle': os.path.join(CONFIG, 'vehicle.yaml'),
              'damping': True, 'cruise_speed': 2.5}
    values.update(settings)
    path = os.path.join(folder, f'{name}.yaml')
    with open(path, 'w') as handle:
        handle.write(''.join(f'{key}: {json.dumps(value)}\n' for key, value in values.items()))
    return path


def start_load(kind, folder):
    """Start the background load; return the processes (ours, ended by pid)."""
    processes = []
    if kind in ('cpu', 'dds'):
        if shutil.which('stress-ng'):
            processes.append(subprocess.Popen(['stress-ng', '--cpu', '2', '--quiet'],
                                              stdout=subprocess.DEVNULL))
        else:
            for _ in range(2):
                processes.append(subprocess.Popen(
                    [sys.executable, '-c', 'while True: pass']))
    if kind == 'dds':
        path = experiment(folder, 'load', time_limit=3600, output=os.path.join(folder, 'load'))
        processes.append(subprocess.Popen(
            ['nice', '-n', '19', RUN, path, '--no-progress', '--clock', 'realtime'],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True))
    return processes


def stop_load(processes):
    for process in processes:
        if process.poll() is None:
            process.send_signal(signal.SIGINT)
    for process in processes:
        try:
            process.wait(timeout=30)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def main():
    parser = argparse.ArgumentParser(prog='benchmark-lockstep-starts',
                                     description=__doc__.strip().splitlines()[0])
    parser.add_argument('--runs', type=int, default=50)
    parser.add_argument('--simulated', type=float, default=0.5)
    parser.add_argument('--load', choices=('none', 'cpu', 'dds'), default='dds')
    args = parser.parse_args()
    folder = tempfile.mkdtemp(prefix='cfc-lockstep-starts-')
    load = start_load(args.load, folder)
    failures, walls = [], []
    try:
        for index in range(args.runs):
            layout = LAYOUTS[index % len(LAYOUTS)]
            output = os.path.join(folder, f'run{index}')
            path = experiment(folder, f'run{index}', clock='lockstep', layout=layout,
                              time_limit=args.simulated, output=output)
            started = time.monotonic()
            result = subprocess.run([RUN, path, '--no-progress'], capture_output=True,
                                    text=True)
            wall = time.monotonic() - started
            walls.append(wall)
            try:
                with open(os.path.join(output, 'run.json')) as handle:
                    record = json.load(handle)
            except (OSError, ValueError):
                record = {}
            ok = result.returncode == 0 and record.get('status') == 'time limit'
            line = (f'{index + 1:3d} {layout:6s} exit {result.returncode} '
                    f'{record.get("status", "-"):10s} {wall:5.1f} s  load '
                    f'{os.getloadavg()[0]:.1f}')
            if not ok:
                failures.append((index, layout, record.get('message')
                                 or result.stderr.strip().splitlines()[-1:]))
                line += f'  FAILED: {failures[-1][2]}'
            print(line, flush=True)
            shutil.rmtree(output, ignore_errors=True)
    except KeyboardInterrupt:
        pass
    finally:
        stop_load(load)
        shutil.rmtree(folder, ignore_errors=True)
    runs = len(walls)
    print(f'{len(failures)} of {runs} lockstep starts failed (load {args.load}); wall per run '
          f'median {sorted(walls)[runs // 2] if runs else 0:.1f} s')
    return 1 if failures else 0


if __name__ == '__main__':
    sys.exit(main())
