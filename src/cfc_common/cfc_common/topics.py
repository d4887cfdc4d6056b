"""
The names of cfc's topics, services and frames, written once.

Every vehicle's name is its namespace: ``/<v>/odom``, ``/<v>/command``, ... The nodes,
the direct engine, the orchestrator and the bag analysis all take the names from here.
"""

from cfc_core.follower_core import tracked_vehicles
from cfc_core.frames import MAP_FRAME

WORLD_FRAME = MAP_FRAME
ENERGY_TOPIC = '/formation/energy'
MARKERS_TOPIC = '/formation/markers'
CLOCK_TOPIC = '/clock'
TF_TOPIC = '/tf'  # every vehicle's <v>/odom -> <v>/base_link (REP-105)
TF_STATIC_TOPIC = '/tf_static'  # latched: every vehicle's map -> <v>/odom, from its start
OBSTACLES_TOPIC = '/obstacles'  # latched: the run's obstacles
TRANSITION_TOPIC = '/formation/transition'  # latched: every accepted formation change
CHANGE_SERVICE = '/formation/change'  # the monitor's: change the formation while driving


def body_frame(vehicle):
    """Return the body frame of ``vehicle`` (REP-105 ``base_link`` in its namespace)."""
    return f'{vehicle}/base_link'


def odom_frame(vehicle):
    """Return the odometry frame of ``vehicle`` (REP-105 ``odom`` in its namespace)."""
    return f'{vehicle}/odom'


def odom_topic(vehicle):
    return f'/{vehicle}/odom'


def vehicle_state_topic(vehicle):
    return f'/{vehicle}/vehicle_state'


def command_topic(vehicle):
    return f'/{vehicle}/command'


def formation_force_topic(follower):
    return f'/{follower}/formation_force'


def path_topic(leader):
    return f'/{leader}/path'


def progress_topic(leader):
    return f'/{leader}/progress'


def start_service(leader):
    return f'/{leader}/start'


def run_topics(formation):
    """Return every data topic a run of ``formation`` publishes (not ``/clock``)."""
    leader = formation.leader
    topics = [ENERGY_TOPIC, MARKERS_TOPIC, OBSTACLES_TOPIC, TRANSITION_TOPIC,
              path_topic(leader), progress_topic(leader)]
    for name in formation.vehicles:
        topics += [odom_topic(name), vehicle_state_topic(name), command_topic(name)]
    topics += [formation_force_topic(name) for name in formation.followers]
    return topics


# What the graph calls a node it knows a publisher of but not its name, yet.
UNKNOWN_NAME = '_NODE_NAME_UNKNOWN_'


def controller_node(formation, vehicle):
    """Return the fully qualified name of the one node that commands ``vehicle``."""
    return f'/{vehicle}/{"leader" if vehicle == formation.leader else "follower"}'


def odometry_readers(formation, paced=False):
    """
    Return {vehicle: the nodes of a run that take ``/<vehicle>/odom``, by full name}.

    Its controller, every follower that tracks it (`tracked_vehicles`: the leader's and
    a neighbour's, and with the vehicles' repulsion on every other vehicle's), the
    leader for every follower with ``paced`` (`cfc_core.pacing`), the monitor and the
    recorder. In real time a vehicle publishes its first state only once
    that many subscriptions have matched its odometry (``wait_for_readers``), so none of
    them, the recorder above all, misses it. Each follower's tracked set is made once:
    the whole map costs a formation of N vehicles N^2 steps, not N^3.
    """
    readers = {vehicle: {controller_node(formation, vehicle), '/formation_monitor',
                         '/cfc_recorder'} for vehicle in formation.vehicles}
    for follower in formation.followers:
        for vehicle in dict.fromkeys(sum(tracked_vehicles(formation, follower), ())):
            if vehicle != follower:
                readers[vehicle].add(f'/{follower}/follower')
        if paced:
            readers[follower].add(f'/{formation.leader}/leader')
    return {vehicle: sorted(names) for vehicle, names in readers.items()}


def command_intruders(publishers, controller):
    """
    Return the publishers of a vehicle's command topic other than its ``controller``.

    ``publishers`` are the graph's endpoint infos (``get_publishers_info_by_topic``); a
    second node of the controller's name counts too. A publisher whose node the graph
    does not name yet (`UNKNOWN_NAME`) is judged once it is named. Shared by the vehicle,
    which stops obeying while there are any, and the orchestrator, which names them.
    """
    names = [f'{info.node_namespace.rstrip("/")}/{info.node_name}' for info in publishers
             if info.node_name != UNKNOWN_NAME]
    intruders = tuple(sorted(name for name in names if name != controller))
    if names.count(controller) > 1:
        intruders += (f'a second {controller}',)
    return intruders
