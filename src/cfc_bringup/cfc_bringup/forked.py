"""
Runs on the direct engine started from a process that has imported them once.

A run's process spends about 1.4 s of its start importing (numpy, matplotlib, the
message classes, the cores): for the matrix's 39 runs of ``--seeds 1`` on two cores,
about a sixth of the runs' wall time. `preload` imports what a direct run needs, once,
in the matrix's own process; `ForkedRun` then starts each run as a child forked from it
(``os.fork``: the modules are already there), which runs `cfc_bringup.run_main.main`
with the run's arguments, its output to the run's log, in a session of its own, the
default signal handlers, and exits with the run's exit code. It is the part of
`subprocess.Popen` the matrix uses (``pid``, ``poll``, ``send_signal``,
``returncode``), so a job holds either. Only for the direct engine, run by the matrix's
own process, which holds no DDS participant and no thread when it forks: a run over DDS
still gets a fresh interpreter (`subprocess.Popen`).
"""

import importlib
import os
import signal
import sys
import traceback

# What a direct run imports, from its main to its figures.
PRELOAD = ('cfc_bringup.run_main', 'cfc_bringup.direct', 'cfc_bringup.run_folder',
           'cfc_analysis.analysis', 'cfc_analysis.plots')


def preload():
    """Import what a run on the direct engine needs (`PRELOAD`) into this process."""
    for name in PRELOAD:
        importlib.import_module(name)


class ForkedRun:
    """
    A run forked from this process: ``run_main.main()`` with ``argv``, output to ``log``.

    ``env`` becomes the child's environment. The child ignores nothing: SIGINT and
    SIGTERM stop the run as they stop ``cfc-run`` (its bag closed, exit 130). With a
    ``handoff`` folder the run leaves the data its analysis read there
    (`run_folder.hand_off`).
    """

    def __init__(self, argv, log_path, env, handoff=None):
        sys.stdout.flush()
        sys.stderr.flush()
        pid = os.fork()
        if pid == 0:  # the child: never returns
            _child(argv, log_path, env, handoff)
        self.pid = pid
        self.returncode = None

    def poll(self):
        """Return the exit code (negative: the signal), or None while it runs."""
        if self.returncode is None:
            pid, status = os.waitpid(self.pid, os.WNOHANG)
            if pid:
                self.returncode = os.waitstatus_to_exitcode(status)
        return self.returncode

    def wait(self):
        """Wait for the child; return its exit code."""
        if self.returncode is None:
            _, status = os.waitpid(self.pid, 0)
            self.returncode = os.waitstatus_to_exitcode(status)
        return self.returncode

    def send_signal(self, signum):
        """Send ``signum`` to the child, while it runs."""
        if self.returncode is None:
            os.kill(self.pid, signum)


def _child(argv, log_path, env, handoff):
    code = 1
    try:
        os.setsid()  # as start_new_session: a terminal's Ctrl-C reaches the parent only
        # the handlers of a new interpreter (a SIGINT after the run's steps, while it
        # analyses, is a KeyboardInterrupt: the run records it and exits 130)
        signal.signal(signal.SIGINT, signal.default_int_handler)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        os.environ.clear()
        os.environ.update(env)
        log = os.open(log_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        null = os.open(os.devnull, os.O_RDONLY)
        os.dup2(null, 0)
        os.dup2(log, 1)
        os.dup2(log, 2)
        # line by line into the log, as an unbuffered child's: the matrix reads progress
        sys.stdout = open(1, 'w', buffering=1, closefd=False)
        sys.stderr = open(2, 'w', buffering=1, closefd=False)
        sys.argv = list(argv)
        from cfc_bag import forked_writer
        from cfc_bringup import figure_drawer, run_folder, run_main
        if handoff is not None:  # the run's decoded bag, for the matrix's report
            run_folder.hand_off(handoff)
        # The matrix runs one run per core: a process drawing the figures or writing the
        # bag beside a run would find no core free, and only add the data's hand-over
        # (3-5 s of its 60).
        figure_drawer.disable()
        forked_writer.disable()
        code = run_main.main()
    except SystemExit as stop:
        code = stop.code if isinstance(stop.code, int) else (0 if stop.code is None else 1)
    except BaseException:  # noqa: B902 (the child's end: whatever it was, into the log)
        traceback.print_exc()
        code = 1
    finally:
        try:
            sys.stdout.flush()
            sys.stderr.flush()
        finally:
            os._exit(code if isinstance(code, int) else 1)
