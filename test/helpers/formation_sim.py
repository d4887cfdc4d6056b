"""
A ROS-free closed loop of one leader and its followers, for tests of the formation laws.

It wires the project's own pieces (the vehicle model, the formation's forces, the
follower controller, the shared speed loop) the way the nodes do, on one 10 ms clock,
without DDS. The leader drives a constant steering angle at a ramped speed.
"""

from dataclasses import dataclass, field

from cfc_core import model
from cfc_core.controller import ControllerGains, FollowerController
from cfc_core.energy import formation_energy
from cfc_core.forces import follower_forces
from cfc_core.parameters import VehicleParameters
from cfc_core.speed_control import SpeedController, SpeedLoopGains
import numpy as np

DT = 0.01


@dataclass
class Run:
    """Time series of a run: t [s], per vehicle state arrays, energies [J]."""

    times: list = field(default_factory=list)
    states: dict = field(default_factory=dict)
    potential_energy: list = field(default_factory=list)
    torsional_energy: list = field(default_factory=list)
    free_length_errors: list = field(default_factory=list)

    def array(self, name):
        return np.array(self.states[name])


def simulate(formation, seconds, cruise_speed=2.0, leader_steering=0.0, acceleration=0.25,
             offsets=None, damping=True, gains=None, params=None, start_time=0.0,
             leader_controller=None):
    """
    Run the formation; ``offsets`` maps followers to initial (dx, dy) errors [m].

    The leader drives straight (or at ``leader_steering``) at a ramped speed, or, with
    ``leader_controller`` (a `cfc_core.tracking.LeaderController`), along its path.
    """
    params = params or VehicleParameters()
    gains = gains or ControllerGains()
    offsets = offsets or {}
    if leader_controller is not None:
        x0, y0, yaw0, _ = leader_controller.path.sample(0.0)
        places = formation.world_positions(float(x0), float(y0), float(yaw0))
    else:
        yaw0 = 0.0
        places = formation.world_positions(0.0, 0.0, 0.0)
    states = {}
    for name, (x, y) in places.items():
        dx, dy = offsets.get(name, (0.0, 0.0))
        states[name] = model.make_state(x=x + dx, y=y + dy, yaw=float(yaw0))
    controllers = {name: FollowerController(gains, params) for name in formation.followers}
    leader_speed_loop = SpeedController(SpeedLoopGains(), params)
    run = Run(states={name: [state.copy()] for name, state in states.items()})
    t = 0.0
    for _ in range(int(round(seconds / DT))):
        leader = states[formation.leader]
        positions = {name: s[:2] for name, s in states.items()}
        velocities = {name: s[model.SPEED] * np.array([np.cos(s[model.YAW]),
                                                       np.sin(s[model.YAW])])
                      for name, s in states.items()}
        heading = leader[model.YAW]
        energy = formation_energy(formation, positions, heading)
        run.times.append(t)
        run.potential_energy.append(energy.potential_energy)
        run.torsional_energy.append(energy.torsional_energy)
        run.free_length_errors.append([edge.free_length_error for edge in energy.edges])
        commands = {}
        target = min(cruise_speed, acceleration * (t + DT)) if t >= start_time else 0.0
        if leader_controller is not None:
            command = leader_controller.update(leader[model.X], leader[model.Y],
                                               leader[model.YAW], leader[model.SPEED], DT)
            commands[formation.leader] = (command.throttle_force, command.steering_angle)
        else:
            commands[formation.leader] = (
                leader_speed_loop.update(target, leader[model.SPEED], DT), leader_steering)
        for name in formation.followers:
            forces = follower_forces(formation, name, positions, velocities, heading,
                                     damping=damping)
            state = states[name]
            output = controllers[name].update(forces.resultant, state[model.YAW],
                                              state[model.SPEED], DT)
            commands[name] = (output.throttle_force, output.steering_angle)
        for name, (throttle, steering) in commands.items():
            states[name], _, _ = model.step(states[name], throttle, steering, DT, params)
            run.states[name].append(states[name].copy())
        t += DT
    return run
