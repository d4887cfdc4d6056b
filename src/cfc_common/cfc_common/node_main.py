"""
The one ``main()`` of every cfc node: start-up errors, spinning and shutdown.

Every package's console script calls `run_node`, so the choice of executor and the
signal handling live here once. The executor is rclpy's EventsExecutor, driven by a
loop of ``spin_once``: in these wheels its ``spin()`` keeps a core busy and ignores
SIGINT and SIGTERM, while the ``spin_once`` loop idles and turns both into exceptions.
Of the ways of spinning measured (``scripts/benchmark-executors``, docs/PERFORMANCE.md)
it costs the least CPU per node and keeps the full rate with the most processes.

Bad start-up input (a parameter out of range, an unreadable parameter file, an invalid
configuration) prints one line naming the node and exits with 2; SIGINT and SIGTERM shut
the node down cleanly with exit code 0.

Shutdown: rclpy's own signal handlers shut the context down at once, so a timer callback
running at that moment publishes on an invalid context, and the executor logs it as
FATAL with a traceback (seen in a vehicle's log after a normal run). Here a signal only
asks the spin loop to stop: the callback under way finishes, the loop ends within one
``spin_once`` period, the nodes (their timers first) are destroyed, and only then is the
context shut down, within a bound (`cfc_common.teardown`).
"""

import re
import signal
import sys
import threading
import time

from cfc_common.teardown import bounded_teardown
import rclpy
from rclpy.duration import Duration
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.signals import SignalHandlerOptions

EXIT_BAD_INPUT = 2
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
FLUSH_AT_STOP = 2.0  # [s] every publisher of a process waits, in all, for acknowledgements
SLOW_TEARDOWN = FLUSH_AT_STOP + 1.0  # [s] a stop slower than this says where its time went


def _one_line(error):
    # rcl appends source locations (", at /project/src/...") that mean nothing to a user.
    text = re.split(r', at /', str(error))[0]
    return ' '.join(text.split())


def run_node(node_factory, name, args=None):
    """
    Initialise rclpy, build the node with ``node_factory()``, spin it, shut down.

    Parameters
    ----------
    node_factory : callable
        Returns the node; may raise ValueError or ParameterException on bad input.
    name : str
        The executable's name, prefixed to error messages.
    args : list of str, optional
        Command-line arguments (``--ros-args ...``); default ``sys.argv``.

    Returns
    -------
    int
        The process exit code.

    """
    return run_nodes([(name, node_factory)], name, args)


def run_nodes(factories, name, args=None):
    """
    Like `run_node`, for several nodes in one process and one executor.

    ``factories`` is a list of (label, factory); an error names the process and the
    label of the node that refused its input.
    """
    stop = threading.Event()
    previous = {number: signal.signal(number, lambda *_: stop.set())
                for number in STOP_SIGNALS}
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except _rclpy.RCLError as error:
        print(f'{name}: {_one_line(error)}', file=sys.stderr)
        return EXIT_BAD_INPUT
    nodes = []
    try:
        for label, factory in factories:
            if stop.is_set():
                return 0
            try:
                nodes.append(factory())
            except (ValueError, ParameterException) as error:
                where = name if label == name else f'{name}: {label}'
                print(f'{where}: {_one_line(error)}', file=sys.stderr)
                return EXIT_BAD_INPUT
        spin(*nodes, stop=stop)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        with bounded_teardown():
            began = time.monotonic()
            waiting = flush(nodes)
            if waiting and nodes:  # what a lagging or vanished subscriber may miss
                nodes[0].get_logger().warning(
                    f'stopping: no acknowledgement within {FLUSH_AT_STOP:g} s on '
                    f'{", ".join(sorted(set(waiting)))}')
            flushed = time.monotonic()
            for node in nodes:
                node.destroy_node()
            destroyed = time.monotonic()
            rclpy.try_shutdown()
            ended = time.monotonic()
            if ended - began > SLOW_TEARDOWN:  # the evidence if the orchestrator's wait is short
                print(f'{name}: slow stop: {flushed - began:.1f} s flushing, '
                      f'{destroyed - flushed:.1f} s destroying the nodes, '
                      f'{ended - destroyed:.1f} s shutting rclpy down', file=sys.stderr)
        for number, handler in previous.items():
            signal.signal(number, handler)
    return 0


def flush(nodes, limit=FLUSH_AT_STOP):
    """
    Wait until every subscriber has acknowledged what ``nodes`` published, or ``limit`` [s].

    Returns the topics of the publishers still waiting for an acknowledgement when the
    time was up (a subscriber that is gone, or starved of CPU), in the nodes' order. An
    acknowledgement answers the writer's heartbeat: the profile ``cfc-run`` gives its
    nodes (``config/fastdds.xml``) sends one every 0.2 s, Fast DDS's default every 3 s.
    """
    deadline = time.monotonic() + limit
    waiting = []
    for node in nodes:
        for publisher in list(node.publishers):
            left = max(deadline - time.monotonic(), 0.0)
            try:
                topic = publisher.topic_name
                if not publisher.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))):
                    waiting.append(topic)
            except Exception:  # noqa: B902 (a destroyed publisher, a context shut down)
                waiting.append('(a publisher already destroyed)')
    return waiting


def spin(*nodes, period=0.1, stop=None):
    """Spin ``nodes`` on one EventsExecutor until ``stop`` is set or the context ends."""
    context = nodes[0].context
    executor = EventsExecutor(context=context)
    for node in nodes:
        executor.add_node(node)
    try:
        while context.ok() and not (stop is not None and stop.is_set()):
            executor.spin_once(timeout_sec=period)
    finally:
        executor.shutdown()
