"""The constants of a run at each instant: the start's and those set live (/parameter_events)."""

from dataclasses import replace
import os
from types import SimpleNamespace

from cfc_analysis.analysis import RunData
from cfc_analysis.live_constants import (AMBIGUITY, constant_sets, ConstantSet,
                                         edge_constants, edge_energy_record_error,
                                         formation_at, set_times)
from cfc_core.formation import load_formation
import numpy as np
import pytest

CONFIG = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), 'config')
WEDGE = load_formation(os.path.join(CONFIG, 'formations', 'wedge3.yaml'))  # every k is 1
EDGES = ['f1-leader', 'f2-leader', 'f1-f2']
WALL = 1.8e9  # [s] a wall clock's seconds since 1970


def recorded(constants_of_time, t, log_t=None, sets=(), changes=()):
    """Return a RunData of energies k e^2 / 2 (e = 0.1 + 0.01 t [m]): k(t) f1-leader's, else 1."""
    t = np.asarray(t, dtype=float)
    errors = np.stack([0.1 + 0.01 * t] * len(EDGES), axis=1)
    k = np.ones_like(errors)
    k[:, 0] = [constants_of_time(value) for value in t]
    return RunData(energy_t=t, energy_log_t=np.asarray(t if log_t is None else log_t),
                   edge_names=list(EDGES), free_length_errors=errors,
                   edge_energies=0.5 * k * errors ** 2, constant_sets=list(sets),
                   changes=list(changes))


def a_set(stamp, value, node='/formation_monitor', name='formation.f1-leader.k',
          log_time=None):
    return ConstantSet(stamp, stamp if log_time is None else log_time, node, name, value)


def test_a_decoded_event_gives_the_formation_constants_it_changed():
    def parameter(name, kind, value):
        return SimpleNamespace(name=name, value=SimpleNamespace(type=kind, double_value=value))
    event = SimpleNamespace(node='formation_monitor',
                            stamp=SimpleNamespace(sec=12, nanosec=500_000_000),
                            changed_parameters=[
                                parameter('formation.f1-leader.k', 3, 5.0),
                                parameter('controller.force_gain', 3, 2.0),  # not a constant
                                parameter('formation.f1-f2.c', 2, 0)])  # an integer: not set
    assert constant_sets(event, 99.5) == [
        ConstantSet(12.5, 99.5, '/formation_monitor', 'formation.f1-leader.k', 5.0)]


def test_a_set_applies_from_the_instant_after_it_on_the_monitors_constants_only():
    data = recorded(lambda t: 1.0, np.arange(0.0, 10.0, 0.5), sets=[
        a_set(WALL + 0.0, 9.0, node='/f1/follower'),  # another node's: not the energy's
        a_set(4.0, 5.0), a_set(7.0, 2.0, name='formation.leader-f1.k')])  # either way round
    k = edge_constants(data, WEDGE)
    t = data.energy_t
    assert list(k[:, 0]) == [1.0 if s <= 4.0 else 5.0 if s <= 7.0 else 2.0 for s in t]
    assert np.all(k[:, 1:] == 1.0)  # the other edges: untouched
    assert formation_at(data, WEDGE, 4.0) == WEDGE
    assert formation_at(data, WEDGE, 4.01).edges[0].spring_constant == 5.0
    assert formation_at(data, WEDGE, 8.0).edges[0].spring_constant == 2.0


def test_the_record_holds_to_the_law_with_the_sets_and_not_without():
    def law(t):
        return 1.0 if t <= 4.0 else 5.0
    data = recorded(law, np.arange(0.0, 10.0, 0.01), sets=[a_set(4.0, 5.0)])
    assert edge_energy_record_error(data, WEDGE) == pytest.approx(0.0, abs=1e-15)
    # Without the set, the record differs by (5 - 1) e^2 / 2 after it (largest at 10 s).
    gap = edge_energy_record_error(replace(data, constant_sets=[]), WEDGE)
    assert gap == pytest.approx(0.5 * 4.0 * (0.1 + 0.01 * 9.99) ** 2, rel=1e-12)


def test_an_energy_next_to_a_set_may_have_either_constant():
    # In real time the monitor may answer a state stamped before the set after it: the
    # instants within AMBIGUITY of a set are not judged; the others are.
    def late(t):
        return 1.0 if t < 4.0 - AMBIGUITY / 2 else 5.0  # took it a step early
    data = recorded(late, np.arange(0.0, 10.0, 0.01), sets=[a_set(4.0, 5.0)])
    assert edge_energy_record_error(data, WEDGE) == pytest.approx(0.0, abs=1e-15)

    def wrong(t):
        return 1.0 if t < 3.0 else 5.0  # a second early: not the set's doing
    data = recorded(wrong, np.arange(0.0, 10.0, 0.01), sets=[a_set(4.0, 5.0)])
    assert edge_energy_record_error(data, WEDGE) > 1e-3


def test_from_the_first_formation_change_on_nothing_is_judged():
    # During a change the monitor blends the constants, after it they are the new
    # formation's: the starting formation's law holds until the change starts.
    def changed(t):
        return 3.0 if t >= 2.0 else 1.0  # blended from 2 s, the new one's from 6 s
    t = np.arange(0.0, 10.0, 0.01)
    assert edge_energy_record_error(recorded(changed, t, changes=[(2.0, 6.0, 'vee3')]),
                                    WEDGE) == pytest.approx(0.0, abs=1e-15)
    assert edge_energy_record_error(recorded(changed, t), WEDGE) > 1e-3
    early = recorded(lambda s: 3.0 if s >= 1.0 else 1.0, t, changes=[(2.0, 6.0, 'vee3')])
    assert edge_energy_record_error(early, WEDGE) > 1e-3  # before the change: judged


def test_in_lockstep_a_set_is_placed_by_the_recorders_log_times():
    # Simulated stamps from 0, the nodes' clocks (and the log times) wall time: the set
    # applies from the first energy logged after it.
    t = np.arange(0.0, 5.0, 0.01)
    log_t = WALL + 2.0 * t  # the run at half real time
    sets = [a_set(WALL + 3.0, 5.0, log_time=WALL + 3.005)]
    data = recorded(lambda s: 1.0 if s <= 1.51 else 5.0, t, log_t, sets)
    assert set_times(data, sets) == [pytest.approx(1.51)]
    assert edge_energy_record_error(data, WEDGE) == pytest.approx(0.0, abs=1e-15)
    late = [a_set(WALL + 20.0, 5.0, log_time=WALL + 20.0)]  # after the last energy
    assert set_times(data, late) == [float('inf')]


def test_a_run_without_energy_has_no_record_to_judge():
    assert edge_energy_record_error(RunData(), WEDGE) is None
