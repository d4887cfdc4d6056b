"""
The pace of the diagnostic messages, free of ROS: which steps publish them.

Every 10 ms step a vehicle publishes its state (odometry) and every controller its
command: that is what the loop needs. What only a person or a plot reads (the vehicle
state's forces, a follower's formation forces, the leader's progress, the monitor's
markers) goes out at ``diagnostics_rate`` of simulated time: 10 Hz by default, 0 never,
100 at every step of a 100 Hz run. The pace is judged on the stamps, so a lockstep run,
the direct engine and a real-time run pick their instants by the same rule.
"""


from .checks import checked_number
from .timebase import NS_PER_S

DEFAULT_DIAGNOSTICS_RATE = 10.0  # [Hz] of simulated time
DEFAULT_TF_RATE = 50.0  # [Hz] of each vehicle's transform on /tf (REP-105)
MAX_DIAGNOSTICS_RATE = 100.0  # [Hz]: every step of a 100 Hz run
# Stamps in real time are a little irregular: an instant this close to the period counts.
_TOLERANCE_NS = 1_000


def check_rate(rate, name='diagnostics_rate'):
    """Return ``rate`` as a float, or raise ValueError (naming ``name``) if not in [0, 100] Hz."""
    return checked_number(rate, name, 0.0, MAX_DIAGNOSTICS_RATE, unit='Hz')


class Pacer:
    """
    Says at which instants a diagnostic message is due, at ``rate`` [Hz].

    The first instant is due; after it, an instant at least one period later, or one
    before the last due instant (a clock that went back). Asking again about the last
    due instant says it is due again, so a step may ask more than once.
    """

    def __init__(self, rate=DEFAULT_DIAGNOSTICS_RATE, name='diagnostics_rate'):
        rate = check_rate(rate, name)
        self.rate = rate
        self.period_ns = int(round(NS_PER_S / rate)) if rate > 0.0 else None
        self.last_ns = None

    def due(self, t_ns):
        """Return whether a diagnostic message is due at ``t_ns`` (and note it if so)."""
        if self.period_ns is None:
            return False
        last = self.last_ns
        if last is not None and last <= t_ns < last + self.period_ns - _TOLERANCE_NS \
                and t_ns != last:
            return False
        self.last_ns = t_ns
        return True
