"""
The step law of one follower, free of ROS: neighbours' states in, a command out.

`FollowerCore` keeps the latest state (pose and speed, from each vehicle's odometry) of
the follower itself, of its neighbours and of the leader (`cfc_core.pose_track.PoseTrack`,
which drops non-finite or implausible states and counts them) and, at each of its own
states (`update`), computes the formation forces (`cfc_core.forces`) and turns them into
throttle and steering (`cfc_core.controller.FollowerController`):

- *readiness*: `ready(t)` says whether every watched state of instant ``t`` is in (the
  lockstep gate, and the direct engine's order); gated (no ``now``), the step computes
  with the states of exactly ``t`` (a neighbour's next state may already be in);
- *staleness*: with ``now`` given (real time), a watched vehicle whose state was last
  received more than ``stale_timeout`` before ``now`` (or never) makes the follower brake
  to rest; without ``now`` (lockstep, direct engine) inputs are gated and never stale;
- *velocities*: every vehicle's velocity, its own and its neighbours', is its measured
  speed along its heading (the dampers' relative velocities);
- *obstacles*: the repulsion of every obstacle in sensing range (`cfc_core.obstacles`,
  with the formation's `RepulsionParameters`) adds to the springs' resultant;
- *other vehicles*: so does the repulsion of every other vehicle's body in sensing range
  (`cfc_core.vehicle_repulsion`). With the formation's ``vehicle_repulsion`` on (gain
  > 0) at the start the follower tracks every vehicle of the formation, not only its
  neighbours and the leader (``nearby``, beside ``watched``): in lockstep and the direct
  engine it waits for their states too; in real time a nearby vehicle never makes it
  brake (only a watched one does), it repels from its latest state;
- *formation changes*: the formation in force at ``t`` is that of its
  `cfc_core.formation_change.FormationSchedule`; a change to a formation with new
  neighbours adds them to the watched vehicles when it is accepted;
- *non-finite fallback*: a non-finite control output resets the controller and brakes;
- *diagnostics*: a step says whether its formation forces are due (`diagnostics`).
"""

import math
from typing import Any, NamedTuple, Optional

from .controller import FollowerController
from .diagnostics import DEFAULT_DIAGNOSTICS_RATE, Pacer
from .forces import follower_forces, FollowerForces
from .formation_change import FormationSchedule
from .obstacles import ObstacleSchedule, repulsion
from .pose_track import PoseTrack
from .timebase import NS_PER_S, seconds
from .vehicle_repulsion import vehicle_repulsion

# A neighbour pose older than this [s] makes the follower brake. It is judged at each
# control step (10 ms), so the follower brakes before a pose is 0.5 s old: a dead
# neighbour is detected within 0.5 s.
STALE_TIMEOUT = 0.45


class FollowerStep(NamedTuple):
    """One control step of a follower: its command and, when it follows, its forces."""

    t_ns: int
    throttle_force: float
    steering_angle: float
    # None when braking (stale inputs or a non-finite output).
    forces: Optional[FollowerForces]
    desired_speed: float
    desired_heading: float
    dropped_poses: int
    stale: tuple  # names whose poses are stale (empty when following)
    stale_before: Optional[tuple]  # the same at the previous step; None before the first
    non_finite: bool  # the control output was not finite: braking
    diagnostics: bool  # the formation forces are due (`cfc_core.diagnostics`)


def tracked_vehicles(formation, name):
    """
    Return (watched, nearby): the vehicles whose states follower ``name`` takes.

    ``watched``: its spring neighbours and the leader (its heading turns the torsional
    springs), whose silence makes it brake; ``nearby``: with the formation's vehicle
    repulsion on (gain > 0), every other vehicle, only to be repelled by. The one rule:
    the follower's core tracks these, the orchestrator counts each vehicle's readers by
    it (`cfc_common.topics.odometry_readers`).
    """
    watched = tuple(dict.fromkeys(formation.neighbours_of(name) + [formation.leader]))
    nearby = tuple(other for other in formation.vehicles
                   if other not in watched and other != name) \
        if formation.vehicle_repulsion.gain > 0.0 else ()
    return watched, nearby


def staleness_message(before, stale, stale_timeout):
    """Return (level, text) to log when the stale set changes from ``before``, else None."""
    if before is not None and tuple(before) == tuple(stale):
        return None
    if stale and before is None:
        return 'info', f'waiting for the states of {", ".join(stale)}: holding at rest'
    if stale:
        return 'warning', (f'no state from {", ".join(stale)} for over {stale_timeout:g} s: '
                           f'braking to rest')
    if before is None:
        return 'info', 'states of every neighbour received: following'
    return 'info', f'states from {", ".join(before)} again: following'


class FollowerCore:
    """
    One follower of a formation: its pose tracks, staleness, controller.

    Parameters
    ----------
    formation : cfc_core.formation.Formation
        The formation; ``name`` must be one of its followers.
    name : str
        The follower.
    vehicle : cfc_core.parameters.VehicleParameters
        Its vehicle.
    controller_gains, speed_gains
        As `FollowerController` takes them.
    damping : bool
        Whether the dampers act.
    stale_timeout : float
        [s], see the module docstring.
    diagnostics_rate : float
        [Hz] of the formation forces, `cfc_core.diagnostics`.
    obstacles : sequence of cfc_core.obstacles.Obstacle
        The obstacles that repel the follower (`set_obstacles` replaces them, from a
        stamp: `cfc_core.obstacles.ObstacleSchedule`).
    wait_for_obstacles : bool
        Hold at rest (not `ready`; in real time: braking, with ``'obstacles'`` among the
        stale inputs) until `set_obstacles` has been called.
    shared_tracks : dict, optional
        name -> `PoseTrack` of every vehicle, shared by every core that takes the same
        states at the same instants (the direct engine's, in lockstep): whoever owns them
        updates each once per step and tells each core with `took_state`, instead of
        every core updating a track of its own with `take_state`. The tracks' law is the
        same either way.

    """

    def __init__(self, formation, name, vehicle, controller_gains, speed_gains=None,
                 damping=True, stale_timeout=STALE_TIMEOUT,
                 diagnostics_rate=DEFAULT_DIAGNOSTICS_RATE, obstacles=(),
                 wait_for_obstacles=False, shared_tracks=None):
        if name not in formation.followers:
            raise ValueError(f'{name or "(no namespace)"} is not a follower of formation '
                             f'{formation.name} (followers: {", ".join(formation.followers)})')
        self.schedule = FormationSchedule(formation)
        self.obstacle_schedule = ObstacleSchedule(obstacles)
        self.obstacles = self.obstacle_schedule.newest  # in force at the last update
        self.obstacles_known = not wait_for_obstacles
        self.name = name
        self.vehicle = vehicle
        self.damping = bool(damping)
        self.stale_timeout = float(stale_timeout)
        self.controller = FollowerController(controller_gains, vehicle, speed_gains)
        self.pacer = Pacer(diagnostics_rate)
        self.leader = formation.leader
        self.watched, self.nearby = tracked_vehicles(formation, name)
        self.shared_tracks = shared_tracks
        self.tracks = {vehicle_name: self._new_track(vehicle_name)
                       for vehicle_name in (name, *self.watched, *self.nearby)}
        self.last_receipt = dict.fromkeys((*self.watched, *self.nearby))  # [ns]
        self.dropped_poses = 0
        self.stale = None  # the stale names at the last step; None before the first
        self.last_control_time = None  # [s]
        self.speed = 0.0
        self._ranked = None  # (formation, name -> its index in formation.vehicles)

    @property
    def formation(self) -> Any:
        """Return the formation the follower started in (its constants as set live)."""
        return self.schedule.base

    def set_formation(self, formation):
        """
        Use ``formation`` (same vehicles and edges, other constants) from the next update.

        Refused (ValueError) once a formation change has been accepted.
        """
        self.schedule.set_base(formation)

    def add_change(self, target, start, duration):
        """
        Accept a change to formation ``target`` over ``duration`` s from ``start`` [s].

        Raises ValueError saying why it is refused (`FormationSchedule.add`). New
        neighbours in ``target`` are watched from now on; returns those whose states
        were not tracked before (a node subscribes to them).
        """
        self.schedule.add(target, start, duration)
        new = [name for name in dict.fromkeys(target.neighbours_of(self.name))
               if name not in self.watched]
        self.watched += tuple(new)
        self.nearby = tuple(name for name in self.nearby if name not in new)
        untracked = [name for name in new if name not in self.tracks]
        for name in untracked:
            self.tracks[name] = self._new_track(name)
            self.last_receipt[name] = None
        return untracked

    def set_obstacles(self, obstacles, from_ns=None):
        """
        Be repelled by ``obstacles`` (`cfc_core.obstacles.Obstacle`) from ``from_ns``.

        None, or an instant not after the last update's: from the next update on.
        """
        self.obstacle_schedule.add(obstacles, from_ns)
        self.obstacles_known = True

    def set_controller_gains(self, gains):
        """Use ``gains`` (`ControllerGains`, checked) from the next update on."""
        self.controller.gains = gains

    def set_speed_gains(self, gains):
        """Use ``gains`` (`SpeedLoopGains`, checked) in the speed loop from the next update."""
        self.controller.speed_loop.gains = gains

    def _new_track(self, name):
        return PoseTrack() if self.shared_tracks is None else self.shared_tracks[name]

    def take_state(self, name, stamp_ns, x, y, yaw, speed, receipt_ns=None):
        """
        Take a vehicle's state at ``stamp_ns``; return False if it was dropped.

        ``name`` is a watched vehicle or the follower itself; ``speed`` [m/s] is along
        the heading. ``receipt_ns`` is when it arrived, for staleness (real time only).
        """
        taken = self.tracks[name].update(seconds(stamp_ns), x, y, yaw, speed)
        return self.took_state(name, taken, speed, receipt_ns)

    def took_state(self, name, taken, speed, receipt_ns=None):
        """
        Count a state of ``name`` its track has ``taken`` (or dropped); return ``taken``.

        What `take_state` does after the track's update: with shared tracks (see the
        class), the owner of the tracks calls it for each core that tracks ``name``.
        """
        if not taken:
            self.dropped_poses += 1
            return False
        if name == self.name:
            self.speed = float(speed)
        elif receipt_ns is not None:
            self.last_receipt[name] = int(receipt_ns)
        return True

    def ready(self, t_ns):
        """Return whether every state (own and watched) of instant ``t_ns`` is in."""
        t = seconds(t_ns)
        return self.obstacles_known and all(
            track.at(t) is not None for track in self.tracks.values())

    def stale_neighbours(self, now_ns):
        """Return the watched names not received within ``stale_timeout`` of ``now_ns``."""
        limit = self.stale_timeout * NS_PER_S
        receipts = self.last_receipt
        return tuple(name for name in self.watched
                     if receipts[name] is None or now_ns - receipts[name] > limit)

    def update(self, t_ns, now_ns=None, within_reach=None):
        """
        Return the `FollowerStep` at the own state's instant ``t_ns``.

        ``now_ns`` is the time staleness is judged at (real time); None judges none.
        ``within_reach`` (gated only): the nearby vehicles that can be within the vehicle
        repulsion's reach at this instant, a superset known to whoever has every pose
        (the direct engine, `cfc_core.engine`); only those are gathered and measured,
        with the same result. None: every nearby vehicle.
        """
        t = seconds(t_ns)
        self.obstacles = self.obstacle_schedule.at(int(t_ns))
        stale = () if now_ns is None else self.stale_neighbours(now_ns)
        if not self.obstacles_known:
            stale += ('obstacles',)
        before, self.stale = self.stale, stale
        dt = 0.0 if self.last_control_time is None else max(t - self.last_control_time, 0.0)
        self.last_control_time = t
        brake = -self.vehicle.max_throttle_force
        if stale:
            return FollowerStep(t_ns=int(t_ns), throttle_force=brake, steering_angle=0.0,
                                forces=None, desired_speed=0.0, desired_heading=0.0,
                                dropped_poses=self.dropped_poses, stale=stale,
                                stale_before=before, non_finite=False, diagnostics=False)

        if now_ns is None:  # gated: the states of this very instant
            positions, headings, velocities = {}, {}, {}
            tracks = self.tracks
            # (within reach and tracked: nearby, or the follower itself or one watched,
            # gathered again to the same values)
            names = tracks if within_reach is None else (
                self.name, *self.watched, *(name for name in within_reach if name in tracks))
            for name in names:
                positions[name], headings[name], velocities[name] = tracks[name].at(t)
        else:  # a nearby vehicle not heard from yet is not there to repel
            known = [(name, track) for name, track in self.tracks.items() if track.known]
            positions = {name: track.position_at(t) for name, track in known}
            headings = {name: track.heading for name, track in known}
            velocities = {name: track.velocity for name, track in known}
        formation = self.schedule.at(t)
        forces = follower_forces(formation, self.name, positions, velocities,
                                 headings[self.leader], damping=self.damping)
        own_x, own_y = positions[self.name]
        obstacles = repulsion(self.obstacles, own_x, own_y, headings[self.name],
                              self.vehicle, formation.repulsion,
                              self.speed) if self.obstacles else ()
        vehicles = () if formation.vehicle_repulsion.gain == 0.0 else vehicle_repulsion(
            self.name, self._poses(formation, positions, headings, within_reach is not None),
            self.vehicle, formation.vehicle_repulsion, velocities)
        forces = forces.with_repulsion(obstacles, vehicles)
        output = self.controller.update(forces.resultant, headings[self.name], self.speed,
                                        dt)
        values = (output.throttle_force, output.steering_angle, output.desired_speed,
                  output.desired_heading, *forces.resultant)
        if not all(math.isfinite(value) for value in values):
            self.controller.reset()
            return FollowerStep(t_ns=int(t_ns), throttle_force=brake, steering_angle=0.0,
                                forces=None, desired_speed=0.0, desired_heading=0.0,
                                dropped_poses=self.dropped_poses, stale=stale,
                                stale_before=before, non_finite=True, diagnostics=False)
        return FollowerStep(t_ns=int(t_ns), throttle_force=float(output.throttle_force),
                            steering_angle=float(output.steering_angle), forces=forces,
                            desired_speed=float(output.desired_speed),
                            desired_heading=float(output.desired_heading),
                            dropped_poses=self.dropped_poses, stale=stale, stale_before=before,
                            non_finite=False, diagnostics=self.pacer.due(t_ns))

    def _poses(self, formation, positions, headings, few):
        """
        Return name -> (x, y, yaw) of every vehicle of ``formation`` with a position.

        In the formation's order (the order `vehicle_repulsion` sums its forces in). With
        ``few`` (the positions of a few of many vehicles), they are sorted by their rank
        in the formation, rather than every vehicle of it asked whether it has one.
        """
        if not few:
            names = [name for name in formation.vehicles if name in positions]
        else:
            if self._ranked is None or self._ranked[0] is not formation:
                self._ranked = (formation, {name: i for i, name
                                            in enumerate(formation.vehicles)})
            rank = self._ranked[1]
            names = sorted((name for name in positions if name in rank), key=rank.__getitem__)
        return {name: (*positions[name], headings[name]) for name in names}


def take_shared_states(cores, tracks, t_ns, states):
    """
    Update shared ``tracks`` once with ``states`` of instant ``t_ns``; tell each core.

    ``states`` maps every vehicle to (x, y, yaw, speed); ``cores`` share ``tracks``
    (`FollowerCore`'s ``shared_tracks``) and take states gated, without receipts, as in
    a lockstep step. Each core counts what its `take_state` would have: every dropped
    state of a vehicle it tracks, and its own speed. (A taken state of another vehicle
    changes nothing else without a receipt, so only the dropped ones are told.) Returns
    the names whose state was dropped.
    """
    t = seconds(t_ns)
    dropped = [name for name, track in tracks.items() if not track.update(t, *states[name])]
    for core in cores:
        for name in dropped:
            if name in core.tracks:
                core.took_state(name, False, states[name][3])
        if core.name not in dropped:
            core.took_state(core.name, True, states[core.name][3])
    return dropped
