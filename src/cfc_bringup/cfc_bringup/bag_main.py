"""
Inspect, repair and plot rosbag2 MCAP bags of cfc runs, without a ROS installation.

    scripts/cfc-bag info BAG              topics, types, counts, duration
    scripts/cfc-bag recover BAG           complete a bag whose recorder was killed
    scripts/cfc-bag plot BAG [--output DIR] [--title T]
                                          positions, potential energy, free-length errors
    scripts/cfc-bag metrics BAG [--vehicle FILE]
                                          the run's metrics as JSON (settling measured)
    scripts/cfc-bag animate BAG [-o FILE] [--fps F] [--speed S] [--title T]
                                          the run as a GIF (or an MP4, with ffmpeg):
                                          bodies, springs coloured by their stretch,
                                          the path, the time (default BAG/../animation.gif)
    scripts/cfc-bag compare BAG BAG ... [--output DIR] [--labels L ...] [--title T]
                                          several runs in one figure each: potential
                                          energy, RMS free-length error, orientation error
    scripts/cfc-bag replay BAG [--rate R] [--clock] [--topics T ...] [--start S]
                               [--duration S]
                                          republish over DDS with the recorded QoS

BAG is a bag folder (with metadata.yaml) or a run folder that holds one in bag/.
The orientation error needs the run's formation: it is read from the run folder's
config.yaml; a bag without one takes the shape at its start as the desired shape. The
body clearance needs the vehicle's size: from --vehicle (a vehicle parameter file), else
the run folder's config.yaml, else the defaults (config/vehicle.yaml's values).
Exit code 2 on bad input.
"""

import argparse
import json
import os
import sys

from cfc_core.parameters import load_vehicle_parameters
import yaml

from .analysis import compute_metrics, read_run, run_formation, run_vehicle
from .bag import read_summary, recover_bag
from .plots import plot_comparison, plot_run


def bag_folder(path):
    if os.path.isfile(os.path.join(path, 'bag', 'metadata.yaml')) or (
            os.path.isdir(os.path.join(path, 'bag')) and not os.path.isfile(
                os.path.join(path, 'metadata.yaml'))):
        return os.path.join(path, 'bag')
    return path


def main():
    parser = argparse.ArgumentParser(prog='cfc-bag',
                                     description=__doc__.strip().splitlines()[0])
    commands = parser.add_subparsers(dest='command', required=True)
    for name in ('info', 'recover', 'plot', 'metrics', 'replay', 'animate'):
        command = commands.add_parser(name)
        command.add_argument('bag')
        if name == 'replay':
            command.add_argument('--rate', type=float, default=1.0,
                                 help='speed factor over the recorded timing (default 1)')
            command.add_argument('--clock', action='store_true',
                                 help='also publish /clock with the recorded log times')
            command.add_argument('--topics', nargs='+', help='only these topics')
            command.add_argument('--start', type=float, default=0.0,
                                 help='skip this many seconds of the bag')
            command.add_argument('--duration', type=float,
                                 help='replay only this many seconds (default: to the end)')
        if name == 'plot':
            command.add_argument('--output', help='folder of the figures (default: BAG/../'
                                 'figures)')
            command.add_argument('--title', default='')
        if name == 'animate':
            command.add_argument('-o', '--output', metavar='FILE',
                                 help='.gif or .mp4 (default: BAG/../animation.gif)')
            command.add_argument('--fps', type=float, default=10.0,
                                 help='frames per second (default: %(default)s)')
            command.add_argument('--speed', type=float, default=4.0,
                                 help='simulated seconds per second (default: %(default)s)')
            command.add_argument('--title', default='')
        if name == 'metrics':
            command.add_argument('--vehicle', metavar='FILE',
                                 help='vehicle parameter file for the bodies (default: the '
                                      "run folder's, else the defaults)")
    command = commands.add_parser('compare')
    command.add_argument('bags', nargs='+', metavar='BAG')
    command.add_argument('--output', default='comparison',
                         help='folder of the figures (default: %(default)s)')
    command.add_argument('--labels', nargs='+', help='one label per bag (default: the run '
                         'folder names)')
    command.add_argument('--title', default='')
    args = parser.parse_args()
    if args.command == 'compare':
        return compare(args)
    folder = bag_folder(args.bag)
    if not os.path.isdir(folder):
        print(f'cfc-bag: {args.bag}: no such bag folder', file=sys.stderr)
        return 2
    try:
        if args.command == 'recover':
            info = recover_bag(folder)
            print(f'recovered {info["message_count"]} messages into {folder}')
            return 0
        if not os.path.isfile(os.path.join(folder, 'metadata.yaml')):
            print(f'cfc-bag: {folder}: no metadata.yaml (an unfinished bag: run '
                  f'"scripts/cfc-bag recover {folder}")', file=sys.stderr)
            return 2
        if args.command == 'info':
            info = yaml.safe_load(open(os.path.join(folder, 'metadata.yaml')))
            info = info['rosbag2_bagfile_information']
            counts = read_summary(folder)
            duration = info['duration']['nanoseconds'] * 1e-9
            print(f'bag: {folder}\nstorage: {info["storage_identifier"]} '
                  f'(metadata version {info["version"]})\n'
                  f'duration: {duration:.3f} s\n'
                  f'messages: {info["message_count"]}\n'
                  f'{"topic":32s} {"type":36s} {"count":>8s} {"rate [Hz]":>10s}')
            for topic in info['topics_with_message_count']:
                meta = topic['topic_metadata']
                count = counts.get(meta['name'], 0)
                rate = count / duration if duration > 0 else 0.0
                print(f'{meta["name"]:32s} {meta["type"]:36s} {count:8d} {rate:10.2f}')
            return 0
        if args.command == 'replay':
            if not args.rate > 0.0:
                print(f'cfc-bag: --rate must be > 0, not {args.rate:g}', file=sys.stderr)
                return 2
            from .replay import replay
            try:
                sent = replay(folder, rate=args.rate, clock=args.clock, topics=args.topics,
                              start=args.start, duration=args.duration)
            except KeyboardInterrupt:
                return 130
            print(f'replayed {sum(sent.values())} messages on {len(sent)} topics')
            return 0
        data = read_run(folder)
        if args.command == 'animate':
            from .animation import animate, AnimationError, progress_bar
            output = args.output or os.path.join(os.path.dirname(os.path.abspath(folder)),
                                                 'animation.gif')
            try:
                frames = animate(data, output, run_vehicle(folder), args.fps, args.speed,
                                 args.title or os.path.basename(
                                     os.path.dirname(os.path.abspath(folder))),
                                 progress_bar())
            except AnimationError as error:
                print(f'cfc-bag: {error}', file=sys.stderr)
                return 2
            print(f'{output} ({frames} frames)')
            return 0
        if args.command == 'metrics':
            if args.vehicle:
                vehicle = load_vehicle_parameters(args.vehicle)
            else:
                vehicle = run_vehicle(folder)
            print(json.dumps(compute_metrics(data, vehicle), indent=2, default=str))
            return 0
        output = args.output or os.path.join(os.path.dirname(os.path.abspath(folder)),
                                             'figures')
        for path in plot_run(data, output, args.title).values():
            print(path)
        return 0
    except (OSError, ValueError, LookupError) as error:
        print(f'cfc-bag: {error}', file=sys.stderr)
        return 2


def compare(args):
    """Draw the comparison figures of ``args.bags``; return the exit code."""
    folders = [bag_folder(path) for path in args.bags]
    for path, folder in zip(args.bags, folders):
        if not os.path.isfile(os.path.join(folder, 'metadata.yaml')):
            print(f'cfc-bag: {path}: no bag folder with a metadata.yaml', file=sys.stderr)
            return 2
    labels = args.labels or [os.path.basename(os.path.dirname(os.path.abspath(folder)))
                             if os.path.basename(folder) == 'bag'
                             else os.path.basename(os.path.abspath(folder))
                             for folder in folders]
    if len(labels) != len(folders):
        print(f'cfc-bag: --labels has {len(labels)} labels for {len(folders)} bags',
              file=sys.stderr)
        return 2
    try:
        runs = [(label, read_run(folder), run_formation(folder))
                for label, folder in zip(labels, folders)]
        for path in plot_comparison(runs, args.output, args.title).values():
            print(path)
    except (OSError, ValueError, LookupError) as error:
        print(f'cfc-bag: {error}', file=sys.stderr)
        return 2
    return 0


if __name__ == '__main__':
    sys.exit(main())
