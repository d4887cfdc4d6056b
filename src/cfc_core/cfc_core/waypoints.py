"""
The waypoint file of a trajectory (SPEC section 3, seed ch. 5) and its loader.

A waypoint file is YAML (``config/trajectories/README.md`` describes it)::

    name: straight                  # optional, a short label
    description: seed experiment 1  # optional, free text
    frame_id: map                   # the frame the coordinates are in
    waypoints:                      # at least two (x, y) pairs [m]
      - [0.0, 0.0]
      - [150.0, 0.0]

`load_waypoints` checks everything that does not depend on the vehicle: the fields, the
shape and the values of every waypoint. Whether the path through the waypoints can be
driven with the vehicle's turning radius is the path generator's concern
(`cfc_core.path.generate_path`).
"""

from dataclasses import dataclass
import math

from cfc_core.yaml_io import check_keys, load_yaml
import numpy as np

REQUIRED_KEYS = ('frame_id', 'waypoints')
OPTIONAL_KEYS = ('name', 'description')
KNOWN_KEYS = REQUIRED_KEYS + OPTIONAL_KEYS


@dataclass(frozen=True, eq=False)
class WaypointFile:
    """
    The validated content of a waypoint file.

    Attributes
    ----------
    frame_id : str
        Frame of the coordinates (``map`` for every file of the project).
    waypoints : numpy.ndarray
        Read-only array of shape (N, 2), N >= 2: (x, y) of each waypoint [m], in
        ``frame_id``, in driving order. Finite, no two consecutive ones equal.
    name : str
        Short label; the file's stem when the file gives none.
    description : str
        Free text; empty when the file gives none.
    source : str
        The path the file was read from, for messages.

    """

    frame_id: str
    waypoints: np.ndarray
    name: str
    description: str = ''
    source: str = ''


def format_waypoint(index, point):
    """
    Return ``'waypoint <index> (<x>, <y>)'``, how every message names a waypoint.

    Parameters
    ----------
    index : int
        Zero-based index into the waypoint array; the text shows it 1-based, as a user
        counts the lines of the file.
    point : sequence of float
        (x, y) [m].

    """
    return f'waypoint {index + 1} ({float(point[0])!r}, {float(point[1])!r})'


def _is_number(value):
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def validate_waypoints(points):
    """
    Return ``points`` as a read-only (N, 2) float array, or raise on a bad waypoint list.

    Parameters
    ----------
    points : sequence of (float, float)
        Waypoints (x, y) [m].

    Returns
    -------
    numpy.ndarray
        Shape (N, 2), N >= 2, finite, no two consecutive waypoints equal.

    Raises
    ------
    ValueError
        One line naming the field or the 1-based waypoint that is wrong.

    """
    if isinstance(points, np.ndarray):
        if points.ndim != 2 or points.shape[1] != 2:
            raise ValueError(f'waypoints: expected a list of [x, y] pairs, '
                             f'got an array of shape {points.shape}')
        rows = points.tolist()
    elif isinstance(points, (list, tuple)):
        rows = list(points)
    else:
        raise ValueError(f'waypoints: expected a list of [x, y] pairs, '
                         f'got {type(points).__name__}')
    for index, row in enumerate(rows):
        if not isinstance(row, (list, tuple)) or len(row) != 2 \
                or not all(_is_number(value) for value in row):
            raise ValueError(f'waypoint {index + 1}: expected [x, y], two numbers '
                             f'in metres, got {row!r}')
        if not all(math.isfinite(value) for value in row):
            raise ValueError(f'{format_waypoint(index, row)}: coordinates must be finite')
    if len(rows) < 2:
        raise ValueError(f'waypoints: at least two are needed, got {len(rows)}')
    array = np.array(rows, dtype=float).reshape(-1, 2)
    for index in range(1, len(array)):
        if np.array_equal(array[index], array[index - 1]):
            raise ValueError(f'{format_waypoint(index, array[index])} repeats '
                             f'waypoint {index}: consecutive waypoints must differ')
    array.setflags(write=False)
    return array


def _text_field(path, document, key, default):
    value = document.get(key, default)
    if not isinstance(value, str):
        raise ValueError(f'{path}: {key}: expected a string, got {value!r}')
    return value


def load_waypoints(path):
    """
    Read and validate a waypoint file.

    Parameters
    ----------
    path : str or os.PathLike
        The YAML file.

    Returns
    -------
    WaypointFile
        The frame, the (N, 2) waypoints [m] and the labels.

    Raises
    ------
    ValueError
        One line that starts with the file path and names the field or the waypoint:
        missing or unreadable file, malformed YAML, a document that is not a mapping, an
        unknown top-level key (a typo never passes), a missing ``frame_id`` or
        ``waypoints``, a waypoint that is not two finite numbers, fewer than two
        waypoints, two equal consecutive waypoints.

    """
    return waypoints_from(load_yaml(str(path)), str(path))


def waypoints_from(document, path):
    """
    Validate the parsed document of a waypoint file ``path``, as `load_waypoints` does.

    For a caller that keeps the document too (the run folder's record): the file is
    read once.
    """
    if not isinstance(document, dict):
        raise ValueError(f'{path}: expected a mapping with the keys '
                         f'{", ".join(REQUIRED_KEYS)}, got {type(document).__name__}')
    check_keys(document, KNOWN_KEYS, path)
    for key in REQUIRED_KEYS:
        if key not in document:
            raise ValueError(f'{path}: missing key {key!r}')
    frame_id = _text_field(path, document, 'frame_id', None)
    if not frame_id.strip():
        raise ValueError(f'{path}: frame_id: must not be empty')
    stem = path.replace('\\', '/').rsplit('/', 1)[-1].rsplit('.', 1)[0]
    name = _text_field(path, document, 'name', stem)
    description = _text_field(path, document, 'description', '')
    try:
        waypoints = validate_waypoints(document['waypoints'])
    except ValueError as error:
        raise ValueError(f'{path}: {error}') from None
    return WaypointFile(frame_id=frame_id, waypoints=waypoints, name=name,
                        description=description, source=path)
