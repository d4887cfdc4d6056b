"""
What each node of a run is given: its ROS parameters, from the resolved experiment.

One function, `node_parameters`, turns an experiment into the parameters of every node
of its formation. The DDS engine writes each node's into its ROS 2 parameter file
(``params/<node>.yaml``, after the vehicle file: `cfc_bringup.plan`); the direct engine
builds its cores from the very same values (`cfc_bringup.direct.engine_settings`, through
`Consumed`), so a setting that one engine passes and the other drops cannot hide: a test
reads every key, and `DDS_ONLY` names those that mean nothing without DDS.

Free of ROS (no rclpy).
"""

from dataclasses import asdict, fields

from cfc_common.topics import controller_node, odometry_readers

from .experiment import stall_windows
from .nodes import node_name

# Keys only a node over DDS uses: whom a vehicle's commands come from and how many
# readers it waits for, whether a follower or the leader waits for /obstacles, the
# lockstep switch, and the files a node reads at its start (the direct engine has their
# contents already: the experiment loaded those files).
DDS_ONLY = frozenset({'controller', 'wait_for_readers', 'wait_for_obstacles', 'lockstep',
                      'formation_file', 'waypoint_file', 'obstacles_file'})


def prefixed(prefix, gains):
    """Return a parameter dataclass's fields as ``<prefix>.<field>`` parameters."""
    return {f'{prefix}.{key}': value for key, value in asdict(gains).items()}


def node_parameters(experiment, obstacles_file=None):
    """
    Return [(robot or None, executable, parameters)] of every node of the formation.

    In the order the DDS engine starts them (vehicles, followers, monitor, leader).
    ``obstacles_file``: where the run folder holds the obstacles (the monitor publishes
    them); the direct engine passes none.
    """
    formation = experiment.formation
    common = {'diagnostics_rate': float(experiment.diagnostics_rate)}
    if experiment.clock == 'lockstep':
        # No use_sim_time: a node in lockstep takes its time from its inputs' stamps, and
        # only the vehicles and the recorder receive /clock.
        common['lockstep'] = True
    nodes = []
    readers = odometry_readers(formation, experiment.pacing is not None)
    for name, (x, y, yaw) in experiment.initial_poses().items():
        nodes.append((name, 'vehicle_sim', dict(common, **{
            'controller': controller_node(formation, name),
            'initial_x': float(x), 'initial_y': float(y), 'initial_yaw': float(yaw),
            'tf_rate': float(experiment.tf_rate),
            # the scheduled faults: in real time the run sets them as the leader starts
            # (their times count from its start, the stamps are the clock's)
            'stall_windows': stall_windows(experiment.faults, name)
            if experiment.clock == 'lockstep' else stall_windows((), name),
            # Its first state reaches every reader, the recorder among them.
            'wait_for_readers': len(readers[name])})))
    for name in formation.followers:
        # The monitor publishes the obstacles at its start: the first step sees them.
        nodes.append((name, 'follower', dict(common, **{
            'formation_file': experiment.formation_file, 'wait_for_obstacles': True,
            'damping': bool(experiment.damping),
            **prefixed('controller', experiment.controller),
            **prefixed('speed_loop', experiment.speed_loop)})))
    monitor = dict(common, formation_file=experiment.formation_file)
    if experiment.obstacles and obstacles_file:
        monitor['obstacles_file'] = obstacles_file
    nodes.append((None, 'formation_monitor', monitor))
    leader = dict(common, **{
        'waypoint_file': experiment.trajectory_file, 'wait_for_obstacles': True,
        'speed_profile.cruise_speed': float(experiment.cruise_speed),
        'pacing': experiment.pacing is not None})
    if experiment.pacing is not None:
        leader.update(formation_file=experiment.formation_file,
                      **prefixed('pacing', experiment.pacing))
    nodes.append((formation.leader, 'leader', leader))
    return nodes


class Consumed:
    """
    The nodes' parameters by fully qualified node name, noting every key read.

    `unread` returns what no reader took: for the direct engine, `DDS_ONLY` at most.
    """

    def __init__(self, nodes):
        self.values = {node_name(robot, executable): values
                       for robot, executable, values in nodes}
        self.read = {name: set() for name in self.values}

    def get(self, node, key):
        """Return one parameter of ``node``, noted as read."""
        self.read[node].add(key)
        return self.values[node][key]

    def gains(self, node, cls, prefix):
        """Build the parameter dataclass ``cls`` from ``node``'s ``<prefix>.*`` parameters."""
        return cls(**{spec.name: self.get(node, f'{prefix}.{spec.name}')
                      for spec in fields(cls)})

    def unread(self):
        """Return {node: keys never read}, for the nodes that have such keys."""
        left = {name: set(values) - self.read[name] for name, values in self.values.items()}
        return {name: keys for name, keys in left.items() if keys}
