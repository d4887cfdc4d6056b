"""
The step law of the formation monitor, free of ROS: every pose in, the energy out.

`MonitorCore` keeps every vehicle's latest pose. Each leader pose makes an instant
*pending*; `poll` computes the formation's energy (`cfc_core.energy`, seed eq. 4-42) at
that instant once the inputs are in: every vehicle known (real time), or every
vehicle's pose of that very instant in (``gated``: lockstep and the direct engine).
Positions of other instants are moved to it along their estimated velocities
(`cfc_core.pose_track`).

Markers are paced on the stamps (so the same in real time and in lockstep): an energy
step carries a `MarkerFrame` when ``marker_period`` of simulated time has passed since
the last one (or time went back), and the frame carries the path's points once every
``path_marker_period``, so a viewer that joins late still gets them.
"""

from typing import NamedTuple, Optional

from .energy import formation_energy, FormationEnergy
from .pose_track import PoseTrack
from .timebase import seconds

DEFAULT_MARKER_RATE = 10.0  # [Hz] of simulated time
# The path marker is sent this often [s].
PATH_MARKER_PERIOD = 1.0


class MarkerFrame(NamedTuple):
    """What the markers of one instant show."""

    positions: dict  # name -> numpy (x, y) [m]
    headings: dict  # name -> yaw [rad]
    path_points: Optional[list]  # [(x, y), ...] when the path marker is due, else None


class MonitorStep(NamedTuple):
    """The monitor's output at one leader instant."""

    t_ns: int
    energy: FormationEnergy
    dropped_poses: int
    markers: Optional[MarkerFrame]


class MonitorCore:
    """
    The formation monitor's state.

    Parameters
    ----------
    formation : cfc_core.formation.Formation
        The formation watched.
    marker_rate : float
        Marker frames per second of simulated time; 0 gives none.

    """

    def __init__(self, formation, marker_rate=DEFAULT_MARKER_RATE):
        if not marker_rate >= 0.0:
            raise ValueError(f'marker_rate must be >= 0 Hz, not {marker_rate!r}')
        self.formation = formation
        self.marker_period = 1.0 / marker_rate if marker_rate > 0.0 else None
        self.tracks = {name: PoseTrack() for name in formation.vehicles}
        self.dropped_poses = 0
        self.path_points = []
        self.pending = None  # [ns] of the leader pose whose energy is still to compute
        self.last_marker = None  # [s]
        self.last_path_marker = None  # [s]

    def take_path(self, points):
        """Take the leader's path as [(x, y), ...] (for the path marker)."""
        self.path_points = list(points)
        self.last_path_marker = None

    def take_pose(self, name, stamp_ns, x, y, yaw):
        """Take a vehicle's pose; return False if it was dropped (non-finite, implausible)."""
        if not self.tracks[name].update(seconds(stamp_ns), x, y, yaw):
            self.dropped_poses += 1
            return False
        if name == self.formation.leader:
            self.pending = int(stamp_ns)
        return True

    def poll(self, gated):
        """Return the `MonitorStep` of the pending instant once its inputs are in, else None."""
        if self.pending is None:
            return None
        t = seconds(self.pending)
        tracks = self.tracks.values()
        if gated:
            ready = all(track.known and track.stamp >= t for track in tracks)
        else:
            ready = all(track.known for track in tracks)
        if not ready:
            return None
        t_ns, self.pending = self.pending, None
        leader_heading = self.tracks[self.formation.leader].heading
        positions = {name: track.position_at(t) for name, track in self.tracks.items()}
        energy = formation_energy(self.formation, positions, leader_heading)
        return MonitorStep(t_ns, energy, self.dropped_poses, self._markers(t, positions))

    def _markers(self, t, positions):
        if self.marker_period is None or not (
                self.last_marker is None or t - self.last_marker >= self.marker_period - 1e-9
                or t < self.last_marker):
            return None
        self.last_marker = t
        path = None
        if self.path_points and (self.last_path_marker is None or not
                                 0.0 <= t - self.last_path_marker < PATH_MARKER_PERIOD):
            path = self.path_points
            self.last_path_marker = t
        return MarkerFrame(positions, {name: track.heading for name, track in
                                       self.tracks.items()}, path)
