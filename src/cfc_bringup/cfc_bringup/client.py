"""
What the command-line clients of a running experiment share (``cfc-param``, ``cfc-change``).

The run's domain (``--domain-id``, else ``ROS_DOMAIN_ID``) and discovery (``--discovery``,
else the environment's, else this machine only), and a node of their own on it, in a
private context, torn down however the command ends (once the graph is quiet, and
within a bound: `wait_for_quiet_graph`, `cfc_common.teardown`). Bad input is one line and exit 2
before any DDS participant is created: a usage error (`ArgumentParser`), a domain out of
range (`run_domain`), a name that is not a ROS node name (`check_node_name`).
"""

import os
import time

from cfc_common.teardown import bounded_teardown
import rclpy
from rclpy.exceptions import InvalidNamespaceException, InvalidNodeNameException
from rclpy.executors import SingleThreadedExecutor
from rclpy.validate_namespace import validate_namespace
from rclpy.validate_node_name import validate_node_name

from .domain import FIRST_ID, LAST_ID
from .nodes import discovery_environment

QUIET_GRAPH = 0.5  # [s] without a discovery change before a client's participant goes
QUIET_GRAPH_LIMIT = 5.0  # [s] at most of that wait


def check_node_name(name):
    """
    Return the fully qualified node name ``name`` (without a trailing '/').

    Raises ValueError (one line) unless it is ``/<namespace>/<node>`` by ROS 2's rules
    (rclpy's `validate_namespace` and `validate_node_name`).
    """
    full = name.rstrip('/')
    if not name.startswith('/') or not full:
        raise ValueError(f'{name!r}: give the fully qualified node name, e.g. /f1/follower')
    namespace, _, node = full.rpartition('/')
    try:
        validate_namespace(namespace or '/')
        validate_node_name(node)
    except (InvalidNamespaceException, InvalidNodeNameException) as error:
        reason = str(error).splitlines()[0].rstrip(':').split(': ', 1)[-1]
        raise ValueError(f'{name!r} is not a node name: {reason}') from None
    return full


def add_domain_arguments(parser):
    """Add ``--domain-id`` and ``--discovery`` to an argparse parser."""
    parser.add_argument('--domain-id', type=int,
                        help="the run's ROS domain id (default: ROS_DOMAIN_ID)")
    parser.add_argument('--discovery', choices=('localhost', 'subnet'),
                        help="as the run's (default: the environment's, else localhost)")


def run_domain(domain_id, environ=os.environ):
    """Return the domain to join, or raise ValueError of one line saying what is wrong."""
    domain = domain_id
    if domain is None:
        try:
            domain = int(environ.get('ROS_DOMAIN_ID', ''))
        except ValueError:
            raise ValueError('give --domain-id (the run prints its domain) or set '
                             'ROS_DOMAIN_ID') from None
    if not FIRST_ID <= domain <= LAST_ID and domain != 0:
        raise ValueError(f'--domain-id {domain} is out of range (0, {FIRST_ID}..{LAST_ID})')
    return domain


def run_client(name, domain, discovery, work):
    """
    Return ``work(node, executor)``'s exit code, run on a node ``name`` on ``domain``.

    The node is shut down on leaving, once the graph is quiet, within a bound whose expiry
    exits the process with that same code (an exception: 1).
    """
    os.environ.update(discovery_environment(discovery, os.environ)[0])
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain,
               signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    node = rclpy.create_node(name, context=context, start_parameter_services=False)
    code, interrupted = 1, False
    try:
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        code = work(node, executor)
        return code
    except KeyboardInterrupt:
        code, interrupted = 130, True
        raise
    finally:
        if not interrupted:  # a Ctrl-C does not wait
            wait_for_quiet_graph(node)
        with bounded_teardown(code=code):
            node.destroy_node()
            rclpy.try_shutdown(context=context)


def graph_signature(node):
    """Return every topic of ``node``'s graph with its counts of publishers, subscribers."""
    return tuple((topic, node.count_publishers(topic), node.count_subscribers(topic))
                 for topic, _ in node.get_topic_names_and_types())


def wait_for_quiet_graph(node, quiet=QUIET_GRAPH, limit=QUIET_GRAPH_LIMIT):
    """
    Return once ``node``'s graph has not changed for ``quiet`` s (at most ``limit`` s).

    A client's participant is new to the run's: the others' endpoints reach it for
    seconds on a busy machine, each through a discovery callback, and deleting the
    participant while one is under way is what livelocks Fast DDS 2.14
    (`cfc_common.teardown`). Waiting out the discovery makes that rare; the bounded
    teardown ends what is left.
    """
    end = time.monotonic() + limit
    last, since = graph_signature(node), time.monotonic()
    while time.monotonic() < end and time.monotonic() - since < quiet:
        time.sleep(QUIET_GRAPH / 10)
        now = graph_signature(node)
        if now != last:
            last, since = now, time.monotonic()
