"""
``cfc-tune``: search an experiment's keys for the best value of a metric (Optuna).

    scripts/cfc-tune SPEC.yaml [--scheduler tcp://HOST:PORT] [--jobs N] [--output DIR]
    scripts/cfc-tune --resume DIR [--scheduler ...] [--jobs N]

The spec is `cfc_sweep.tune`'s; the trials run as a sweep's (`cfc_sweep.sweep`), on this
machine or a Dask cluster. Exit codes: 0 a best trial was written, 1 no trial met the
constraints (or every one failed), 2 bad input, 130 interrupted (``--resume DIR`` goes
on with the stored study).
"""

from argparse import ArgumentParser
from dataclasses import replace
import os
import sys
import time

from .sweep import finish
from .sweep_main import (add_execution_arguments, EXIT_BAD_INPUT, EXIT_FAILED,
                         EXIT_INTERRUPTED, EXIT_OK, open_folder)
from .tune import load_tune_spec, run_study, write_best, write_trials


def main(argv=None):
    parser = ArgumentParser(
        prog='cfc-tune', description="Search an experiment's keys for the best value of a "
        'metric (cfc, Optuna), on this machine or a Dask cluster.',
        epilog='Exit codes: 0 best trial written, 1 none feasible, 2 bad input, '
        '130 interrupted.')
    parser.add_argument('spec', nargs='?', help='tuning spec (YAML)')
    parser.add_argument('--output', help='study folder (default: runs/tune-<name>-<time>)')
    parser.add_argument('--resume', metavar='DIR', help='go on with the study in DIR')
    add_execution_arguments(parser)
    args = parser.parse_args(argv)

    def load(path, state):
        spec, settings = load_tune_spec(path)
        return (spec, settings) if state is None else (
            replace(spec, engine=state['engine']), settings)

    try:
        folder, state, spec, settings, executor = open_folder(args, 'tune', 'study', load)
    except ValueError as error:
        print(f'cfc-tune: {error}', file=sys.stderr)
        return EXIT_BAD_INPUT
    started = time.time()
    name = os.path.splitext(os.path.basename(spec.source))[0]
    print(f'cfc-tune: {settings["trials"]} trials of {settings["metric"]} '
          f'({settings["direction"]}) on {executor.where}; folder {folder}', flush=True)
    interrupted = True
    try:
        study, interrupted = run_study(spec, settings, folder, state, executor, name,
                                       say=lambda line: print(line, flush=True))
    finally:
        if not interrupted:
            executor.close()
        finish(folder, state, started, executor.where, interrupted)
    best = write_trials(folder, study, settings)
    if interrupted:
        print(f'cfc-tune: interrupted; scripts/cfc-tune --resume {folder} goes on',
              file=sys.stderr)
        return EXIT_INTERRUPTED
    if best is None:
        print('cfc-tune: no trial met the constraints; trials in '
              f'{os.path.join(folder, "trials.csv")}', file=sys.stderr)
        return EXIT_FAILED
    experiment = write_best(folder, spec, best)
    values = ', '.join(f'{key}={value:.6g}' for key, value in best.params.items())
    print(f'cfc-tune: best trial {best.number} ({best.user_attrs.get("run")}): '
          f'{settings["metric"]} = {best.value:.6g} at {values}; experiment {experiment}',
          flush=True)
    return EXIT_OK


if __name__ == '__main__':
    sys.exit(main())
