"""
The names of cfc's topics, services and frames, written once.

Every vehicle's name is its namespace: ``/<v>/odom``, ``/<v>/command``, ... The nodes,
the direct engine, the orchestrator and the bag analysis all take the names from here.
"""

WORLD_FRAME = 'map'
ENERGY_TOPIC = '/formation/energy'
MARKERS_TOPIC = '/formation/markers'
CLOCK_TOPIC = '/clock'
TF_TOPIC = '/tf'  # every vehicle's map -> <v>/base_link (REP-105)


def body_frame(vehicle):
    """Return the body frame of ``vehicle`` (REP-105 ``base_link`` in its namespace)."""
    return f'{vehicle}/base_link'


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
    topics = [ENERGY_TOPIC, MARKERS_TOPIC, path_topic(leader), progress_topic(leader)]
    for name in formation.vehicles:
        topics += [odom_topic(name), vehicle_state_topic(name), command_topic(name)]
    topics += [formation_force_topic(name) for name in formation.followers]
    return topics
