"""
Run one recorded formation experiment: every robot its own ROS 2 node and process.

    scripts/cfc-run [EXPERIMENT] [--output DIR] [--overwrite] [--domain-id N]
                    [--time-limit S] [--engine ros|direct] [--clock realtime|lockstep]
                    [--layout node|robot|single] [--discovery localhost|subnet]
                    [--nodes PATTERN ...] [--foxglove [PORT]] [--foxglove-pace sim|real]
                    [--no-progress]

EXPERIMENT is a file of config/experiments/ (default: wedge3_racetrack.yaml). The run
folder (default: the experiment's output, else runs/<name>-<date>-<time>) receives the
bag, the resolved configuration, a log per node, metrics.json and the figures.
``--engine direct`` runs every node's core in this process without middleware
(`cfc_bringup.direct`), in lockstep order. ``--discovery subnet`` lets other hosts join
the run's domain; ``--nodes`` starts only the matching nodes (fully qualified names,
shell patterns: ``'/f2/*'``, ``/cfc_recorder``), so that one experiment can run across
hosts, each with ``--domain-id`` the same. ``--foxglove [PORT]`` serves the run live to
Foxglove (`cfc_bringup.live_view`) from the process that writes the bag. Exit codes: 0
done, 1 a node failed, 2 bad input, 130 interrupted (the bag is kept in every case).
"""

import dataclasses
import os
import sys

from cfc_core.checks import checked_number

from .arguments import ArgumentParser
from .direct import DirectRun
from .domain import FIRST_ID, LAST_ID
from .experiment import (check_time_limit, CLOCKS, DISCOVERY, ENGINES, LAYOUTS,
                         load_experiment, run_mode)
from .live_view import check_port, DEFAULT_PORT, PACES
from .nodes import RECORDER_NODE, select_nodes
from .paths import project_root
from .run_folder import EXIT_BAD_INPUT, prepare_output

TOP = project_root()
DEFAULT = os.path.join(TOP, 'config', 'experiments', 'wedge3_racetrack.yaml')


def main():
    parser = ArgumentParser(
        prog='cfc-run', description='Run one recorded formation experiment (cfc).',
        epilog='Exit codes: 0 done, 1 a node failed, 2 bad input, 130 interrupted.')
    parser.add_argument('experiment', nargs='?', default=DEFAULT,
                        help='experiment file (default: %(default)s)')
    parser.add_argument('--output', help="run folder (default: the experiment's output)")
    parser.add_argument('--overwrite', action='store_true',
                        help='replace a run folder that already holds a run')
    parser.add_argument('--domain-id', type=int,
                        help=f'ROS domain id ({FIRST_ID}..{LAST_ID}; default: a free one)')
    parser.add_argument('--time-limit', type=float,
                        help='stop after this many simulated seconds')
    parser.add_argument('--engine', choices=ENGINES,
                        help='ros (the nodes over DDS) or direct (every core in this '
                        "process, lockstep order) (default: the experiment's, else ros)")
    parser.add_argument('--clock', choices=CLOCKS,
                        help="realtime or lockstep (default: the experiment's, else realtime)")
    parser.add_argument('--layout', choices=LAYOUTS,
                        help="processes: node, robot or single (default: the experiment's, "
                        'else node)')
    parser.add_argument('--discovery', choices=DISCOVERY,
                        help='localhost (this machine only) or subnet (default: the '
                        "experiment's, else the environment's ROS_AUTOMATIC_DISCOVERY_RANGE "
                        'or ROS_STATIC_PEERS, else localhost)')
    parser.add_argument('--nodes', nargs='+', metavar='PATTERN',
                        help="start only the experiment's nodes whose fully qualified names "
                        "match (e.g. '/f2/*' /cfc_recorder); needs --domain-id")
    parser.add_argument('--foxglove', nargs='?', type=int, const=DEFAULT_PORT, metavar='PORT',
                        help='serve the run live to Foxglove on this port (default '
                        f"{DEFAULT_PORT}; the experiment's foxglove key otherwise)")
    parser.add_argument('--foxglove-pace', choices=PACES,
                        help="the direct engine's live stream: sim (as fast as it runs) or "
                        "real (paced to the wall) (default: the experiment's, else sim)")
    parser.add_argument('--no-progress', action='store_true',
                        help='no progress bar, a line every 10 s instead')
    args = parser.parse_args()

    def refuse(message):
        print(f'cfc-run: {message}', file=sys.stderr)
        return EXIT_BAD_INPUT

    if args.domain_id is not None and not FIRST_ID <= args.domain_id <= LAST_ID:
        return refuse(f'--domain-id {args.domain_id} is out of range '
                      f'({FIRST_ID}..{LAST_ID})')
    try:
        if args.time_limit is not None:
            checked_number(args.time_limit, '--time-limit', 0.0, low_open=True)
    except ValueError as error:
        return refuse(str(error))
    try:
        experiment = load_experiment(args.experiment, top=TOP)
        if args.time_limit is not None:
            check_time_limit(experiment, args.time_limit, args.experiment)
        engine = args.engine or experiment.engine
        if engine == 'direct' and args.domain_id is not None:
            raise ValueError('--domain-id: the direct engine uses no ROS domain')
        if engine == 'direct' and (args.discovery or args.nodes):
            raise ValueError(f'{"--discovery" if args.discovery else "--nodes"}: the direct '
                             'engine starts no nodes and uses no DDS')
        if args.nodes and args.domain_id is None:
            raise ValueError('--nodes needs --domain-id: the hosts of one run must share '
                             'a domain')
        # The file's layout goes with its own engine; with --engine direct its clock is
        # replaced by lockstep, as before.
        engine, clock, layout = run_mode(
            engine, args.clock or (experiment.clock if engine == 'ros' else None),
            args.layout or (experiment.layout if engine == experiment.engine else None),
            {'clock': f'--clock {args.clock}', 'layout': '--layout'})
        experiment = dataclasses.replace(
            experiment, engine=engine, clock=clock, layout=layout,
            foxglove=args.foxglove if args.foxglove is not None else experiment.foxglove,
            foxglove_pace=args.foxglove_pace or experiment.foxglove_pace)
        # (refuses a pattern that matches none)
        selected = select_nodes(experiment, args.nodes) if args.nodes else None
        if experiment.foxglove is not None and (selected is None
                                                or '/' + RECORDER_NODE in selected):
            check_port(experiment.foxglove)  # on the host with the recorder, before any node
        output = os.path.abspath(args.output or experiment.output)
        log = lambda text: print(text, file=sys.stderr, flush=True)  # noqa: E731
        show = False if args.no_progress else None
        if engine == 'direct':
            # Built first: a run that cannot build its first step writes nothing.
            run = DirectRun(experiment, output, time_limit=args.time_limit,
                            show_progress=show, log=log)
        prepare_output(output, args.overwrite)
    except ValueError as error:  # LiveViewError too
        return refuse(str(error))
    if engine == 'direct':
        return run.execute()
    from .runner import Run  # rclpy: only for a run over DDS
    run = Run(experiment, output, domain_id=args.domain_id, time_limit=args.time_limit,
              show_progress=show, log=log, discovery=args.discovery, nodes=args.nodes)
    try:
        return run.execute()
    except RuntimeError as error:  # no free domain id
        return refuse(str(error))


if __name__ == '__main__':
    sys.exit(main())
