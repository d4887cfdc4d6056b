"""
A recorded run as a moving picture: ``scripts/cfc-bag animate BAG [-o FILE]``.

Every frame shows, in the ``map`` frame, the leader's path, each vehicle's body as it
was recorded (the rectangle of `cfc_core.body`, the leader in magenta), each spring as a
line between its two vehicles coloured by its stretch (free-length error over desired
length: blue compressed, red stretched, grey at rest), the obstacles while they are in
force (an obstacle set applies from its stamp: `cfc_core.obstacles`), the vehicles'
repulsion as a dotted line between two bodies closer than its sensing range
(`cfc_core.vehicle_repulsion`, the run's formation's, else the default), and the
simulated time. The view follows the formation. GIF needs nothing more (Pillow, with
matplotlib); MP4 needs an ``ffmpeg`` on the PATH.
"""

import math
import os
import sys

from cfc_core.body import body_corners, separation
from cfc_core.parameters import VehicleParameters
from cfc_core.vehicle_repulsion import DEFAULT_VEHICLE_REPULSION
import matplotlib

matplotlib.use('Agg')
from matplotlib import animation as mpl_animation  # noqa: E402 (after the backend)
from matplotlib import pyplot  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402
from matplotlib.patches import Polygon  # noqa: E402
import numpy as np  # noqa: E402

from .analysis import obstacles_in_force, pose_at  # noqa: E402
from .plots import draw_obstacles  # noqa: E402

FORMATS = ('.gif', '.mp4')
STRAIN_SCALE = 0.2  # stretch at which a spring's colour is full
MARGIN = 6.0  # [m] of view around the formation


class AnimationError(ValueError):
    """A bag or request that cannot be animated (the message is one line)."""


def frame_times(data, fps, speed):
    """Return the simulated times [s] of the frames: ``speed`` x real time at ``fps``."""
    start = max(series[0, 0] for series in data.poses.values())
    end = min(series[-1, 0] for series in data.poses.values())
    if end <= start:
        return np.array([start])
    return np.arange(start, end + 1e-9, speed / fps)


def repulsion_range_of(formation):
    """
    Return the sensing range [m] of ``formation``'s vehicle repulsion (0: it is off).

    None (no formation on record) gives the default law's.
    """
    if formation is None:
        return DEFAULT_VEHICLE_REPULSION.sensing_range
    law = formation.vehicle_repulsion
    return law.sensing_range if law.gain > 0.0 else 0.0


def animate(data, path, vehicle=None, fps=10.0, speed=4.0, title='', progress=None,
            repulsion_range=DEFAULT_VEHICLE_REPULSION.sensing_range):
    """
    Render the run in ``data`` (`analysis.RunData`) to ``path`` (.gif or .mp4).

    ``repulsion_range`` [m]: the vehicles' repulsion's sensing range (0: none drawn).

    ``speed`` is simulated seconds per second of the animation; ``progress(done, total)``
    is called after each frame. Returns the number of frames. Raises AnimationError for
    a run without poses, an unknown format or an MP4 without ffmpeg.
    """
    extension = os.path.splitext(path)[1].lower()
    if extension not in FORMATS:
        raise AnimationError(f'{path}: the animation is a .gif or an .mp4, not '
                             f'{extension or "a file without extension"}')
    if extension == '.mp4' and not mpl_animation.FFMpegWriter.isAvailable():
        raise AnimationError(f'{path}: an MP4 needs ffmpeg on the PATH (apt-get install '
                             'ffmpeg); a .gif needs nothing more')
    if not data.poses:
        raise AnimationError('the bag holds no vehicle poses (no <v>/odom or <v>/pose)')
    if not (fps > 0.0 and speed > 0.0 and math.isfinite(fps) and math.isfinite(speed)):
        raise AnimationError(f'--fps and --speed must be > 0, not {fps:g} and {speed:g}')
    vehicle = vehicle or VehicleParameters()
    times = frame_times(data, fps, speed)
    names = data.vehicles
    figure, axes = pyplot.subplots(figsize=(6.4, 6.4), dpi=80)
    axes.set_aspect('equal')
    axes.set_xlabel('x [m] (map)')
    axes.set_ylabel('y [m]')
    axes.set_title(title or 'cfc run')
    if data.path is not None and len(data.path):
        axes.plot(data.path[:, 0], data.path[:, 1], color='0.6', linewidth=1.0,
                  linestyle='--', label="leader's path")
    discs = draw_obstacles(axes, data.obstacles)
    present = obstacles_in_force(data, times)
    repelled = LineCollection([], colors='#d62728', linewidths=1.0, linestyles=':',
                              zorder=2, label="vehicles' repulsion acts")
    axes.add_collection(repelled)
    bodies = {}
    for name in names:
        leader = name == data.leader
        bodies[name] = axes.add_patch(Polygon(
            np.zeros((4, 2)), closed=True, facecolor='#e6339a' if leader else '#f2cc19',
            edgecolor='black', linewidth=0.8, zorder=3))
    labels = {name: axes.text(0.0, 0.0, name, fontsize=7, zorder=4) for name in names}
    edges = [tuple(edge.split('-', 1)) for edge in data.edge_names]
    edges = [(a, b) for a, b in edges if a in data.poses and b in data.poses]
    springs = LineCollection([], cmap='coolwarm_r', linewidths=1.5, zorder=2)
    springs.set_clim(-STRAIN_SCALE, STRAIN_SCALE)
    axes.add_collection(springs)
    figure.colorbar(springs, ax=axes, shrink=0.6,
                    label='(DL - |L|) / DL: red stretched, blue compressed')
    clock = axes.text(0.02, 0.97, '', transform=axes.transAxes, va='top', fontsize=9)

    def draw(index):
        t = times[index]
        places = {}
        for name in names:
            x, y, yaw = pose_at(data.poses[name], t)
            places[name] = (x, y)
            bodies[name].set_xy(body_corners(x, y, yaw, vehicle))
            labels[name].set_position((x + 0.8, y + 0.8))
        # the springs in force at t (a formation change adds and removes some)
        shown, strains = [], []
        if data.free_length_errors is not None and data.energy_t is not None:
            row = min(int(np.searchsorted(data.energy_t, t)), len(data.energy_t) - 1)
            for k, edge in enumerate(data.edge_names):
                a, b = edge.split('-', 1)
                error = data.free_length_errors[row, k]
                if (a, b) in edges and np.isfinite(error):
                    shown.append((places[a], places[b]))
                    strains.append(error / data.desired_lengths[k])
        springs.set_segments(shown)
        springs.set_array(np.array(strains))
        for disc, there in zip(discs, present[index]):
            disc.set_visible(bool(there))
        poses = {name: pose_at(data.poses[name], t) for name in names}
        repelled.set_segments([
            (places[a], places[b]) for i, a in enumerate(names) for b in names[i + 1:]
            if repulsion_range > 0.0
            and separation(poses[a], poses[b], vehicle)[0] < repulsion_range])
        points = np.array(list(places.values()))
        centre = 0.5 * (points.min(axis=0) + points.max(axis=0))
        half = 0.5 * float(np.max(points.max(axis=0) - points.min(axis=0))) + MARGIN
        axes.set_xlim(centre[0] - half, centre[0] + half)
        axes.set_ylim(centre[1] - half, centre[1] + half)
        clock.set_text(f't = {t - data.start_time:6.1f} s')
        return []

    movie = mpl_animation.FuncAnimation(figure, draw, frames=len(times), blit=False)
    writer = (mpl_animation.PillowWriter(fps=fps) if extension == '.gif'
              else mpl_animation.FFMpegWriter(fps=fps))
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    partial = f'{path}.part{extension}'
    try:
        movie.save(partial, writer=writer,
                   progress_callback=(lambda done, total: progress(done + 1, total))
                   if progress else None)
        os.replace(partial, path)
    finally:
        pyplot.close(figure)
        if os.path.exists(partial):
            os.remove(partial)
    return len(times)


def progress_bar(stream=sys.stderr, width=30):
    """
    Return a ``progress(done, total)`` that shows how far the rendering is.

    On a terminal a bar redrawn in place on one line; elsewhere (a log) a line at every
    tenth of the frames.
    """
    tty = stream.isatty()
    shown = [-1]

    def show(done, total):
        step = int(10 * done / max(total, 1)) if not tty else int(width * done / max(total, 1))
        if step == shown[0] and done < total:
            return
        shown[0] = step
        if tty:
            filled = int(round(width * done / max(total, 1)))
            stream.write(f'\ranimate: [{"#" * filled}{"." * (width - filled)}] '
                         f'{done}/{total} frames' + ('\n' if done >= total else ''))
        else:
            stream.write(f'animate: {done}/{total} frames\n')
        stream.flush()
    return show
