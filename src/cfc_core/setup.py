import os
import sys

from setuptools import find_packages, setup

package_name = 'cfc_core'

# The modules of a direct run's step (and of the nodes' cores), compiled to C extensions
# by mypyc when the build asks for it (CFC_COMPILE=1: scripts/setup does); the sources
# stay the law, and a build without it (colcon's, a plain pip install) runs them as they
# are. Their dataclasses (and the path) say @mypyc_attr(native_class=False)
# (cfc_core/_mypyc.py) and stay plain Python classes: mypyc's own would check their fields'
# types when made (before the checks of bad input, which say what is wrong in one line),
# and could not be copied or pickled (an experiment is; a sweep pickles its points).
COMPILED = ['body', 'controller', 'diagnostics', 'energy', 'follower_core', 'forces', 'frames',
            'geometry', 'leader_core', 'model', 'monitor_core', 'path', 'pose_track',
            'speed_control', 'timebase', 'tracking', 'vehicle_core', 'vehicle_repulsion']


def compiled_modules():
    """Return the extension modules of `COMPILED`, or none (CFC_COMPILE unset or 0)."""
    if os.environ.get('CFC_COMPILE', '0') != '1' or {'egg_info', 'dist_info'} & set(sys.argv):
        return []  # not asked for, or only the metadata (mypyc's analysis takes 7 s)
    from mypyc.build import mypycify
    # mypy's cache in build/ (removed after the install), not beside the sources
    return mypycify(['--ignore-missing-imports', '--cache-dir', 'build/mypy_cache']
                    + [f'{package_name}/{name}.py' for name in COMPILED], opt_level='3')


setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools', 'numpy', 'PyYAML'],
    ext_modules=compiled_modules(),
    options={'build_ext': {'parallel': os.cpu_count() or 1}},
    zip_safe=False,
    maintainer='cfc developers',
    maintainer_email='dev@cfc.invalid',
    description=('The step laws of cfc, free of ROS: vehicle model, path, formation, forces, '
                 'controllers, node cores and the direct engine.'),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
        ],
    },
)
