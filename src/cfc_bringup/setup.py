from setuptools import find_packages, setup

package_name = 'cfc_bringup'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools', 'numpy', 'PyYAML'],
    zip_safe=True,
    maintainer='cfc developers',
    maintainer_email='dev@cfc.invalid',
    description=('Running cfc: the orchestrator (cfc-run), the direct engine, the lockstep clock, '
                 'the recorder, the node container, bag tools, the matrix and benchmarks.'),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'lockstep_clock = cfc_bringup.lockstep_clock:main',
        ],
    },
)
