"""
The compiled core (mypyc, src/cfc_core/setup.py) is its sources, run faster.

``scripts/setup`` installs cfc_core's step modules as C extensions compiled from the same
sources; a build without it (colcon's, ``CFC_COMPILE=0``) runs them as Python. These tests
check that the installed modules are the compiled ones, and that the compiled and the
source modules step three experiments to the same numbers, bit for bit.
"""

import ast
import importlib.machinery
import os
import subprocess
import sys

import pytest

TOP = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SOURCES = os.path.join(TOP, 'src', 'cfc_core')
STAMP = os.path.join(TOP, '.venv', '.cfc-stamps', 'cfc_core')

# Steps a direct run's engine and prints where its core came from, then a digest of the
# repr of every step (every vehicle's state, the leader's, the followers' and the
# monitor's outputs: floats in full).
PROGRAM = """
import hashlib, sys
from cfc_bringup.direct import engine_settings
from cfc_bringup.experiment import load_experiment
from cfc_common.messages import path_message, path_points, PLAIN
from cfc_core.engine import FormationEngine
import cfc_core.model
experiment = load_experiment(sys.argv[1])
engine = FormationEngine(engine_settings(experiment))
engine.take_path(path_points(path_message(experiment.path, 0, types=PLAIN)))
digest = hashlib.sha256()
for _ in range(int(sys.argv[2])):
    step = engine.step()
    digest.update(repr((step.vehicles, step.leader, step.followers,
                        step.monitor and step.monitor.energy)).encode())
print(cfc_core.model.__file__)
print(digest.hexdigest(), step.t_ns)
"""


def compiled_names():
    """Return the module names setup.py compiles (its ``COMPILED``)."""
    with open(os.path.join(SOURCES, 'setup.py')) as handle:
        tree = ast.parse(handle.read())
    for node in tree.body:
        if isinstance(node, ast.Assign) and getattr(node.targets[0], 'id', '') == 'COMPILED':
            return ast.literal_eval(node.value)
    raise AssertionError('setup.py names no COMPILED modules')


def skip_unless_compiled():
    if os.environ.get('CFC_COMPILE') == '0':
        pytest.skip('set up with CFC_COMPILE=0: the core runs as Python')
    if os.path.isfile(STAMP) and open(STAMP).read().startswith('python-'):
        pytest.skip('the set-up could not compile cfc_core (build/packages.log says why)')


def test_the_installed_step_modules_are_the_compiled_ones():
    skip_unless_compiled()
    names = compiled_names()
    assert 'model' in names and 'follower_core' in names
    for name in names:
        module = importlib.import_module(f'cfc_core.{name}')
        assert module.__file__.endswith(tuple(importlib.machinery.EXTENSION_SUFFIXES)), \
            (f'{module.__file__}: not compiled (set up with CFC_COMPILE=0? then run the '
             'tests with it too)')
        assert not module.__file__.startswith(SOURCES)
    # What stays Python (its classes are copied, pickled and checked as Python classes)
    import cfc_core.formation
    assert cfc_core.formation.__file__.endswith('.py')


def test_the_compiled_modules_dataclasses_stay_python_classes():
    """
    Each dataclass of a compiled module is a plain Python class (`cfc_core._mypyc`).

    Its fields are not checked against their annotations when it is made, its methods can
    be replaced, and it is copied and pickled as before; so is the path.
    """
    skip_unless_compiled()
    import copy
    import dataclasses
    import pickle

    from cfc_core.controller import ControllerGains
    from cfc_core.path import generate_path, Line
    found = 0
    for name in compiled_names():
        module = importlib.import_module(f'cfc_core.{name}')
        for value in list(vars(module).values()):
            if isinstance(value, type) and value.__module__ == module.__name__ and \
                    dataclasses.is_dataclass(value):
                value._probe = 1.0  # a native class's namespace takes nothing new
                del value._probe
                found += 1
    assert found >= 8
    gains = ControllerGains()
    assert pickle.loads(pickle.dumps(gains)) == gains == copy.deepcopy(gains)
    assert Line([0.0, 0.0], [3.0, 4.0]).start == [0.0, 0.0]  # a list as given (not a tuple)
    path = generate_path([(0.0, 0.0), (30.0, 0.0), (30.0, 30.0)], 5.0)
    for again in (copy.deepcopy(path), pickle.loads(pickle.dumps(path))):
        assert again.length == path.length and again.segments == path.segments


def _steps(experiment, steps, sources):
    environment = dict(os.environ, CFC_HOME=TOP)
    environment.pop('PYTHONPATH', None)
    if sources:
        environment['PYTHONPATH'] = SOURCES  # the .py files before the installed package
    result = subprocess.run([sys.executable, '-c', PROGRAM, experiment, str(steps)],
                            capture_output=True, text=True, env=environment, cwd=TOP,
                            timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    where, digest = result.stdout.split('\n')[:2]
    return where, digest


@pytest.mark.parametrize('experiment, steps', [
    ('wedge3_racetrack', 3000),  # the racetrack's corners
    ('corner_racetrack', 2000),  # obstacles: the repulsion, the vehicles' bodies
    ('crossing_change_straight', 2500),  # a formation change, the vehicles' repulsion
])
def test_the_compiled_core_steps_as_its_sources_do(experiment, steps):
    skip_unless_compiled()
    path = os.path.join(TOP, 'config', 'experiments', f'{experiment}.yaml')
    compiled_at, compiled = _steps(path, steps, sources=False)
    source_at, source = _steps(path, steps, sources=True)
    assert not compiled_at.endswith('.py') and source_at == os.path.join(
        SOURCES, 'cfc_core', 'model.py')
    assert compiled == source
