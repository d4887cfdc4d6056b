"""
Executor benchmark (issue 9): which way of spinning an rclpy node costs least at 100 Hz.

    scripts/benchmark-executors [--processes 11 20] [--duration 20]
                                [--executors single events-loop ...] [--json FILE]

For each number of processes K and each way of spinning, K processes are started, each
one node with a 100 Hz timer that publishes a ``geometry_msgs/PoseStamped`` (reliable,
volatile, depth 100) stamped with the wall time and subscribes to the poses of its two
ring neighbours, as a cfc vehicle does. The ways of spinning (`EXECUTORS`):

- ``single``: ``SingleThreadedExecutor.spin()``;
- ``single-loop``: ``SingleThreadedExecutor`` driven by ``spin_once(timeout_sec=0.1)``;
- ``events``: ``rclpy.experimental.EventsExecutor.spin()``;
- ``events-loop``: ``EventsExecutor`` driven by ``spin_once(timeout_sec=0.1)``, as
  ``cfc_common.node_main.spin`` does;
- ``multi``: ``MultiThreadedExecutor.spin()``.

Once every process has received from both neighbours (a readiness barrier) and 1 s more
has passed, a window of D seconds is measured: CPU per process from
``/proc/<pid>/stat`` (utime + stime over the window), resident memory at its end, the
fraction of 10 ms timer slots in the window without a tick within 5 ms of the slot's due
time (late or missed ticks), the achieved timer rate, the pub->sub latency (receive wall
time minus the stamp) and the fraction received of what the neighbours published in the
window. The parent then asks each child on its stdin to stop measuring; the child writes
its raw measurements (tick times, stamps and receive times) to the JSON file named on its
command line, so a child that later ignores signals still reports. Then half of the
processes get SIGINT and the other half SIGTERM, and the time each takes to exit is
measured; one still running after 3 s counts as ignoring the signal and is ended with
SIGKILL, by its pid, and the Fast DDS shared-memory files it leaves behind are removed.
Each trial runs on a ROS domain of its own with discovery kept on this machine. A trial
whose processes are not all ready after 15 + 1.5 K s is measured all the same: its
figures then show what did not work. The CPU that other processes of the machine used
during a window (``/proc/stat`` minus the trial's own, approximate: the two are
accounted differently) is reported, with a warning under the table above 20 % of a core.

The table printed at the end is Markdown. Not part of the test suite: it takes about
35 s per executor and K. Bad input: one line, exit code 2.
"""

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from typing import List, Optional, Sequence, Tuple

import numpy as np

EXECUTORS = ('single', 'single-loop', 'events', 'events-loop', 'multi')
RATE = 100.0              # timer rate of every node [Hz]
LATE_TOLERANCE = 0.005    # a tick later than this after its due time is late [s]
SIGNAL_TIMEOUT = 3.0      # a process still running this long after a signal ignores it [s]
SETTLE = 1.0              # wait after the readiness barrier before measuring [s]
GRACE = 0.5               # wait after the window for messages still in flight [s]
LOOP_TIMEOUT = 0.1        # spin_once timeout of the two loop variants [s]
OTHER_LOAD_WARNING = 20.0  # CPU used outside the trial that makes its figures suspect [% core]
NS = 1_000_000_000
EXIT_BAD_INPUT = 2


# --------------------------------------------------------------------------------------
# Pure aggregation (no DDS): unit-tested in test/test_bench_executors.py.

def percentiles(values: Sequence[float], quantiles: Sequence[float]) -> List[float]:
    """
    Return the given percentiles of ``values`` (linear interpolation, as numpy does).

    Parameters
    ----------
    values : sequence of float
        The samples, in any unit.
    quantiles : sequence of float
        Percentiles in [0, 100].

    Returns
    -------
    list of float
        One value per percentile, in the unit of ``values``; NaN for each if ``values``
        is empty.

    """
    data = np.asarray(values, dtype=float)
    if data.size == 0:
        return [math.nan] * len(quantiles)
    return [float(value) for value in np.percentile(data, quantiles)]


def late_ticks(ticks: Sequence[float], first_due: float, period: float, start: float,
               end: float, tolerance: float = LATE_TOLERANCE) -> Tuple[int, int]:
    """
    Count the timer slots of a window that had no tick on time.

    A periodic timer is due at ``first_due + n * period``. A slot whose due time lies in
    ``[start, end)`` is on time when some tick falls in ``[due, due + tolerance]``;
    otherwise its tick was late or missed. With ``tolerance < period`` a tick can serve
    one slot only.

    Parameters
    ----------
    ticks : sequence of float
        The times the timer callback ran [s], in any order.
    first_due : float
        The timer's first due time [s].
    period : float
        The timer period [s], > 0.
    start, end : float
        The window [s].
    tolerance : float, optional
        How late a tick may be and still count as on time [s].

    Returns
    -------
    late : int
        Slots of the window without a tick on time (late or missed).
    slots : int
        Slots whose due time lies in the window.

    """
    if period <= 0.0:
        raise ValueError(f'timer period must be > 0, got {period}')
    first = math.ceil((start - first_due) / period)
    last = math.ceil((end - first_due) / period)  # exclusive
    due = first_due + period * np.arange(max(first, 0), max(last, 0))
    if due.size == 0:
        return 0, 0
    times = np.sort(np.asarray(ticks, dtype=float))
    if times.size == 0:
        return int(due.size), int(due.size)
    # The first tick at or after each due time is the only candidate for its slot.
    index = np.searchsorted(times, due, side='left')
    candidate = times[np.minimum(index, times.size - 1)]
    on_time = (index < times.size) & (candidate <= due + tolerance)
    return int(due.size - np.count_nonzero(on_time)), int(due.size)


def achieved_rate(ticks: Sequence[float], start: float, end: float) -> float:
    """Return the number of ticks in ``[start, end)`` per second of the window [Hz]."""
    times = np.asarray(ticks, dtype=float)
    return float(np.count_nonzero((times >= start) & (times < end)) / (end - start))


def in_window(stamps: Sequence[float], start: float, end: float) -> np.ndarray:
    """Return a boolean mask of the ``stamps`` [s] that lie in ``[start, end)``."""
    times = np.asarray(stamps, dtype=float)
    return (times >= start) & (times < end)


def received_fraction(published: Sequence[float], received: Sequence[float], start: float,
                      end: float) -> Tuple[int, int]:
    """
    Count what one subscription received of what its publisher sent in a window.

    Parameters
    ----------
    published : sequence of float
        The stamps the publisher sent [s].
    received : sequence of float
        The stamps the subscription received [s].
    start, end : float
        The window [s]; a message belongs to it by its stamp.

    Returns
    -------
    received : int
        Messages stamped in the window that arrived.
    expected : int
        Messages stamped in the window that were sent.

    """
    return (int(np.count_nonzero(in_window(received, start, end))),
            int(np.count_nonzero(in_window(published, start, end))))


def cpu_seconds(stat_text: str, clock_ticks: int) -> float:
    """
    Return the user plus system CPU time [s] from the text of ``/proc/<pid>/stat``.

    The command name (field 2) may hold spaces and parentheses, so the fields are
    counted after its last ``)``: utime and stime are fields 14 and 15.
    """
    fields = stat_text.rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / clock_ticks


def machine_busy_seconds(stat_text: str, clock_ticks: int) -> float:
    """
    Return the CPU time [s] all cores spent busy, from the text of ``/proc/stat``.

    Busy is every state of the ``cpu`` line but idle and iowait (guest time is already
    counted in user time).
    """
    for line in stat_text.splitlines():
        if line.startswith('cpu '):
            values = [int(value) for value in line.split()[1:]]
            return (sum(values[:8]) - values[3] - values[4]) / clock_ticks
    raise ValueError('no cpu line in /proc/stat')


def rss_mib(status_text: str) -> float:
    """Return the resident set size [MiB] from the text of ``/proc/<pid>/status``."""
    for line in status_text.splitlines():
        if line.startswith('VmRSS:'):
            return int(line.split()[1]) / 1024.0
    return math.nan


def summarise_signal(times: Sequence[Optional[float]]) -> str:
    """
    Describe how a group of processes reacted to a signal, for the table.

    Parameters
    ----------
    times : sequence of float or None
        Each process's time from the signal to its exit [s]; None if it ignored it.

    Returns
    -------
    str
        The longest exit time, ``ignored`` if every process ignored the signal, or both
        with the count of those that ignored it.

    """
    exited = [value for value in times if value is not None]
    ignored = len(times) - len(exited)
    if not times:
        return '-'
    if not exited:
        return f'ignored ({ignored}/{len(times)})'
    text = f'{max(exited):.2f}'
    if ignored:
        text += f', {ignored}/{len(times)} ignored'
    return text


def summarise_trial(children: Sequence[dict], start_ns: int, end_ns: int,
                    period: float = 1.0 / RATE) -> dict:
    """
    Aggregate the raw measurements of one trial's children over its window.

    Parameters
    ----------
    children : sequence of dict
        Each child's record as it wrote it: ``index``, ``first_due_ns``, ``ticks_ns``
        (the stamps it published), ``received`` (neighbour index as a string ->
        ``stamp_ns`` and ``receive_ns`` lists). A record without ``ticks_ns`` (a child
        that wrote nothing) counts as missing every tick and receiving nothing; what its
        neighbours received from it is left out, since what it sent is unknown.
    start_ns, end_ns : int
        The window, in wall-clock nanoseconds.
    period : float, optional
        The timer period [s].

    Returns
    -------
    dict
        ``late_fraction`` (slots without a tick on time / slots), ``rate_hz`` (mean
        achieved rate per process) and ``rate_min_hz``, ``latency_p50_ms``,
        ``latency_p99_ms``, ``latency_max_ms``, ``received`` and ``expected`` message
        counts and their ratio ``received_fraction``, and ``per_process`` rows.

    """
    def seconds(values_ns):
        # Relative to the window start, so float64 keeps sub-microsecond resolution.
        return (np.asarray(values_ns, dtype=np.int64) - start_ns) * 1e-9

    start, end = 0.0, (end_ns - start_ns) * 1e-9
    published = {child['index']: seconds(child['ticks_ns']) for child in children
                 if 'ticks_ns' in child}
    late = slots = received = expected = 0
    latencies = []
    rates = []
    per_process = []
    for child in children:
        ticks = published.get(child['index'], np.zeros(0))
        if 'first_due_ns' in child:
            child_late, child_slots = late_ticks(ticks, (child['first_due_ns'] - start_ns)
                                                 * 1e-9, period, start, end)
        else:
            child_slots = int(round((end - start) / period))
            child_late = child_slots
        late += child_late
        slots += child_slots
        rate = achieved_rate(ticks, start, end)
        rates.append(rate)
        child_received = child_expected = 0
        for source, data in child.get('received', {}).items():
            stamps = seconds(data['stamp_ns'])
            if int(source) not in published:
                continue  # what it sent is unknown
            got, sent = received_fraction(published[int(source)], stamps, start, end)
            child_received += got
            child_expected += sent
            mask = in_window(stamps, start, end)
            latencies.append((seconds(data['receive_ns'])[mask] - stamps[mask]) * 1e3)
        received += child_received
        expected += child_expected
        per_process.append({'index': child['index'], 'late_ticks': child_late,
                            'slots': child_slots, 'rate_hz': rate,
                            'received': child_received, 'expected': child_expected})
    latency = np.concatenate(latencies) if latencies else np.zeros(0)
    p50, p99, worst = percentiles(latency, [50, 99, 100])
    return {
        'late_fraction': late / slots if slots else math.nan,
        'rate_hz': float(np.mean(rates)) if rates else math.nan,
        'rate_min_hz': float(np.min(rates)) if rates else math.nan,
        'latency_p50_ms': p50, 'latency_p99_ms': p99, 'latency_max_ms': worst,
        'received': received, 'expected': expected,
        'received_fraction': received / expected if expected else math.nan,
        'per_process': per_process,
    }


COLUMNS = ('K', 'executor', 'CPU/process [% core]', 'RSS/process [MiB]', 'late ticks',
           'timer rate [Hz]', 'latency p50 [ms]', 'latency p99 [ms]', 'received',
           'SIGINT exit [s]', 'SIGTERM exit [s]')


def table_row(result: dict) -> List[str]:
    """Return the cells of one trial's row of the Markdown table."""
    def number(value, digits):
        return '-' if value is None or not math.isfinite(value) else f'{value:.{digits}f}'

    return [
        str(result['processes']), f'`{result["executor"]}`',
        number(result['cpu_percent_mean'], 1) + f' (max {number(result["cpu_percent_max"], 1)})',
        number(result['rss_mib_mean'], 0),
        number(100.0 * result['late_fraction'], 1) + ' %',
        number(result['rate_hz'], 1) + f' (min {number(result["rate_min_hz"], 1)})',
        number(result['latency_p50_ms'], 2), number(result['latency_p99_ms'], 2),
        number(100.0 * result['received_fraction'], 2) + ' %',
        summarise_signal(result['signal_exit_s']['SIGINT']),
        summarise_signal(result['signal_exit_s']['SIGTERM']),
    ]


def markdown_table(results: Sequence[dict]) -> str:
    """Return the results as a Markdown table, one row per trial."""
    rows = [list(COLUMNS), ['---:', ':---'] + ['---:'] * (len(COLUMNS) - 2)]
    rows += [table_row(result) for result in results]
    return '\n'.join('| ' + ' | '.join(row) + ' |' for row in rows)


# --------------------------------------------------------------------------------------
# The child: one benchmark node, spun the way its command line says.

def _child_main(argv: Sequence[str]) -> int:
    parser = argparse.ArgumentParser(prog='bench_executors child')
    parser.add_argument('--executor', choices=EXECUTORS, required=True)
    parser.add_argument('--index', type=int, required=True)
    parser.add_argument('--count', type=int, required=True)
    parser.add_argument('--output', required=True)
    args = parser.parse_args(argv)

    import rclpy
    from rclpy.executors import (ExternalShutdownException, MultiThreadedExecutor,
                                 SingleThreadedExecutor)
    from rclpy.experimental import EventsExecutor

    rclpy.init()
    node = _make_node_class()(args.index, args.count)
    threading.Thread(target=_serve_requests, args=(node, args.output), daemon=True).start()
    if args.executor.startswith('events'):
        executor = EventsExecutor(context=node.context)
    elif args.executor == 'multi':
        executor = MultiThreadedExecutor(context=node.context)
    else:
        executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    try:
        if args.executor.endswith('-loop'):
            while node.context.ok():
                executor.spin_once(timeout_sec=LOOP_TIMEOUT)
        else:
            executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def _serve_requests(node, path):
    # A line 'dump' on stdin ends the measurement: the file is written, then 'dumped'.
    for line in sys.stdin:
        if line.strip() == 'dump':
            node.write(path)
            print('dumped', flush=True)


def _make_node_class():
    from geometry_msgs.msg import PoseStamped
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.VOLATILE)

    class BenchNode(Node):
        """A 100 Hz pose publisher that records its ticks and its neighbours' poses."""

        def __init__(self, index, count):
            super().__init__(f'bench_{index}')
            self.index = index
            self._ticks = []
            self._received = {}
            self._ready = False
            self._message = PoseStamped()
            self._message.header.frame_id = 'map'
            self._message.pose.position.x = float(index)
            self._message.pose.orientation.w = 1.0
            self._publisher = self.create_publisher(PoseStamped, f'/bench_{index}/pose', qos)
            self._subscriptions = []
            for source in sorted({(index - 1) % count, (index + 1) % count}):
                stamps, receives = [], []
                self._received[source] = (stamps, receives)
                self._subscriptions.append(self.create_subscription(
                    PoseStamped, f'/bench_{source}/pose',
                    lambda message, s=stamps, r=receives: self._on_pose(message, s, r), qos))
            self._timer = self.create_timer(1.0 / RATE, self._on_tick)
            until_ns = self._timer.time_until_next_call()
            self.first_due_ns = self.get_clock().now().nanoseconds + until_ns

        def _on_tick(self):
            now = time.time_ns()
            self._ticks.append(now)
            stamp = self._message.header.stamp
            stamp.sec, stamp.nanosec = divmod(now, NS)
            self._publisher.publish(self._message)
            if not self._ready and self._publisher.get_subscription_count() >= 2 and all(
                    stamps for stamps, _ in self._received.values()):
                self._ready = True
                print('ready', flush=True)

        @staticmethod
        def _on_pose(message, stamps, receives):
            receives.append(time.time_ns())
            stamps.append(message.header.stamp.sec * NS + message.header.stamp.nanosec)

        def write(self, path):
            record = {
                'index': self.index, 'pid': os.getpid(), 'period_ns': NS // int(RATE),
                'first_due_ns': self.first_due_ns, 'ticks_ns': list(self._ticks),
                'received': {str(source): {'stamp_ns': list(stamps),
                                           'receive_ns': list(receives)[:len(stamps)]}
                             for source, (stamps, receives) in self._received.items()},
            }
            with open(path + '.tmp', 'w') as handle:
                json.dump(record, handle)
            os.replace(path + '.tmp', path)

    return BenchNode


# --------------------------------------------------------------------------------------
# The parent: trials, measurement from /proc, signals, cleanup.

class _Child:
    """One benchmark process, its protocol lines and its shared-memory files."""

    def __init__(self, index, count, executor, folder, env):
        self.index = index
        self.output = os.path.join(folder, f'child_{index}.json')
        self.log_path = os.path.join(folder, f'child_{index}.log')
        argv = [sys.executable, '-m', 'benchmarks.executors', '_child',
                '--executor', executor, '--index', str(index), '--count', str(count),
                '--output', self.output]
        with open(self.log_path, 'w') as log:
            self.process = subprocess.Popen(
                argv, env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=log,
                text=True, bufsize=1, start_new_session=True)
        self.pid = self.process.pid
        self.ready = threading.Event()
        self.dumped = threading.Event()
        self.shm_files = set()
        self.signal = None
        self.exit_s = None
        self.killed = False
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for line in self.process.stdout:
            word = line.strip()
            if word == 'ready':
                self.ready.set()
            elif word == 'dumped':
                self.dumped.set()

    def alive(self):
        return self.process.poll() is None

    def request(self, line):
        try:
            self.process.stdin.write(line + '\n')
            self.process.stdin.flush()
        except (BrokenPipeError, OSError):
            pass

    def note_shm(self):
        from cfc_bringup import shm
        self.shm_files |= shm.files_of(self.pid)

    def cpu(self, clock_ticks):
        try:
            with open(f'/proc/{self.pid}/stat') as handle:
                return cpu_seconds(handle.read(), clock_ticks)
        except OSError:
            return math.nan

    def rss(self):
        try:
            with open(f'/proc/{self.pid}/status') as handle:
                return rss_mib(handle.read())
        except OSError:
            return math.nan

    def log_tail(self, lines=5):
        try:
            with open(self.log_path) as handle:
                return ''.join(handle.readlines()[-lines:]).rstrip()
        except OSError:
            return ''


def _signal_name(number):
    return None if number is None else signal.Signals(number).name


def _machine_busy(clock_ticks):
    with open('/proc/stat') as handle:
        return machine_busy_seconds(handle.read(), clock_ticks)


def _say(text):
    print(f'benchmark-executors: {text}', file=sys.stderr, flush=True)


def _wait_for(children, event_name, timeout):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if all(getattr(child, event_name).is_set() or not child.alive() for child in children):
            break
        time.sleep(0.05)
    return [child for child in children if getattr(child, event_name).is_set()]


def _stop(children):
    """Send SIGINT to the even-indexed children and SIGTERM to the others; time exits."""
    for child in children:
        child.note_shm()
    sent = {}
    for child in children:
        if not child.alive():
            continue  # it died before being asked to stop: no signal time
        child.signal = signal.SIGINT if child.index % 2 == 0 else signal.SIGTERM
        sent[child.index] = time.monotonic()
        try:
            os.kill(child.pid, child.signal)
        except ProcessLookupError:
            pass
    waiting = [child for child in children if child.signal is not None]
    deadline = time.monotonic() + SIGNAL_TIMEOUT
    while waiting and time.monotonic() < deadline:
        for child in list(waiting):
            if not child.alive():
                child.exit_s = time.monotonic() - sent[child.index]
                waiting.remove(child)
        time.sleep(0.002)
    return waiting


def _kill(children):
    """End ``children`` with SIGKILL by pid, reap them, remove their shared memory."""
    from cfc_bringup import shm
    files = set()
    for child in children:
        if child.alive():
            child.note_shm()
            child.killed = True
            try:
                os.kill(child.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        files |= child.shm_files
    for child in children:
        try:
            child.process.wait(timeout=10.0)
        except subprocess.TimeoutExpired:
            pass
    return shm.remove_unused(files) if files else []


def run_trial(executor: str, count: int, duration: float, folder: str) -> dict:
    """
    Run one trial: ``count`` processes spinning the ``executor`` way for ``duration`` s.

    Returns
    -------
    dict
        The figures of `summarise_trial` and the process measurements (CPU, memory,
        signal exit times, what was killed, the shared-memory files removed).

    """
    from cfc_bringup.domain import claim_domain

    claim = claim_domain()
    env = claim.env()
    clock_ticks = os.sysconf('SC_CLK_TCK')
    children = []
    removed = []
    try:
        _say(f'K={count} {executor}: starting {count} processes on ROS domain '
             f'{claim.domain_id}')
        started = time.monotonic()
        children = [_Child(index, count, executor, folder, env) for index in range(count)]
        ready = _wait_for(children, 'ready', 15.0 + 1.5 * count)
        startup_s = time.monotonic() - started
        dead = [child for child in children if not child.alive()]
        if dead:
            raise RuntimeError(f'{len(dead)} of {count} processes died at start-up; '
                               f'the first said: {dead[0].log_tail(1)}')
        _say(f'K={count} {executor}: {len(ready)}/{count} ready after {startup_s:.1f} s; '
             f'measuring {duration:g} s')
        for child in children:
            child.note_shm()
        time.sleep(SETTLE)
        start_ns = time.time_ns()
        busy_start = _machine_busy(clock_ticks)
        cpu_start = [child.cpu(clock_ticks) for child in children]
        time.sleep(duration)
        end_ns = time.time_ns()
        busy_end = _machine_busy(clock_ticks)
        cpu_end = [child.cpu(clock_ticks) for child in children]
        died = [child for child in children if not child.alive()]
        if died:
            _say(f'K={count} {executor}: {len(died)} processes died during the window; '
                 f'the first said: {died[0].log_tail(1)}')
        rss = [child.rss() for child in children]
        window = (end_ns - start_ns) * 1e-9
        time.sleep(GRACE)
        for child in children:
            child.request('dump')
        dumped = _wait_for(children, 'dumped', 15.0)
        _say(f'K={count} {executor}: {len(dumped)}/{count} wrote their measurements; '
             f'sending SIGINT to {(count + 1) // 2} and SIGTERM to {count // 2}')
        removed = _kill(_stop(children))
        killed = [child for child in children if child.killed]
        if killed:
            _say(f'K={count} {executor}: {len(killed)} ignored the signal for '
                 f'{SIGNAL_TIMEOUT:g} s and were killed with SIGKILL (pids '
                 f'{", ".join(str(child.pid) for child in killed)}); removed '
                 f'{len(removed)} shared-memory files')
    finally:
        # Whatever went wrong, no child outlives its trial.
        removed += _kill([child for child in children if child.alive()])
        claim.release()
    records = []
    for child in children:
        try:
            with open(child.output) as handle:
                records.append(json.load(handle))
        except (OSError, ValueError):
            records.append({'index': child.index})
    result = summarise_trial(records, start_ns, end_ns)
    cpu = [100.0 * (end - begin) / window for begin, end in zip(cpu_start, cpu_end)]
    other_cpu = 100.0 * (busy_end - busy_start) / window - float(np.nansum(cpu))
    _say(f'K={count} {executor}: other processes used {other_cpu:.0f} % of a core during '
         f'the window')
    for row, child, child_cpu, child_rss in zip(result['per_process'], children, cpu, rss):
        row.update({'pid': child.pid, 'cpu_percent': child_cpu, 'rss_mib': child_rss,
                    'signal': _signal_name(child.signal), 'exit_s': child.exit_s,
                    'killed': child.killed, 'returncode': child.process.returncode})
    result.update({
        'executor': executor, 'processes': count, 'duration_s': window,
        'startup_s': startup_s, 'ready': len(ready), 'wrote': len(dumped),
        'cpu_percent_mean': float(np.nanmean(cpu)), 'cpu_percent_max': float(np.nanmax(cpu)),
        'rss_mib_mean': float(np.nanmean(rss)), 'other_cpu_percent': other_cpu,
        'died_before_signal': [child.pid for child in children if child.signal is None],
        'signal_exit_s': {name: [child.exit_s for child in children
                                 if _signal_name(child.signal) == name]
                          for name in ('SIGINT', 'SIGTERM')},
        'killed_pids': [child.pid for child in children if child.killed],
        'removed_shared_memory': sorted(removed),
    })
    return result


class _Terminated(Exception):
    """SIGTERM to the benchmark itself: end the trial's children, then exit 143."""


def _on_sigterm(number, frame):
    raise _Terminated()


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        print(f'{self.prog}: {message}', file=sys.stderr)
        sys.exit(EXIT_BAD_INPUT)


def _positive_int(text):
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'not an integer: {text!r}')
    if not 3 <= value <= 60:
        raise argparse.ArgumentTypeError(
            f'{value} processes: need 3..60 (a ring of two distinct neighbours each)')
    return value


def _duration(text):
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'not a number: {text!r}')
    if not (math.isfinite(value) and 1.0 <= value <= 3600.0):
        raise argparse.ArgumentTypeError(f'{text} s: need 1..3600 s')
    return value


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run the benchmark (or, with ``_child`` first, one of its processes)."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ['_child']:
        return _child_main(argv[1:])
    parser = _Parser(prog='benchmark-executors', description=__doc__.strip().splitlines()[0])
    parser.add_argument('--processes', type=_positive_int, nargs='+', default=[11],
                        metavar='K', help='numbers of processes to try (default 11)')
    parser.add_argument('--duration', type=_duration, default=20.0, metavar='D',
                        help='measured window per trial [s] (default 20)')
    parser.add_argument('--executors', nargs='+', choices=EXECUTORS, default=list(EXECUTORS),
                        metavar='NAME', help=f'ways of spinning: {", ".join(EXECUTORS)}')
    parser.add_argument('--json', metavar='FILE', help='also write the results to FILE')
    args = parser.parse_args(argv)
    if args.json:
        folder = os.path.dirname(os.path.abspath(args.json))
        if not os.path.isdir(folder):
            parser.error(f'--json {args.json}: folder {folder} does not exist')
    results = []
    signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        for count in args.processes:
            for executor in args.executors:
                with tempfile.TemporaryDirectory(prefix='cfc-bench-') as folder:
                    results.append(run_trial(executor, count, args.duration, folder))
    except KeyboardInterrupt:
        _say('interrupted')
        return 130
    except _Terminated:
        _say('terminated')
        return 143
    except RuntimeError as error:
        _say(str(error))
        return 1
    finally:
        if args.json and results:
            with open(args.json, 'w') as handle:
                json.dump({'cpus': os.cpu_count(), 'rate_hz': RATE,
                           'late_tolerance_s': LATE_TOLERANCE, 'results': results},
                          handle, indent=1)
    print(f'\nExecutors, {RATE:g} Hz nodes, each publishing one PoseStamped and taking two '
          f'(ring); {args.duration:g} s measured; {os.cpu_count()} cores. Late ticks: 10 ms '
          f'slots without a tick within {1e3 * LATE_TOLERANCE:g} ms of their due time. '
          f'Signal: longest exit of the half that got it; "ignored" after '
          f'{SIGNAL_TIMEOUT:g} s, then SIGKILL.\n')
    print(markdown_table(results))
    busy = [result for result in results if result['other_cpu_percent'] > OTHER_LOAD_WARNING]
    if busy:
        print(f'\nWarning: other processes used more than {OTHER_LOAD_WARNING:g} % of a core '
              f'during {len(busy)} of the trials ('
              + ', '.join(f'K={result["processes"]} {result["executor"]}: '
                          f'{result["other_cpu_percent"]:.0f} %' for result in busy)
              + '): their figures are not of an otherwise idle machine.')
    return 0


if __name__ == '__main__':
    sys.exit(main())
