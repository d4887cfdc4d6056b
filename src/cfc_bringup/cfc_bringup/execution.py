"""
Where a sweep's runs go: processes on this machine, or a Dask distributed cluster.

One function runs one point wherever it is (`run_point`): it writes the point's
``config/`` tree (`cfc_bringup.portable.experiment_files`) into a folder of its own, runs
``python -m cfc_bringup.run_main`` on it (what ``scripts/cfc-run`` runs) and returns a
`RunResult`: the run's status from its ``run.json``, its ``metrics.json``, the end of its
log and, on a cluster, the whole run folder as a gzipped tar (no shared file system is
assumed: the folder comes back to the client through Dask).

`LocalExecutor` runs ``jobs`` points at once in threads, each its own ``run_main``
process; `DaskExecutor` submits them to a scheduler, whose workers (``dask worker
tcp://HOST:PORT``, started on each host from the project's ``.venv``) run the same
function. A worker that dies takes its tasks with it, and the scheduler gives them to
another worker (Dask's own rescheduling; a task that killed three workers is reported
failed). The child of a run dies with the thread that started it (Linux
``PR_SET_PDEATHSIG``), so a killed worker leaves no orphan run behind.
"""

import ctypes
import io
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tarfile
import tempfile
import threading
import time
from typing import NamedTuple

from .portable import write_files

LOG_TAIL = 20_000  # [bytes] of a run's log brought back with its result
_PR_SET_PDEATHSIG = 1


class RunResult(NamedTuple):
    """What one run of a sweep gave: plain values, so that Dask can send it back."""

    id: str  # noqa: A003 (the run's id, as results.csv names it)
    status: str  # run.json's status ('completed', 'time limit', ...), or why it has none
    exit_code: int
    wall_time: float  # [s] of the run's process
    message: str  # run.json's message, or the log's last line when it failed early
    metrics: dict  # its metrics.json, or None
    log: str  # the end of its log
    host: str
    archive: bytes = None  # the run folder, tar.gz, when it ran away from the output


def _die_with_parent():  # pragma: no cover (runs in the child)
    try:
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
    except (OSError, AttributeError):
        pass


_RUNNING = set()
_LOCK = threading.Lock()


def _read_json(path):
    try:
        with open(path) as handle:
            return json.load(handle)
    except (OSError, ValueError):
        return None


def run_point(files, run_id, output=None):
    """
    Run one point; return its `RunResult`.

    ``files`` is the point's ``config/`` tree ({relative path: text}); ``output`` the run
    folder to write (on this machine), or None: a temporary one, returned as the
    result's ``archive``.
    """
    work = tempfile.mkdtemp(prefix=f'cfc-sweep-{run_id}-')
    try:
        experiment = write_files(files, work)
        folder = output or os.path.join(work, 'run')
        log_path = os.path.join(work, 'run.log')
        started = time.monotonic()
        with open(log_path, 'w') as log:
            process = subprocess.Popen(
                [sys.executable, '-m', 'cfc_bringup.run_main', experiment, '--output',
                 folder, '--no-progress'], stdout=log, stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL, preexec_fn=_die_with_parent)
            with _LOCK:
                _RUNNING.add(process)
            try:
                code = process.wait()
            finally:
                with _LOCK:
                    _RUNNING.discard(process)
        wall = time.monotonic() - started
        with open(log_path, errors='replace') as handle:
            text = handle.read()[-LOG_TAIL:]
        record = _read_json(os.path.join(folder, 'run.json')) or {}
        lines = [line for line in text.splitlines() if line.strip()]
        status = record.get('status') or ('interrupted' if code in (130, -signal.SIGINT)
                                          else f'failed (exit {code})')
        if code != 0 and status in ('completed', 'time limit'):
            status = f'failed (exit {code})'
        archive = None
        if output is None and os.path.isdir(folder):
            buffer = io.BytesIO()
            with tarfile.open(fileobj=buffer, mode='w:gz') as tar:
                tar.add(folder, arcname='.')
            archive = buffer.getvalue()
        return RunResult(run_id, status, code, round(wall, 3),
                         record.get('message') or (lines[-1] if code and lines else ''),
                         _read_json(os.path.join(folder, 'metrics.json')), text,
                         socket.gethostname(), archive)
    finally:
        shutil.rmtree(work, ignore_errors=True)


def stop_runs(sig=signal.SIGINT):
    """Send ``sig`` to every run this process started that is still going."""
    with _LOCK:
        running = list(_RUNNING)
    for process in running:
        try:
            process.send_signal(sig)
        except OSError:
            pass


def unpack(archive, folder):
    """Write a result's archive out as the run folder ``folder`` (replaced)."""
    shutil.rmtree(folder, ignore_errors=True)
    os.makedirs(folder)
    with tarfile.open(fileobj=io.BytesIO(archive), mode='r:gz') as tar:
        tar.extractall(folder, filter='data')


class LocalExecutor:
    """``jobs`` runs at once on this machine, each its own process."""

    def __init__(self, jobs):
        from concurrent.futures import ThreadPoolExecutor
        self.jobs = jobs
        self.pool = ThreadPoolExecutor(max_workers=jobs)
        self.where = f'this machine, {jobs} at once'

    def submit(self, files, run_id, output):
        return self.pool.submit(run_point, files, run_id, output)

    def as_completed(self, futures):
        from concurrent.futures import as_completed
        return as_completed(futures)

    def close(self, interrupted=False):
        if interrupted:  # the queued are cancelled first, then the runs going stopped
            self.pool.shutdown(wait=False, cancel_futures=True)
            stop_runs()  # SIGINT: each run stops its nodes and keeps a readable bag
        self.pool.shutdown(wait=True)


class SchedulerError(ValueError):
    """The scheduler cannot be reached: one line."""


class DaskExecutor:
    """The runs on a Dask distributed cluster; their folders come back through Dask."""

    def __init__(self, address, timeout=10.0):
        try:
            from distributed import Client
        except ImportError:  # pragma: no cover (the lock pins it)
            raise SchedulerError('--scheduler needs dask distributed (scripts/setup '
                                 'installs it)') from None
        try:
            self.client = Client(address, timeout=f'{timeout:g}s', set_as_default=False)
        except (OSError, TimeoutError, ValueError) as error:
            reason = str(error).splitlines()[0] if str(error) else type(error).__name__
            raise SchedulerError(f'--scheduler {address}: cannot reach the scheduler '
                                 f'within {timeout:g} s ({reason})') from None
        workers = self.client.scheduler_info().get('workers', {})
        self.threads = sum(worker.get('nthreads', 1) for worker in workers.values())
        self.where = f'the Dask scheduler {address} ({len(workers)} workers now)'

    def submit(self, files, run_id, output):
        # The folder is written here, from the archive: a worker may be another machine.
        return self.client.submit(run_point, files, run_id, None, pure=False,
                                  key=f'cfc-sweep-{run_id}-{os.getpid()}-{time.time_ns()}')

    def as_completed(self, futures):
        from distributed import as_completed
        return as_completed(futures, loop=self.client.loop)

    def close(self, interrupted=False):
        if interrupted:
            for future in getattr(self, 'futures', ()):
                future.cancel()
        self.client.close()


def result_of(future, run_id):
    """Return a future's `RunResult`; a task Dask gave up on (a killed worker) as failed."""
    try:
        return future.result()
    except Exception as error:  # noqa: B902 (whatever the cluster raised, the run failed)
        reason = str(error).splitlines()[0] if str(error) else type(error).__name__
        return RunResult(run_id, 'failed (lost)', -1, 0.0,
                         f'{type(error).__name__}: {reason}', None, '', '', None)
