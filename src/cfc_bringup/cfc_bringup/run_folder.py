"""
A run folder: made empty, analysed at the end, ``run.json`` written; the progress shown.

Shared by both engines (`cfc_bringup.runner` over DDS, `cfc_bringup.direct`), free of
ROS: the direct engine loads no rclpy.
"""

import json
import math
import os
import shutil
import sys
import time

from cfc_analysis.analysis import compute_metrics, hand_off as leave_for_report, read_run
import yaml

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130

# Where a finished run leaves the data its analysis read from its bag (`hand_off`), for
# the process that forked it: the matrix's report then does not read the bag again.
_HANDOFF = None


def hand_off(folder):
    """Leave each run's decoded bag in ``folder`` (`cfc_analysis.analysis.hand_off`)."""
    global _HANDOFF
    _HANDOFF = folder


def prepare_output(folder, overwrite):
    """
    Make an empty run folder; refuse one that already holds a run unless ``overwrite``.

    Raises
    ------
    ValueError
        If the folder holds files and ``overwrite`` is false.

    """
    if os.path.exists(folder) and os.listdir(folder):
        if not overwrite:
            raise ValueError(f'{folder}: output folder already holds a run '
                             f'(use --overwrite to replace it)')
        shutil.rmtree(folder)
    os.makedirs(os.path.join(folder, 'logs'), exist_ok=True)


def write_config(output, experiment, **extra):
    """Write ``config.yaml``: the experiment as the run used it, in full, and ``extra``."""
    resolved = experiment.resolved()
    resolved.update(output=output, **extra)
    with open(os.path.join(output, 'config.yaml'), 'w') as handle:
        yaml.safe_dump(resolved, handle, sort_keys=False)


def finish_run(output, experiment, status, message, record, wall_time, sim_time, log,
               figures=None, data=None):
    """
    Analyse the bag of a finished run (metrics.json, figures), write run.json, report.

    Shared by both engines. ``figures``: a `figure_drawer.FigureDrawer`, which draws the
    figures while the metrics are computed; None: drawn here. ``data``: the `RunData` of
    the bag, decoded as it was written (`analysis.RunTap`); None: read from the bag.
    Returns the exit code of the status.
    """
    bag = os.path.join(output, 'bag')
    if str(record.get('bag', '')).startswith('recorded on another host'):
        pass  # nothing to analyse here
    elif not os.path.exists(os.path.join(bag, 'metadata.yaml')):
        record['bag'] = 'incomplete: the recorder did not close it (scripts/cfc-bag recover)'
    else:
        record['bag'] = bag
        try:
            if data is None:
                data = read_run(bag)
            drawn = os.path.join(output, 'figures')
            handed = figures is not None and figures.draw(data, drawn, experiment.name)
            metrics = compute_metrics(data, experiment.vehicle, experiment.formation)
            metrics['status'] = status
            with open(os.path.join(output, 'metrics.json'), 'w') as handle:
                json.dump(_plain(metrics), handle, indent=2)
            failed = figures.wait() if handed else False
            if failed is False:  # not handed over, or its process was killed
                from cfc_analysis.plots import plot_run  # matplotlib: only now
                plot_run(data, drawn, experiment.name)
            elif failed:
                record['analysis_error'] = failed
            if _HANDOFF is not None:
                leave_for_report(_HANDOFF, output, data)
        except KeyboardInterrupt:  # Ctrl-C while analysing: the run is recorded anyway
            record['analysis_error'] = 'interrupted (the bag is complete: scripts/cfc-bag ' \
                                       'metrics and plot analyse it again)'
            status = record['status'] = 'interrupted'
        except Exception as error:  # noqa: B902 (the run record says what went wrong)
            record['analysis_error'] = f'{type(error).__name__}: {error}'
    code = {'completed': EXIT_OK, 'time limit': EXIT_OK,
            'interrupted': EXIT_INTERRUPTED}.get(status, EXIT_FAILED)
    record['exit_code'] = code
    write_record(output, record)
    summary = f'{experiment.name}: {status}'
    if message:
        summary += f': {message}'
    log(summary + f' ({wall_time:.1f} s wall, {sim_time:.1f} s simulated)')
    log(f'  bag:     {bag if record.get("bag") == bag else record.get("bag")}')
    if os.path.isdir(os.path.join(output, 'figures')):
        log(f'  figures: {os.path.join(output, "figures")}')
    if os.path.exists(os.path.join(output, 'metrics.json')):
        log(f'  metrics: {os.path.join(output, "metrics.json")}')
    return code


def write_record(output, record):
    """Write ``run.json`` atomically (as `cfc_bringup.matrix` writes ``matrix.json``)."""
    write_json(os.path.join(output, 'run.json'), record)


def write_json(path, record):
    """Write a JSON record atomically: a reader sees the old file or the new one, whole."""
    with open(path + '.tmp', 'w') as handle:
        json.dump(record, handle, indent=2)
    os.replace(path + '.tmp', path)


class ProgressDisplay:
    """A progress bar on a terminal (tqdm), else a line every 10 s of wall time."""

    def __init__(self, name, show, log):
        self.name = name
        self.log = log
        self.bar = None
        self.last_print = time.monotonic()
        if show:
            from tqdm import tqdm
            self.bar = tqdm(total=100, unit='%', bar_format='{l_bar}{bar}| {postfix}',
                            desc=name, file=sys.stderr)

    @staticmethod
    def line(name, sim_time, fraction, energy):
        energy = '-' if energy is None else f'{energy:8.4f} J'
        return (f'{name}: t {sim_time:6.1f} s  leader {100.0 * fraction:5.1f} %  '
                f'potential energy {energy}')

    def show(self, sim_time, fraction, energy):
        text = self.line(self.name, sim_time, fraction, energy)
        if self.bar is not None:
            self.bar.n = round(100.0 * fraction, 1)
            self.bar.set_postfix_str(text.split(': ', 1)[1])
        elif time.monotonic() - self.last_print >= 10.0:
            self.log(text)
            self.last_print = time.monotonic()

    def close(self):
        if self.bar is not None:
            self.bar.close()


def _plain(value):
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
