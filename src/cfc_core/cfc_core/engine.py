"""
The direct engine's closed loop: every core of a formation stepped in one process.

`FormationEngine` holds a `VehicleCore` per vehicle, the `LeaderCore`, a `FollowerCore`
per follower and the `MonitorCore`, and runs them one step of ``step_ns`` at a time in
the order of a lockstep run over DDS (`cfc_bringup.lockstep_clock`):

1. every vehicle integrates from the previous instant to the new one with the command
   that answered its previous state (at the first step: its initial state);
2. the leader answers its vehicle's state (with pacing, once every follower's of the
   instant is in too); every follower, once its own state and its watched poses of the
   instant are in, answers its own;
3. the monitor computes the energy at the instant from every vehicle's state.

The obstacles (those at the start and the later sets, each from its instant:
`cfc_core.obstacles.ObstacleSchedule`) and the scheduled formation changes go to every
follower's core and the monitor's (the obstacles to the leader's too) before the first
step, as a lockstep run over DDS hands them out before its clock starts.

Each core also says which of its diagnostic messages are due (`cfc_core.diagnostics`).

The cores are the ones the rclpy nodes run, with the same parameters, so a direct run
computes the numbers a lockstep run over DDS does (`test/test_direct.py` compares them
message for message). Nothing here knows ROS: `step` returns the cores' outputs, and
the caller (`cfc_bringup.direct`) turns them into messages.
"""

from dataclasses import dataclass, field
from typing import NamedTuple, Optional

from .controller import ControllerGains
from .diagnostics import DEFAULT_DIAGNOSTICS_RATE, DEFAULT_TF_RATE
from .follower_core import FollowerCore, STALE_TIMEOUT, take_shared_states
from .frames import start_frame
from .leader_core import LeaderCore, LeaderStep
from .monitor_core import MonitorCore, MonitorStep
from .pose_track import MAX_COORDINATE, PoseTrack
from .speed_control import SpeedLoopGains
from .tracking import PurePursuitGains, SpeedLimits
from .vehicle_core import COMMAND_TIMEOUT, VehicleCore
from .vehicle_repulsion import vehicles_within_reach

STEP_NS = 10_000_000  # 10 ms, the lockstep clock's step and the vehicles' update period
# From this many vehicles on, the pairs within the vehicle repulsion's reach are found
# once per step for every follower (`FormationEngine._within_reach`).
REACH_FILTER_FROM = 12


@dataclass(frozen=True)
class EngineSettings:
    """Everything of a run the cores take, with the nodes' defaults."""

    formation: object
    path: object
    vehicle: object  # VehicleParameters of every vehicle
    initial_poses: dict  # name -> (x, y, yaw) [m, m, rad]
    damping: bool = True
    controller: ControllerGains = field(default_factory=ControllerGains)
    speed_loop: SpeedLoopGains = field(default_factory=SpeedLoopGains)  # followers'
    speed_limits: SpeedLimits = field(default_factory=SpeedLimits)  # the leader's
    pure_pursuit: PurePursuitGains = field(default_factory=PurePursuitGains)
    leader_speed_loop: SpeedLoopGains = field(default_factory=SpeedLoopGains)
    diagnostics_rate: float = DEFAULT_DIAGNOSTICS_RATE
    tf_rate: float = DEFAULT_TF_RATE
    command_timeout: float = COMMAND_TIMEOUT
    stale_timeout: float = STALE_TIMEOUT
    step_ns: int = STEP_NS
    obstacles: tuple = ()  # cfc_core.obstacles.Obstacle
    obstacle_events: tuple = ()  # (from [ns], obstacles): the sets in force from then
    changes: tuple = ()  # (target Formation, start [s], transition [s]), in time order
    stalls: dict = field(default_factory=dict)  # name -> [(start_ns, end_ns)] (faults)
    pacing: object = None  # cfc_core.pacing.PacingParameters of the leader; None: off


class EngineStep(NamedTuple):
    """The outputs of every core at one instant."""

    t_ns: int
    vehicles: dict  # name -> VehicleSample
    vehicle_diagnostics: frozenset  # the vehicles whose state (`VehicleState`) is due
    vehicle_transforms: frozenset  # the vehicles whose transform on /tf is due
    leader: LeaderStep
    followers: dict  # name -> FollowerStep
    monitor: Optional[MonitorStep]


class FormationEngine:
    """
    Every core of a formation, stepped together.

    Raises ValueError (from the cores) on settings they refuse, before any step.
    """

    def __init__(self, settings):
        formation = settings.formation
        missing = set(formation.vehicles) - set(settings.initial_poses)
        if missing:
            raise ValueError(f'no initial pose for {", ".join(sorted(missing))}')
        self.settings = settings
        self.formation = formation
        self.step_ns = int(settings.step_ns)
        rate = settings.diagnostics_rate
        self.vehicles = {name: VehicleCore(settings.vehicle, *settings.initial_poses[name],
                                           dt_ns=self.step_ns,
                                           command_timeout=settings.command_timeout,
                                           diagnostics_rate=rate,
                                           tf_rate=settings.tf_rate)
                         for name in formation.vehicles}
        # map -> <v>/odom of every vehicle: its start (REP-105), as /tf_static carries it.
        self.origins = {name: start_frame(*settings.initial_poses[name])
                        for name in formation.vehicles}
        for name, windows in settings.stalls.items():
            self.vehicles[name].set_stalls(windows)
        self.leader_name = formation.leader
        # A lockstep run starts the leader before the clock: it drives from the start.
        self.leader = LeaderCore(settings.path, settings.vehicle,
                                 pursuit_gains=settings.pure_pursuit,
                                 speed_limits=settings.speed_limits,
                                 speed_gains=settings.leader_speed_loop, started=True,
                                 diagnostics_rate=rate, obstacles=settings.obstacles,
                                 formation=formation, pacing=settings.pacing)
        # Every follower takes every state of an instant as the others do: one track per
        # vehicle, updated once per step, serves them all (`FollowerCore`'s shared_tracks).
        self.tracks = {name: PoseTrack() for name in formation.vehicles}
        self.followers = {name: FollowerCore(formation, name, settings.vehicle,
                                             settings.controller, settings.speed_loop,
                                             damping=settings.damping,
                                             stale_timeout=settings.stale_timeout,
                                             diagnostics_rate=rate,
                                             obstacles=settings.obstacles,
                                             shared_tracks=self.tracks)
                          for name in formation.followers}
        self.monitor = MonitorCore(formation, rate, settings.vehicle, settings.obstacles)
        # Every formation a follower can be in: the first and each change's target.
        repulsions = [shape.vehicle_repulsion for shape in
                      (formation, *(target for target, _, _ in settings.changes))]
        # For a few vehicles numpy costs more than the loop over every pair it saves.
        self._repulsions = repulsions if len(formation.vehicles) >= REACH_FILTER_FROM \
            and any(r.gain > 0.0 for r in repulsions) else None
        for from_ns, obstacles in settings.obstacle_events:
            for core in (self.leader, *self.followers.values(), self.monitor):
                core.set_obstacles(obstacles, from_ns)
        for target, start, duration in settings.changes:
            self.monitor.add_change(target, start, duration)
            for core in self.followers.values():
                core.add_change(target, start, duration)
        self.t_ns = None  # the instant of the last step

    def _within_reach(self, poses, samples):
        """Return `vehicles_within_reach` for many vehicles (`REACH_FILTER_FROM`), or None."""
        if self._repulsions is None:
            return None
        return vehicles_within_reach(poses, self.followers, self.settings.vehicle,
                                     self._repulsions,
                                     max(abs(sample.speed) for sample in samples.values()))

    def take_path(self, points):
        """Give the monitor the published path's points (as the path topic would)."""
        self.monitor.take_path(points)

    def step(self):
        """
        Advance every core by one step; the first call gives the initial instant.

        Raises ValueError when a vehicle's state is one the followers drop (not finite,
        or beyond `cfc_core.pose_track.MAX_COORDINATE`), which they cannot go on without.
        """
        t_ns = 0 if self.t_ns is None else self.t_ns + self.step_ns
        samples, poses, diagnostics, transforms = {}, {}, [], []
        for name, core in self.vehicles.items():
            # Every vehicle took its command of the last instant in the last step.
            core.lockstep_to(t_ns)
            sample = samples[name] = core.sample()
            if core.diagnostics_due():
                diagnostics.append(name)
            if core.tf_due():
                transforms.append(name)
            # The map pose as the nodes compose it from the odometry (in the vehicle's
            # odom frame, its heading a quaternion) and map -> odom.
            poses[name] = self.origins[name].transmitted(sample.x, sample.y, sample.yaw)
        self.t_ns = t_ns

        leader_sample = samples[self.leader_name]
        if self.leader.pacing is not None:  # every follower's state of the instant
            for name in self.followers:
                self.leader.take_state(name, t_ns, *poses[name], samples[name].speed)
        leader = self.leader.update(t_ns, *poses[self.leader_name], leader_sample.speed)
        self.vehicles[self.leader_name].take_command(t_ns, leader.throttle_force,
                                                     leader.steering_angle)
        followers = {}
        dropped = take_shared_states(self.followers.values(), self.tracks, t_ns,
                                     {name: (*poses[name], sample.speed)
                                      for name, sample in samples.items()})
        if dropped:
            # A follower takes no such state: in lockstep over DDS it would wait for one
            # for ever (the run stalls); here the run ends, saying why.
            raise ValueError(
                f'the state of {", ".join(dropped)} at {t_ns * 1e-9:.2f} s is not a '
                f"vehicle's (not finite, or beyond {MAX_COORDINATE:g} m): "
                + '; '.join(f'{name} (x, y, yaw, speed) = ({poses[name][0]:g}, '
                            f'{poses[name][1]:g}, {poses[name][2]:g}, '
                            f'{samples[name].speed:g})' for name in dropped))
        within_reach = self._within_reach(poses, samples)
        for name, core in self.followers.items():
            step = core.update(t_ns, within_reach=None if within_reach is None
                               else within_reach[name])
            self.vehicles[name].take_command(t_ns, step.throttle_force, step.steering_angle)
            followers[name] = step

        monitor = self.monitor
        for name, sample in samples.items():
            monitor.take_state(name, t_ns, *poses[name], sample.speed)
        return EngineStep(t_ns, samples, frozenset(diagnostics), frozenset(transforms),
                          leader, followers, monitor.poll(gated=True,
                                                          within_reach=within_reach))
