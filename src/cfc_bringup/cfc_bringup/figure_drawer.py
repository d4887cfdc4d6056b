"""
A run's figures drawn by a process of their own, forked when the run starts.

At the end of a 5-robot direct run the figures (`cfc_analysis.plots.plot_run`) took
about a second, some 0.4 s of it importing matplotlib, after the metrics. A
`FigureDrawer` is a process forked at the run's start: it imports the figures' modules
while the run steps (the machine's other core), then waits. `draw` hands it the data the
analysis read (pickled through a pipe) and returns, so the figures are drawn while the
run's metrics are computed, side by side, each by a process forked from the drawer
(`plots.draw_all`); `wait` returns what it said. Without ``os.fork``, or when the
process is gone (killed), or beside other threads (a fork would copy their locks, held),
the run draws them itself, as before (`run_folder.finish_run`).

The process ignores SIGINT (a terminal's Ctrl-C is the run's to handle: it still analyses
what it recorded) and ends when the run hands it nothing (`close`).
"""

import os
import pickle
import signal

from cfc_bag.forked_writer import fork_helper, fork_is_safe

# Whether runs fork a drawer (`disable`).
_ENABLED = True
# The figures drawn at once, each by a process forked from the drawer (`plots.draw_all`):
# the run's metrics are computed beside them, and then it waits for them.
JOBS = 3


def disable():
    """Draw the figures in the run's own process (a matrix's runs fill every core)."""
    global _ENABLED
    _ENABLED = False


class FigureDrawer:
    """The process that draws a run's figures (`plot_run`), forked now."""

    def __init__(self):
        self.pid = self._data = self._answer = None
        self._handed = False
        if not _ENABLED or not fork_is_safe():
            return  # a fork beside other threads could inherit their locks: none
        data_read, data_write = os.pipe()
        answer_read, answer_write = os.pipe()
        pid = fork_helper()
        if pid == 0:  # the drawer: never returns
            os.close(data_write)
            os.close(answer_read)
            _drawer(data_read, answer_write)
        os.close(data_read)
        os.close(answer_write)
        self.pid, self._data, self._answer = pid, data_write, answer_read

    def draw(self, data, folder, title):
        """Hand over ``plot_run(data, folder, title)``; return False if it cannot be."""
        if self._data is None:
            return False
        try:
            with os.fdopen(self._data, 'wb') as pipe:
                self._data = None
                pickle.dump((data, folder, title), pipe, protocol=pickle.HIGHEST_PROTOCOL)
        except (OSError, pickle.PicklingError):  # the drawer is gone: draw them here
            self.close()
            return False
        self._handed = True
        return True

    def wait(self):
        """
        Wait for the figures handed over; return None, or the error that stopped them.

        Returns False when the process ended without a word (killed): they are not
        drawn, and the run draws them itself.
        """
        with os.fdopen(self._answer, 'rb') as pipe:
            self._answer = None
            answer = pipe.read().decode(errors='replace')
        self._handed = False
        self._reap()
        return None if answer == 'ok' else (answer or False)

    def close(self):
        """End the drawer (stopped if it was drawing) and reap it."""
        for name in ('_data', '_answer'):
            if getattr(self, name) is not None:
                os.close(getattr(self, name))
                setattr(self, name, None)
        if self._handed and self.pid is not None:  # the run gave up waiting (Ctrl-C)
            try:
                os.kill(self.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
        self._reap()

    def _reap(self):
        if self.pid is not None:
            try:
                os.waitpid(self.pid, 0)
            except ChildProcessError:
                pass
            self.pid = None


def _drawer(data_read, answer_write):
    code = 1
    try:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        from cfc_analysis.plots import plot_run
        with os.fdopen(data_read, 'rb') as pipe:
            handed = pipe.read()
        code = 0
        if handed:
            data, folder, title = pickle.loads(handed)
            try:
                plot_run(data, folder, title, jobs=JOBS)
                answer = b'ok'
            except Exception as error:  # noqa: B902 (the run's record says what went wrong)
                answer = f'{type(error).__name__}: {error}'.encode()
            os.write(answer_write, answer)
    except BaseException:  # noqa: B902 (the drawer's end: the run draws them itself)
        code = 1
    finally:
        os._exit(code)
