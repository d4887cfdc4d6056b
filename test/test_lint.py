"""Lint as ament_lint does: flake8 with the ament configuration, and pep257."""

import os

from ament_flake8.main import main_with_errors
from ament_pep257.main import main as pep257_main

TOP = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCRIPTS = os.path.join(TOP, 'scripts')
# Executable Python scripts without a .py extension are named explicitly.
FOLDERS = ('src', 'scripts', 'test', 'benchmarks')
PATHS = [os.path.join(TOP, folder) for folder in FOLDERS] + sorted(
    os.path.join(SCRIPTS, name) for name in os.listdir(SCRIPTS)
    if os.path.isfile(os.path.join(SCRIPTS, name)) and '.' not in name
    and open(os.path.join(SCRIPTS, name)).readline().startswith('#!/usr/bin/env python'))


def test_flake8():
    rc, errors = main_with_errors(argv=PATHS)
    assert rc == 0, f'{len(errors)} flake8 errors:\n' + '\n'.join(errors)


def test_pep257():
    assert pep257_main(argv=PATHS) == 0
