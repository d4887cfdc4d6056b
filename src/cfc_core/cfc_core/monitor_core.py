"""
The step law of the formation monitor, free of ROS: every state in, the energy out.

`MonitorCore` keeps every vehicle's latest state (pose and speed). Each leader state
makes an instant *pending*; `poll` computes the formation's energy (`cfc_core.energy`,
seed eq. 4-42) at that instant once the inputs are in: every vehicle known (real time),
or every vehicle's state of that very instant in (``gated``: lockstep and the direct
engine). Positions of other instants are moved to it along their measured velocities
(`cfc_core.pose_track`).

The formation in force at an instant is that of its
`cfc_core.formation_change.FormationSchedule` (the same changes as the followers'); the
obstacles' repulsion potential of every follower (`cfc_core.obstacles`) and the other
vehicles' (`cfc_core.vehicle_repulsion`, given the vehicles' bodies) go beside the
springs' energy.

Markers are diagnostics (`cfc_core.diagnostics`): an energy step carries a
`MarkerFrame` at ``diagnostics_rate`` of simulated time, and the frame carries the path's
points once every ``PATH_MARKER_PERIOD``, so a viewer that joins late still gets them.
"""

from typing import Any, NamedTuple, Optional

from .diagnostics import DEFAULT_DIAGNOSTICS_RATE, Pacer
from .energy import formation_energy, FormationEnergy
from .formation_change import FormationSchedule, time_text
from .obstacles import ObstacleSchedule, repulsion
from .pose_track import PoseTrack
from .timebase import seconds
from .vehicle_repulsion import vehicle_energy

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
    formation: Any = None  # the Formation in force at the instant


class MonitorCore:
    """
    The formation monitor's state.

    Parameters
    ----------
    formation : cfc_core.formation.Formation
        The formation watched.
    diagnostics_rate : float
        Marker frames per second of simulated time, in [0, 100]; 0 gives none.
    vehicle : cfc_core.parameters.VehicleParameters, optional
        The vehicles' bodies, for the obstacles' and the vehicles' repulsion potential
        (without it, neither).
    obstacles : sequence of cfc_core.obstacles.Obstacle

    """

    def __init__(self, formation, diagnostics_rate=DEFAULT_DIAGNOSTICS_RATE, vehicle=None,
                 obstacles=()):
        self.schedule = FormationSchedule(formation)
        self.vehicle = vehicle
        self.obstacle_schedule = ObstacleSchedule()
        self.obstacles = ()  # in force at the last poll
        self.set_obstacles(obstacles)
        self.pacer = Pacer(diagnostics_rate)
        self.tracks = {name: PoseTrack() for name in formation.vehicles}
        self.dropped_poses = 0
        self.path_points = []
        self.path_known = False  # `poll(wait_for_path=True)` waits for it
        self.pending = None  # [ns] of the leader state whose energy is still to compute
        self.latest_time = 0.0  # [s] the newest leader state's
        self.last_path_marker = None  # [s]

    @property
    def formation(self) -> Any:
        """Return the formation the run started in (its constants as set live)."""
        return self.schedule.base

    def set_formation(self, formation):
        """
        Use ``formation`` (the same vehicles and edges, other constants) from the next poll.

        Refused (ValueError) once a formation change has been accepted.
        """
        self.schedule.set_base(formation)

    def set_obstacles(self, obstacles, from_ns=None):
        """
        Take the obstacles (`cfc_core.obstacles.Obstacle`) from ``from_ns`` on.

        None, or an instant not after the last poll's: from the next poll on
        (`cfc_core.obstacles.ObstacleSchedule`).
        """
        if obstacles and self.vehicle is None:
            raise ValueError('the monitor needs the vehicle parameters to weigh obstacles')
        self.obstacle_schedule.add(obstacles, from_ns)

    def add_change(self, target, start, duration):
        """Accept a formation change (`FormationSchedule.add`; ValueError when refused)."""
        return self.schedule.add(target, start, duration)

    def request_change(self, target, start, duration, clock_stamps=False):
        """
        Accept a change asked for while the run goes (the monitor's service), or refuse it.

        ``start`` <= 0 starts it at the latest leader instant the monitor has; a later
        start must not be before that instant. With ``clock_stamps`` (real time: the
        stamps are the clock's) "now" is unknown until the leader's first state. Raises
        ValueError saying why; returns the accepted `FormationChange`.
        """
        if clock_stamps and not self.tracks[self.formation.leader].known:
            raise ValueError('no state of the leader yet: the run has not started')
        latest = self.latest_time
        if start <= 0.0:
            start = latest
        elif start < latest:
            raise ValueError(f'start_time {time_text(start)} s is before the latest instant, '
                             f'{time_text(latest)} s')
        return self.add_change(target, start, duration)

    def take_path(self, points):
        """Take the leader's path as [(x, y), ...] (for the path marker)."""
        self.path_points = list(points)
        self.path_known = True
        self.last_path_marker = None

    def take_state(self, name, stamp_ns, x, y, yaw, speed):
        """Take a vehicle's state; return False if it was dropped (non-finite, implausible)."""
        if not self.tracks[name].update(seconds(stamp_ns), x, y, yaw, speed):
            self.dropped_poses += 1
            return False
        if name == self.formation.leader:
            self.pending = int(stamp_ns)
            self.latest_time = max(self.latest_time, seconds(stamp_ns))
        return True

    def poll(self, gated, wait_for_path=False, within_reach=None):
        """
        Return the `MonitorStep` of the pending instant once its inputs are in, else None.

        ``gated``: the states of that very instant (lockstep); ``wait_for_path``: and the
        leader's path (a lockstep node, whose path arrives over DDS in its own time; the
        direct engine hands it over before the first step, or has none).
        ``within_reach``: as `vehicle_energy` takes it (the direct engine's).
        """
        if self.pending is None:
            return None
        t = seconds(self.pending)
        tracks = self.tracks.values()
        if gated:
            # Every state of the instant (and the path: the markers of a lockstep step are
            # the same in every run only if each run's first one draws it).
            ready = (self.path_known or not wait_for_path) and all(
                track.known and track.stamp >= t for track in tracks)
        else:
            ready = all(track.known for track in tracks)
        if not ready:
            return None
        t_ns, self.pending = self.pending, None
        formation = self.schedule.at(t)
        leader_heading = self.tracks[formation.leader].heading
        positions = {name: track.position_at(t) for name, track in self.tracks.items()}
        self.obstacles = self.obstacle_schedule.at(t_ns)
        obstacles = vehicles = 0.0
        if self.obstacles:
            obstacles = sum(entry.potential for name in formation.followers
                            for entry in repulsion(self.obstacles, *positions[name],
                                                   self.tracks[name].heading, self.vehicle,
                                                   formation.repulsion))
        if self.vehicle is not None and formation.vehicle_repulsion.gain > 0.0:
            poses = {name: (*positions[name], track.heading)
                     for name, track in self.tracks.items()}
            vehicles = vehicle_energy(poses, formation.followers, self.vehicle,
                                      formation.vehicle_repulsion, within_reach)
        energy = formation_energy(formation, positions, leader_heading, obstacles, vehicles)
        return MonitorStep(t_ns, energy, self.dropped_poses,
                           self._markers(t_ns, t, positions), formation)

    def _markers(self, t_ns, t, positions):
        if not self.pacer.due(t_ns):
            return None
        path = None
        if self.path_points and (self.last_path_marker is None or not
                                 0.0 <= t - self.last_path_marker < PATH_MARKER_PERIOD):
            path = self.path_points
            self.last_path_marker = t
        return MarkerFrame(positions, {name: track.heading for name, track in
                                       self.tracks.items()}, path)
