"""
Change the formation of a running experiment, through the monitor's service, without ROS.

    scripts/cfc-change [--domain-id N] [--discovery localhost|subnet] [--start S] FORMATION T

FORMATION is a formation file or the name of one in the run's formations folder
(``config/formations/``: ``vee3``); T the transition time [s]. The change starts at the
monitor's latest instant, or at ``--start`` [s] of simulated time (in lockstep the
run's clock starts at 0; in real time the stamps are the clock's). What ``ros2 service
call /formation/change cfc_msgs/srv/ChangeFormation`` does.

Exit codes: 0 accepted, 1 refused (the monitor's reason is printed), 2 bad input or no
monitor on the domain.
"""

import argparse
import os
import sys
import time

from cfc_common.topics import CHANGE_SERVICE
from cfc_msgs.srv import ChangeFormation
import rclpy
from rclpy.executors import SingleThreadedExecutor

from .domain import FIRST_ID, LAST_ID
from .runner import discovery_environment

TIMEOUT = 10.0  # [s] for the service to appear and to answer


def _arguments(argv):
    parser = argparse.ArgumentParser(
        prog='cfc-change', description='Change the formation of a running experiment.',
        epilog='Exit codes: 0 accepted, 1 refused by the monitor, 2 bad input or no monitor.')
    parser.add_argument('--domain-id', type=int,
                        help="the run's ROS domain id (default: ROS_DOMAIN_ID)")
    parser.add_argument('--discovery', choices=('localhost', 'subnet'),
                        help="as the run's (default: the environment's, else localhost)")
    parser.add_argument('--start', type=float, default=0.0,
                        help='simulated time to start at [s] (default: now)')
    parser.add_argument('formation', help="a formation file, or a name in the run's "
                                          'formations folder (vee3)')
    parser.add_argument('transition', type=float, help='transition time [s], > 0')
    return parser.parse_args(argv)


def main(argv=None):
    """Ask the monitor for the change; return the exit code."""
    args = _arguments(sys.argv[1:] if argv is None else argv)

    def refuse(message):
        print(f'cfc-change: {message}', file=sys.stderr)
        return 2

    domain = args.domain_id
    if domain is None:
        try:
            domain = int(os.environ.get('ROS_DOMAIN_ID', ''))
        except ValueError:
            return refuse('give --domain-id (the run prints its domain) or set ROS_DOMAIN_ID')
    if not FIRST_ID <= domain <= LAST_ID and domain != 0:
        return refuse(f'--domain-id {domain} is out of range (0, {FIRST_ID}..{LAST_ID})')
    os.environ.update(discovery_environment(args.discovery, os.environ)[0])
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain,
               signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    node = rclpy.create_node(f'cfc_change_{os.getpid()}', context=context,
                             start_parameter_services=False)
    try:
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        client = node.create_client(ChangeFormation, CHANGE_SERVICE)
        deadline = time.monotonic() + TIMEOUT
        while not client.service_is_ready():
            if time.monotonic() > deadline:
                return refuse(f'no {CHANGE_SERVICE} on domain {domain} (is a run going?)')
            executor.spin_once(timeout_sec=0.1)
        future = client.call_async(ChangeFormation.Request(
            formation=args.formation, transition_time=args.transition,
            start_time=args.start))
        while not future.done():
            if time.monotonic() > deadline + TIMEOUT:
                return refuse(f'{CHANGE_SERVICE} did not answer')
            executor.spin_once(timeout_sec=0.1)
        result = future.result()
        if not result.accepted:
            print(f'cfc-change: refused: {result.message}', file=sys.stderr)
            return 1
        print(result.message)
        return 0
    except KeyboardInterrupt:
        return 130
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)


if __name__ == '__main__':
    sys.exit(main())
