"""
The package split: the step laws free of ROS, the simulator replaceable.

``cfc_core`` holds the math and the node cores and never imports rclpy or a message
package, so the direct engine and plain tests run it without ROS; no other node package
imports ``cfc_vehicle_sim``, so a real vehicle's driver can take its place.
"""

import ast
import os

TOP = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SRC = os.path.join(TOP, 'src')
ROS = ('rclpy', 'rcl_interfaces', 'builtin_interfaces', 'rosgraph_msgs', 'std_srvs')


def imported_modules(package):
    """Return {(file, module)} of every absolute import in a package's Python files."""
    found = set()
    for folder, _, files in os.walk(os.path.join(SRC, package, package)):
        for name in files:
            if not name.endswith('.py'):
                continue
            path = os.path.join(folder, name)
            with open(path) as handle:
                tree = ast.parse(handle.read(), path)
            for node in ast.walk(tree):
                if isinstance(node, ast.Import):
                    found |= {(name, alias.name) for alias in node.names}
                elif isinstance(node, ast.ImportFrom) and not node.level:
                    found.add((name, node.module))
    return found


def test_the_cores_and_the_math_import_nothing_of_ros():
    imports = imported_modules('cfc_core')
    # It did read the package: every module of it that imports anything absolutely.
    sources = {name for name in os.listdir(os.path.join(SRC, 'cfc_core', 'cfc_core'))
               if name.endswith('.py')}
    read = {name for name, _ in imports}
    assert {'engine.py', 'forces.py', 'model.py', 'follower_core.py'} <= read <= sources
    ros = sorted((name, module) for name, module in imports
                 if module.split('.')[0] in ROS or module.split('.')[0].endswith('_msgs'))
    assert not ros, f'cfc_core imports ROS: {ros}'


def test_only_the_tools_need_the_simulator():
    for package in ('cfc_core', 'cfc_common', 'cfc_leader', 'cfc_follower', 'cfc_monitor'):
        users = sorted(name for name, module in imported_modules(package)
                       if module.split('.')[0] == 'cfc_vehicle_sim')
        assert not users, f'{package} imports cfc_vehicle_sim in {users}'


def test_the_node_packages_hold_only_their_node():
    for package, node in (('cfc_vehicle_sim', 'vehicle_node.py'), ('cfc_leader', 'leader_node.py'),
                          ('cfc_follower', 'follower_node.py'),
                          ('cfc_monitor', 'monitor_node.py')):
        files = sorted(name for name in os.listdir(os.path.join(SRC, package, package))
                       if name.endswith('.py'))
        assert files == ['__init__.py', node], package
