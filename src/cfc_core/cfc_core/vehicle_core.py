"""
The step law of one vehicle's simulator, free of ROS: take commands, advance to ``t``.

`VehicleCore` holds the state of `cfc_core.model` and integrates it in fixed steps of
``dt`` with the latest valid command. Time is always passed in (integer nanoseconds),
never read from a clock, so the same core runs in the ``vehicle_sim`` node (real time
or lockstep) and in the direct engine (`cfc_core.engine`):

- `take_command` keeps a finite command and the time it counts from; a non-finite one is
  dropped and counted. During a *stall* (a scheduled fault: `set_stalls`, windows
  ``[start, end)`` of the core's time) a command is taken but not applied: the vehicle
  holds the last command applied before, which times out, so it brakes as on a lost
  controller; the lockstep step still counts it as the answer it waits for.
- `advance` integrates whole steps up to ``t``. In every step the command counts as
  timed out when it is older than ``command_timeout`` (or there is none yet); the
  vehicle then brakes with the full force.
- `sample` gives what the vehicle publishes at its current instant: its state (pose,
  speed, yaw rate: the odometry) at every step, the rest (forces, steering) when
  `diagnostics_due` says so (`cfc_core.diagnostics`).

The two ways of stepping are rules of the core too: `follow_clock` (real time: a clock
tick, any number of steps, a clock that went back restarts) and `lockstep_to` (one
lockstep step, once the command that answered the current state is in), used by the
``vehicle_sim`` node and the direct engine alike.
"""

import math
from typing import NamedTuple

from . import model
from .diagnostics import DEFAULT_DIAGNOSTICS_RATE, DEFAULT_TF_RATE, Pacer
from .parameters import VehicleParameters
from .timebase import NS_PER_S

# Without a valid command for this long [s], the vehicle brakes to rest.
COMMAND_TIMEOUT = 0.2
# In real time a stalled process catches up at most this many steps at once; beyond,
# time is skipped.
MAX_CATCH_UP_STEPS = 100


def stall_pairs(values, name='stall_windows'):
    """
    Return the stall windows [(start_ns, end_ns)] of a flat [start, end, ...] list [s].

    The one reading of the vehicle's ``stall_windows`` parameter, by its node and the
    direct engine: pairs of finite times, each end at or after its start (a window of
    no length, as the default [0, 0], stalls nothing). Raises ValueError of one line.
    """
    values = list(values)
    if len(values) % 2:
        raise ValueError(f'{name} must hold pairs [start, end, ...] [s], not {values!r}')
    for value in values:
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not math.isfinite(value):
            raise ValueError(f'{name} must hold finite times [s], not {value!r}')
    pairs = [(int(round(start * NS_PER_S)), int(round(end * NS_PER_S)))
             for start, end in zip(values[::2], values[1::2])]
    for (start, end), first in zip(pairs, values[::2]):
        if end < start:
            raise ValueError(f'{name}: a stall must end at or after its start '
                             f'({first:g} s)')
    return pairs


class VehicleSample(NamedTuple):
    """What a vehicle reports at one instant (SI units, map frame, angles in rad)."""

    t_ns: int
    x: float
    y: float
    yaw: float
    speed: float
    steering_angle: float
    yaw_rate: float
    steering_rate: float
    commanded_throttle_force: float
    throttle_force: float
    friction_force: float
    generalized_mass: float
    command_timed_out: bool
    dropped_commands: int


class VehicleCore:
    """
    One simulated vehicle: state, held command, command timeout.

    Parameters
    ----------
    params : VehicleParameters
        The vehicle.
    x, y, yaw : float
        Initial pose of the rear axle [m, m, rad], map frame; must be finite.
    dt_ns : int
        Integration step [ns], > 0.
    command_timeout : float
        A command older than this [s] is timed out: the vehicle brakes to rest.
    diagnostics_rate : float
        [Hz] of the vehicle state beyond the odometry, `cfc_core.diagnostics`.
    tf_rate : float
        [Hz] of the vehicle's transform on /tf (`tf_due`), paced the same way.

    """

    def __init__(self, params, x, y, yaw, dt_ns, command_timeout,
                 diagnostics_rate=DEFAULT_DIAGNOSTICS_RATE, tf_rate=DEFAULT_TF_RATE):
        if not isinstance(params, VehicleParameters):
            raise ValueError('params must be VehicleParameters')
        if not all(math.isfinite(value) for value in (x, y, yaw)):
            raise ValueError('initial pose must be finite')
        if int(dt_ns) <= 0:
            raise ValueError(f'dt must be > 0 ns, not {dt_ns}')
        if not command_timeout > 0.0:
            raise ValueError(f'command_timeout must be > 0 s, not {command_timeout!r}')
        self.params = params
        self.pacer = Pacer(diagnostics_rate)
        self.tf_pacer = Pacer(tf_rate, 'tf_rate')
        self.state = model.make_state(x=x, y=y, yaw=yaw).tolist()  # floats: fast steps
        self.dt_ns = int(dt_ns)
        self.dt = self.dt_ns / NS_PER_S
        self.timeout_ns = int(round(command_timeout * NS_PER_S))
        self.t_ns = None  # the instant of self.state; None until `start`
        self.command = (0.0, 0.0)
        self.command_ns = None  # when the latest applied command counts from
        self.received_ns = None  # the latest valid command's instant, applied or not
        self.stalls = ()  # [(start, end) ns): commands of these instants are not applied
        self.stalled_commands = 0
        self.dropped_commands = 0
        self.timed_out = True
        self.throttle_force = 0.0
        self.steering_rate = 0.0

    @property
    def started(self) -> bool:
        return self.t_ns is not None

    def start(self, t_ns):
        """Set the instant of the current state to ``t_ns`` (the first step, or a restart)."""
        self.t_ns = int(t_ns)

    def take_command(self, t_ns, throttle_force, steering_angle):
        """
        Hold a command [N, rad] from ``t_ns`` on; return False if it was dropped.

        ``t_ns`` is the command's stamp in lockstep, its time of receipt in real time.
        """
        if not (math.isfinite(throttle_force) and math.isfinite(steering_angle)):
            self.dropped_commands += 1
            return False
        self.received_ns = int(t_ns)
        if self.stalled(t_ns):
            self.stalled_commands += 1
            return True
        self.command = (float(throttle_force), float(steering_angle))
        self.command_ns = int(t_ns)
        return True

    def set_stalls(self, windows):
        """
        Stall in each window ``(start_ns, end_ns)`` (start < end) from now on.

        Replaces the windows held; a window of no length stalls nothing.
        """
        stalls = []
        for start, end in windows:
            start, end = int(start), int(end)
            if end < start:
                raise ValueError(f'a stall must end after it starts, not {start} -> {end} ns')
            if end > start:
                stalls.append((start, end))
        self.stalls = tuple(sorted(stalls))

    def stalled(self, t_ns):
        """Return whether instant ``t_ns`` is in a stall window."""
        return any(start <= t_ns < end for start, end in self.stalls)

    def has_command_for(self, t_ns):
        """Return whether a command of instant ``t_ns`` or later has been taken."""
        return self.received_ns is not None and self.received_ns >= t_ns

    def advance(self, t_ns, max_steps=None):
        """
        Integrate whole steps of ``dt`` from the current instant toward ``t_ns``.

        ``round((t_ns - t) / dt)`` steps are integrated; with ``max_steps``, a larger
        backlog is cut to the last ``max_steps`` steps (the time before is skipped).
        Returns (steps integrated, steps skipped); the instant is then ``t_ns`` rounded
        to whole steps. Before `start`, or for a ``t_ns`` in the past, nothing moves.
        """
        if self.t_ns is None or t_ns <= self.t_ns:
            return 0, 0
        steps = int(round((t_ns - self.t_ns) / self.dt_ns))
        skipped = 0
        if max_steps is not None and steps > max_steps:
            skipped = steps - max_steps
            self.t_ns += skipped * self.dt_ns
            steps = max_steps
        for _ in range(steps):
            self.t_ns += self.dt_ns
            self._step()
        return steps, skipped

    def follow_clock(self, t_ns, max_steps=MAX_CATCH_UP_STEPS):
        """
        Take a real-time clock tick at ``t_ns``; return (publish, steps skipped).

        The first tick starts the vehicle there and publishes its initial state; a
        clock that went back by more than a step (a restarted ``/clock``) starts again
        from it, publishing nothing; otherwise the whole steps since the last tick are
        integrated (at most ``max_steps``) and published if there was one. Steps are
        rounded to the nearest, so the vehicle's instant may be up to half a step ahead
        of the clock: a tick before it is early, not a clock that went back, and the
        instants stay on the grid of whole steps from the first.
        """
        if not self.started or t_ns < self.t_ns - self.dt_ns:
            first = not self.started
            self.start(t_ns)
            return first, 0
        steps, skipped = self.advance(t_ns, max_steps=max_steps)
        return steps > 0, skipped

    def lockstep_to(self, t_ns):
        """
        Do the lockstep step to ``t_ns``; return False (nothing done) to wait for input.

        The first step starts the vehicle at ``t_ns``; every later one integrates from
        the current instant with the command that answered it, so it waits until a
        command of the current instant has been taken.
        """
        if not self.started:
            self.start(t_ns)
            return True
        if not self.has_command_for(self.t_ns):
            return False
        self.advance(t_ns)
        return True

    def _step(self):
        self.timed_out = (self.command_ns is None
                          or self.t_ns - self.command_ns > self.timeout_ns)
        throttle, steering = self.command
        if self.timed_out:
            throttle = -self.params.max_throttle_force
        self.state, self.throttle_force, self.steering_rate = model.step(
            self.state, throttle, steering, self.dt, self.params)

    def diagnostics_due(self):
        """Return whether the vehicle state (beyond the odometry) is due at this instant."""
        return self.pacer.due(self.t_ns)

    def tf_due(self):
        """Return whether the transform map -> <v>/base_link is due at this instant."""
        return self.tf_pacer.due(self.t_ns)

    def sample(self):
        """Return the `VehicleSample` of the current instant."""
        x, y, yaw, speed, steer = self.state
        params = self.params
        return VehicleSample(
            t_ns=self.t_ns, x=x, y=y, yaw=yaw, speed=speed, steering_angle=steer,
            yaw_rate=speed * math.tan(steer) / params.wheelbase,
            steering_rate=float(self.steering_rate),
            commanded_throttle_force=self.command[0],
            throttle_force=float(self.throttle_force),
            friction_force=float(model.friction_force(speed, params)),
            generalized_mass=float(model.generalized_mass(steer, params)),
            command_timed_out=self.timed_out, dropped_commands=self.dropped_commands)
