"""
The nodes of an experiment by their names on the graph, and how DDS reaches them.

Free of ROS (no rclpy): the orchestrator, the clients (cfc-param, cfc-change) and the
host options (``--nodes``, ``--discovery``) share these.
"""

import fnmatch
import os

from .paths import config_dir

RECORDER_NODE = 'cfc_recorder'
_RANGES = {'localhost': 'LOCALHOST', 'subnet': 'SUBNET'}  # experiment.DISCOVERY


def discovery_environment(choice, environ, source='--discovery'):
    """
    Return (variables to set, a line saying how discovery is configured).

    An explicit ``choice`` (``localhost`` or ``subnet``, from ``source``) sets
    ``ROS_AUTOMATIC_DISCOVERY_RANGE``; without one, a range or ``ROS_STATIC_PEERS``
    already in ``environ`` is honoured; else discovery stays on this machine.
    """
    peers = environ.get('ROS_STATIC_PEERS')
    if choice is not None:
        variables = {'ROS_AUTOMATIC_DISCOVERY_RANGE': _RANGES[choice]}
        text = f'discovery {choice} (from {source})'
    elif environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE') or peers:
        variables = {}
        text = ('discovery from the environment: ROS_AUTOMATIC_DISCOVERY_RANGE='
                f'{environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE") or "(unset)"}')
    else:
        variables = {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}
        text = 'discovery localhost (the default)'
    if peers:
        text += f', ROS_STATIC_PEERS={peers}'
    return variables, text


# The Fast DDS profile variables; the first is the one Fast DDS 2.x (Jazzy's) reads.
PROFILE_VARIABLES = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')


def dds_profile_environment(environ):
    """
    Return (variables to set, a phrase saying which Fast DDS profile the processes take).

    A profile already named in ``environ`` is honoured; else the project's
    ``config/fastdds.xml`` (its reliable writers ask for acknowledgements every 0.2 s
    instead of every 3 s: a stopping node's flush is done in a fraction of a second).
    """
    for variable in PROFILE_VARIABLES:
        if environ.get(variable):
            return {}, f'Fast DDS profile {environ[variable]} (from {variable})'
    path = os.path.join(config_dir(), 'fastdds.xml')
    if not os.path.isfile(path):
        return {}, 'Fast DDS defaults (no config/fastdds.xml)'
    return {PROFILE_VARIABLES[0]: path}, f'Fast DDS profile {path}'


def experiment_nodes(experiment):
    """Return the fully qualified names of every node a run of ``experiment`` starts."""
    formation = experiment.formation
    names = ['/' + RECORDER_NODE]
    names += [node_name(name, 'vehicle_sim') for name in formation.vehicles]
    names += [node_name(name, 'follower') for name in formation.followers]
    names += [node_name(None, 'formation_monitor'), node_name(formation.leader, 'leader')]
    if experiment.clock == 'lockstep':
        names.append(node_name(None, 'lockstep_clock'))
    return names


def select_nodes(experiment, patterns):
    """
    Return the names of `experiment_nodes` that match any of ``patterns`` (shell globs).

    Raises ValueError (one line) for a pattern that matches none.
    """
    names = experiment_nodes(experiment)
    for pattern in patterns:
        if not any(fnmatch.fnmatchcase(name, pattern) for name in names):
            raise ValueError(f'--nodes {pattern}: no node of the experiment matches (its '
                             f'nodes: {", ".join(names)})')
    return [name for name in names if any(fnmatch.fnmatchcase(name, p) for p in patterns)]


def node_name(robot, executable_name):
    """Return the fully qualified name of a node of the formation."""
    return f'/{executable_name}' if robot is None else f'/{robot}/{executable_name}'
