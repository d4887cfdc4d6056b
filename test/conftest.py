"""Test-wide fixtures: every DDS participant of a test runs on a domain of its own."""

import os
import sys

TOP = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# The tools (cfc_bringup, installed) find config/ and runs/ through CFC_HOME.
os.environ['CFC_HOME'] = TOP
# The benchmarks (benchmarks/, not installed) are imported by their tests from the tree.
sys.path.append(TOP)

from cfc_bringup.domain import claim_domain  # noqa: E402, I100
import pytest  # noqa: E402, I100

# Discovery stays on this machine for every participant the tests create, in this process
# and in the processes it starts.
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.pop('ROS_LOCALHOST_ONLY', None)


# scripts/test --fast: the development tier, without the tests marked `system` (those that
# run an experiment, on either engine, the matrix or a build). A test left unmarked that
# does anyway fails here, so the tiers cannot drift.
FAST = os.environ.get('CFC_TEST_TIER') == 'fast'
SYSTEM_COMMANDS = ('cfc-run', 'cfc-matrix', 'cmake', 'colcon')


@pytest.fixture(autouse=True, scope='session')
def _fast_tier_starts_no_system():
    """In the fast tier, refuse any start of the system (session-wide: fixtures too)."""
    if not FAST:
        yield
        return
    import subprocess

    from cfc_bringup.direct import DirectRun  # a run of cfc-run in this process, too

    real = subprocess.Popen.__init__

    def guarded(self, args, *rest, **options):
        words = [args] if isinstance(args, (str, bytes, os.PathLike)) else list(args)
        if {os.path.basename(str(word)) for word in words} & set(SYSTEM_COMMANDS):
            raise AssertionError(f'the fast tier starts {" ".join(map(str, words))}: mark '
                                 'the test @pytest.mark.system')
        real(self, args, *rest, **options)

    def refused(self, *args, **kwargs):
        raise AssertionError('the fast tier runs an experiment on the direct engine: mark '
                             'the test @pytest.mark.system')

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(subprocess.Popen, '__init__', guarded)
        patch.setattr(DirectRun, 'execute', refused)
        yield


@pytest.fixture
def ros_domain():
    """Claim a ROS domain id for this test alone; release it when the test ends."""
    claim = claim_domain()
    yield claim
    claim.release()


# The reference run: the 3-robot wedge on the straight line for 8 s, with an obstacle that
# repels f1 from 5.6 s on, another published on the leader's path from 3 s to 5.5 s (it
# slows for it: a later obstacle set), a change to the vee from 1 s to 6 s and f2 stalled
# from 2 s to 3 s (a scheduled fault), the leader paced by its followers' lag (tight
# bounds, so that the stall slows it), on the direct engine.
# Every lockstep run over DDS (each process layout, two hosts) must record its messages
# exactly, so one direct run (a few seconds, in this process) serves them all.
REFERENCE_SECONDS = 8.0
REFERENCE_SETTINGS = {'time_limit': REFERENCE_SECONDS,
                      'obstacles': [{'x': 5.0, 'y': 5.0, 'radius': 1.0},
                                    {'x': 8.0, 'y': 0.0, 'radius': 0.5, 'appear': 3.0,
                                     'vanish': 5.5}],
                      'changes': [{'at': 1.0, 'formation': 'vee3', 'transition': 5.0}],
                      'faults': [{'at': 2.0, 'vehicle': 'f2', 'stall': 1.0}],
                      'pacing': {'lag_start': 0.8, 'lag_stop': 3.0}}


@pytest.fixture(scope='session')
def reference(tmp_path_factory):
    """Return (experiment file, run folder) of the reference run on the direct engine."""
    from cfc_bringup.run_main import main
    from helpers.cli import call_main
    from test_system import experiment_file

    folder = tmp_path_factory.mktemp('reference')
    path = experiment_file(folder, 'reference', **REFERENCE_SETTINGS)
    code, _, err = call_main(main, 'cfc-run', path, '--engine', 'direct', '--no-progress')
    assert code == 0, err[-3000:]
    return path, folder / 'run'


# Module fixtures that start a run: the tests sharing one go to one xdist worker
# (scripts/test runs `--dist loadgroup`), so each run is made once.
SHARED_RUNS = ('straight_run', 'lockstep_runs', 'live_run', 'run_folder', 'local_sweep')


def pytest_collection_modifyitems(items):
    """Group the tests of each shared run for pytest-xdist."""
    for item in items:
        for name in SHARED_RUNS:
            if name in getattr(item, 'fixturenames', ()):
                item.add_marker(pytest.mark.xdist_group(name))
                break
