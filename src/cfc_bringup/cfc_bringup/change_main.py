"""
Change the formation of a running experiment, through the monitor's service, without ROS.

    scripts/cfc-change [--domain-id N] [--discovery localhost|subnet] [--start S] [--wait S]
                       FORMATION T

FORMATION is a formation file or the name of one in the run's formations folder
(``config/formations/``: ``vee3``); T the transition time [s]. The change starts at the
monitor's latest instant, or at ``--start`` [s] of simulated time (in lockstep the
run's clock starts at 0; in real time the stamps are the clock's). What ``ros2 service
call /formation/change cfc_msgs/srv/ChangeFormation`` does.

Exit codes: 0 accepted, 1 refused (the monitor's reason is printed: a bad formation or
timing, by the schedule's own rules), 2 bad input (one line, before any DDS participant:
a usage error, a domain out of range, a --wait not finite and > 0) or no monitor on the domain.
"""

import os
import sys
import time

from cfc_common.topics import CHANGE_SERVICE
from cfc_core.checks import checked_number
from cfc_msgs.srv import ChangeFormation

from .arguments import ArgumentParser
from .client import add_domain_arguments, run_client, run_domain

TIMEOUT = 20.0  # [s] for the service to appear (discovery), and again to answer


def _arguments(argv):
    parser = ArgumentParser(
        prog='cfc-change', description='Change the formation of a running experiment.',
        epilog='Exit codes: 0 accepted, 1 refused by the monitor, 2 bad input or no monitor.')
    add_domain_arguments(parser)
    parser.add_argument('--wait', type=float, default=TIMEOUT, metavar='S',
                        help=f'how long to wait for the service, and again for its answer [s] '
                             f'(default {TIMEOUT:g})')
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

    try:
        checked_number(args.wait, '--wait', 0.0, low_open=True)
    except ValueError as error:
        return refuse(str(error))
    try:
        domain = run_domain(args.domain_id)
    except ValueError as error:
        return refuse(str(error))
    try:
        return run_client(f'cfc_change_{os.getpid()}', domain, args.discovery,
                          lambda node, executor: _change(node, executor, args, domain, refuse))
    except KeyboardInterrupt:
        return 130


def _change(node, executor, args, domain, refuse):
    client = node.create_client(ChangeFormation, CHANGE_SERVICE)
    deadline = time.monotonic() + args.wait
    while not client.service_is_ready():
        if time.monotonic() > deadline:
            return refuse(f'no {CHANGE_SERVICE} on domain {domain} (is a run going?)')
        executor.spin_once(timeout_sec=0.1)
    future = client.call_async(ChangeFormation.Request(
        formation=args.formation, transition_time=args.transition, start_time=args.start))
    while not future.done():
        if time.monotonic() > deadline + args.wait:
            return refuse(f'{CHANGE_SERVICE} did not answer')
        executor.spin_once(timeout_sec=0.1)
    result = future.result()
    if not result.accepted:
        print(f'cfc-change: refused: {result.message}', file=sys.stderr)
        return 1
    print(result.message)
    return 0


if __name__ == '__main__':
    sys.exit(main())
