"""
Inspect, repair and plot rosbag2 MCAP bags of cfc runs, without a ROS installation.

    scripts/cfc-bag info BAG              topics, types, counts, duration
    scripts/cfc-bag recover BAG [-o OUT]  a new, complete bag (default BAG-recovered) of
                                          what BAG holds (one whose recorder was killed)
    scripts/cfc-bag plot BAG [--output DIR] [--title T]
                                          positions, potential energy, free-length errors
    scripts/cfc-bag metrics BAG [--vehicle FILE]
                                          the run's metrics as JSON (settling measured;
                                          the formation's constants, live sets included,
                                          from the run folder)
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
A bag that is not a complete rosbag2 MCAP bag (truncated, empty, not MCAP, no or a
wrong metadata.yaml) is refused with one line naming the file (truncated ones: try
recover). recover never changes BAG; it refuses a file that is not MCAP and an OUT that
exists. Exit codes: 0 done, 1 a write failed (recover's, the figures'), 2 bad input.
"""

import argparse
import json
import os
import sys

from cfc_bag.bag import BagError, BagWriteError, check_bag, recover_bag, recover_hint
from cfc_core.checks import checked_number

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130
EXIT_PIPE = 128 + 13  # its output's reader went away (SIGPIPE's number)


def bag_folder(path):
    """Return the bag folder ``path`` means: itself, its ``bag/`` (a run), or a file's."""
    if os.path.isfile(path) and path.endswith('.mcap'):
        return os.path.dirname(os.path.abspath(path))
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
        if name == 'recover':
            command.add_argument('-o', '--output', metavar='FOLDER',
                                 help='the new bag folder (default: BAG-recovered, beside '
                                      'BAG); must not exist')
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
    try:
        code = run(args)
        sys.stdout.flush()  # a reader that left (`| head`) shows here, not at the exit
        return code
    except BrokenPipeError:
        # Not an error of the bag: quiet, with the code of a tool that SIGPIPE ends.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_PIPE
    except BagWriteError as error:  # recover's new bag could not be written
        print(f'cfc-bag: {error}', file=sys.stderr)
        return EXIT_FAILED
    except (OSError, ValueError, LookupError) as error:  # BagError: a bag that is not one
        print(f'cfc-bag: {error}', file=sys.stderr)
        return EXIT_BAD_INPUT


def run(args):
    """Do ``args.command``; return the exit code. Bad input raises (BagError, ...)."""
    if args.command == 'compare':
        return compare(args)
    folder = bag_folder(args.bag)
    if args.command == 'recover':
        output = args.output or os.path.abspath(folder) + '-recovered'
        info = recover_bag(folder, output)
        duration = info['duration']['nanoseconds'] * 1e-9
        print(f'recovered {info["message_count"]} messages ({duration:.3f} s, '
              f'{len(info["topics_with_message_count"])} topics) of {folder} into a new bag: '
              f'{os.path.abspath(output)}')
        return EXIT_OK
    if args.command == 'replay':
        checked_number(args.rate, '--rate', 0.0, low_open=True)
    bag = check_bag(folder)
    if args.command == 'info':
        info = bag.info
        duration = info['duration']['nanoseconds'] * 1e-9
        print(f'bag: {folder}\nstorage: {info["storage_identifier"]} '
              f'(metadata version {info.get("version")})\n'
              f'duration: {duration:.3f} s\n'
              f'messages: {info["message_count"]}\n'
              f'{"topic":32s} {"type":36s} {"count":>8s} {"rate [Hz]":>10s}')
        for topic in info['topics_with_message_count']:
            meta = topic['topic_metadata']
            count = bag.counts.get(meta['name'], 0)
            rate = count / duration if duration > 0 else 0.0
            print(f'{meta["name"]:32s} {meta["type"]:36s} {count:8d} {rate:10.2f}')
        return EXIT_OK
    if args.command == 'replay':
        from mcap.exceptions import McapError
        from zstandard import ZstdError

        from .nodes import dds_profile_environment
        from .replay import replay
        # Before the first participant: its writers ask for acknowledgements as a run's do,
        # so the flush at the end (every subscriber has it all) takes a moment, not 2 s.
        os.environ.update(dds_profile_environment(os.environ)[0])
        try:
            sent = replay(folder, rate=args.rate, clock=args.clock, topics=args.topics,
                          start=args.start, duration=args.duration)
        except KeyboardInterrupt:
            return EXIT_INTERRUPTED
        except (McapError, ZstdError, EOFError) as error:  # a corrupt chunk on the way
            raise BagError(f'{folder}: unreadable ({type(error).__name__}: {error}); '
                           f'{recover_hint(folder)}') from error
        print(f'replayed {sum(sent.values())} messages on {len(sent)} topics')
        return EXIT_OK
    # The analysis and the figures (numpy, rosbags, matplotlib) only when they are needed:
    # a refused bag is refused at once.
    from cfc_analysis.analysis import compute_metrics, read_run, run_formation, run_vehicle
    data = read_run(folder)
    if args.command == 'metrics':
        from cfc_core.parameters import load_vehicle_parameters
        if args.vehicle:
            vehicle = load_vehicle_parameters(args.vehicle)
        else:
            vehicle = run_vehicle(folder)
        # The run folder's formation (never the file it came from), with its live sets.
        print(json.dumps(compute_metrics(data, vehicle, run_formation(folder)), indent=2,
                         default=str))
        return EXIT_OK
    if args.command == 'animate':
        from cfc_analysis.animation import (animate, AnimationError, progress_bar,
                                            repulsion_range_of)
        output = args.output or os.path.join(os.path.dirname(os.path.abspath(folder)),
                                             'animation.gif')
        try:
            frames = animate(data, output, run_vehicle(folder), args.fps, args.speed,
                             args.title or os.path.basename(
                                 os.path.dirname(os.path.abspath(folder))),
                             progress_bar(),
                             repulsion_range_of(run_formation(folder)))
        except AnimationError as error:
            print(f'cfc-bag: {error}', file=sys.stderr)
            return EXIT_BAD_INPUT
        except OSError as error:
            return _cannot_write(output, error)
        print(f'{output} ({frames} frames)')
        return EXIT_OK
    from cfc_analysis.plots import plot_run
    output = args.output or os.path.join(os.path.dirname(os.path.abspath(folder)),
                                         'figures')
    try:
        paths = plot_run(data, output, args.title)
    except OSError as error:
        return _cannot_write(output, error)
    for path in paths.values():
        print(path)
    return EXIT_OK


def _cannot_write(output, error):
    print(f'cfc-bag: {output}: cannot be written ({error.strerror or error})',
          file=sys.stderr)
    return EXIT_FAILED


def compare(args):
    """Draw the comparison figures of ``args.bags``; return the exit code."""
    folders = [bag_folder(path) for path in args.bags]
    for folder in folders:
        check_bag(folder)
    labels = args.labels or [os.path.basename(os.path.dirname(os.path.abspath(folder)))
                             if os.path.basename(folder) == 'bag'
                             else os.path.basename(os.path.abspath(folder))
                             for folder in folders]
    if len(labels) != len(folders):
        raise ValueError(f'--labels has {len(labels)} labels for {len(folders)} bags')
    from cfc_analysis.analysis import read_run, run_formation
    from cfc_analysis.plots import plot_comparison
    runs = [(label, read_run(folder), run_formation(folder))
            for label, folder in zip(labels, folders)]
    try:
        paths = plot_comparison(runs, args.output, args.title)
    except OSError as error:
        return _cannot_write(args.output, error)
    for path in paths.values():
        print(path)
    return EXIT_OK


if __name__ == '__main__':
    sys.exit(main())
