"""
The parameters of a running node, through the standard parameter services, without ROS.

    scripts/cfc-param [--domain-id N] [--discovery localhost|subnet] [--wait S] list NODE
    scripts/cfc-param [--domain-id N] [--discovery localhost|subnet] [--wait S] get NODE NAME
    scripts/cfc-param [--domain-id N] [--discovery localhost|subnet] [--wait S]
                      set NODE NAME VALUE

NODE is a fully qualified node name (``/f1/follower``), or a shell pattern (``'/*'``)
for every node of the domain that has the parameter: a formation constant is held by
every follower and the monitor, and ``set '/*' formation.f1-leader.k 2.0`` sets it on
all of them. The domain is ``--domain-id``,
else ``ROS_DOMAIN_ID`` (a run prints its domain on its first line and writes it to
``run.json``). ``list`` prints every parameter with its value, ``get`` one, and ``set``
one: VALUE is read as YAML (``1.5``, ``true``, ``text``), an integer given for a
floating-point parameter taken as a float. What ``ros2 param`` does, over the same
services (``<node>/list_parameters``, ``get_parameters``, ``set_parameters``).
``--wait`` (default 20 s) is how long a node's service may take to appear, and again to
answer: discovery on a busy machine takes seconds.

Exit codes: 0 done, 1 the node refused the value (its reason is printed), 2 bad input or
no such node or parameter.
"""

import fnmatch
import math
import os
import sys
import time

from cfc_core.checks import checked_number
from cfc_core.formation import other_order
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, ListParameters, SetParameters
import yaml

from .arguments import ArgumentParser
from .client import (add_domain_arguments, check_node_name, run_client,
                     run_domain)

TIMEOUT = 20.0  # [s] by default for a node's parameter service to appear, and to answer
DISCOVERY_WAIT = 10.0  # [s] at most of discovery before a pattern is matched to the graph
DISCOVERY_STABLE = 3.0  # [s] the graph's node set must stand still before that

_FIELDS = {ParameterType.PARAMETER_BOOL: 'bool_value',
           ParameterType.PARAMETER_INTEGER: 'integer_value',
           ParameterType.PARAMETER_DOUBLE: 'double_value',
           ParameterType.PARAMETER_STRING: 'string_value',
           ParameterType.PARAMETER_BYTE_ARRAY: 'byte_array_value',
           ParameterType.PARAMETER_BOOL_ARRAY: 'bool_array_value',
           ParameterType.PARAMETER_INTEGER_ARRAY: 'integer_array_value',
           ParameterType.PARAMETER_DOUBLE_ARRAY: 'double_array_value',
           ParameterType.PARAMETER_STRING_ARRAY: 'string_array_value'}


_PATTERN = '*?['  # a NODE with one of these is a shell pattern


class ParamError(Exception):
    """Bad input or an absent node or parameter: the message is one line (exit 2)."""


def value_of(message):
    """Return the Python value of a rcl_interfaces/ParameterValue (None if not set)."""
    field = _FIELDS.get(message.type)
    return None if field is None else getattr(message, field)


def parameter_value(text, current):
    """
    Return the ParameterValue of ``text`` (YAML) for a parameter whose value is ``current``.

    An integer for a floating-point parameter becomes a float; anything else keeps the
    type YAML gives it, and the node refuses a wrong one with its reason.
    """
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError:
        value = text
    if current.type == ParameterType.PARAMETER_DOUBLE and isinstance(value, str):
        try:
            value = float(text)  # nan, inf: the node's check refuses them, with its reason
        except ValueError:
            pass
    message = ParameterValue()
    if current.type == ParameterType.PARAMETER_DOUBLE and isinstance(value, int) \
            and not isinstance(value, bool):
        value = float(value)
    if isinstance(value, bool):
        message.type, message.bool_value = ParameterType.PARAMETER_BOOL, value
    elif isinstance(value, int):
        message.type, message.integer_value = ParameterType.PARAMETER_INTEGER, value
    elif isinstance(value, float):
        message.type, message.double_value = ParameterType.PARAMETER_DOUBLE, value
    elif isinstance(value, str):
        message.type, message.string_value = ParameterType.PARAMETER_STRING, value
    else:
        raise ParamError(f'{text!r}: give a number, true or false, or a text')
    return message


class ParameterClient:
    """The parameter services of one node, called from a node of our own."""

    def __init__(self, node, target, executor, timeout=TIMEOUT):
        self.node = node
        self.timeout = timeout
        self.executor = executor
        self.target = target.rstrip('/')
        self.clients = {kind: node.create_client(srv, f'{self.target}/{kind}')
                        for kind, srv in (('list_parameters', ListParameters),
                                          ('get_parameters', GetParameters),
                                          ('set_parameters', SetParameters))}

    def call(self, kind, request):
        client = self.clients[kind]
        if not client.wait_for_service(timeout_sec=self.timeout):
            raise ParamError(f'{self.target}: no such node on this domain (its {kind} '
                             f'service did not appear in {self.timeout:g} s)')
        future = client.call_async(request)
        end = time.monotonic() + self.timeout
        while not future.done() and time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.05)
        if not future.done():
            raise ParamError(f'{self.target}: {kind} did not answer in {self.timeout:g} s')
        return future.result()

    def names(self):
        return sorted(self.call('list_parameters', ListParameters.Request()).result.names)

    def get(self, names):
        values = self.call('get_parameters', GetParameters.Request(names=names)).values
        if len(values) != len(names):
            missing = names[0] if len(names) == 1 else ', '.join(names)
            raise ParamError(f'{self.target}: no parameter {missing!r}')
        for name, value in zip(names, values):
            if value.type == ParameterType.PARAMETER_NOT_SET:
                raise ParamError(f'{self.target}: no parameter {name!r}')
        return values

    def assign(self, name, value):
        result = self.call('set_parameters', SetParameters.Request(
            parameters=[Parameter(name=name, value=value)])).results[0]
        return result.successful, result.reason


def _format(value):
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else str(value)
    if isinstance(value, bool):
        return str(value).lower()
    return str(value) if not hasattr(value, 'tolist') else str(list(value))


def _arguments(argv):
    parser = ArgumentParser(
        prog='cfc-param', description="A running node's parameters (list, get, set).",
        epilog='Exit codes: 0 done, 1 the node refused the value, 2 bad input or no such '
               'node or parameter.')
    add_domain_arguments(parser)
    parser.add_argument('--wait', type=float, default=TIMEOUT, metavar='S',
                        help="how long a node's service may take to appear, and again to "
                        'answer [s] (default %(default)g)')
    parser.add_argument('command', choices=('list', 'get', 'set'))
    parser.add_argument('node', help='fully qualified node name, e.g. /f1/follower')
    parser.add_argument('name', nargs='?', help='parameter name (get, set)')
    parser.add_argument('value', nargs='?', help='new value, as YAML (set)')
    return parser.parse_args(argv)


def main(argv=None):
    """Run the command; return the exit code."""
    args = _arguments(sys.argv[1:] if argv is None else argv)

    def refuse(message):
        print(f'cfc-param: {message}', file=sys.stderr)
        return 2

    try:
        domain = run_domain(args.domain_id)
    except ValueError as error:
        return refuse(str(error))
    try:
        checked_number(args.wait, '--wait', 0.0, low_open=True)
    except ValueError as error:
        return refuse(str(error))
    if not args.node.startswith('/'):
        return refuse(f'{args.node}: give the fully qualified node name, e.g. /f1/follower')
    if not any(char in args.node for char in _PATTERN):
        try:
            args.node = check_node_name(args.node)  # before any DDS participant
        except ValueError as error:
            return refuse(str(error))
    if args.command in ('get', 'set') and not args.name:
        return refuse(f'{args.command} needs a parameter name')
    if args.command == 'set' and args.value is None:
        return refuse('set needs a value')
    if args.command != 'set' and args.value is not None or \
            args.command == 'list' and args.name:
        return refuse(f'{args.command}: too many arguments')
    try:
        return run_client(f'cfc_param_{os.getpid()}', domain, args.discovery,
                          lambda node, executor: _run(node, executor, args, refuse))
    except KeyboardInterrupt:
        return 130


def _run(node, executor, args, refuse):
    try:
        deadline = time.monotonic() + args.wait
        while True:
            targets = _targets(node, executor, args.node)
            codes = [_command(ParameterClient(node, target, executor, args.wait), args,
                              f'{target}: ' if len(targets) > 1 or target != args.node
                              else '') for target in targets]
            if not all(code == 'absent' for code in codes):
                return max(code for code in codes if code != 'absent')
            # A pattern matched only nodes without the parameter: on a busy machine the
            # graph may not hold its holders yet. Look again, within --wait.
            if time.monotonic() > deadline:
                return refuse(f'{args.node}: no node there has a parameter {args.name!r}')
    except ParamError as error:
        return refuse(str(error))


def _targets(node, executor, pattern):
    """Return the nodes NODE names: itself, or those of the domain that match a pattern."""
    if not any(char in pattern for char in _PATTERN):
        return [pattern]
    start = time.monotonic()
    names, stable_since = set(), start
    # Let discovery bring in the graph: until the node set has stood still a while.
    while time.monotonic() - start < DISCOVERY_WAIT:
        executor.spin_once(timeout_sec=0.1)
        now_names = {f'{namespace.rstrip("/")}/{name}'
                     for name, namespace in node.get_node_names_and_namespaces()}
        if now_names != names:
            names, stable_since = now_names, time.monotonic()
        elif time.monotonic() - stable_since > DISCOVERY_STABLE and \
                time.monotonic() - start > DISCOVERY_STABLE:
            break
    names = sorted(names)
    found = [name for name in names if fnmatch.fnmatchcase(name, pattern)
             and name != node.get_fully_qualified_name()
             and not name.startswith('/cfc_param_') and name != '/cfc_orchestrator']
    if not found:
        raise ParamError(f'{pattern}: no node of this domain matches')
    return found


def _command(client, args, label):
    """Do the command on one node; return its exit code, or 'absent' if it lacks the name."""
    if args.command == 'list':
        names = client.names()
        for name, value in zip(names, client.get(names)):
            print(f'{label}{name}: {_format(value_of(value))}')
        return 0
    name, other = args.name, other_order(args.name)
    if label or other:
        names = client.names()
        if name not in names and other in names:
            name = other  # an edge's constant, named the other way round
        elif label and name not in names:
            return 'absent'
    current = client.get([name])[0]
    if args.command == 'get':
        print(f'{label}{name}: {_format(value_of(current))}')
        return 0
    successful, reason = client.assign(name, parameter_value(args.value, current))
    if not successful:
        print(f'cfc-param: {client.target} refused {args.name} = {args.value}: {reason}',
              file=sys.stderr)
        return 1
    now = client.get([name])[0]
    print(f'{label}{name}: {_format(value_of(current))} -> {_format(value_of(now))}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
