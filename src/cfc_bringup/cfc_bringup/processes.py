"""
Child processes of a run: started with their logs, watched, stopped in order.

Each node runs in a session of its own, so a Ctrl-C at the terminal reaches only the
orchestrator, which then stops the nodes in the order it chooses. Stopping is what
``ros2 launch`` does: SIGINT, then SIGTERM after a timeout, then SIGKILL.
"""

import os
import signal
import subprocess
import time


class NodeProcess:
    """One node's process: its name, command line and log file."""

    def __init__(self, name, argv, env, log_path, niceness=0):
        self.name = name
        self.argv = argv
        self.env = env
        self.log_path = log_path
        self.niceness = niceness  # added to the orchestrator's by `lower_priority`
        self.process = None
        self.stopping = False

    def start(self):
        log = open(self.log_path, 'w')
        self.process = subprocess.Popen(self.argv, env=self.env, stdout=log,
                                        stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                        start_new_session=True)
        log.close()
        return self

    def lower_priority(self):
        """
        Add ``niceness`` to the process's priority, each of its threads (Linux: per thread).

        Return the threads lowered. A thread made later inherits it from the one that
        makes it. Without the right to, the priority stays: the run does not depend on it.
        """
        if not self.niceness or self.process is None:
            return 0
        nice = os.getpriority(os.PRIO_PROCESS, 0) + self.niceness
        try:
            threads = [int(tid) for tid in os.listdir(f'/proc/{self.process.pid}/task')]
        except OSError:
            threads = [self.process.pid]
        lowered = 0
        for tid in threads:
            try:
                os.setpriority(os.PRIO_PROCESS, tid, nice)
                lowered += 1
            except OSError:
                pass  # gone, or no right to
        return lowered

    @property
    def pid(self):
        return self.process.pid if self.process else None

    def poll(self):
        return self.process.poll() if self.process else None

    def died(self):
        """Return True if the process ended without being asked to."""
        return self.process is not None and not self.stopping and self.poll() is not None


def stop_all(processes, sigint_timeout=5.0, sigterm_timeout=5.0):
    """
    Stop several processes at once: each signal goes to all, then the next one.

    Returns name -> how it ended.
    """
    for process in processes:
        process.stopping = True
    results = {}
    alive = [p for p in processes if p.process is not None and p.poll() is None]
    for process in processes:
        if process.process is None:
            results[process.name] = 'not started'
        elif process.poll() is not None:
            results[process.name] = f'had exited ({process.process.returncode})'
    for sig, timeout in ((signal.SIGINT, sigint_timeout), (signal.SIGTERM, sigterm_timeout),
                         (signal.SIGKILL, 10.0)):
        for process in alive:
            try:
                process.process.send_signal(sig)
            except ProcessLookupError:
                pass
        deadline = time.monotonic() + timeout
        while alive and time.monotonic() < deadline:
            for process in list(alive):
                if process.poll() is not None:
                    results[process.name] = (f'{signal.Signals(sig).name} '
                                             f'({process.process.returncode})')
                    alive.remove(process)
            time.sleep(0.02)
        if not alive:
            break
    for process in alive:
        results[process.name] = 'could not be stopped'
    return results


def status_kib(pid, key):
    """Return a ``/proc/<pid>/status`` figure [KiB] (``VmRSS``, ``VmHWM``; pid 'self') or None."""
    try:
        with open(f'/proc/{pid}/status') as handle:
            for line in handle:
                if line.startswith(key + ':'):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


def executable(name):
    """Return the path of a console script of the environment this Python runs in."""
    import sys
    path = os.path.join(sys.prefix, 'bin', name)
    if not os.path.exists(path):
        raise FileNotFoundError(f'{path} not found: run scripts/setup')
    return path
