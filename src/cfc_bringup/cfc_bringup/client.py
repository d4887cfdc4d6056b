"""
What the command-line clients of a running experiment share (``cfc-param``, ``cfc-change``).

The run's domain (``--domain-id``, else ``ROS_DOMAIN_ID``) and discovery (``--discovery``,
else the environment's, else this machine only), and a node of their own on it, in a
private context, torn down however the command ends.
"""

from contextlib import contextmanager
import os

import rclpy
from rclpy.executors import SingleThreadedExecutor

from .domain import FIRST_ID, LAST_ID
from .runner import discovery_environment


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


@contextmanager
def client_node(name, domain, discovery):
    """Yield (node, executor): a node ``name`` on ``domain``, shut down on leaving."""
    os.environ.update(discovery_environment(discovery, os.environ)[0])
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain,
               signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    node = rclpy.create_node(name, context=context, start_parameter_services=False)
    try:
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        yield node, executor
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)
