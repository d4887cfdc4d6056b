"""
The figures of a run, drawn from its bag (`analysis.read_run`) with matplotlib.

- ``positions.png``: every vehicle's track over the leader's path (seed Figs. 6-2 ... 6-19);
- ``potential_energy.png``: the linear-spring energy of eq. 4-42 over time, the
  torsional energy beside it (seed Figs. 6-20 ... 6-23);
- ``free_length_errors.png``: each edge's DL - |L| over time (seed Figs. 4-10, 4-11).
"""

import os

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402


def _save(figure, axes, path, xlabel, ylabel, title, columns=1):
    axes.set_xlabel(xlabel)
    axes.set_ylabel(ylabel)
    axes.set_title(title)
    axes.grid(True, alpha=0.3)
    if axes.get_legend_handles_labels()[0]:
        axes.legend(loc='best', fontsize='small', ncol=columns)
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


def plot_positions(data, path, title=''):
    figure, axes = plt.subplots(figsize=(8, 6))
    if data.path is not None:
        axes.plot(data.path[:, 0], data.path[:, 1], color='0.7', linewidth=3,
                  label='path', zorder=0)
    for name, series in data.poses.items():
        axes.plot(series[:, 1], series[:, 2], linewidth=1.2, label=name)
        axes.plot(series[0, 1], series[0, 2], 'o', color=axes.lines[-1].get_color(),
                  markersize=4)
    axes.set_aspect('equal', adjustable='datalim')
    _save(figure, axes, path, 'x [m]', 'y [m]', title or 'Vehicle positions')


def plot_energy(data, path, title=''):
    figure, axes = plt.subplots(figsize=(8, 4))
    if data.potential_energy is not None:
        t = data.energy_t - data.start_time
        axes.plot(t, data.potential_energy, label='linear springs (eq. 4-42)')
        axes.plot(t, data.torsional_energy, label='torsional springs', alpha=0.7)
    _save(figure, axes, path, 'time since start [s]', 'potential energy [J]',
          title or 'Potential energy')


def plot_free_length_errors(data, path, title=''):
    figure, axes = plt.subplots(figsize=(8, 4))
    if data.free_length_errors is not None:
        t = data.energy_t - data.start_time
        for index, name in enumerate(data.edge_names):
            axes.plot(t, data.free_length_errors[:, index], label=name, linewidth=1.0)
    _save(figure, axes, path, 'time since start [s]', 'free-length error DL - |L| [m]',
          title or 'Free-length errors', columns=2)


def plot_run(data, folder, title=''):
    """Write the three figures of a run into ``folder``; return their paths."""
    os.makedirs(folder, exist_ok=True)
    paths = {}
    for stem, function in (('positions', plot_positions), ('potential_energy', plot_energy),
                           ('free_length_errors', plot_free_length_errors)):
        paths[stem] = os.path.join(folder, f'{stem}.png')
        function(data, paths[stem], title=f'{title}: {stem.replace("_", " ")}' if title
                 else '')
    return paths
