"""
The follower's two-loop controller (SPEC section 5, seed "Velocity and Force Control").

The seed leaves the details open; this is how they are settled here.

Outer loop, force to velocity. The PI law of the seed's second eq. 4-41 is applied to the
resultant force *vector*: ``v_d = k_p F + k_i integral(F dt)``, a desired velocity
vector in the world frame. In formation F = 0 and the integral alone carries the
formation's velocity, so the follower does not stop once in formation (the seed: "the
integral term ensures that the desired velocity does not become zero"). Because the law
is the same in every direction, lateral and longitudinal errors are corrected alike.

- Desired heading: the direction of v_d. Below ``heading_hold_speed`` v_d has no reliable
  direction (at rest, or F and the integral nearly cancelling), so the follower holds its
  heading: no steering chatter when the force is near zero.
- Desired speed: ``|v_d| (1 + cos e) / 2``, e the angle from the vehicle's heading to
  v_d. A front-steered vehicle cannot move sideways or turn in place: the lateral part
  of v_d is reached by steering, and the speed falls smoothly as e grows, to 0 only for
  a v_d straight behind. Taking just the component along the heading, max(0, v_d . h),
  was tried first: a follower whose v_d swung behind it in a sharp turn stopped, could
  then never turn, and was left behind for good (the 5-robot wedge on a racetrack with
  90-degree corners lost a follower 96 m behind); with this law it keeps rolling slowly
  while it steers round.
- Clamping and anti-windup: |v_d| is limited to ``max_desired_speed`` (below the vehicle's
  terminal speed, so the throttle is not saturated for long). The integral does not grow
  while |v_d| is at that limit (conditional integration), nor in the lateral direction
  while the steering is at its limit and the force pushes further into it; |k_i integral|
  itself never exceeds ``max_desired_speed``.

Steering: proportional on the heading error, ``phi = k_h wrap(theta_d - theta)``,
clamped to the steering limit (the vehicle adds its rate limit).

Inner loop: throttle tracks the desired speed with the shared speed loop
(`cfc_core.speed_control.SpeedController`, its own gains).
"""

from dataclasses import dataclass, field
import math
from typing import Any

from cfc_core._mypyc import mypyc_attr
from cfc_core.model import clamp
from cfc_core.parameters import check_ranges, described
from cfc_core.speed_control import SpeedController, SpeedLoopGains


@mypyc_attr(native_class=False)
@dataclass(frozen=True)
class ControllerGains:
    """Gains and limits of the follower controller; see the module docstring."""

    force_gain: float = field(default=0.7, metadata=described(
        'k_p of v_d = k_p F + k_i int F dt [m/s per N].', 0.0, 100.0))
    force_integral_gain: float = field(default=0.25, metadata=described(
        'k_i of v_d = k_p F + k_i int F dt [m/s per N s].', 0.0, 100.0))
    heading_gain: float = field(default=1.0, metadata=described(
        'k_h: steering angle per heading error [rad/rad].', 1e-6, 100.0))
    max_desired_speed: float = field(default=3.2, metadata=described(
        'Limit of |v_d| [m/s]; keep it below the terminal speed f_max / (k_d m).',
        1e-6, 100.0))
    heading_hold_speed: float = field(default=0.1, metadata=described(
        'Below this |v_d| [m/s] the follower holds its heading.', 0.0, 100.0))

    def __post_init__(self):
        check_ranges(self)


@mypyc_attr(native_class=False)
@dataclass
class ControlOutput:
    """One control step's result; angles [rad], speeds [m/s], forces [N]."""

    throttle_force: float
    steering_angle: float
    desired_speed: float
    desired_heading: float
    desired_velocity: tuple  # (x, y) [m/s]
    velocity_saturated: bool
    steering_saturated: bool


def wrap_angle(angle):
    """Return ``angle`` wrapped to [-pi, pi] [rad]."""
    return math.remainder(angle, 2.0 * math.pi)


class FollowerController:
    """The outer PI force-to-velocity loop, heading steering and inner speed loop."""

    def __init__(self, gains, vehicle, speed_gains=None):
        self.gains = gains
        self.vehicle = vehicle
        self.speed_loop = SpeedController(speed_gains or SpeedLoopGains(), vehicle)
        self.integral = (0.0, 0.0)  # integral of F dt [N s], (x, y)
        self._last_steering_saturation = 0.0  # -1, 0 or +1

    def reset(self):
        """Forget the integral (the formation's carried velocity) and the speed loop's."""
        self.integral = (0.0, 0.0)
        self._last_steering_saturation = 0.0
        self.speed_loop.reset()

    def update(self, force, heading: float, speed: float, dt: float) -> Any:
        """
        Advance the controller by ``dt`` seconds.

        Parameters
        ----------
        force : sequence of float
            Resultant force on the follower (x, y), world frame [N].
        heading : float
            The follower's heading [rad].
        speed : float
            The follower's speed [m/s].
        dt : float
            Time since the last update [s]; 0 integrates nothing.

        Returns
        -------
        ControlOutput

        """
        gains = self.gains
        force_x, force_y = float(force[0]), float(force[1])
        forward_x, forward_y = math.cos(heading), math.sin(heading)
        left_x, left_y = -forward_y, forward_x

        step_x, step_y = force_x * dt, force_y * dt
        # Anti-windup: no lateral integration that drives steering further into its limit.
        lateral = step_x * left_x + step_y * left_y
        if self._last_steering_saturation * lateral > 0.0:
            step_x, step_y = step_x - lateral * left_x, step_y - lateral * left_y
        integral_x, integral_y = self.integral
        candidate_x, candidate_y = integral_x + step_x, integral_y + step_y
        # typed: compiled (setup.py), the loop's arithmetic is C's on doubles, in Python's
        # order (the same bits)
        limit: float = gains.max_desired_speed
        k_p: float = gains.force_gain
        k_i: float = gains.force_integral_gain
        velocity_x = k_p * force_x + k_i * candidate_x
        velocity_y = k_p * force_y + k_i * candidate_y
        if math.hypot(velocity_x, velocity_y) > limit and \
                math.hypot(candidate_x, candidate_y) > math.hypot(integral_x, integral_y):
            candidate_x, candidate_y = integral_x, integral_y  # conditional integration
            velocity_x = k_p * force_x + k_i * candidate_x
            velocity_y = k_p * force_y + k_i * candidate_y
        carried = k_i * math.hypot(candidate_x, candidate_y)
        if carried > limit:
            candidate_x, candidate_y = candidate_x * (limit / carried), \
                candidate_y * (limit / carried)
        self.integral = (candidate_x, candidate_y)

        magnitude = math.hypot(velocity_x, velocity_y)
        saturated = magnitude > limit
        if saturated:
            velocity_x, velocity_y = velocity_x * (limit / magnitude), \
                velocity_y * (limit / magnitude)
            magnitude = limit

        if magnitude < gains.heading_hold_speed:
            desired_heading = heading
        else:
            desired_heading = math.atan2(velocity_y, velocity_x)
        if magnitude > 0.0:
            along = velocity_x * forward_x + velocity_y * forward_y
            desired_speed = magnitude * (1.0 + along / magnitude) / 2.0
        else:
            desired_speed = 0.0

        max_steer = self.vehicle.max_steering_angle
        raw_steering = gains.heading_gain * wrap_angle(desired_heading - heading)
        steering = clamp(raw_steering, -max_steer, max_steer)
        self._last_steering_saturation = (
            0.0 if abs(raw_steering) <= max_steer else math.copysign(1.0, raw_steering))

        throttle = self.speed_loop.update(desired_speed, speed, dt)
        return ControlOutput(throttle, steering, desired_speed, desired_heading,
                             (velocity_x, velocity_y), saturated,
                             self._last_steering_saturation != 0.0)
