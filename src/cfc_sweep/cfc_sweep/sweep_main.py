"""
``cfc-sweep``: many runs of one experiment over a grid or a sample of its keys.

    scripts/cfc-sweep SPEC.yaml [--scheduler tcp://HOST:PORT] [--jobs N] [--output DIR]
    scripts/cfc-sweep --resume DIR [--scheduler ...] [--jobs N]

The spec (`cfc_sweep.spec`) names a base experiment, the keys to vary and the seeds.
Every point is checked before any run starts; then the runs go to this machine
(``--jobs`` at once, default one per core) or to a Dask distributed cluster
(``--scheduler``), and the sweep folder (`cfc_sweep.sweep`) gets each run folder,
``results.csv`` and the figures. Exit codes: 0 every run finished, 1 some failed,
2 bad input (one line naming the file and field), 130 interrupted (``--resume DIR``
completes it).
"""

from argparse import ArgumentParser
from dataclasses import replace
import os
import sys
import time

from cfc_bringup.execution import DaskExecutor, LocalExecutor

from .results import OK
from .spec import ENGINES, load_spec
from .sweep import finish, load_state, pending, prepare, run_points

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130


def executor_from(args):
    """Return the executor the arguments ask for; raise SchedulerError if unreachable."""
    if args.scheduler:
        return DaskExecutor(args.scheduler, timeout=args.connect_timeout)
    return LocalExecutor(args.jobs or os.cpu_count() or 1)


def open_folder(args, tool, kind, load):
    """
    Check the arguments both mains share; return (folder, state, spec, extra, executor).

    ``load(spec_file, state)`` reads the spec (``state`` None: a new folder; else the
    resumed folder's ``sweep.json``) and returns (spec, extra). A new folder is made
    (`prepare`) only once everything is checked and the executor reached. Raises
    ValueError (`SpecError`, `SchedulerError`): the one-line refusal.
    """
    if bool(args.spec) == bool(args.resume):
        raise ValueError('give a spec file or --resume DIR (one of them)')
    if args.resume and args.engine:
        raise ValueError(f'--engine: a resumed {kind} runs on the engine it was made for')
    if args.jobs is not None and args.jobs < 1:
        raise ValueError(f'--jobs must be at least 1, not {args.jobs}')
    if args.resume:
        folder = os.path.abspath(args.resume)
        state = load_state(folder)
        spec, extra = load(state['spec_file'], state)
        return folder, state, spec, extra, executor_from(args)
    spec, extra = load(args.spec, None)
    if args.engine:
        spec = replace(spec, engine=args.engine)
    name = os.path.splitext(os.path.basename(spec.source))[0]
    folder = os.path.abspath(args.output or os.path.join(
        'runs', f'{tool}-{name}-{time.strftime("%Y%m%d-%H%M%S")}'))
    if os.path.exists(folder) and os.listdir(folder):
        raise ValueError(f'--output {folder} exists and is not empty '
                         '(--resume it, or choose another)')
    executor = executor_from(args)
    if os.path.isdir(folder):
        os.rmdir(folder)
    return folder, prepare(spec, folder, tool=f'cfc-{tool}'), spec, extra, executor


def add_execution_arguments(parser):
    parser.add_argument('--scheduler', metavar='ADDRESS',
                        help='a Dask distributed scheduler (tcp://HOST:PORT); default: '
                        'this machine')
    parser.add_argument('--jobs', type=int,
                        help='without --scheduler: runs at once (default: one per core)')
    parser.add_argument('--connect-timeout', type=float, default=10.0,
                        help='seconds to wait for the scheduler (default: %(default)s)')
    parser.add_argument('--engine', choices=ENGINES,
                        help="the runs' engine: direct, or ros (the nodes over DDS, in "
                        "lockstep) (default: the spec's, else direct)")


def main(argv=None):
    parser = ArgumentParser(
        prog='cfc-sweep', description='Run an experiment over a grid or a sample of its '
        'keys (cfc), on this machine or a Dask cluster.',
        epilog='Exit codes: 0 every run finished, 1 some failed, 2 bad input, '
        '130 interrupted.')
    parser.add_argument('spec', nargs='?', help='sweep spec (YAML)')
    parser.add_argument('--output', help='sweep folder (default: runs/sweep-<name>-<time>)')
    parser.add_argument('--resume', metavar='DIR',
                        help='run what is missing, failed or interrupted in a sweep folder')
    add_execution_arguments(parser)
    args = parser.parse_args(argv)

    try:
        folder, state, _, _, executor = open_folder(
            args, 'sweep', 'sweep',
            lambda path, state: (None if state else load_spec(path), None))
    except ValueError as error:
        print(f'cfc-sweep: {error}', file=sys.stderr)
        return EXIT_BAD_INPUT
    started = time.time()
    todo = pending(state)
    print(f'cfc-sweep: {len(todo)} of {len(state["points"])} runs to do, on '
          f'{executor.where}; folder {folder}', flush=True)
    completed = False
    try:
        completed = run_points(folder, state, executor, todo,
                               say=lambda line: print(line, flush=True))
    finally:
        if completed:
            executor.close()
        finish(folder, state, started, executor.where, not completed)
    failed = [point['id'] for point in state['points']
              if state['runs'].get(point['id'], {}).get('status') not in OK]
    print(f'cfc-sweep: results {os.path.join(folder, "results.csv")}; '
          f'{len(state["points"]) - len(failed)} of {len(state["points"])} runs finished; '
          f'wall time {time.time() - started:.1f} s', flush=True)
    if not completed:
        print(f'cfc-sweep: interrupted; scripts/cfc-sweep --resume {folder} completes it',
              file=sys.stderr)
        return EXIT_INTERRUPTED
    return EXIT_FAILED if failed else EXIT_OK


if __name__ == '__main__':
    sys.exit(main())
