"""
The step law of the leader, free of ROS: start, hold, drive the path, done.

`LeaderCore.update` takes the leader vehicle's state at ``t`` (every odometry message is
one control step) and returns its command and its progress along the path:

- before `start` it holds the vehicle at rest (brakes while it moves, else no force);
- once started it drives with `cfc_core.tracking.LeaderController` (pure pursuit, speed
  profile, speed loop), and stops short of the obstacles on its path
  (`cfc_core.yielding`: ``set_obstacles``);
- with ``wait_for_obstacles`` it holds at rest, started or not, until the first
  obstacles are set (`update` says so: ``waiting`` is true), as a follower does;
- with ``pacing`` it slows while its followers lag behind their places
  (`cfc_core.pacing`; their states come through `take_state`, and in lockstep `ready`
  says when every one of an instant is in);
- it is *done* once the controller has finished the path and the vehicle stands still;
- its progress is a diagnostic (`cfc_core.diagnostics`): a step says whether it is due
  (`diagnostics`), at ``diagnostics_rate`` and, whatever the rate, at the step the leader
  becomes done, the event an orchestrator ends a run on.
"""

import math
from typing import NamedTuple

from .diagnostics import DEFAULT_DIAGNOSTICS_RATE, Pacer
from .obstacles import ObstacleSchedule
from .pacing import FormationPacer
from .timebase import seconds
from .tracking import LeaderController, SpeedProfile
from .yielding import PathYield


class LeaderStep(NamedTuple):
    """The leader's output for one instant: command [N, rad] and progress [m]."""

    t_ns: int
    throttle_force: float
    steering_angle: float
    arc_length: float
    path_length: float
    fraction: float
    cross_track_error: float
    done: bool
    just_done: bool  # done at this step for the first time
    diagnostics: bool  # the progress is due
    blocked_by: int = -1  # the obstacle it stops short of (`cfc_core.yielding`), or -1
    stop_distance: float = math.inf  # [m] to that stop
    waiting: bool = False  # held at rest: the obstacles are not known yet
    paced: bool = False  # slowed for the formation (`cfc_core.pacing`)
    lagging: str = ''  # the follower that lags most (pacing on)
    lag: float = -math.inf  # [m] its lag behind its place


class LeaderCore:
    """
    The leader's state: started, done, and its `LeaderController`.

    Parameters
    ----------
    path : cfc_core.path.Path
        The path to follow.
    vehicle : cfc_core.parameters.VehicleParameters
        The leader's vehicle.
    pursuit_gains, speed_limits, speed_gains
        As `LeaderController` takes them.
    started : bool
        Drive at once instead of holding until `start`.
    diagnostics_rate : float
        [Hz] of the progress, `cfc_core.diagnostics`.
    yield_parameters : cfc_core.yielding.YieldParameters, optional
        How it stops short of an obstacle on its path.
    obstacles : sequence of cfc_core.obstacles.Obstacle
        The obstacles at the start (`set_obstacles` replaces them).
    wait_for_obstacles : bool
        Hold at rest until `set_obstacles` has been called.
    formation : cfc_core.formation.Formation, optional
        The formation, for ``pacing``.
    pacing : cfc_core.pacing.PacingParameters, optional
        Pace the leader by its followers' lag (None: off).

    """

    def __init__(self, path, vehicle, pursuit_gains=None, speed_limits=None,
                 speed_gains=None, started=False,
                 diagnostics_rate=DEFAULT_DIAGNOSTICS_RATE, yield_parameters=None,
                 obstacles=(), wait_for_obstacles=False, formation=None, pacing=None):
        self.path = path
        self.vehicle = vehicle
        self.yielding = PathYield(path, vehicle, yield_parameters)
        self.obstacle_schedule = ObstacleSchedule(obstacles)
        self.obstacles = self.obstacle_schedule.newest  # in force at the last update
        self.yielding.set_obstacles(self.obstacles)
        self.obstacles_known = not wait_for_obstacles
        self.controller = LeaderController(path, vehicle, pursuit_gains=pursuit_gains,
                                           speed_limits=speed_limits, speed_gains=speed_gains,
                                           yielding=self.yielding)
        self.pacer = Pacer(diagnostics_rate)
        self.pacing = None if pacing is None else FormationPacer(formation, pacing)
        self.started = bool(started)
        self.done = False
        self.last_t = None  # [s] of the last control step

    def set_speed_limits(self, limits):
        """
        Drive by a speed profile of ``limits`` (`SpeedLimits`) from the next update on.

        Raises ValueError, changing nothing, if the vehicle cannot follow them.
        """
        limits.check_vehicle(self.vehicle)
        self.controller.profile = SpeedProfile(self.path, limits, self.vehicle)

    def set_obstacles(self, obstacles, from_ns=None):
        """
        Stop short of ``obstacles`` (`cfc_core.obstacles.Obstacle`) from ``from_ns``.

        None, or an instant not after the last update's: from the next update on
        (`cfc_core.obstacles.ObstacleSchedule`).
        """
        self.obstacle_schedule.add(obstacles, from_ns)
        self.obstacles_known = True

    def take_state(self, name, stamp_ns, x, y, yaw, speed, receipt_ns=None):
        """Take a follower's state for the pacing; return False if it was dropped."""
        return self.pacing.take_state(name, stamp_ns, x, y, yaw, speed, receipt_ns)

    def ready(self, t_ns):
        """Return whether the inputs of instant ``t_ns`` are in (lockstep: the pacing's)."""
        return self.pacing is None or self.pacing.ready(t_ns)

    def start(self):
        """Start driving; return False if it was already driving."""
        was = self.started
        self.started = True
        return not was

    def update(self, t_ns, x, y, yaw, speed, now_ns=None):
        """
        Return the `LeaderStep` for the vehicle's state at ``t_ns``, or None.

        None (and nothing changes) for a non-finite state. ``now_ns`` (real time): when
        the pacing judges its followers' states stale; None takes those of ``t_ns``.
        """
        if not all(math.isfinite(value) for value in (x, y, yaw, speed)):
            return None
        t = seconds(t_ns)
        obstacles = self.obstacle_schedule.at(int(t_ns))
        if obstacles is not self.obstacles:
            self.obstacles = obstacles
            self.yielding.set_obstacles(obstacles)
        dt = None if self.last_t is None else t - self.last_t
        self.last_t = t
        just_done = False
        blocked_by, stop_distance, paced = -1, math.inf, False
        pace = None
        if self.started and self.obstacles_known and dt is not None and dt > 0.0:
            if self.pacing is not None:
                limits = self.controller.profile.limits
                pace = self.pacing.pace(t_ns, x, y, yaw, limits.cruise_speed,
                                        limits.max_acceleration, dt, now_ns)
            output = self.controller.update(x, y, yaw, speed, dt,
                                            math.inf if pace is None else pace.cap)
            throttle, steering = float(output.throttle_force), float(output.steering_angle)
            arc_length, cross_track = output.arc_length, output.cross_track_error
            blocked_by, stop_distance = output.blocked_by, output.stop_distance
            paced = output.paced
            if output.finished and speed <= 0.0 and not self.done:
                self.done = just_done = True
        else:
            # Before the start: hold at rest.
            throttle = -self.vehicle.max_throttle_force if speed > 0.0 else 0.0
            steering = 0.0
            arc_length, _, cross_track = self.path.closest((x, y))
        length = float(self.path.length)
        return LeaderStep(
            t_ns=int(t_ns), throttle_force=throttle, steering_angle=steering,
            arc_length=float(arc_length), path_length=length,
            fraction=float(min(max(arc_length / length, 0.0), 1.0)),
            cross_track_error=float(cross_track), done=self.done, just_done=just_done,
            diagnostics=self.pacer.due(t_ns) or just_done, blocked_by=blocked_by,
            stop_distance=float(stop_distance), waiting=not self.obstacles_known,
            paced=paced,
            lagging=pace.worst if pace else '', lag=pace.lag if pace else -math.inf)
