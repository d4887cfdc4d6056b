"""The leader stops short of obstacles on its path, waits, and goes on (cfc_core.yielding)."""

import dataclasses
import math

from cfc_core import model
from cfc_core.leader_core import LeaderCore
from cfc_core.obstacles import body_clearance, Obstacle
from cfc_core.parameters import VehicleParameters
from cfc_core.path import generate_path
from cfc_core.tracking import LeaderController, SpeedLimits
from cfc_core.yielding import braking_distance, PathYield, YieldParameters
import pytest

VEHICLE = VehicleParameters()
DT = 0.01
STRAIGHT = generate_path([[0.0, 0.0], [150.0, 0.0]], VEHICLE.min_turning_radius)
MARGIN = YieldParameters().margin
FRONT = VEHICLE.wheelbase + VEHICLE.body_overhang  # body ahead of the rear axle [m]


def integrated_stop(speed, vehicle, dt=1e-5):
    """Distance to rest at full braking force, by a fine explicit integration."""
    a, k = vehicle.max_throttle_force / vehicle.mass, vehicle.friction_coefficient
    distance = 0.0
    while speed > 0.0:
        rate = a + k * speed
        step = min(dt, speed / rate)
        distance += speed * step - 0.5 * rate * step * step
        speed -= rate * step
    return distance


@pytest.mark.parametrize('speed', [0.3, 1.0, 2.5, 3.2])
def test_braking_distance_is_the_integral_of_the_braked_model(speed):
    assert braking_distance(speed, VEHICLE) == pytest.approx(
        integrated_stop(speed, VEHICLE), rel=1e-4)
    assert braking_distance(speed, VEHICLE, latency=0.01) == pytest.approx(
        braking_distance(speed, VEHICLE) + 0.01 * speed)


def test_braking_distance_without_friction_is_v_squared_over_2a():
    vehicle = dataclasses.replace(VEHICLE, friction_coefficient=0.0)
    a = vehicle.max_throttle_force / vehicle.mass
    assert braking_distance(2.0, vehicle) == pytest.approx(4.0 / (2.0 * a), rel=1e-12)
    assert braking_distance(0.0, vehicle) == 0.0


def test_the_first_block_is_where_the_body_front_comes_within_the_margin():
    # An obstacle of radius 1 on the line at x = 50: the body's front (1.1 m ahead of the
    # rear axle) is within 0.5 m of its edge (x = 49) once the axle is past 47.4 m.
    yielding = PathYield(STRAIGHT, VEHICLE)
    yielding.set_obstacles([Obstacle(60.0, 20.0, 1.0), Obstacle(50.0, 0.0, 1.0)])
    blocked_at, index = yielding.first_block(0.0)
    assert index == 1
    assert 49.0 - FRONT - MARGIN < blocked_at <= 49.0 - FRONT - MARGIN + 0.1 + 1e-9
    # Behind the obstacle the path is clear again, and the first block is none.
    assert yielding.first_block(60.0) == (math.inf, -1)


def test_an_obstacle_beside_the_path_beyond_the_margin_blocks_nothing():
    # The body's side is 0.3 m from the line; a disc whose edge is 0.85 m from it leaves
    # 0.55 m > 0.5 m, one 0.75 m from it 0.45 m.
    yielding = PathYield(STRAIGHT, VEHICLE)
    yielding.set_obstacles([Obstacle(50.0, 1.85, 1.0)])
    assert yielding.first_block(0.0) == (math.inf, -1)
    yielding.set_obstacles([Obstacle(50.0, 1.75, 1.0)])
    assert yielding.first_block(0.0)[1] == 0


def drive(core, seconds, events=(), state=None, start=0):
    """
    Drive ``core`` (a LeaderCore) on the vehicle model for ``seconds`` from ``state``.

    ``start``: the first step's number (10 ms each). ``events``: [(t [s] from the
    start, obstacles)] set at that instant. Returns the rows (t, x, y, yaw, speed, step)
    of every step, the state after the last and the next step's number.
    """
    if state is None:
        state = model.make_state(0.0, 0.0, 0.0).tolist()
    events = sorted(events, key=lambda event: event[0])
    rows = []
    steps = int(round(seconds / DT))
    for k in range(start, start + steps):
        t = (k - start) * DT
        while events and events[0][0] <= t + 1e-9:
            core.set_obstacles(events.pop(0)[1])
        x, y, yaw, speed = state[0], state[1], state[2], state[3]
        step = core.update(k * 10_000_000, x, y, yaw, speed)
        rows.append((t, x, y, yaw, speed, step))
        state, _, _ = model.step(state, step.throttle_force, step.steering_angle, DT, VEHICLE)
    return rows, state, start + steps


def least_clearance(rows, obstacle):
    return min(body_clearance(x, y, yaw, VEHICLE, obstacle)[0]
               for _, x, y, yaw, _, _ in rows)


def test_an_obstacle_published_ahead_stops_the_leader_short_it_waits_then_drives_on():
    # At cruise (2.5 m/s from about 10 s), a disc appears 15 m ahead of the body at 20 s,
    # stays until 45 s, then goes: the leader stops at least the margin short of it,
    # stands still while it is there, and then finishes the path.
    core = LeaderCore(STRAIGHT, VEHICLE, started=True)
    rows, state, k = drive(core, 20.0)
    assert state[3] == pytest.approx(2.5, abs=0.05)
    obstacle = Obstacle(state[0] + FRONT + 15.0 + 1.0, 0.0, 1.0)
    more, state, k = drive(core, 25.0, [(0.0, [obstacle])], state, k)
    assert least_clearance(more, obstacle) >= MARGIN - 1e-9
    stopped = [row for row in more if row[4] == 0.0]
    assert stopped, 'the leader never stood still'
    # Once at rest it stays at rest while the obstacle is there, yielding to it.
    first = more.index(stopped[0])
    assert all(row[4] == 0.0 and row[5].blocked_by == 0 for row in more[first:])
    assert all(row[5].throttle_force <= 0.0 for row in more[first:])
    # It stopped within a sample (and the braking's tail) of its stop point.
    stop_clearance = body_clearance(*stopped[0][1:4], VEHICLE, obstacle)[0]
    assert MARGIN <= stop_clearance <= MARGIN + 0.3
    # The obstacle goes: the leader drives on, ramping at the profile's acceleration.
    rest, _, _ = drive(core, 120.0, [(0.0, [])], state, k)
    assert rest[-1][5].done
    speeds = [row[4] for row in rest[:300]]
    assert speeds[0] == 0.0 and speeds[-1] > 0.5
    assert all(row[5].blocked_by == -1 for row in rest)


def test_the_ramp_after_a_release_rises_at_the_profiles_acceleration():
    yielding = PathYield(STRAIGHT, VEHICLE)
    yielding.set_obstacles([Obstacle(50.0, 0.0, 1.0)])
    blocked_at, _ = yielding.first_block(0.0)
    s = blocked_at - 0.1  # standing at the stop point
    held = yielding.limit(s, 0.0, 2.5, 0.0, DT, 0.3)
    assert held.desired_speed == 0.0 and held.brake and held.blocked_by == 0
    yielding.set_obstacles([])
    caps = [yielding.limit(s, 0.0, 2.5, 0.0, DT, 0.3) for _ in range(5)]
    assert [c.desired_speed for c in caps] == pytest.approx([0.003 * (i + 1) for i in range(5)])
    assert all(c.desired_acceleration == 0.3 and not c.brake for c in caps)
    # Until the profile's own speed is below the ramp: then the profile alone.
    yielding.ramp = 2.499
    free = yielding.limit(s, 1.0, 2.5, 0.1, DT, 0.3)
    assert (free.desired_speed, free.desired_acceleration) == (2.5, 0.1)
    assert yielding.ramp is None and free.blocked_by == -1


def test_an_obstacle_within_the_braking_distance_brakes_at_full_force():
    yielding = PathYield(STRAIGHT, VEHICLE)
    yielding.set_obstacles([Obstacle(50.0, 0.0, 1.0)])
    blocked_at, _ = yielding.first_block(0.0)
    # 2 m before the stop point at 2.5 m/s: braking needs about 3.2 m.
    s = blocked_at - 0.1 - 2.0
    held = yielding.limit(s, 2.5, 2.5, 0.0, DT, 0.3)
    assert held.brake and held.blocked_by == 0
    assert held.desired_speed == pytest.approx(math.sqrt(2 * 0.3 * 2.0))
    # 10 m before it, it slows at a_y instead.
    yielding.ramp = None
    far = yielding.limit(blocked_at - 0.1 - 10.0, 2.5, 2.5, 0.0, DT, 0.3)
    assert not far.brake and far.desired_acceleration == -0.3
    assert far.desired_speed == pytest.approx(math.sqrt(2 * 0.3 * 10.0))
    controller = LeaderController(STRAIGHT, VEHICLE, yielding=yielding)
    yielding.ramp = None
    command = controller.update(s, 0.0, 0.0, 2.5, DT)
    assert command.throttle_force == -VEHICLE.max_throttle_force


@pytest.mark.parametrize('obstacles', [[], [Obstacle(75.0, 6.0, 1.0)]])
def test_without_an_obstacle_on_the_path_the_commands_are_the_profiles_bit_for_bit(obstacles):
    plain = LeaderController(STRAIGHT, VEHICLE, speed_limits=SpeedLimits())
    yielding = PathYield(STRAIGHT, VEHICLE)
    yielding.set_obstacles(obstacles)
    yielded = LeaderController(STRAIGHT, VEHICLE, speed_limits=SpeedLimits(),
                               yielding=yielding)
    state = model.make_state(0.0, 0.0, 0.0).tolist()
    for _ in range(8000):
        a = plain.update(state[0], state[1], state[2], state[3], DT)
        b = yielded.update(state[0], state[1], state[2], state[3], DT)
        assert (a.throttle_force, a.steering_angle) == (b.throttle_force, b.steering_angle)
        state, _, _ = model.step(state, a.throttle_force, a.steering_angle, DT, VEHICLE)
    assert a.finished


def test_a_leader_waiting_for_obstacles_holds_at_rest_until_they_come():
    core = LeaderCore(STRAIGHT, VEHICLE, started=True, wait_for_obstacles=True)
    first = core.update(0, 0.0, 0.0, 0.0, 0.0)
    second = core.update(10_000_000, 0.0, 0.0, 0.0, 0.0)
    assert first.waiting and second.waiting and second.throttle_force == 0.0
    core.set_obstacles([])
    third = core.update(20_000_000, 0.0, 0.0, 0.0, 0.0)
    assert not third.waiting and third.throttle_force > 0.0


@pytest.mark.parametrize('values, field', [({'margin': -0.1}, 'margin'),
                                           ({'deceleration': 0.0}, 'deceleration'),
                                           ({'spacing': math.nan}, 'spacing')])
def test_yield_parameters_are_validated(values, field):
    with pytest.raises(ValueError, match=field):
        YieldParameters(**values)


@pytest.mark.parametrize('gap', [4.0, 6.0, 15.0])
def test_an_obstacle_published_beyond_the_braking_distance_is_never_hit(gap):
    # At cruise the leader needs 3.2 m to stop at full force; with the margin and one
    # sample, a disc that appears 3.8 m or more ahead of its body is kept the margin off.
    assert braking_distance(2.5, VEHICLE, DT) + MARGIN + 0.1 < gap
    core = LeaderCore(STRAIGHT, VEHICLE, started=True)
    _, state, k = drive(core, 20.0)
    obstacle = Obstacle(state[0] + FRONT + gap + 1.0, 0.0, 1.0)
    rows, _, _ = drive(core, 15.0, [(0.0, [obstacle])], state, k)
    assert least_clearance(rows, obstacle) >= MARGIN - 1e-9
    assert rows[-1][4] == 0.0 and rows[-1][5].blocked_by == 0
