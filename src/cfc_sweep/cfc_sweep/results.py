"""
A sweep's results: ``results.csv`` (one row per run), ``sweep.json``, the figures.

``results.csv`` has the run's id and seed, the varied values, its status, exit code, wall
time and host, and every metric of its ``metrics.json``, flattened with dotted names
(``follower_max_lag.f1.lag``; a list as JSON text). Rows come in the points' order; a
run that did not finish has its metrics empty.

The figures (``figures/``): each chosen metric against each varied key (every run a dot,
the mean over seeds a line), and, when two keys vary on a grid, a heat map of the
metric's mean over the grid.
"""

import csv
import json
import math
import os

FIXED_COLUMNS = ('id', 'seed')
RUN_COLUMNS = ('status', 'exit_code', 'wall_time', 'host')
OK = ('completed', 'time limit')


def flatten(metrics, prefix=''):
    """Return {dotted name: value} of a metrics mapping (nested mappings flattened)."""
    flat = {}
    for key, value in (metrics or {}).items():
        name = f'{prefix}{key}'
        if isinstance(value, dict):
            flat.update(flatten(value, f'{name}.'))
        elif isinstance(value, (list, tuple)):
            flat[name] = json.dumps(value)
        else:
            flat[name] = value
    return flat


def write_results(folder, keys, points, runs):
    """
    Write ``results.csv``; return its rows ({column: value}).

    ``points`` are the sweep's points (id, values, seed) as ``sweep.json`` holds them,
    ``runs`` maps ids to their entries (status, exit_code, wall_time, host, metrics).
    """
    rows, metric_names = [], []
    for point in points:
        run = runs.get(point['id'], {})
        row = {'id': point['id'], 'seed': point['seed'], **point['values']}
        row.update({column: run.get(column, 'pending') if column == 'status'
                    else run.get(column, '') for column in RUN_COLUMNS})
        flat = flatten(run.get('metrics'))
        for name in flat:
            if name not in metric_names:
                metric_names.append(name)
        row.update(flat)
        rows.append(row)
    columns = [*FIXED_COLUMNS, *keys, *RUN_COLUMNS, *sorted(metric_names)]
    path = os.path.join(folder, 'results.csv')
    with open(path + '.part', 'w', newline='') as handle:
        writer = csv.DictWriter(handle, fieldnames=columns, restval='')
        writer.writeheader()
        for row in rows:
            writer.writerow({key: '' if value is None else value for key, value in row.items()})
    os.replace(path + '.part', path)
    return rows


def metric_value(value):
    """Return a metric's value as a float if it is a finite number, else None."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    return float(value) if math.isfinite(value) else None


def write_figures(folder, keys, rows, metrics):
    """Draw each metric against each key, and the heat maps of a two-key grid."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    figures = os.path.join(folder, 'figures')
    os.makedirs(figures, exist_ok=True)
    written = []
    done = [row for row in rows if row.get('status') in OK]
    for metric in metrics:
        values = [(row, metric_value(row.get(metric))) for row in done]
        values = [(row, value) for row, value in values if value is not None]
        if not values:
            continue
        for key in keys:
            figure, axes = plt.subplots(figsize=(6.0, 4.0))
            xs = [row[key] for row, _ in values]
            axes.plot(xs, [value for _, value in values], 'o', alpha=0.6, label='runs')
            means = {}
            for x, (_, value) in zip(xs, values):
                means.setdefault(x, []).append(value)
            ordered = sorted(means)
            axes.plot(ordered, [sum(means[x]) / len(means[x]) for x in ordered], '-',
                      label='mean over the other keys and seeds')
            axes.set_xlabel(key)
            axes.set_ylabel(metric)
            axes.grid(True, alpha=0.3)
            axes.legend(fontsize=8)
            figure.tight_layout()
            name = f'{metric}_vs_{key}.png'
            figure.savefig(os.path.join(figures, name), dpi=100)
            plt.close(figure)
            written.append(name)
        if len(keys) == 2:
            name = _heat_map(plt, figures, keys, values, metric)
            if name:
                written.append(name)
    return written


def _heat_map(plt, figures, keys, values, metric):
    first = sorted({row[keys[0]] for row, _ in values})
    second = sorted({row[keys[1]] for row, _ in values})
    if len(first) * len(second) > 400 or len(first) < 2 or len(second) < 2:
        return None  # not a grid (a hypercube's points are all different)
    cells = {}
    for row, value in values:
        cells.setdefault((row[keys[0]], row[keys[1]]), []).append(value)
    grid = [[sum(cells[(a, b)]) / len(cells[(a, b)]) if (a, b) in cells else math.nan
             for a in first] for b in second]
    figure, axes = plt.subplots(figsize=(6.0, 4.5))
    image = axes.imshow(grid, origin='lower', aspect='auto', cmap='viridis')
    axes.set_xticks(range(len(first)), [f'{a:g}' for a in first])
    axes.set_yticks(range(len(second)), [f'{b:g}' for b in second])
    axes.set_xlabel(keys[0])
    axes.set_ylabel(keys[1])
    for j, row in enumerate(grid):
        for i, value in enumerate(row):
            if math.isfinite(value):
                axes.text(i, j, f'{value:.3g}', ha='center', va='center', fontsize=7,
                          color='white')
    figure.colorbar(image, label=metric)
    figure.tight_layout()
    name = f'{metric}_map.png'
    figure.savefig(os.path.join(figures, name), dpi=100)
    plt.close(figure)
    return name
