"""
The figures of a run, drawn from its bag (`analysis.read_run`) with matplotlib.

- ``positions.png``: every vehicle's track over the leader's path (seed Figs. 6-2 ... 6-19),
  with the run's obstacles;
- ``potential_energy.png``: the linear-spring energy of eq. 4-42 over time, the
  torsional energy beside it (seed Figs. 6-20 ... 6-23), and the obstacles' repulsion
  potential when there are obstacles;
- ``free_length_errors.png``: each edge's DL - |L| over time (seed Figs. 4-10, 4-11).

The energy and error figures shade each formation change (from its start to its end).

Comparisons of several runs in one figure (``scripts/cfc-bag compare``, the matrix
report): the potential energy of each run (seed Figs. 4-8, 4-9, 6-20 ... 6-23), the RMS
free-length error of each run (Figs. 4-10, 4-11), and the orientation error of each
run's shape about its leader (the seed's claim about the torsional springs).
"""

from concurrent.futures import ProcessPoolExecutor
import math
import multiprocessing
import os

from cfc_core.body import body_corners
from cfc_core.energy import ORIENTATION_HELD
from cfc_core.parameters import VehicleParameters
import matplotlib
import matplotlib.collections
import matplotlib.patches
import numpy as np

from .analysis import free_length_error_rms, orientation_errors, pose_at, run_shape
from .shape import corners

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402, I100

SNAPSHOT_EVERY = 10.0  # [s] the formation's bodies drawn this often along the path
FIGURE_WIDTH = 11.0  # [in] of a positions figure; its height follows the data's extent
VIEW_MARGIN = 4.0  # [m] around the data
MIN_ASPECT, MAX_ASPECT = 0.2, 0.8  # the view's height over its width
LEGEND_ROW = 0.35  # [in] at the foot of a figure whose legend is below its axes


def _save(figure, axes, path, xlabel, ylabel, title, columns=1, below=False):
    axes.set_xlabel(xlabel)
    axes.set_ylabel(ylabel)
    axes.set_title(title)
    axes.grid(True, alpha=0.3)
    handles, labels = axes.get_legend_handles_labels()
    room = 0.0
    if handles and below:  # off the data: a row along the figure's foot
        figure.legend(handles, labels, loc='lower center', fontsize='small', ncol=columns,
                      frameon=False)
        room = LEGEND_ROW / figure.get_size_inches()[1]
    elif handles:
        axes.legend(loc='best', fontsize='small', ncol=columns)
    figure.tight_layout(rect=(0.0, room, 1.0, 1.0))
    figure.savefig(path, dpi=120)
    plt.close(figure)


def _mark_changes(axes, data):
    """Shade every formation change of the run, labelled with its new formation."""
    for index, (start, end, name) in enumerate(data.changes):
        axes.axvspan(start - data.start_time, end - data.start_time, color='tab:purple',
                     alpha=0.12, label=f'change to {name}' if index < 4 else None)


def draw_obstacles(axes, obstacles):
    """Draw the `cfc_core.obstacles.Obstacle` discs (grey, labelled once); return them."""
    return [axes.add_patch(matplotlib.patches.Circle(
        (obstacle.x, obstacle.y), obstacle.radius, color='0.35', alpha=0.8, zorder=1,
        label='obstacles' if index == 0 else None))
        for index, obstacle in enumerate(obstacles)]


def plot_positions(data, path, title='', vehicle=None, every=SNAPSHOT_EVERY):
    """
    Draw the vehicles' paths at equal aspect, the view fitted to them, with snapshots.

    Every ``every`` seconds from the leader's start, each vehicle's body outline
    (`cfc_core.body.body_corners`, ``vehicle`` a `VehicleParameters`, default the
    defaults) and thin lines from the leader to each vehicle show the formation's shape.
    The view fits the paths and obstacles at equal aspect, its height between
    `MIN_ASPECT` and `MAX_ASPECT` of its width (a long straight run is a wide strip, not
    a thin band in a tall frame), and the figure takes the view's shape.
    """
    vehicle = vehicle or VehicleParameters()
    series = {name: poses for name, poses in data.poses.items() if len(poses)}
    points = [poses[:, 1:3] for poses in series.values()]
    points += [np.array([[o.x - o.radius, o.y - o.radius], [o.x + o.radius, o.y + o.radius]])
               for o in data.obstacles]
    if points:
        every_point = np.vstack(points)
        low, high = every_point.min(axis=0) - VIEW_MARGIN, every_point.max(axis=0) + VIEW_MARGIN
    else:
        low, high = np.array([-1.0, -1.0]), np.array([1.0, 1.0])
    span = np.maximum(high - low, 1.0)
    # At equal aspect; a strip thinner than MIN_ASPECT of its length gets more y about its
    # middle, so that the formation stays readable and the frame is not mostly margin.
    aspect = float(np.clip(span[1] / span[0], MIN_ASPECT, MAX_ASPECT))
    if span[1] < aspect * span[0]:
        middle = 0.5 * (low[1] + high[1])
        low[1], high[1] = middle - 0.5 * aspect * span[0], middle + 0.5 * aspect * span[0]
    elif span[1] > aspect * span[0]:
        middle = 0.5 * (low[0] + high[0])
        low[0], high[0] = middle - 0.5 * span[1] / aspect, middle + 0.5 * span[1] / aspect
    figure, axes = plt.subplots(figsize=(FIGURE_WIDTH, FIGURE_WIDTH * aspect + 1.6))
    draw_obstacles(axes, data.obstacles)
    if data.path is not None:
        axes.plot(data.path[:, 0], data.path[:, 1], color='0.7', linewidth=3,
                  label='path', zorder=0)
    colours = {}
    for name, poses in series.items():
        axes.plot(poses[:, 1], poses[:, 2], linewidth=1.0, label=name)
        colours[name] = axes.lines[-1].get_color()
        axes.plot(poses[0, 1], poses[0, 2], 'o', color=colours[name], markersize=3)
    leader = series.get(data.leader)
    if leader is not None and every > 0.0:
        end = min(poses[-1, 0] for poses in series.values())
        lines, bodies, edges = [], [], []
        for instant in np.arange(data.start_time, end, every):
            for line, body, colour in _snapshot(series, data.leader, instant, vehicle,
                                                colours):
                if line is not None:
                    lines.append(line)
                bodies.append(body)
                edges.append(colour)
        # One artist for every line and one for every body: drawn as the separate lines
        # and outlines would be, in a fraction of the time.
        axes.add_collection(matplotlib.collections.LineCollection(
            lines, colors='0.55', linewidths=0.5, zorder=2))
        axes.add_collection(matplotlib.collections.PolyCollection(
            bodies, closed=True, facecolors='none', edgecolors=edges, linewidths=0.8,
            zorder=3))
    axes.set_xlim(low[0], high[0])
    axes.set_ylim(low[1], high[1])
    axes.set_aspect('equal', adjustable='box')
    _save(figure, axes, path, 'x [m]', 'y [m]', title or 'Vehicle positions', columns=8,
          below=True)


def _snapshot(series, leader, instant, vehicle, colours):
    """
    Return each vehicle's (line from the leader, body, colour) at ``instant`` [s].

    The line is the segment from the leader's reference point to the vehicle's (None for
    the leader), the body its corners (`cfc_core.body.body_corners`); nothing when the
    leader has no pose then.
    """
    at = {name: pose_at(poses, instant) for name, poses in series.items()
          if poses[0, 0] <= instant <= poses[-1, 0]}
    if leader not in at:
        return []
    return [(None if name == leader else [at[leader][:2], (x, y)],
             body_corners(x, y, yaw, vehicle), colours[name])
            for name, (x, y, yaw) in at.items()]


def plot_energy(data, path, title=''):
    figure, axes = plt.subplots(figsize=(8, 4))
    if data.potential_energy is not None:
        t = data.energy_t - data.start_time
        axes.plot(t, data.potential_energy, label='linear springs (eq. 4-42)')
        axes.plot(t, data.torsional_energy, label='torsional springs', alpha=0.7)
        if data.obstacles:
            axes.plot(t, data.obstacle_energy, label='obstacle repulsion', alpha=0.7)
        if data.vehicle_energy is not None and np.any(data.vehicle_energy > 0.0):
            axes.plot(t, data.vehicle_energy, label='vehicle repulsion', alpha=0.7)
    _mark_changes(axes, data)
    _save(figure, axes, path, 'time since start [s]', 'potential energy [J]',
          title or 'Potential energy')


def plot_free_length_errors(data, path, title=''):
    figure, axes = plt.subplots(figsize=(8, 4))
    if data.free_length_errors is not None:
        t = data.energy_t - data.start_time
        for index, name in enumerate(data.edge_names):
            axes.plot(t, data.free_length_errors[:, index], label=name, linewidth=1.0)
    _mark_changes(axes, data)
    _save(figure, axes, path, 'time since start [s]', 'free-length error DL - |L| [m]',
          title or 'Free-length errors', columns=2)


def plot_run(data, folder, title='', jobs=1):
    """
    Write the three figures of a run into ``folder``; return their paths.

    ``jobs`` at a time (`draw_all`: a run's figure drawer draws them side by side).
    """
    os.makedirs(folder, exist_ok=True)
    paths, draws = {}, []
    for stem, function in (('positions', plot_positions), ('potential_energy', plot_energy),
                           ('free_length_errors', plot_free_length_errors)):
        paths[stem] = os.path.join(folder, f'{stem}.png')
        figure_title = f'{title}: {stem.replace("_", " ")}' if title else ''
        draws.append((paths[stem], lambda path, function=function, figure_title=figure_title:
                      function(data, path, title=figure_title)))
    draw_all(draws, jobs)
    return paths


# The figures a forked worker of `draw_all` draws: the parent's, as it was at the fork.
_DRAWS = []


def draw_all(draws, jobs=None):
    """
    Call each ``draw(path)`` of ``draws``, ``jobs`` at a time in forked processes.

    A figure's closure holds its runs' data: a forked worker has it, nothing is pickled
    but an index. Without fork (or with one job) they are drawn here, in order. An error
    in one is raised here, as a draw in this process would raise it. ``jobs`` None: one
    per core.
    """
    global _DRAWS
    jobs = min(jobs or os.cpu_count() or 1, len(draws))
    if jobs <= 1 or 'fork' not in multiprocessing.get_all_start_methods():
        for path, draw in draws:
            draw(path)
        return
    _DRAWS = draws
    try:
        with ProcessPoolExecutor(jobs, mp_context=multiprocessing.get_context('fork')) as pool:
            list(pool.map(_draw_one, range(len(draws))))
    finally:
        _DRAWS = []


def _draw_one(index):
    path, draw = _DRAWS[index]
    draw(path)


def plot_energy_comparison(runs, path, title=''):
    """
    Draw the linear-spring potential energy (eq. 4-42) of several runs in one figure.

    Parameters
    ----------
    runs : list of (str, RunData)
        A label and the data of each run.
    path : str
        The PNG file to write.
    title : str
        The figure's title.

    """
    figure, axes = plt.subplots(figsize=(8, 4))
    for label, data in runs:
        if data.potential_energy is not None:
            axes.plot(data.energy_t - data.start_time, data.potential_energy, label=label,
                      linewidth=1.0)
    _save(figure, axes, path, 'time since start [s]', 'potential energy (eq. 4-42) [J]',
          title or 'Potential energy', columns=2)


def plot_free_length_error_comparison(runs, path, title=''):
    """
    Draw the RMS over the edges of DL - |L| (`analysis.free_length_error_rms`) per run.

    ``runs`` is a list of (label, RunData); the figure goes to ``path``.
    """
    figure, axes = plt.subplots(figsize=(8, 4))
    for label, data in runs:
        rms = free_length_error_rms(data)
        if rms.size:
            axes.plot(data.energy_t - data.start_time, rms, label=label, linewidth=1.0)
    _save(figure, axes, path, 'time since start [s]',
          'free-length error, RMS over edges [m]', title or 'Free-length errors', columns=2)


def plot_orientation_comparison(runs, path, title=''):
    """
    Draw each run's orientation error (`analysis.orientation_errors`) in degrees.

    ``runs`` is a list of (label, RunData, Formation or None); None takes the shape at
    the start as the desired one. The figure goes to ``path``.
    """
    figure, axes = plt.subplots(figsize=(8, 4))
    for label, data, formation in runs:
        t, angles = orientation_errors(data, formation)
        if t.size:
            axes.plot(t, np.degrees(angles), label=label, linewidth=1.0)
    _save(figure, axes, path, 'time since start [s]', 'orientation error [deg]',
          title or "Rotation of the shape about the leader, from the leader's heading",
          columns=2)


def plot_follow_angle_comparison(runs, path, title='', shade_corners=False):
    """
    Draw each run's follow-angle error, RMS over its followers (`analysis.run_shape`) [deg].

    ``runs`` is a list of (label, RunData, Formation or None); the torsion claim's held
    bound (`cfc_core.energy.ORIENTATION_HELD`) is drawn dashed, and with
    ``shade_corners`` the first run's corners (`shape.corners`) are shaded. The figure
    goes to ``path``.
    """
    figure, axes = plt.subplots(figsize=(10, 4))
    shaded = not shade_corners
    for label, data, formation in runs:
        shape = run_shape(data, formation)
        if shape is not None and shape.t.size:
            axes.plot(shape.t, np.degrees(shape.error), label=label, linewidth=1.0)
            if not shaded:
                for index, (start, end) in enumerate(corners(shape.t, shape.heading)):
                    axes.axvspan(start, end, color='0.85', zorder=0,
                                 label='corners' if index == 0 else None)
                shaded = True
    axes.axhline(math.degrees(ORIENTATION_HELD), color='0.4', linestyle='--', linewidth=0.8,
                 label='held bound')
    _save(figure, axes, path, 'time since start [s]',
          'follow-angle error, RMS over followers [deg]',
          title or "Followers' follow-angle errors, from the leader's heading", columns=2)


def plot_comparison(runs, folder, title=''):
    """
    Write the three comparison figures of several runs into ``folder``; return their paths.

    ``runs`` is a list of (label, RunData, Formation or None). The figures are
    ``potential_energy.png``, ``free_length_errors.png`` and ``orientation_errors.png``.
    """
    os.makedirs(folder, exist_ok=True)
    paths = {stem: os.path.join(folder, f'{stem}.png') for stem in (
        'potential_energy', 'free_length_errors', 'orientation_errors')}
    prefix = f'{title}: ' if title else ''
    plot_energy_comparison([run[:2] for run in runs], paths['potential_energy'],
                           f'{prefix}potential energy' if title else '')
    plot_free_length_error_comparison([run[:2] for run in runs], paths['free_length_errors'],
                                      f'{prefix}free-length errors' if title else '')
    plot_orientation_comparison(runs, paths['orientation_errors'],
                                f'{prefix}orientation errors' if title else '')
    return paths
