"""
Soak benchmark: a long 5-robot run, the memory of every process and the recorder's losses.

    scripts/benchmark-soak [--minutes 10] [--formation wedge5] [--output DIR]

The leader drives laps of the racetrack for the given time (one path of repeated laps,
which crosses itself: the path's hinted search keeps the leader on its lap). Every
process's resident memory is sampled every 5 s by the orchestrator (run.json); this
prints its growth from the first minute to the end, and the recorder's completeness per
topic from the DDS sequence numbers. Targets (issue 8): growth < 10 % per process,
completeness >= 99.9 %. Not part of the test suite: it takes as long as it says.
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile

from cfc_bringup.paths import project_root
import yaml

TOP = project_root()
CONFIG = os.path.join(TOP, 'config')


def main():
    parser = argparse.ArgumentParser(prog='benchmark-soak', description=__doc__.splitlines()[1])
    parser.add_argument('--minutes', type=float, default=10.0)
    parser.add_argument('--formation', default='wedge5')
    parser.add_argument('--output', default=os.path.join(TOP, 'runs', 'soak'))
    args = parser.parse_args()
    seconds = args.minutes * 60.0
    lap = yaml.safe_load(open(os.path.join(CONFIG, 'trajectories', 'racetrack.yaml')))
    laps = int(seconds * 2.5 / 200.0) + 2
    waypoints = lap['waypoints'] + lap['waypoints'][1:] * (laps - 1)
    with tempfile.TemporaryDirectory() as folder:
        os.makedirs(os.path.join(folder, 'config', 'experiments'))
        trajectory = os.path.join(folder, 'laps.yaml')
        with open(trajectory, 'w') as handle:
            yaml.safe_dump({'name': 'racetrack_laps', 'frame_id': 'map',
                            'waypoints': waypoints}, handle)
        experiment = os.path.join(folder, 'config', 'experiments', 'soak.yaml')
        with open(experiment, 'w') as handle:
            yaml.safe_dump({
                'formation': os.path.join(CONFIG, 'formations', f'{args.formation}.yaml'),
                'trajectory': trajectory, 'vehicle': os.path.join(CONFIG, 'vehicle.yaml'),
                'time_limit': seconds, 'output': args.output}, handle)
        code = subprocess.call([os.path.join(TOP, 'scripts', 'cfc-run'), experiment,
                                '--overwrite', '--no-progress'])
    record = json.load(open(os.path.join(args.output, 'run.json')))
    print(f'\nsoak: {args.formation}, {args.minutes:g} min, exit code {code}, status '
          f'{record["status"]}, {record["wall_time"]:.0f} s wall')
    print(f'{"process":28s} {"RSS at 60 s [MiB]":>18s} {"RSS at end [MiB]":>17s} '
          f'{"growth":>8s}')
    worst = 0.0
    for name, samples in sorted(record['memory'].items()):
        after = [rss for t, rss in samples if t >= 60.0 + samples[0][0]]
        if len(after) < 2:
            continue
        growth = after[-1] / after[0] - 1.0
        worst = max(worst, growth)
        print(f'{name:28s} {after[0] / 1024:18.1f} {after[-1] / 1024:17.1f} '
              f'{100 * growth:7.2f} %')
    info = yaml.safe_load(open(os.path.join(args.output, 'bag', 'metadata.yaml')))
    completeness = json.loads(info['rosbag2_bagfile_information']['custom_data']
                              ['cfc_recorder_completeness'])
    lowest = min(completeness.items(), key=lambda item: item[1]['completeness'])
    print(f'recorder completeness: lowest {100 * lowest[1]["completeness"]:.3f} % '
          f'({lowest[0]}, {lowest[1]["received"]} of {lowest[1]["sent"]}) over '
          f'{len(completeness)} topics')
    memory_ok = worst < 0.10
    complete_ok = lowest[1]['completeness'] >= 0.999
    print(f'memory growth after the first minute: worst {100 * worst:.2f} % '
          f'(target < 10 %): {"PASS" if memory_ok else "FAIL"}')
    print(f'recorder completeness (target >= 99.9 %): {"PASS" if complete_ok else "FAIL"}')
    return 0 if (code == 0 and memory_ok and complete_ok) else 1


if __name__ == '__main__':
    sys.exit(main())
