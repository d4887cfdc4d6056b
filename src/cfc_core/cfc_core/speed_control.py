"""
The inner speed loop shared by the leader and the followers (seed Fig. 4-7, inner loop).

Throttle tracks a desired speed: a feed-forward of the viscous friction that the desired
speed meets (and, optionally, of the desired acceleration), plus a PI term on the speed
error with anti-windup, clamped to the throttle limit. `SpeedController` is the only
speed loop of the project.
"""

from dataclasses import dataclass, field

from ._mypyc import mypyc_attr
from .model import friction_force
from .parameters import check_ranges, described


@mypyc_attr(native_class=False)
@dataclass(frozen=True)
class SpeedLoopGains:
    """
    Gains of the inner speed loop f = k_d m V_d + m a_d + k_p e + k_i integral(e dt).

    e = V_d - V is the speed error [m/s]. With the friction known, the feed-forward holds
    a constant speed by itself and the proportional term corrects transients (turning
    changes the generalized mass M(phi) and with it the speed); the integral removes the
    error left by a friction that differs from the model's.

    Attributes
    ----------
    proportional_gain : float
        k_p [N s/m], >= 0.
    integral_gain : float
        k_i [N/m], >= 0. Anti-windup: the integral stops growing while the force is at
        its limit in the direction the error pushes, and its term stays within the
        force limit.
    acceleration_feedforward : bool
        Whether to add m a_d, a_d the profile's dV_d/dt.

    """

    proportional_gain: float = field(default=150.0, metadata=described(
        'k_p of the speed loop [N s/m] (150 = m * 2/s for m = 75 kg).', 0.0, 1e6))
    integral_gain: float = field(default=20.0, metadata=described(
        'k_i of the speed loop [N/m].', 0.0, 1e6))
    acceleration_feedforward: bool = field(default=True, metadata=described(
        'Whether to add m a_d, the desired acceleration, as feed-forward.'))

    def __post_init__(self):
        check_ranges(self)


class SpeedController:
    """
    The inner speed loop: desired speed in, throttle force out (PI with anti-windup).

    The state is the integral of the speed error [m]; `reset` clears it.
    """

    def __init__(self, gains, vehicle):
        """
        Build the loop for ``vehicle``.

        Parameters
        ----------
        gains : SpeedLoopGains
            k_p, k_i and the feed-forward switch.
        vehicle : cfc_core.parameters.VehicleParameters
            Mass, friction and force limit of the vehicle.

        """
        self.gains = gains
        self.vehicle = vehicle
        self.error_integral = 0.0

    def reset(self):
        """Forget the integral of the speed error."""
        self.error_integral = 0.0

    def update(self, desired_speed, speed, dt, desired_acceleration=0.0):
        """
        Return the throttle force f [N] for one control step of ``dt`` seconds.

        Parameters
        ----------
        desired_speed : float
            V_d [m/s].
        speed : float
            Measured speed V [m/s].
        dt : float
            Control period [s], > 0.
        desired_acceleration : float
            a_d = dV_d/dt [m/s^2], used when the gains enable its feed-forward.

        Returns
        -------
        float
            k_d m V_d + m a_d + k_p e + k_i integral(e dt), clamped to
            [-f_max, f_max]; negative brakes.

        """
        limit = self.vehicle.max_throttle_force
        error = desired_speed - speed
        feedforward = friction_force(desired_speed, self.vehicle)
        if self.gains.acceleration_feedforward:
            feedforward += self.vehicle.mass * desired_acceleration
        unclamped = (feedforward + self.gains.proportional_gain * error
                     + self.gains.integral_gain * self.error_integral)
        pushing_into_limit = (unclamped >= limit and error > 0.0) or \
            (unclamped <= -limit and error < 0.0)
        if self.gains.integral_gain > 0.0 and not pushing_into_limit:
            bound = limit / self.gains.integral_gain
            self.error_integral = min(max(self.error_integral + error * dt, -bound), bound)
        force = (feedforward + self.gains.proportional_gain * error
                 + self.gains.integral_gain * self.error_integral)
        return min(max(force, -limit), limit)
