"""
A formation that waits for its slowest member: the leader's speed paced by the lag.

A follower that stalls (its controller dies, its vehicle stops) or falls behind would
otherwise see the leader drive on: the springs stretch until the shape tears, and a
follower that recovers chases its place at full throttle. With pacing on, the leader
slows while the formation lags and stops while it lags too far. The law (SPEC-style):

- A follower's *lag* is how far it is behind its desired place, along the leader's
  heading: ``lag_i = (P_i - p_i) . h``, with ``P_i`` its place in the formation turned
  and moved to the leader's pose (`cfc_core.formation.Formation.world_positions`),
  ``p_i`` its position and ``h`` the leader's heading (a follower ahead of its place
  has a negative lag; one beside it none). A follower whose state is older than
  ``stale_timeout`` (real time), not known yet, or of the instant but dropped as
  non-finite (lockstep), counts as lagging by ``lag_stop``.
- The worst lag ``l`` gives the leader's speed cap ``V_p = s V_c`` with the scale
  ``s = clamp((lag_stop - l) / (lag_stop - lag_start), 0, 1)`` and ``V_c`` the cruise
  speed: the cruise speed while every follower is within ``lag_start`` of its place,
  down to 0 at ``lag_stop``. The cap rises at most at the profile's acceleration (it
  falls at once), so a leader that waited starts again as from rest.
- The leader drives at the lesser of its profile's speed and the cap.

Pacing is off by default, so the seed's experiments keep the seed's setup (a leader that
drives its path regardless). The leader takes every follower's odometry for it; in
lockstep and on the direct engine it answers a state of instant t once it has every
follower's of t, so both engines give the same commands.
"""

from dataclasses import dataclass, field
import math
from typing import NamedTuple

from .parameters import check_ranges, described
from .pose_track import PoseTrack
from .timebase import NS_PER_S, seconds


@dataclass(frozen=True)
class PacingParameters:
    """The lags of the pacing law (module docstring) and when a state is stale."""

    lag_start: float = field(default=1.5, metadata=described(
        'A follower this far behind its place [m] starts to slow the leader.', 0.0, 1000.0))
    lag_stop: float = field(default=4.0, metadata=described(
        'A follower this far behind its place [m] stops the leader; > lag_start.',
        1e-3, 1000.0))
    stale_timeout: float = field(default=0.45, metadata=described(
        'A follower state older than this [s] counts as lagging by lag_stop (real time).',
        0.01, 3600.0))

    def __post_init__(self):
        check_ranges(self)
        if self.lag_stop <= self.lag_start:
            raise ValueError(f'lag_stop must be above lag_start ({self.lag_start:g}), '
                             f'not {self.lag_stop:g}')

    def scale(self, lag):
        """Return the leader's speed scale s for the worst lag ``lag`` [m]."""
        return min(max((self.lag_stop - lag) / (self.lag_stop - self.lag_start), 0.0), 1.0)


def formation_lags(formation, leader_pose, positions):
    """
    Return {name: lag [m]} of the followers at ``positions`` ({name: (x, y)}).

    A follower's lag (module docstring): ``(P - p) . h``, its distance behind its place in
    ``formation`` at ``leader_pose`` (x, y, yaw), along the leader's heading.
    """
    x, y, yaw = leader_pose
    places = formation.world_positions(x, y, yaw)
    hx, hy = math.cos(yaw), math.sin(yaw)
    return {name: (places[name][0] - px) * hx + (places[name][1] - py) * hy
            for name, (px, py) in positions.items()}


class Pace(NamedTuple):
    """The pacing of one leader step."""

    cap: float  # [m/s] the leader's speed cap (inf: pacing off)
    worst: str  # the follower that lags most ('' for none)
    lag: float  # [m] its lag


class FormationPacer:
    """
    The followers' states the leader paces by, and the cap's rise.

    Parameters
    ----------
    formation : cfc_core.formation.Formation
    parameters : PacingParameters

    """

    def __init__(self, formation, parameters=None):
        self.formation = formation
        self.parameters = parameters or PacingParameters()
        self.tracks = {name: PoseTrack() for name in formation.followers}
        self.receipts = dict.fromkeys(formation.followers)  # [ns] real time
        # [s] the stamp of each follower's last state dropped as non-finite: in lockstep
        # that instant's state is in, known to be bad (it counts as lag_stop)
        self.dropped_at = dict.fromkeys(formation.followers)
        self.cap = None  # [m/s] the last cap

    def take_state(self, name, stamp_ns, x, y, yaw, speed, receipt_ns=None):
        """Take a follower's state; return False if it was dropped (non-finite)."""
        if not self.tracks[name].update(seconds(stamp_ns), x, y, yaw, speed):
            self.dropped_at[name] = seconds(stamp_ns)
            return False
        if receipt_ns is not None:
            self.receipts[name] = int(receipt_ns)
        return True

    def ready(self, t_ns):
        """
        Return whether every follower's state of instant ``t_ns`` is in (lockstep).

        A state of that instant dropped as non-finite is in too: it counts as
        ``lag_stop`` (`lags`), so the leader stops for it rather than waiting for ever.
        """
        t = seconds(t_ns)
        return all(track.at(t) is not None or self.dropped_at[name] == t
                   for name, track in self.tracks.items())

    def lags(self, t_ns, x, y, yaw, now_ns=None):
        """
        Return name -> lag [m] of every follower at the leader's pose at ``t_ns``.

        ``now_ns`` (real time): a state received longer than ``stale_timeout`` before it
        counts as ``lag_stop``; None (gated) takes the states of instant ``t_ns``.
        """
        t = seconds(t_ns)
        limit = self.parameters.stale_timeout * NS_PER_S
        positions = {}
        for name, track in self.tracks.items():
            if now_ns is None:
                state = track.at(t)
                position = None if state is None else state[0]
            else:
                receipt = self.receipts[name]
                fresh = track.known and receipt is not None and now_ns - receipt <= limit
                position = track.position_at(t) if fresh else None
            if position is not None:
                positions[name] = position
        lags = formation_lags(self.formation, (x, y, yaw), positions)
        return {name: lags.get(name, self.parameters.lag_stop) for name in self.tracks}

    def pace(self, t_ns, x, y, yaw, cruise_speed, max_acceleration, dt, now_ns=None):
        """Return the `Pace` of the leader at pose (x, y, yaw) at ``t_ns``."""
        lags = self.lags(t_ns, x, y, yaw, now_ns)
        worst = max(lags, key=lags.get) if lags else ''
        lag = lags[worst] if lags else -math.inf
        cap = self.parameters.scale(lag) * cruise_speed
        if self.cap is not None and dt > 0.0:
            cap = min(cap, self.cap + max_acceleration * dt)
        self.cap = cap
        return Pace(cap, worst, float(lag))
