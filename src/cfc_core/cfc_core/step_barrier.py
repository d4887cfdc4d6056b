"""
The bookkeeping of a lockstep simulation, free of ROS: who has finished which step.

A lockstep run advances simulated time in fixed steps. Step k is the instant
``start + k * step``; the clock announces it, every participant does its part of it and
acknowledges it, and only when every participant has acknowledged step k does the clock
announce step k + 1. So no node can fall behind or run ahead, whatever the machine's
load, and two runs of the same experiment compute the same numbers.

Some participants only need to keep up roughly: a recorder must not fall so far behind
that its subscriptions' histories overflow, but nothing it does feeds back into the
simulation. They are *lagging* participants: the clock may run up to ``max_lead`` steps
ahead of the latest step they acknowledged.

Times are integer nanoseconds, so steps never drift by rounding.
"""


class StepBarrier:
    """Which participants have acknowledged the current step, and when the next may start."""

    def __init__(self, participants, step_ns, start_ns=0, lagging=(), max_lead=20):
        participants = list(participants)
        if not participants:
            raise ValueError('a lockstep barrier needs at least one participant')
        if len(set(participants)) != len(participants):
            raise ValueError('participants must be distinct')
        if step_ns <= 0:
            raise ValueError(f'step must be > 0 ns, not {step_ns}')
        if max_lead < 1:
            raise ValueError(f'max_lead must be >= 1 step, not {max_lead}')
        self.participants = frozenset(participants)
        self.lagging = frozenset(lagging)
        if self.participants & self.lagging:
            raise ValueError('a participant cannot also be lagging')
        self.step_ns = int(step_ns)
        self.start_ns = int(start_ns)
        self.max_lead = int(max_lead)
        self.step = 0
        self._acknowledged = set()
        self._lagging_done = dict.fromkeys(self.lagging)  # name -> latest acknowledged

    @property
    def now_ns(self):
        """Return the instant of the current step [ns]."""
        return self.start_ns + self.step * self.step_ns

    def acknowledge(self, name, stamp_ns):
        """
        Note that ``name`` has finished the step at ``stamp_ns``.

        Acknowledgements of other steps (repeats of older ones) and of unknown names
        are ignored. Returns True if ``name`` was a participant that had not yet
        acknowledged the current step.
        """
        if name in self._lagging_done:
            previous = self._lagging_done[name]
            if previous is None or stamp_ns > previous:
                self._lagging_done[name] = stamp_ns
            return False
        if name not in self.participants or stamp_ns != self.now_ns \
                or name in self._acknowledged:
            return False
        self._acknowledged.add(name)
        return True

    def missing(self):
        """Return the participants that have not acknowledged the current step, sorted."""
        return sorted(self.participants - self._acknowledged)

    def lagging_behind(self):
        """Return the lagging participants that hold the next step back, sorted."""
        limit = self.now_ns - (self.max_lead - 1) * self.step_ns
        return sorted(name for name, done in self._lagging_done.items()
                      if done is None or done < limit)

    def complete(self):
        """Return True when the next step may start: all acknowledged, laggards close."""
        return not self.missing() and not self.lagging_behind()

    def advance(self):
        """Start the next step and return its instant [ns]; the barrier must be complete."""
        if not self.complete():
            raise RuntimeError(f'step {self.step} is not complete: waiting for '
                               f'{", ".join(self.missing() + self.lagging_behind())}')
        self.step += 1
        self._acknowledged.clear()
        return self.now_ns
