"""Both engines take one mapping of an experiment to its nodes' parameters (issue 25)."""

from dataclasses import replace
import os

from cfc_bringup.direct import _settings, engine_settings
from cfc_bringup.experiment import load_experiment
from cfc_bringup.node_parameters import Consumed, DDS_ONLY, node_parameters
from cfc_core.controller import ControllerGains
import pytest

TOP = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXPERIMENTS = sorted(os.listdir(os.path.join(TOP, 'config', 'experiments')))


def experiment_of(name):
    return load_experiment(os.path.join(TOP, 'config', 'experiments', name), top=TOP)


@pytest.mark.parametrize('name', EXPERIMENTS)
def test_the_direct_engine_reads_every_parameter_but_those_of_dds(name):
    experiment = experiment_of(name)
    nodes = Consumed(node_parameters(experiment, obstacles_file='/run/obstacles.yaml'))
    _settings(nodes, experiment)
    unread = set().union(*nodes.unread().values())
    given = set().union(*(values for values in nodes.values.values()))
    assert unread == DDS_ONLY & given
    # a vehicle node per vehicle, a follower node per follower, the monitor, the leader
    formation = experiment.formation
    assert len(nodes.values) == len(formation.vehicles) + len(formation.followers) + 2


def test_a_parameter_the_direct_engine_would_drop_is_caught():
    # What the guard above is for: a key added to the nodes' mapping that the direct
    # engine does not read shows as unread.
    experiment = experiment_of('wedge3_straight.yaml')
    nodes = node_parameters(experiment)
    nodes[0][2]['brand_new_setting'] = 1.0
    consumed = Consumed(nodes)
    _settings(consumed, experiment)
    assert consumed.unread()['/leader/vehicle_sim'] == {
        'brand_new_setting', 'controller', 'wait_for_readers'}


def test_the_settings_carry_the_experiments_values():
    experiment = experiment_of('wedge3_racetrack.yaml')
    settings = engine_settings(experiment)
    assert settings.initial_poses == experiment.initial_poses()
    assert settings.controller == experiment.controller != ControllerGains(force_gain=9.0)
    assert settings.speed_loop == experiment.speed_loop
    assert settings.damping == experiment.damping
    assert settings.speed_limits.cruise_speed == experiment.cruise_speed
    assert (settings.diagnostics_rate, settings.tf_rate) == (experiment.diagnostics_rate,
                                                             experiment.tf_rate)
    assert settings.formation is experiment.formation and settings.path is experiment.path


def test_in_lockstep_every_node_gets_the_switch_and_the_monitor_its_obstacles():
    experiment = experiment_of('gate_straight.yaml')
    assert experiment.obstacles
    nodes = {(robot, executable): values for robot, executable, values
             in node_parameters(experiment, obstacles_file='/run/obstacles.yaml')}
    assert nodes[(None, 'formation_monitor')]['obstacles_file'] == '/run/obstacles.yaml'
    assert 'obstacles_file' not in dict(node_parameters(experiment)[-2][2])  # direct: none
    lockstep = replace(experiment, clock='lockstep')
    assert all(values.get('lockstep') is True
               for _, _, values in node_parameters(lockstep))
