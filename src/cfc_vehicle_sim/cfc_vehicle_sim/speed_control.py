"""
The inner speed loop shared by the leader and the followers (seed Fig. 4-7, inner loop).

Throttle tracks a desired speed: a feed-forward of the viscous friction that the desired
speed meets, plus a proportional term on the speed error scaled by the mass, so the gain
is a rate [1/s] independent of the vehicle: ``f = k_d m v_d + m k_v (v_d - V)``, clamped
to the throttle limit. A proportional loop with friction feed-forward has no steady-state
error on this model (the friction is the only steady load), so it needs no integrator and
no anti-windup.
"""

from .model import clamp, friction_force


def throttle_for_speed(desired_speed, speed, params, speed_gain):
    """
    Return the throttle force [N] that drives the speed toward ``desired_speed``.

    Parameters
    ----------
    desired_speed : float
        Speed to reach [m/s].
    speed : float
        Current speed [m/s].
    params : VehicleParameters
        The vehicle (mass, friction, throttle limit).
    speed_gain : float
        k_v [1/s]: the speed error's decay rate while the throttle is not saturated.

    """
    throttle = (friction_force(desired_speed, params)
                + params.mass * speed_gain * (desired_speed - speed))
    return clamp(throttle, -params.max_throttle_force, params.max_throttle_force)
