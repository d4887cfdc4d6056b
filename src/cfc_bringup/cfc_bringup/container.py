"""
Several cfc nodes in one process, on one executor, like a ROS 2 component container.

    python -m cfc_bringup.container NAME SPEC.json

SPEC.json is a list of ``{"executable": ..., "arguments": [...]}``: the console script a
node would otherwise run as (``vehicle_sim``, ``follower``, ``leader``,
``formation_monitor``) and its own command line (``--ros-args -r __ns:=/f1 -p ...``),
which applies to that node only. The nodes are the same classes the console scripts run,
spun together by `cfc_common.node_main.run_nodes`; the orchestrator uses this for
the ``robot`` and ``single`` process layouts of an experiment. A node that refuses its
input stops the process with one line naming it and exit code 2.
"""

import json
import sys

from cfc_common.node_main import EXIT_BAD_INPUT, run_nodes
from cfc_follower.follower_node import FollowerNode
from cfc_leader.leader_node import LeaderNode
from cfc_monitor.monitor_node import MonitorNode
from cfc_vehicle_sim.vehicle_node import VehicleSimNode

NODES = {'vehicle_sim': VehicleSimNode, 'follower': FollowerNode, 'leader': LeaderNode,
         'formation_monitor': MonitorNode}


def read_spec(path):
    """
    Return [(label, executable, arguments)] from a container spec file.

    Raises
    ------
    ValueError
        One line naming the file, on anything but a list of known nodes.

    """
    try:
        with open(path) as handle:
            spec = json.load(handle)
    except (OSError, ValueError) as error:
        raise ValueError(f'{path}: {error}') from None
    if not isinstance(spec, list) or not spec:
        raise ValueError(f'{path}: expected a non-empty list of nodes')
    nodes = []
    for index, entry in enumerate(spec):
        if not isinstance(entry, dict) or entry.get('executable') not in NODES \
                or not isinstance(entry.get('arguments', []), list):
            raise ValueError(f'{path}: node {index}: expected executable (one of '
                             f'{", ".join(NODES)}) and a list of arguments')
        arguments = [str(a) for a in entry.get('arguments', [])]
        namespace = next((a.split(':=', 1)[1] for a in arguments if a.startswith('__ns:=')),
                         '')
        nodes.append((f'{namespace.rstrip("/")}/{entry["executable"]}', entry['executable'],
                      arguments))
    return nodes


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 2:
        print('usage: python -m cfc_bringup.container NAME SPEC.json', file=sys.stderr)
        return EXIT_BAD_INPUT
    name, path = argv
    try:
        nodes = read_spec(path)
    except ValueError as error:
        print(f'{name}: {error}', file=sys.stderr)
        return EXIT_BAD_INPUT

    def factory(executable, arguments):
        return lambda: NODES[executable](cli_args=arguments, use_global_arguments=False)

    return run_nodes([(label, factory(executable, arguments))
                      for label, executable, arguments in nodes], name, args=[])


if __name__ == '__main__':
    sys.exit(main())
