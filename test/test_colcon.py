"""
A ROS user's first step: the repository cloned into a workspace's ``src/``, built by colcon.

colcon (``colcon-common-extensions`` from PyPI, in ``.venv``) builds every package of
``src/`` against the wheels, the two interface packages with CMake and the others as
ament_python packages, into ``install/``; a node then starts from ``install/`` with its
``setup.bash``, its modules and messages taken from there. The workspace is a copy of the
tracked files, as a clone holds them. Every message and service has its type support
handle in each of the six type support libraries (C and C++; the C++ ones are unity
builds, `cmake/python_only.cmake`, which must drop none).
"""

import os
import shutil
import signal
import subprocess
import sys
import time

import pytest

TOP = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
VENV = sys.prefix
BUILD_TIMEOUT = 480  # [s]
STARTED = 'simulating leader at 100 Hz'
TYPE_SUPPORTS = [f'rosidl_typesupport{kind}{language}' for language in ('_c', '_cpp')
                 for kind in ('', '_fastrtps', '_introspection')]


def tracked_files():
    listed = subprocess.run(['git', 'ls-files', '-z'], cwd=TOP, capture_output=True,
                            check=True).stdout.decode().split('\0')
    return [name for name in listed if name and os.path.isfile(os.path.join(TOP, name))]


def packages():
    """Return the names of the packages of src/ (each folder with a package.xml)."""
    return sorted(name for name in os.listdir(os.path.join(TOP, 'src'))
                  if os.path.isfile(os.path.join(TOP, 'src', name, 'package.xml')))


def workspace(tmp_path):
    """Return a workspace whose src/cfc holds the repository's tracked files."""
    root = tmp_path / 'ws'
    clone = root / 'src' / 'cfc'
    for name in tracked_files():
        target = clone / name
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(os.path.join(TOP, name), target)
    return root


def interfaces(package):
    """Return (kind, name) of each interface of an interface package: ('msg', 'Obstacle')."""
    folder = os.path.join(TOP, 'src', package)
    return sorted((kind, name[:-len(kind) - 1]) for kind in ('msg', 'srv')
                  if os.path.isdir(os.path.join(folder, kind))
                  for name in os.listdir(os.path.join(folder, kind))
                  if name.endswith('.' + kind))


def exported(library):
    """Return the names a shared library defines (its dynamic symbols)."""
    listed = subprocess.run(['nm', '-D', '--defined-only', str(library)], capture_output=True,
                            text=True, check=True).stdout
    return {line.split()[-1] for line in listed.splitlines() if line.strip()}


def build_environment():
    environment = dict(os.environ, AMENT_PREFIX_PATH=VENV, CMAKE_PREFIX_PATH=VENV,
                       PATH=os.path.join(VENV, 'bin') + os.pathsep + os.environ['PATH'],
                       VIRTUAL_ENV=VENV)
    for name in ('PYTHONPATH', '_ROS_WHEELS_BOOTSTRAP_COMPLETE', 'COLCON_PREFIX_PATH'):
        environment.pop(name, None)
    return environment


@pytest.mark.system
@pytest.mark.timeout(BUILD_TIMEOUT + 120)
def test_colcon_builds_every_package_and_a_node_starts_from_install(tmp_path, ros_domain):
    # The wheels' 100 and more package.xml files in .venv are no packages of a workspace.
    assert os.path.isfile(os.path.join(VENV, 'COLCON_IGNORE'))
    root = workspace(tmp_path)
    environment = build_environment()
    built = subprocess.run([os.path.join(VENV, 'bin', 'colcon'), 'build'], cwd=root,
                           env=environment, capture_output=True, text=True,
                           timeout=BUILD_TIMEOUT)
    assert built.returncode == 0, built.stdout[-3000:] + built.stderr[-3000:]
    expected = packages()
    assert {'cfc_msgs', 'tf2_msgs', 'cfc_vehicle_sim'} <= set(expected)
    assert f'Summary: {len(expected)} packages finished' in built.stdout, built.stdout[-2000:]
    for name in expected:
        assert (root / 'install' / name / 'share' / name / 'package.xml').is_file(), name
    for package in ('cfc_msgs', 'tf2_msgs'):
        kinds = interfaces(package)
        assert kinds, package
        for support in TYPE_SUPPORTS:
            names = exported(root / 'install' / package / 'lib' / f'lib{package}__{support}.so')
            for kind, name in kinds:
                what = 'message' if kind == 'msg' else 'service'
                handle = f'{support}__get_{what}_type_support_handle__{package}__{kind}__{name}'
                assert handle in names, handle

    install = root / 'install'
    environment = dict(environment, ROS_DOMAIN_ID=str(ros_domain.domain_id))
    origins = subprocess.run(
        ['bash', '-c', 'source install/setup.bash && python -c "import cfc_vehicle_sim, '
         'cfc_msgs.msg; print(cfc_vehicle_sim.__file__); print(cfc_msgs.msg.__file__)"'],
        cwd=root, env=environment, capture_output=True, text=True, timeout=60)
    assert origins.returncode == 0, origins.stderr
    for line in origins.stdout.split():
        assert line.startswith(str(install)), line  # not .venv's copies

    node = install / 'cfc_vehicle_sim' / 'lib' / 'cfc_vehicle_sim' / 'vehicle_sim'
    log = tmp_path / 'vehicle_sim.log'
    with open(log, 'w') as output:
        process = subprocess.Popen(
            ['bash', '-c', f'source install/setup.bash && exec {node} --ros-args '
             '-r __ns:=/leader -p vehicle_name:=leader'],
            cwd=root, env=environment, stdout=output, stderr=subprocess.STDOUT,
            start_new_session=True)
    try:
        deadline = time.monotonic() + 60.0
        while STARTED not in log.read_text() and process.poll() is None \
                and time.monotonic() < deadline:
            time.sleep(0.2)
        assert STARTED in log.read_text(), log.read_text()
    finally:
        if process.poll() is None:
            process.send_signal(signal.SIGINT)
        try:
            code = process.wait(timeout=30)
        except subprocess.TimeoutExpired:
            process.kill()  # ours: it would not stop
            code = process.wait()
    assert code == 0, log.read_text()
